"""A PNG of the frame with the returned grasps drawn: a debugging aid for people, never read back by code.

Each grasp is the closing axis (finger to finger) with short jaw ticks at both ends, green when valid and
red when not, labelled with its rank and quality. Depth-only requests are drawn on the depth as grey.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from service.postprocess import PixelGrasp
from service.preprocess import valid_depth_mask

VALID_BGR = (40, 200, 40)
INVALID_BGR = (40, 40, 220)


def background(depth_m: np.ndarray, rgb: np.ndarray | None) -> np.ndarray:
    """BGR canvas: the colour frame, or the depth scaled to grey (near = bright)."""
    if rgb is not None:
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    valid = valid_depth_mask(depth_m)
    near, far = (float(depth_m[valid].min()), float(depth_m[valid].max())) if valid.any() else (0.0, 1.0)
    grey = np.where(valid, (far - depth_m) / max(far - near, 1e-6) * 255, 0).astype(np.uint8)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


def draw_grasps(canvas: np.ndarray, grasps: list[tuple[PixelGrasp, bool]]) -> np.ndarray:
    """Frame-pixel grasps with their validity, drawn in place on a BGR image."""
    thickness = max(1, round(min(canvas.shape[:2]) / 240))
    for rank, (g, valid) in enumerate(grasps, start=1):
        colour = VALID_BGR if valid else INVALID_BGR
        axis = np.array([math.cos(g.angle), -math.sin(g.angle)])
        jaw = np.array([axis[1], -axis[0]]) * max(4.0, g.width_px * 0.2)
        centre = np.array([g.u, g.v])
        ends = [centre - axis * g.width_px / 2, centre + axis * g.width_px / 2]
        cv2.line(canvas, _pt(ends[0]), _pt(ends[1]), colour, thickness, cv2.LINE_AA)
        for end in ends:
            cv2.line(canvas, _pt(end - jaw), _pt(end + jaw), colour, thickness + 1, cv2.LINE_AA)
        cv2.circle(canvas, _pt(centre), thickness + 2, colour, -1, cv2.LINE_AA)
        cv2.putText(canvas, f"{rank}:{g.quality:.2f}", _pt(centre + (6, -6)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4 * thickness, colour, thickness, cv2.LINE_AA)
    return canvas


def overlay_png(depth_m: np.ndarray, rgb: np.ndarray | None, grasps: list[tuple[PixelGrasp, bool]]) -> bytes:
    ok, buf = cv2.imencode(".png", draw_grasps(background(depth_m, rgb), grasps))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))
