"""Image bytes -> numpy: depth in metres (float32) and RGB (uint8, R-G-B order).

The pixel count is read from the file header (PNG IHDR, JPEG SOF, TIFF IFD, NPY header) or from the declared
width x height BEFORE anything is decompressed, so a small file that inflates to gigapixels is refused cheaply.
Common PNGs decode in `service.png`, with a faster inflate, the rest with OpenCV; NPY is read with
allow_pickle=False. Errors are ApiErrors naming the field.
"""

from __future__ import annotations

import io
import struct

import cv2
import numpy as np

from service import png
from service.errors import invalid, malformed, too_large, unsupported

MAGIC = {
    b"\x89PNG\r\n\x1a\n": "png",
    b"II*\x00": "tiff",
    b"MM\x00*": "tiff",
    b"\x93NUMPY": "npy",
    b"\xff\xd8\xff": "jpeg",
}
ALIASES = {"jpg": "jpeg", "tif": "tiff", "mono16": "16UC1"}
RAW = {"16UC1": (np.dtype("<u2"), 1), "32FC1": (np.dtype("<f4"), 1), "rgb8": (np.dtype(np.uint8), 3)}
DEPTH_ENCODINGS = ("png", "tiff", "npy", "16UC1", "32FC1")
RGB_ENCODINGS = ("png", "jpeg", "tiff", "npy", "rgb8")
DEFAULT_DEPTH_SCALE = {np.dtype(np.uint16): 0.001, np.dtype(np.float32): 1.0}


def sniff(data: bytes) -> str | None:
    for magic, name in MAGIC.items():
        if data.startswith(magic):
            return name
    return None


def _png_size(data: bytes) -> tuple[int, int]:
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise ValueError("no IHDR chunk")
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def _jpeg_size(data: bytes) -> tuple[int, int]:
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            raise ValueError("bad marker")
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        length = struct.unpack(">H", data[i + 2 : i + 4])[0]
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            height, width = struct.unpack(">HH", data[i + 5 : i + 9])
            return width, height
        i += 2 + length
    raise ValueError("no frame header")


def _tiff_size(data: bytes) -> tuple[int, int]:
    order = "<" if data[:2] == b"II" else ">"
    (offset,) = struct.unpack(order + "I", data[4:8])
    (count,) = struct.unpack(order + "H", data[offset : offset + 2])
    dims: dict[int, int] = {}
    for k in range(count):
        entry = data[offset + 2 + 12 * k : offset + 14 + 12 * k]
        tag, kind = struct.unpack(order + "HH", entry[:4])
        if tag in (256, 257):
            fmt = order + ("H" if kind == 3 else "I")
            dims[tag] = struct.unpack(fmt, entry[8 : 8 + struct.calcsize(fmt)])[0]
    return dims[256], dims[257]


def _npy_header(data: bytes) -> tuple[tuple[int, ...], np.dtype]:
    stream = io.BytesIO(data)
    version = np.lib.format.read_magic(stream)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, _, dtype = read(stream)  # the header only: no array data is read here
    return shape, dtype


def _check_pixels(width: int, height: int, max_pixels: int, field: str) -> None:
    if width <= 0 or height <= 0:
        raise malformed(f"image header declares {width}x{height}", field)
    if width * height > max_pixels:
        raise too_large(f"{width}x{height} = {width * height} pixels exceeds the limit of {max_pixels}", field)


def _header_size(data: bytes, kind: str, field: str) -> tuple[int, int]:
    try:
        if kind == "png":
            return _png_size(data)
        if kind == "jpeg":
            return _jpeg_size(data)
        if kind == "tiff":
            return _tiff_size(data)
        shape, dtype = _npy_header(data)
    except (ValueError, KeyError, IndexError, struct.error, SyntaxError) as exc:
        raise malformed(f"truncated or corrupt {kind} header: {exc}", field) from exc
    if dtype.hasobject:
        raise unsupported("NPY with Python objects is refused (no pickles)", field)
    if len(shape) not in (2, 3):
        raise invalid(f"NPY array must be H x W or H x W x C, got shape {list(shape)}", field, "wrong_shape")
    return shape[1], shape[0]


