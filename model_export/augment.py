"""Label-consistent augmentation: one random affine warp applied to the frame and its rectangles.

The paper augments by rotating, translating, cropping and scaling the raw data. All four are one
2x3 affine in frame pixels (rotation by any angle and zoom about the centre of the model's crop,
then a shift), so the same matrix warps the depth, the RGB and the rectangle corners; the shared
preprocessing then cuts the usual crop out of the warped frame. Zooming in is the random crop.
Missing depth stays missing (valid-weighted warp), so the shared inpainting still sees the holes.
Zoom changes pixels per metre, so metric models train with `METRIC` (rotations, flips of the angle by turning,
shifts; no zoom): their scale comes from real camera heights and focal lengths instead. `mirror` also reflects half
the frames about the crop's vertical axis (before the turn): a mirrored scene is as graspable as the scene, and
rotations alone never show the network an object's mirror image.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from service.preprocess import Crop, valid_depth_mask


@dataclass(frozen=True)
class AugmentConfig:
    max_rotation_deg: float = 180.0  # uniform in [-max, max]: any angle by default
    min_zoom: float = 0.8  # < 1 shows more of the scene, > 1 is a random crop
    max_zoom: float = 1.2
    max_shift_fraction: float = 0.1  # of the crop side, independently in u and v
    mirror: bool = False  # reflect half the frames (u -> -u about the crop centre) before turning

    def to_dict(self) -> dict:
        return asdict(self)


METRIC = AugmentConfig(min_zoom=1.0, max_zoom=1.0)


def affine_about(centre: tuple[float, float], angle: float, zoom: float, shift: tuple[float, float],
                 mirrored: bool = False) -> np.ndarray:
    """2x3 matrix: reflect u about `centre` (if `mirrored`), turn by `angle` (counter-clockwise as displayed, so
    grasp angles grow by it) and scale by `zoom` about `centre`, then shift by (du, dv) pixels."""
    matrix = cv2.getRotationMatrix2D(centre, math.degrees(angle), zoom)
    if mirrored:  # u -> 2 cu - u first: the turn's linear part gets its first column negated
        matrix[:, 2] += matrix[:, 0] * 2 * centre[0]
        matrix[:, 0] *= -1
    matrix[:, 2] += shift
    return matrix


def random_affine(rng: np.random.Generator, cfg: AugmentConfig, crop: Crop) -> np.ndarray:
    centre = (crop.x0 + (crop.width - 1) / 2, crop.y0 + (crop.height - 1) / 2)
    angle = math.radians(rng.uniform(-cfg.max_rotation_deg, cfg.max_rotation_deg))
    zoom = rng.uniform(cfg.min_zoom, cfg.max_zoom)
    du, dv = rng.uniform(-cfg.max_shift_fraction, cfg.max_shift_fraction, size=2) * crop.size
    mirrored = bool(cfg.mirror and rng.random() < 0.5)  # drawn only when asked: unmirrored runs replay exactly
    return affine_about(centre, angle, zoom, (du, dv), mirrored)


def warp_depth(depth_m: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Warp metric depth; output pixels that are mostly interpolated from holes become holes (0)."""
    height, width = depth_m.shape
    valid = valid_depth_mask(depth_m)
    args = dict(flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    weight = cv2.warpAffine(valid.astype(np.float32), matrix, (width, height), **args)
    summed = cv2.warpAffine(np.where(valid, depth_m, 0).astype(np.float32), matrix, (width, height), **args)
    out = np.zeros_like(summed)
    keep = weight > 0.5
    out[keep] = summed[keep] / weight[keep]
    return out


def warp_image(image: np.ndarray, matrix: np.ndarray, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    height, width = image.shape[:2]
    return cv2.warpAffine(image, matrix, (width, height), flags=interpolation, borderMode=cv2.BORDER_REPLICATE)
