"""Grasp rectangles (Cornell style) and the rectangle metric's geometry.

A rectangle is 4 corners (x = column, y = row). As GG-CNN and GR-ConvNet read Cornell, the edge
corner0 -> corner1 runs along the closing axis: its direction is the grasp angle, measured from +u
towards -v (counter-clockwise as displayed) and wrapped to [-pi/2, pi/2), and its length is the
opening; corner1 -> corner2 is the jaw size. This module is the only place that turns corners into
(centre, angle, opening, jaw) and back, so labels, augmentation and evaluation cannot disagree.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from service.postprocess import PixelGrasp, wrap_angle


@dataclass(frozen=True)
class GraspRectangle:
    """Four (x, y) corners as a float64 [4, 2] array, corner order as in the Cornell files."""

    points: np.ndarray

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=np.float64)
        if points.shape != (4, 2):
            raise ValueError(f"a grasp rectangle needs 4 (x, y) corners, got shape {points.shape}")
        object.__setattr__(self, "points", points)

    @classmethod
    def from_grasp(cls, u: float, v: float, angle: float, opening_px: float, jaw_px: float) -> GraspRectangle:
        """Corners of the rectangle centred at (u, v) whose closing axis points along `angle`."""
        closing = np.array([math.cos(angle), -math.sin(angle)])
        jaw = np.array([math.sin(angle), math.cos(angle)])
        centre = np.array([u, v], dtype=np.float64)
        half_open, half_jaw = closing * opening_px / 2, jaw * jaw_px / 2
        return cls(np.stack([
            centre - half_open - half_jaw,
            centre + half_open - half_jaw,
            centre + half_open + half_jaw,
            centre - half_open + half_jaw,
        ]))

    @classmethod
    def from_pixel_grasp(cls, grasp: PixelGrasp, jaw_px: float | None = None) -> GraspRectangle:
        """The rectangle of a decoded grasp; the jaw defaults to half the opening, as GG-CNN evaluates."""
        jaw = grasp.width_px / 2 if jaw_px is None else jaw_px
        return cls.from_grasp(grasp.u, grasp.v, grasp.angle, grasp.width_px, jaw)

    def to_pixel_grasp(self, quality: float = 1.0) -> PixelGrasp:
        u, v = self.centre
        return PixelGrasp(u=u, v=v, angle=self.angle, width_px=self.opening, quality=quality)

    @property
    def centre(self) -> tuple[float, float]:
        u, v = self.points.mean(axis=0)
        return float(u), float(v)

    @property
    def angle(self) -> float:
        dx, dy = self.points[1] - self.points[0]
        return float(wrap_angle(math.atan2(-dy, dx)))

    @property
    def opening(self) -> float:
        """Length of corner0 -> corner1: the finger opening in pixels."""
        return float(np.linalg.norm(self.points[1] - self.points[0]))

    @property
    def jaw(self) -> float:
        """Length of corner1 -> corner2: the jaw (finger) size in pixels."""
        return float(np.linalg.norm(self.points[2] - self.points[1]))

    def middle_third(self) -> GraspRectangle:
        """The training mask of the paper and GG-CNN: the middle third along the opening, full jaw."""
        u, v = self.centre
        return GraspRectangle.from_grasp(u, v, self.angle, self.opening / 3, self.jaw)

    def transformed(self, matrix: np.ndarray) -> GraspRectangle:
        """Corners mapped by a 2x3 affine matrix (the one the image was warped with)."""
        matrix = np.asarray(matrix, dtype=np.float64)
        return GraspRectangle(self.points @ matrix[:, :2].T + matrix[:, 2])

    def mapped(self, fn: Callable[[float, float], tuple[float, float]]) -> GraspRectangle:
        """Corners mapped point-wise, e.g. by `Crop.frame_to_model`."""
        return GraspRectangle(np.array([fn(float(x), float(y)) for x, y in self.points]))

    def area(self) -> float:
        return float(abs(cv2.contourArea(self.points.astype(np.float32))))

    def iou(self, other: GraspRectangle) -> float:
        """Polygon intersection over union (exact for convex quadrilaterals)."""
        a, b = self.points.astype(np.float32), other.points.astype(np.float32)
        inter, _ = cv2.intersectConvexConvex(_counter_clockwise(a), _counter_clockwise(b))
        union = self.area() + other.area() - inter
        return float(inter / union) if union > 0 else 0.0


def _counter_clockwise(points: np.ndarray) -> np.ndarray:
    """intersectConvexConvex needs a consistent winding; Cornell files use either."""
    signed = cv2.contourArea(points, oriented=True)
    return points[::-1].copy() if signed < 0 else points


def angle_difference(a: float, b: float) -> float:
    """Absolute difference of two grasp angles modulo pi, in [0, pi/2]."""
    return abs(float(wrap_angle(a - b)))


def grasp_matches(predicted: GraspRectangle, truths: list[GraspRectangle],
                  min_iou: float = 0.25, max_angle: float = math.radians(30)) -> bool:
    """The rectangle metric of GG-CNN and GR-ConvNet: some positive within 30 deg and IoU > 0.25."""
    return any(
        angle_difference(predicted.angle, truth.angle) < max_angle and predicted.iou(truth) > min_iou
        for truth in truths
    )
