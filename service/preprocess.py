"""Preprocessing shared by training, evaluation and serving: frame -> network input.

One implementation on purpose: GG-CNN-style code bases drifted because training and deployment normalised depth
differently. Everything here works on decoded numpy arrays (metric depth, R,G,B uint8) and never looks at labels:
the crop comes from the image shape or the request's roi alone.

Order: choose a square crop -> resample depth (valid-weighted bilinear average, so holes do not bleed in) and RGB to
`input_size` -> inpaint remaining holes (OpenCV) -> robust min-max normalise depth to [0, 1], RGB / 255 ->
stack channels by mode. Must not import FastAPI, onnxruntime or torch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np


class NoValidDepth(ValueError):
    """The depth image holds no usable reading inside the crop."""


@dataclass(frozen=True)
class PreprocessConfig:
    """Every constant of the frame -> input transform; recorded in the model manifest."""

    input_size: int = 304
    crop_fraction: float = 1.0  # side of the centred square crop as a fraction of min(H, W)
    depth_low_percentile: float = 0.5  # robust min-max: percentiles instead of raw min/max (noise spikes)
    depth_high_percentile: float = 99.5
    depth_min_span_m: float = 0.01  # a flat table is not stretched into full-range noise
    inpaint_radius_px: int = 3
    rgb_scale: float = 255.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> PreprocessConfig:
        return cls(**data)


@dataclass(frozen=True)
class Crop:
    """A square region of the frame (x0, y0, size in frame pixels) resampled to out_size x out_size.

    Pixel centres map as OpenCV's resize maps them: model = (frame - x0 + 0.5) * scale - 0.5.
    """

    x0: int
    y0: int
    size: int
    out_size: int = 304

    @property
    def scale(self) -> float:
        """Model pixels per frame pixel."""
        return self.out_size / self.size

    def frame_to_model(self, u: float, v: float) -> tuple[float, float]:
        s = self.scale
        return (u - self.x0 + 0.5) * s - 0.5, (v - self.y0 + 0.5) * s - 0.5

    def model_to_frame(self, u: float, v: float) -> tuple[float, float]:
        s = self.scale
        return (u + 0.5) / s - 0.5 + self.x0, (v + 0.5) / s - 0.5 + self.y0


def choose_crop(height: int, width: int, cfg: PreprocessConfig, roi: tuple[int, int, int, int] | None = None) -> Crop:
    """The square fed to the model: centred by default, or around the request's roi [x, y, w, h].

    A roi must lie inside the frame (ValueError otherwise); a non-square roi becomes the square of its longer
    side, shifted to stay inside the frame, because a non-uniform resize would distort grasp angles.
    """
    short = min(height, width)
    if roi is None:
        side = max(1, min(short, int(round(cfg.crop_fraction * short))))
        return Crop((width - side) // 2, (height - side) // 2, side, cfg.input_size)
    x, y, w, h = (int(round(float(a))) for a in roi)
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > width or y + h > height:
        raise ValueError(f"roi {list(roi)} is not inside the {width}x{height} frame")
    side = min(short, max(w, h))
    x0 = min(max(0, x + w // 2 - side // 2), width - side)
    y0 = min(max(0, y + h // 2 - side // 2), height - side)
    return Crop(x0, y0, side, cfg.input_size)


def crop_resize(image: np.ndarray, crop: Crop, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Cut the crop out of an H x W (x C) image and resize it to out_size x out_size.

    Bilinear by default: several times cheaper than INTER_AREA at the 480 -> 304 ratio, and it is what training
    saw too, so the choice cannot make serving drift from training.
    """
    patch = image[crop.y0 : crop.y0 + crop.size, crop.x0 : crop.x0 + crop.size]
    if crop.size == crop.out_size:
        return np.ascontiguousarray(patch)
    return cv2.resize(patch, (crop.out_size, crop.out_size), interpolation=interpolation)


def valid_depth_mask(depth_m: np.ndarray) -> np.ndarray:
    """0, NaN and inf mean "no reading" (conventions.md)."""
    return np.isfinite(depth_m) & (depth_m > 0)


