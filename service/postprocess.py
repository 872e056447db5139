"""Postprocessing shared by evaluation and serving: network maps -> ranked pixel grasps.

Q is smoothed with a Gaussian (GG-CNN's post-processing), grasps are local maxima of the smoothed Q, ranked,
thinned by non-maximum suppression, and decoded: angle = 0.5 * atan2(sin 2phi, cos 2phi) wrapped to
[-pi/2, pi/2). The width map means what the manifest says: `width_px / width_scale_px` in model pixels (paper),
or, when `width_max_m` is set (metric models), the jaw opening at contact in metres over `width_max_m`; a metric
grasp carries `width_m` and a `width_px` at the reference depth, which the service redoes at the grasp's own depth.
Coordinates stay in the pixel space of the maps (model input pixels); mapping back to the frame is the caller's
job (`Crop.model_to_frame`). No FastAPI, onnxruntime or torch here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class PostprocessConfig:
    """Every constant of the maps -> grasps decoding; recorded in the model manifest."""

    q_sigma: float = 2.0
    angle_sigma: float = 2.0
    width_sigma: float = 1.0
    nms_radius_px: int = 10  # in map pixels: two grasps closer than this are one grasp
    width_scale_px: float = 150.0  # paper models: the width map is width_px / 150
    width_max_m: float | None = None  # metric models: the width map is the chord in metres / width_max_m

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> PostprocessConfig:
        return cls(**data)


@dataclass(frozen=True)
class PixelGrasp:
    """A grasp in the pixel space of the maps: centre (u, v), closing-axis angle, opening, quality."""

    u: float
    v: float
    angle: float
    width_px: float
    quality: float
    width_m: float | None = None  # metric models only: the predicted jaw opening at contact


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap to [-pi/2, pi/2): a grasp and the same grasp turned by pi are one grasp."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2


def _blur(image: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)


def smooth_maps(
    q: np.ndarray, cos2: np.ndarray, sin2: np.ndarray, width: np.ndarray, cfg: PostprocessConfig,
    px_per_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed Q, angle map in radians and width map in model pixels, from the raw H x W network maps."""
    q_s = _blur(np.asarray(q, dtype=np.float32), cfg.q_sigma)
    c = _blur(np.asarray(cos2, dtype=np.float32), cfg.angle_sigma)
    s = _blur(np.asarray(sin2, dtype=np.float32), cfg.angle_sigma)
    angle = wrap_angle(0.5 * np.arctan2(s, c))
    width_map = _blur(np.asarray(width, dtype=np.float32), cfg.width_sigma)
    return q_s, angle.astype(np.float32), width_map * width_unit(cfg, px_per_m)


def width_unit(cfg: PostprocessConfig, px_per_m: float | None = None) -> float:
    """Model pixels per unit of the width map: width_scale_px, or width_max_m at `px_per_m` (metric models)."""
    if cfg.width_max_m is None:
        return cfg.width_scale_px
    if px_per_m is None:
        raise ValueError("a metric width map needs the model's pixels per metre")
    return cfg.width_max_m * px_per_m


def _smoothed_at(image: np.ndarray, r: int, c: int, sigma: float) -> float:
    """Gaussian-smoothed value of one pixel: what the blurred map holds there, without blurring the whole map."""
    if sigma <= 0:
        return float(image[r, c])
    k = int(round(4 * sigma))  # the radius OpenCV uses for float images
    r0, r1, c0, c1 = max(0, r - k), min(image.shape[0], r + k + 1), max(0, c - k), min(image.shape[1], c + k + 1)
    yy, xx = np.mgrid[r0:r1, c0:c1]
    weights = np.exp(-((yy - r) ** 2 + (xx - c) ** 2) / (2 * sigma**2))
    return float((image[r0:r1, c0:c1] * weights).sum() / weights.sum())


def find_peaks(q: np.ndarray, top_k: int, min_quality: float, nms_radius_px: int) -> list[tuple[int, int]]:
    """(row, col) of up to top_k local maxima of q, best first, no two closer than nms_radius_px."""
    if top_k == 1:
        row, col = np.unravel_index(int(np.argmax(q)), q.shape)
        return [(int(row), int(col))] if q[row, col] >= min_quality else []
    size = 2 * max(1, nms_radius_px) + 1
    kernel = np.ones((size, size), np.uint8)
    local_max = (q >= cv2.dilate(q, kernel)) & (q > cv2.erode(q, kernel))  # a flat plateau is no peak
    rows, cols = np.nonzero(local_max & (q >= min_quality))
    order = np.argsort(-q[rows, cols], kind="stable")
    kept: list[tuple[int, int]] = []
    r2 = nms_radius_px**2
    for i in order:
        r, c = int(rows[i]), int(cols[i])
        if all((r - kr) ** 2 + (c - kc) ** 2 > r2 for kr, kc in kept):
            kept.append((r, c))
            if len(kept) == top_k:
                break
    return kept


def decode_grasps(
    q: np.ndarray,
    cos2: np.ndarray,
    sin2: np.ndarray,
    width: np.ndarray,
    cfg: PostprocessConfig,
    top_k: int = 1,
    min_quality: float = 0.0,
    px_per_m: float | None = None,
) -> list[PixelGrasp]:
    """Best grasps first. Quality is the smoothed Q at the peak, clipped to [0, 1]. Metric models need
    `px_per_m` (`PreprocessConfig.model_px_per_m`) for the width in model pixels at the reference depth.

    Only Q is smoothed as a whole map (peaks need it); angle and width are smoothed at the peaks alone, which
    gives the values `smooth_maps` would hold there at a fraction of the cost.
    """
    q_s = _blur(np.asarray(q, dtype=np.float32), cfg.q_sigma)
    grasps = []
    for r, c in find_peaks(q_s, top_k, min_quality, cfg.nms_radius_px):
        angle = wrap_angle(0.5 * math.atan2(_smoothed_at(sin2, r, c, cfg.angle_sigma),
                                            _smoothed_at(cos2, r, c, cfg.angle_sigma)))
        value = max(_smoothed_at(width, r, c, cfg.width_sigma), 0.0)
        width_m = None if cfg.width_max_m is None else value * cfg.width_max_m
        grasps.append(PixelGrasp(u=float(c), v=float(r), angle=float(angle), width_px=value * width_unit(cfg, px_per_m),
                                 quality=float(np.clip(q_s[r, c], 0.0, 1.0)), width_m=width_m))
    return grasps
