"""Training targets: the four maps the network learns, painted from positive grasp rectangles.

Q = 1 on the middle third of each positive rectangle along its opening (paper, GG-CNN) and 0
elsewhere; cos 2phi, sin 2phi and width / width_scale_px are painted on the same pixels, width
clipped to width_scale_px first. The scale is the decoder's own (`PostprocessConfig.width_scale_px`),
so target and decoder cannot disagree. Rectangles must already be in the maps' pixel space.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from model_export.grasp import GraspRectangle

SUBPIXEL_BITS = 4  # fillPoly fixed-point precision: corners are placed to 1/16 px


def grasp_maps(rectangles: list[GraspRectangle], size: int,
               width_scale_px: float = 150.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(q, cos2, sin2, width) float32 size x size maps; a later rectangle overwrites an earlier one."""
    q = np.zeros((size, size), np.float32)
    cos2 = np.zeros_like(q)
    sin2 = np.zeros_like(q)
    width = np.zeros_like(q)
    for rectangle in rectangles:
        mask = polygon_mask(rectangle.middle_third(), size)
        angle = rectangle.angle
        q[mask] = 1.0
        cos2[mask] = math.cos(2 * angle)
        sin2[mask] = math.sin(2 * angle)
        width[mask] = min(rectangle.opening, width_scale_px) / width_scale_px
    return q, cos2, sin2, width


def polygon_mask(rectangle: GraspRectangle, size: int) -> np.ndarray:
    """Boolean size x size mask of the pixels whose centres the rectangle covers."""
    canvas = np.zeros((size, size), np.uint8)
    corners = np.round(rectangle.points * (1 << SUBPIXEL_BITS)).astype(np.int32)
    cv2.fillPoly(canvas, [corners], 1, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return canvas.astype(bool)
