"""Grasp candidates for labelling: antipodal pairs on the rendered object silhouettes, plus random ones.

A top-down parallel-jaw grasp holds when the pads press on two opposing faces whose normals lie
inside the friction cone of the closing axis. Seen from the camera, those faces are the silhouette's
boundary, so candidates are found by casting a ray from a boundary pixel inwards (close to its normal)
to where it leaves the object, and keeping pairs whose exit normal is also inside the cone. Random
candidates (anywhere on or near the objects, any angle and opening) add the hard negatives a
detector must learn. An antipodal centre is the chord's midpoint shifted along the closing axis by up to
`centre_shift` of the clearance, so labels do not teach that only exact midpoints hold. Nothing here runs
physics; `labelling.py` decides which candidates hold.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from service.camera import Pinhole
from service.geometry import metres_to_pixels, pixels_to_metres
from service.gripper import PANDA
from service.postprocess import wrap_angle


@dataclass(frozen=True)
class SamplingConfig:
    antipodal: int = 36
    random: int = 12
    friction_cone_deg: float = 20.0  # conservative for pad friction ~1 and object friction 0.7-1
    ray_jitter_deg: float = 12.0
    clearance_m: tuple[float, float] = (0.012, 0.025)  # opening minus object width at the grasp
    max_opening_m: float = PANDA.max_opening_m
    finger_width_m: float = PANDA.pad_width_m
    random_opening_m: tuple[float, float] = (0.02, PANDA.max_opening_m)
    centre_shift: float = 0.4  # antipodal centres move along the axis by up to this share of half the clearance


@dataclass(frozen=True)
class ImageGrasp:
    """A grasp in the pixels of the frame, with the metric opening it is tested with.

    `angle` follows the conventions (closing axis from +u towards -v, in [-pi/2, pi/2));
    `surface_depth_m` is the clean depth at the centre, the depth at which pixels and metres relate;
    `opening_m` is what the gripper opens to, `chord_m` the object's width across the axis (antipodal only).
    """

    u: float
    v: float
    angle: float
    opening_m: float
    surface_depth_m: float
    kind: str  # "antipodal" or "random"
    chord_m: float | None = None

    def axis(self) -> np.ndarray:
        return np.array([np.cos(self.angle), -np.sin(self.angle)])

    def pixels(self, length_m: float, angle: float, intr: Pinhole) -> float:
        """A metric length at the grasp depth along an image direction, in pixels."""
        return metres_to_pixels(length_m, angle, self.surface_depth_m, intr.fx, intr.fy)

    def corners(self, intr: Pinhole, finger_width_m: float, length_m: float | None = None) -> np.ndarray:
        """Cornell rectangle, 4 x 2 (x, y): corner0 -> corner1 is the opening (`length_m`, default the
        gripper's opening), corner1 -> corner2 the jaw."""
        a = self.axis()
        b = np.array([-a[1], a[0]])
        half_w = a * self.pixels(self.opening_m if length_m is None else length_m, self.angle, intr) / 2
        half_h = b * self.pixels(finger_width_m, self.angle + np.pi / 2, intr) / 2
        c = np.array([self.u, self.v])
        return np.array([c - half_w - half_h, c + half_w - half_h, c + half_w + half_h, c - half_w + half_h])


def _outward_normals(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    smooth = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 2.0)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    norm = np.hypot(gx, gy) + 1e-9
    return -gx / norm, -gy / norm


def _surface_depth(depth_m: np.ndarray, u: float, v: float) -> float:
    h, w = depth_m.shape
    x, y = int(round(u)), int(round(v))
    window = depth_m[max(0, y - 2): min(h, y + 3), max(0, x - 2): min(w, x + 3)]
    return float(np.median(window))


def antipodal_candidates(object_mask: np.ndarray, depth_m: np.ndarray, intr: Pinhole, rng: np.random.Generator,
                         count: int, cfg: SamplingConfig = SamplingConfig()) -> list[ImageGrasp]:
    """Up to `count` antipodal grasps on one object's silhouette (bool mask)."""
    contours, _ = cv2.findContours(object_mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return []
    boundary = np.concatenate([c[:, 0, :] for c in contours]).astype(np.float64)
    nx, ny = _outward_normals(object_mask)
    h, w = object_mask.shape
    cos_cone = np.cos(np.deg2rad(cfg.friction_cone_deg))
    max_len_px = int(cfg.max_opening_m * max(intr.fx, intr.fy) / max(float(depth_m.min()), 0.1)) + 4
    steps = np.arange(1, max_len_px, 0.5)
    grasps: list[ImageGrasp] = []
    for _ in range(count * 4):
        if len(grasps) >= count:
            break
        x1, y1 = boundary[rng.integers(len(boundary))]
        n1 = np.array([nx[int(y1), int(x1)], ny[int(y1), int(x1)]])
        turn = np.deg2rad(rng.uniform(-cfg.ray_jitter_deg, cfg.ray_jitter_deg))
        d = -np.array([n1[0] * np.cos(turn) - n1[1] * np.sin(turn), n1[0] * np.sin(turn) + n1[1] * np.cos(turn)])
        xs, ys = np.round(x1 + d[0] * steps).astype(int), np.round(y1 + d[1] * steps).astype(int)
        inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
        inside[inside] = object_mask[ys[inside], xs[inside]]
        outside = np.nonzero(~inside[2:])[0]
        if len(outside) == 0:
            continue
        k = outside[0] + 1  # last step inside the object
        x2, y2 = x1 + d[0] * steps[k], y1 + d[1] * steps[k]
        n2 = np.array([nx[int(round(y2)), int(round(x2))], ny[int(round(y2)), int(round(x2))]])
        if np.dot(n2, d) < cos_cone or np.dot(-n1, d) < cos_cone:
            continue
        angle = float(wrap_angle(float(np.arctan2(-d[1], d[0]))))
        z = _surface_depth(depth_m, (x1 + x2) / 2, (y1 + y2) / 2)
        width_m = pixels_to_metres(steps[k] + 1.0, angle, z, intr.fx, intr.fy)
        clearance = rng.uniform(*cfg.clearance_m)
        opening = width_m + clearance
        if opening > cfg.max_opening_m:
            continue
        shift_px = metres_to_pixels(rng.uniform(-1, 1) * cfg.centre_shift * clearance / 2, angle, z, intr.fx, intr.fy)
        u, v = (x1 + x2) / 2 + shift_px * d[0], (y1 + y2) / 2 + shift_px * d[1]
        grasps.append(ImageGrasp(float(u), float(v), angle, float(opening), z, "antipodal", float(width_m)))
    return grasps


def random_candidates(objects_mask: np.ndarray, depth_m: np.ndarray, rng: np.random.Generator, count: int,
                      cfg: SamplingConfig = SamplingConfig()) -> list[ImageGrasp]:
    """Centres on or near any object, uniform angle and opening."""
    near = cv2.dilate(objects_mask.astype(np.uint8), np.ones((15, 15), np.uint8))
    vs, us = np.nonzero(near)
    if len(us) == 0:
        return []
    picks = rng.integers(len(us), size=count)
    return [ImageGrasp(float(us[i]), float(vs[i]), float(wrap_angle(float(rng.uniform(-np.pi, np.pi)))),
                       float(rng.uniform(*cfg.random_opening_m)), _surface_depth(depth_m, us[i], vs[i]), "random")
            for i in picks]


def sample_candidates(mask: np.ndarray, depth_m: np.ndarray, intr: Pinhole, rng: np.random.Generator,
                      cfg: SamplingConfig = SamplingConfig()) -> list[ImageGrasp]:
    """Antipodal candidates shared among the objects of `mask` (values 1..K), then random ones."""
    labels = [k for k in np.unique(mask) if k > 0]
    grasps: list[ImageGrasp] = []
    for i, k in enumerate(labels):
        share = cfg.antipodal // len(labels) + (1 if i < cfg.antipodal % len(labels) else 0)
        grasps += antipodal_candidates(mask == k, depth_m, intr, rng, share, cfg)
    return grasps + random_candidates(mask > 0, depth_m, rng, cfg.random, cfg)
