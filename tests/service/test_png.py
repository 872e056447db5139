"""The fast PNG path gives OpenCV's pixels, hands every other PNG to OpenCV and refuses corrupt ones."""

import struct
import zlib

import cv2
import numpy as np
import pytest

from service import png
from service.decode import decode_depth, decode_rgb
from service.errors import ApiError


def chunk(kind: bytes, payload: bytes) -> bytes:
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))


def handmade(filtered_rows: np.ndarray, filters: np.ndarray, bits: int, colour: int = 0) -> bytes:
    """A PNG whose rows carry the given filter types and already-filtered bytes (any bytes are a valid image)."""
    height = filtered_rows.shape[0]
    width = filtered_rows.shape[1] // (bits // 8 * (3 if colour == 2 else 1))
    stream = np.concatenate([filters[:, None].astype(np.uint8), filtered_rows], axis=1).tobytes()
    ihdr = struct.pack(">IIBBBBB", width, height, bits, colour, 0, 0, 0)
    return png.SIGNATURE + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(stream)) + chunk(b"IEND", b"")


def opencv(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)


@pytest.mark.parametrize("dtype", [np.uint16, np.uint8])
@pytest.mark.parametrize("shape", [(480, 640), (7, 3), (1, 1)])
def test_opencv_encoded_grey_decodes_fast_to_the_same_pixels(dtype, shape):
    image = np.random.default_rng(0).integers(0, np.iinfo(dtype).max, shape, dtype=dtype)
    data = cv2.imencode(".png", image)[1].tobytes()
    fast = png.decode(data)
    assert fast is not None and fast.dtype == dtype
    np.testing.assert_array_equal(fast, image)


@pytest.mark.parametrize("bits", [16, 8])
def test_rows_mixing_none_and_sub_filters_unfilter_like_opencv(bits):
    rng = np.random.default_rng(1)
    rows = rng.integers(0, 256, (33, 21 * bits // 8), dtype=np.uint8)
    data = handmade(rows, rng.integers(0, 2, 33), bits)
    np.testing.assert_array_equal(png.decode(data), opencv(data))


@pytest.mark.parametrize("row_filter", [2, 3, 4])  # Up, Average, Paeth
def test_other_row_filters_go_to_opencv_with_the_same_result(row_filter):
    rng = np.random.default_rng(2)
    rows = rng.integers(0, 256, (12, 2 * 9), dtype=np.uint8)
    filters = np.where(rng.random(12) < 0.5, 1, row_filter)
    filters[0] = row_filter
    data = handmade(rows, filters, 16)
    assert png.decode(data) is None
    np.testing.assert_allclose(decode_depth(data, "png", 0.001, None, None, 10**6),
                               opencv(data).astype(np.float32) * np.float32(0.001))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_rgb_decodes_fast_in_rgb_order(dtype):
    rgb = np.random.default_rng(3).integers(0, np.iinfo(dtype).max, (10, 12, 3), dtype=dtype)
    data = cv2.imencode(".png", rgb[..., ::-1])[1].tobytes()
    np.testing.assert_array_equal(png.decode(data), rgb)
    if dtype == np.uint8:
        np.testing.assert_array_equal(decode_rgb(data, "png", None, None, 10**6), rgb)


def test_alpha_and_palette_pngs_are_left_to_opencv():
    rgba = np.random.default_rng(4).integers(0, 256, (10, 12, 4), dtype=np.uint8)
    data = cv2.imencode(".png", rgba)[1].tobytes()
    assert png.decode(data) is None
    np.testing.assert_array_equal(decode_rgb(data, "png", None, None, 10**6), rgba[..., [2, 1, 0]])


def test_a_transparency_key_is_left_to_opencv():
    data = handmade(np.zeros((4, 8), np.uint8), np.zeros(4), 16)
    at = data.index(b"IDAT") - 4
    data = data[:at] + chunk(b"tRNS", b"\x00\x00") + data[at:]
    assert png.decode(data) is None


def corrupted_idat(data: bytes) -> bytes:
    at = data.index(b"IDAT") + 10
    return data[:at] + bytes([data[at] ^ 0xFF]) + data[at + 1 :]


def taller(data: bytes) -> bytes:
    """The same image data under a header that promises twice the rows."""
    ihdr = struct.pack(">IIBBBBB", 64, 96, 16, 0, 0, 0, 0)
    return png.SIGNATURE + chunk(b"IHDR", ihdr) + data[33:]


def bomb() -> bytes:
    """A 4 x 4 header over a stream that inflates to 10 MB."""
    ihdr = struct.pack(">IIBBBBB", 4, 4, 16, 0, 0, 0, 0)
    return (png.SIGNATURE + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(bytes(10_000_000)))
            + chunk(b"IEND", b""))


@pytest.mark.parametrize("name, make, message", [
    ("bad CRC", lambda d: corrupted_idat(d), "CRC"),
    ("truncated", lambda d: d[: len(d) // 2], "truncated"),
    ("no IEND", lambda d: d[: d.index(b"IEND") - 4], "truncated"),
    ("inflates short", lambda d: taller(d), "inflates to 6192 bytes, the header needs 12384"),
    ("bomb", lambda d: bomb(), r"inflates to 37\+ bytes, the header needs 36"),
])
def test_corrupt_pngs_are_refused_naming_the_field(name, make, message):
    good = cv2.imencode(".png", np.arange(64 * 48, dtype=np.uint16).reshape(48, 64))[1].tobytes()
    data = make(good)
    with pytest.raises(png.CorruptPng, match=message):
        png.decode(data)
    with pytest.raises(ApiError) as caught:
        decode_depth(data, "png", None, None, None, 10**8)
    assert caught.value.status == 400 and caught.value.field == "depth"