def inpaint_depth(depth_m: np.ndarray, radius_px: int = 3) -> np.ndarray:
    """Fill missing readings with OpenCV inpainting (the paper inpaints depth before normalising)."""
    depth = np.asarray(depth_m, dtype=np.float32)
    valid = valid_depth_mask(depth)
    if not valid.any():
        raise NoValidDepth("depth has no valid reading (all zero, NaN or inf)")
    if valid.all():
        return depth.copy()
    scale = float(depth[valid].max())
    work = np.where(valid, depth / scale, 0.0).astype(np.float32)
    mask = (~valid).astype(np.uint8)
    filled = cv2.inpaint(work, mask, radius_px, cv2.INPAINT_NS)
    return filled * scale


def resample_depth(depth_m: np.ndarray, crop: Crop) -> np.ndarray:
    """Crop + resize depth as a valid-weighted average, so that holes shrink instead of smearing zeros.

    Works on the crop's pixels only (masks of the whole frame would cost three times as much), and skips the
    weighting when the crop has no hole.
    """
    patch = np.asarray(depth_m, dtype=np.float32)[crop.y0 : crop.y0 + crop.size, crop.x0 : crop.x0 + crop.size]
    size = (crop.out_size, crop.out_size)
    valid = valid_depth_mask(patch)
    if valid.all():
        return patch.copy() if crop.size == crop.out_size else cv2.resize(patch, size, interpolation=cv2.INTER_LINEAR)
    weight = valid.astype(np.float32)
    summed = np.where(valid, patch, np.float32(0.0))
    if crop.size != crop.out_size:
        weight = cv2.resize(weight, size, interpolation=cv2.INTER_LINEAR)
        summed = cv2.resize(summed, size, interpolation=cv2.INTER_LINEAR)
    out = np.zeros_like(summed)
    ok = weight > 0.5
    out[ok] = summed[ok] / weight[ok]
    return out


def normalise_depth(depth_m: np.ndarray, cfg: PreprocessConfig) -> np.ndarray:
    """Min-max to [0, 1] between robust percentiles (paper's Eq. 1, made robust to sensor spikes)."""
    sample = depth_m[::2, ::2].ravel()  # a quarter of the pixels gives the same percentiles at a quarter of the cost
    n = sample.size - 1
    k_lo, k_hi = int(n * cfg.depth_low_percentile / 100), int(n * cfg.depth_high_percentile / 100)
    part = np.partition(sample, (k_lo, k_hi))
    lo, hi = part[k_lo], part[k_hi]
    span = max(float(hi - lo), cfg.depth_min_span_m, 1e-6)
    return np.clip((depth_m - lo) / span, 0.0, 1.0).astype(np.float32)


def depth_channel(depth_m: np.ndarray, crop: Crop, cfg: PreprocessConfig) -> np.ndarray:
    """The network's depth channel for one frame."""
    small = resample_depth(depth_m, crop)
    if not valid_depth_mask(small).any():
        raise NoValidDepth("depth has no valid reading inside the crop")
    return normalise_depth(inpaint_depth(small, cfg.inpaint_radius_px), cfg)


def preprocess(
    depth_m: np.ndarray, rgb: np.ndarray | None, mode: str, cfg: PreprocessConfig, crop: Crop
) -> np.ndarray:
    """Frame -> network input [C, input_size, input_size] float32 in [0, 1], channels as the mode names them."""
    depth = depth_channel(depth_m, crop, cfg)
    if mode == "depth":
        return depth[np.newaxis]
    if mode not in ("grey_depth", "rgbd"):
        raise ValueError(f"unknown mode {mode!r}")
    if rgb is None:
        raise ValueError(f"mode {mode} needs an rgb image")
    colour = crop_resize(rgb, crop)  # resized while still uint8: a third of the bytes to move
    if mode == "grey_depth":
        colour = cv2.cvtColor(colour, cv2.COLOR_RGB2GRAY)[..., np.newaxis]
    out = np.empty((colour.shape[2] + 1, crop.out_size, crop.out_size), np.float32)
    np.multiply(colour.transpose(2, 0, 1), np.float32(1.0 / cfg.rgb_scale), out=out[:-1], casting="unsafe")
    out[-1] = depth
    return out
