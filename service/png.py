"""Fast PNG decoding for the common camera case: greyscale or RGB, 8 or 16 bits, rows filtered with None or Sub.

libpng (through OpenCV) spends most of a depth frame's decode in zlib's inflate; ISA-L's inflate is about 2.5x
faster on the same stream, and None/Sub rows unfilter as a running sum along each row, which numpy does at memory
speed. OpenCV's encoder and depth cameras' drivers write such rows. Colour comes out in R, G, B order, the file's,
with no swap to OpenCV's B, G, R and back. Anything else (palettes, alpha or tRNS transparency, interlacing,
Up/Average/Paeth rows) returns None and goes to OpenCV, so every valid PNG still decodes, to the same pixels. Chunk
CRCs are checked and the inflate is bounded by the header's size, as libpng does.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
from isal import isal_zlib

SIGNATURE = b"\x89PNG\r\n\x1a\n"
CHANNELS = {0: 1, 2: 3}  # colour type -> samples per pixel: greyscale, RGB
NO_INTERLACE = 0
ROW_FILTERS = (0, 1)  # None, Sub: the rows this decoder unfilters itself


class CorruptPng(ValueError):
    """The bytes claim to be a PNG but cannot be one (bad CRC, truncated, inflates to the wrong size)."""


def _chunks(data: bytes) -> list[tuple[bytes, memoryview]]:
    """(type, payload) of every chunk up to IEND, with CRCs checked."""
    view = memoryview(data)
    chunks, i = [], len(SIGNATURE)
    while True:
        if i + 12 > len(data):
            raise CorruptPng("truncated chunk")
        (length,) = struct.unpack_from(">I", data, i)
        kind = bytes(view[i + 4 : i + 8])
        end = i + 8 + length
        if end + 4 > len(data):
            raise CorruptPng(f"truncated {kind.decode('latin-1')} chunk")
        (crc,) = struct.unpack_from(">I", data, end)
        if zlib.crc32(view[i + 4 : end]) != crc:
            raise CorruptPng(f"CRC mismatch in {kind.decode('latin-1')} chunk")
        chunks.append((kind, view[i + 8 : end]))
        if kind == b"IEND":
            return chunks
        i = end + 4


def decode(data: bytes) -> np.ndarray | None:
    """A greyscale or RGB PNG (8 or 16 bits, non-interlaced, None/Sub rows) -> H x W (x 3, R-G-B) uint8/uint16;
    None for other PNGs."""
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise CorruptPng("no IHDR chunk")
    width, height, depth, colour, _, _, interlace = struct.unpack_from(">IIBBBBB", data, 16)
    if colour not in CHANNELS or depth not in (8, 16) or interlace != NO_INTERLACE:
        return None
    chunks = _chunks(data)
    if any(kind == b"tRNS" for kind, _ in chunks):  # OpenCV adds an alpha channel for it
        return None
    channels, sample = CHANNELS[colour], depth // 8
    bpp = channels * sample
    stride = 1 + width * bpp
    raw = _inflate([payload for kind, payload in chunks if kind == b"IDAT"], stride * height)
    rows = np.frombuffer(raw, np.uint8).reshape(height, stride)
    filters = rows[:, 0]
    if not np.isin(filters, ROW_FILTERS).all():
        return None
    pixels = rows[:, 1:].reshape(height, width, bpp)
    sub = filters == 1
    if sub.all():
        pixels = np.cumsum(pixels, axis=1, dtype=np.uint8)  # Sub: each byte adds the one bpp bytes to its left
    elif sub.any():
        pixels = pixels.copy()
        pixels[sub] = np.cumsum(pixels[sub], axis=1, dtype=np.uint8)
    shape = (height, width, channels) if channels > 1 else (height, width)
    if sample == 1:
        return pixels.reshape(shape)
    return pixels.reshape(height, width * bpp).view(">u2").astype(np.uint16).reshape(shape)


def _inflate(payloads: list[memoryview], size: int) -> bytes:
    """The IDAT stream inflated; never more than one byte beyond `size`, so a zip bomb stops there."""
    try:
        inflater = isal_zlib.decompressobj()
        parts, total = [], 0
        for payload in payloads:
            part = inflater.decompress(payload, size + 1 - total)
            parts.append(part)
            total += len(part)
            if total > size:
                break
    except isal_zlib.error as exc:
        raise CorruptPng(f"image data does not inflate: {exc}") from exc
    if total != size:
        raise CorruptPng(f"image data inflates to {total}{'+' if total > size else ''} bytes, the header needs {size}")
    return b"".join(parts)
