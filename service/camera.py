"""The pinhole camera model of the project's conventions, once: the service deprojects a grasp with it and the
simulation harness renders, labels and adds noise with it.

Intrinsics are in pixels of the frame, with the top-left pixel's centre at (0, 0); camera points are in the optical
frame (x right, y down, z forward) and z is depth along the optical axis, not ray length. Rectified images only:
no distortion. Plain numpy, no import of the app, so training and the harness can use it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pinhole:
    """Pinhole intrinsics; `width` and `height` (pixels) where the image size is known."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None = None
    height: int | None = None

    def deproject(self, u: np.ndarray | float, v: np.ndarray | float, z: np.ndarray | float) -> np.ndarray:
        """Pixels at depths z -> camera points, stacked on a last axis of 3 (a scalar pixel gives one point), in
        the inputs' precision: the harness's noise works in float32 over whole images."""
        u, v, z = np.broadcast_arrays(*(np.asarray(a) for a in (u, v, z)))
        return np.stack([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z], axis=-1)

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Camera points N x 3 -> their pixels and depth, N x 3 (u, v, z)."""
        p = np.atleast_2d(np.asarray(points_camera, float))
        return np.c_[self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy, p[:, 2]]