def _encoding(data: bytes, declared: str | None, allowed: tuple[str, ...], field: str) -> str:
    declared = ALIASES.get(declared, declared) if declared else None
    if declared in RAW:
        if declared not in allowed:
            raise unsupported(f"encoding {declared} is not accepted for {field}", field)
        return declared
    found = sniff(data)
    if declared is not None and declared not in allowed:
        raise unsupported(f"encoding {declared!r} is not one of {list(allowed)}", field)
    if found is None:
        raise unsupported(f"unrecognised image bytes (expected one of {list(allowed)})", field)
    if declared is not None and declared != found:
        raise unsupported(f"encoding says {declared} but the bytes are {found}", field)
    if found not in allowed:
        raise unsupported(f"{found} is not accepted for {field}", field)
    return found


def _decode(
    data: bytes, declared: str | None, allowed: tuple[str, ...], width: int | None, height: int | None,
    max_pixels: int, field: str,
) -> tuple[np.ndarray, bool]:
    """Bytes -> (array, whether colour is in R-G-B order): PNG fast path, raw and NPY as stored, OpenCV B-G-R."""
    kind = _encoding(data, declared, allowed, field)
    if kind in RAW:
        if width is None or height is None:
            raise invalid(f"encoding {kind} needs width and height", field, "missing_size")
        _check_pixels(width, height, max_pixels, field)
        dtype, channels = RAW[kind]
        expected = width * height * channels * dtype.itemsize
        if len(data) != expected:
            raise malformed(f"{kind} {width}x{height} needs {expected} bytes, got {len(data)}", field)
        shape = (height, width, channels) if channels > 1 else (height, width)
        return np.frombuffer(data, dtype).reshape(shape), True
    w, h = _header_size(data, kind, field)
    _check_pixels(w, h, max_pixels, field)
    if kind == "npy":
        try:
            return np.load(io.BytesIO(data), allow_pickle=False), True
        except (ValueError, OSError, EOFError) as exc:
            raise malformed(f"truncated or corrupt npy: {exc}", field) from exc
    if kind == "png":
        try:
            image = png.decode(data)
        except png.CorruptPng as exc:
            raise malformed(f"truncated or corrupt png image: {exc}", field) from exc
        if image is not None:
            return image, True
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.shape[0] != h or image.shape[1] != w:
        raise malformed(f"truncated or corrupt {kind} image", field)
    return image, False


def decode_depth(
    data: bytes, encoding: str | None, depth_scale: float | None, width: int | None, height: int | None,
    max_pixels: int,
) -> np.ndarray:
    """Depth image -> H x W float32 metres; 0, NaN and inf stay as they are (no reading)."""
    raw, _ = _decode(data, encoding, DEPTH_ENCODINGS, width, height, max_pixels, "depth")
    if raw.ndim != 2:
        raise invalid(f"depth must have one channel, got shape {list(raw.shape)}", "depth", "wrong_shape")
    if raw.dtype not in DEFAULT_DEPTH_SCALE:
        raise invalid(f"depth must be uint16 or float32, got {raw.dtype}", "depth", "wrong_dtype")
    scale = DEFAULT_DEPTH_SCALE[raw.dtype] if depth_scale is None else depth_scale
    if raw.dtype == np.float32 and scale == 1.0:
        return raw
    return raw.astype(np.float32) * np.float32(scale)


def decode_rgb(
    data: bytes, encoding: str | None, width: int | None, height: int | None, max_pixels: int
) -> np.ndarray:
    """Colour image -> H x W x 3 uint8 in R, G, B order."""
    raw, in_rgb_order = _decode(data, encoding, RGB_ENCODINGS, width, height, max_pixels, "rgb")
    if raw.dtype != np.uint8:
        raise invalid(f"rgb must be 8-bit, got {raw.dtype}", "rgb", "wrong_dtype")
    if raw.ndim == 2:
        return cv2.cvtColor(raw, cv2.COLOR_GRAY2RGB)
    if raw.ndim != 3 or raw.shape[2] not in (3, 4):
        raise invalid(f"rgb must have 3 channels, got shape {list(raw.shape)}", "rgb", "wrong_shape")
    if in_rgb_order:
        return raw[..., :3]
    return cv2.cvtColor(raw, cv2.COLOR_BGRA2RGB if raw.shape[2] == 4 else cv2.COLOR_BGR2RGB)
