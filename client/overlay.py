"""Grasps drawn on the frame they were predicted for, for people to look at (not for the robot).

A grasp is drawn as its closing axis from finger to finger with a short jaw plate at each end, green
when valid and red when not, best grasp thickest.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from client.result import Grasp

VALID_RGB = (40, 220, 40)
INVALID_RGB = (230, 40, 40)


def depth_to_rgb(depth_m: np.ndarray) -> np.ndarray:
    """Depth shown as a colour map over its valid range (near = warm); pixels without a reading are black."""
    valid = np.isfinite(depth_m) & (depth_m > 0)
    out = np.zeros((*depth_m.shape, 3), np.uint8)
    if not valid.any():
        return out
    lo, hi = np.percentile(depth_m[valid], [1, 99])
    scaled = np.clip((hi - np.where(valid, depth_m, hi)) / max(hi - lo, 1e-6), 0, 1)
    out[:] = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_JET)[:, :, ::-1]
    out[~valid] = 0
    return out


def draw_grasps(image_rgb: np.ndarray, grasps: Sequence[Grasp]) -> np.ndarray:
    """Copy of the H x W x 3 RGB frame with each grasp drawn; image-space angle is counter-clockwise from +u."""
    canvas = np.ascontiguousarray(image_rgb[:, :, ::-1].copy())  # OpenCV draws on BGR
    for rank, g in reversed(list(enumerate(grasps))):
        p = g.pixel
        axis = np.array([np.cos(p.angle), -np.sin(p.angle)])
        jaw = np.array([axis[1], -axis[0]]) * max(p.width_px / 4, 4.0)
        centre = np.array([p.u, p.v])
        ends = [centre - axis * p.width_px / 2, centre + axis * p.width_px / 2]
        bgr = (VALID_RGB if g.valid else INVALID_RGB)[::-1]
        thickness = 2 if rank == 0 else 1
        cv2.line(canvas, _pt(ends[0]), _pt(ends[1]), bgr, thickness, cv2.LINE_AA)
        for end in ends:
            cv2.line(canvas, _pt(end - jaw), _pt(end + jaw), bgr, thickness + 1, cv2.LINE_AA)
        cv2.circle(canvas, _pt(centre), 3, bgr, -1, cv2.LINE_AA)
        cv2.putText(canvas, f"{g.quality:.2f}", _pt(centre + (6, -6)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, bgr, 1,
                    cv2.LINE_AA)
    return canvas[:, :, ::-1].copy()


def _pt(xy: np.ndarray) -> tuple[int, int]:
    return int(round(float(xy[0]))), int(round(float(xy[1])))


def save_png(path: str, image_rgb: np.ndarray) -> None:
    if not cv2.imwrite(path, np.ascontiguousarray(image_rgb[:, :, ::-1])):
        raise OSError(f"could not write {path}")
