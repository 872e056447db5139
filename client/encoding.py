"""Images to bytes for the wire, following the project's depth conventions.

Float depth is metres (0, NaN and inf mean no reading and go out as 0); integer depth is stored units
with a `depth_scale` in metres per unit. RGB is H x W x 3 uint8 in R, G, B order; OpenCV wants B, G, R,
so the swap happens here and nowhere else.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import cv2
import numpy as np

DEPTH_ENCODINGS = ("png", "npy", "tiff")
RGB_ENCODINGS = ("png", "jpeg")
MM_PER_M = 1000.0
_CONTENT_TYPES = {"png": "image/png", "tiff": "image/tiff", "jpeg": "image/jpeg", "npy": "application/octet-stream"}


@dataclass(frozen=True)
class EncodedImage:
    """One image ready to upload, with what the service needs to decode it."""

    data: bytes
    encoding: str
    depth_scale: float | None = None

    @property
    def content_type(self) -> str:
        return _CONTENT_TYPES[self.encoding]

    def filename(self, stem: str) -> str:
        return f"{stem}.{'tiff' if self.encoding == 'tiff' else self.encoding}"


def _imencode(ext: str, image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(ext, image)
    if not ok:
        raise ValueError(f"OpenCV could not encode a {image.dtype} image as {ext}")
    return buf.tobytes()


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return buf.getvalue()


def encode_depth(depth: np.ndarray, encoding: str = "png", depth_scale: float | None = None) -> EncodedImage:
    """Depth frame to bytes: float metres, or integer units with `depth_scale` (default 0.001, millimetres).

    PNG carries float depth as 16-bit millimetres (1 mm steps, the ROS `16UC1` convention); NPY and
    TIFF carry it as float32 metres without loss. Integer depth is sent as it is, never rescaled.
    """
    if encoding not in DEPTH_ENCODINGS:
        raise ValueError(f"depth encoding must be one of {DEPTH_ENCODINGS}, got {encoding!r}")
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    if depth.ndim != 2:
        raise ValueError(f"depth must be H x W, got shape {depth.shape}")
    if np.issubdtype(depth.dtype, np.floating):
        if depth_scale is not None:
            raise ValueError("float depth is in metres; depth_scale only applies to integer depth")
        metres = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
        if encoding == "png":
            mm = np.clip(np.rint(metres * MM_PER_M), 0, np.iinfo(np.uint16).max).astype(np.uint16)
            return EncodedImage(_imencode(".png", mm), "png", 1.0 / MM_PER_M)
        data = _npy(metres) if encoding == "npy" else _imencode(".tiff", metres)
        return EncodedImage(data, encoding, 1.0)
    if depth.dtype != np.uint16:
        raise ValueError(f"integer depth must be uint16, got {depth.dtype}")
    scale = 1.0 / MM_PER_M if depth_scale is None else float(depth_scale)
    if not scale > 0:
        raise ValueError(f"depth_scale must be positive, got {scale}")
    data = _npy(depth) if encoding == "npy" else _imencode(f".{encoding}", depth)
    return EncodedImage(data, encoding, scale)


def encode_rgb(rgb: np.ndarray, encoding: str = "png") -> EncodedImage:
    """H x W x 3 uint8 R, G, B to PNG (lossless, the default) or JPEG (smaller, lossy)."""
    if encoding not in RGB_ENCODINGS:
        raise ValueError(f"rgb encoding must be one of {RGB_ENCODINGS}, got {encoding!r}")
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be H x W x 3 uint8, got shape {rgb.shape} {rgb.dtype}")
    ext = ".png" if encoding == "png" else ".jpg"
    return EncodedImage(_imencode(ext, np.ascontiguousarray(rgb[:, :, ::-1])), encoding)
