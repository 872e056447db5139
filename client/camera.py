"""Camera parameters in the forms robot code already has them, turned into what the wire carries.

Accepts `{fx, fy, cx, cy}`, `{K: [9 numbers]}`, ROS 1 / ROS 2 `CameraInfo` (as a dict or a message object,
`K` or `k`, with `width` and `height`) and 3x3 matrices. Checks here are only the ones that catch a
mistake before the upload; the service validates again and its answer is the authority.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels of the frame as sent (rectified images, no distortion)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None = None  # the frame's size, where known: the service checks it against the image sent
    height: int | None = None

    def to_wire(self) -> dict[str, float | int]:
        wire: dict[str, float | int] = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}
        if self.width is not None and self.height is not None:
            wire["width"] = self.width
            wire["height"] = self.height
        return wire


def _field(source: Any, *names: str) -> Any:
    """First present field among `names`, from a mapping or a message object (ROS 1 `K`, ROS 2 `k`)."""
    for name in names:
        if isinstance(source, Mapping):
            if name in source:
                return source[name]
        elif hasattr(source, name):
            return getattr(source, name)
    return None


def _from_matrix(matrix: Any, width: Any = None, height: Any = None) -> Intrinsics:
    k = np.asarray(matrix, dtype=float)
    if k.size != 9:
        raise ValueError(f"camera matrix K must have 9 numbers, got {k.size}")
    k = k.reshape(3, 3)
    return _checked(k[0, 0], k[1, 1], k[0, 2], k[1, 2], width, height)


def _checked(fx: Any, fy: Any, cx: Any, cy: Any, width: Any, height: Any) -> Intrinsics:
    values = [float(fx), float(fy), float(cx), float(cy)]
    if not all(math.isfinite(x) for x in values):
        raise ValueError(f"intrinsics must be finite, got fx, fy, cx, cy = {values}")
    if values[0] <= 0 or values[1] <= 0:
        raise ValueError(f"focal lengths must be positive, got fx={values[0]}, fy={values[1]}")
    # CameraInfo uses width = height = 0 for "not set".
    size = (int(width), int(height)) if width and height else (None, None)
    return Intrinsics(*values, *size)


def parse_intrinsics(value: Any) -> Intrinsics:
    """Intrinsics from any of the accepted forms; raises ValueError naming what was wrong."""
    if isinstance(value, Intrinsics):
        return value
    if isinstance(value, np.ndarray) or (isinstance(value, list | tuple) and len(value) in (3, 9)):
        return _from_matrix(value)
    width, height = _field(value, "width"), _field(value, "height")
    if _field(value, "fx") is not None:
        fx, fy, cx, cy = (_field(value, n) for n in ("fx", "fy", "cx", "cy"))
        if None in (fy, cx, cy):
            raise ValueError("intrinsics need all of fx, fy, cx, cy")
        return _checked(fx, fy, cx, cy, width, height)
    matrix = _field(value, "K", "k")
    if matrix is None:
        raise ValueError("intrinsics need fx, fy, cx, cy or a 3x3 camera matrix K (ROS CameraInfo)")
    return _from_matrix(matrix, width, height)


def parse_extrinsics(value: Any) -> list[list[float]] | None:
    """`T_base_camera` as nested row-major lists; a rigid 4x4 matrix mapping camera points to the base."""
    if value is None:
        return None
    t = np.asarray(value, dtype=float)
    if t.shape != (4, 4):
        raise ValueError(f"extrinsics must be a 4x4 matrix T_base_camera, got shape {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError("extrinsics must be finite")
    return t.tolist()
