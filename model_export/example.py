"""One example as training and evaluation see it: the model input and the rectangles in model pixels.

The input comes from `service.preprocess` with the crop `service.preprocess.choose_crop` picks from
the image shape alone, exactly as the service prepares a request; the rectangles follow the same
crop (and the augmentation warp, when one is given), never the other way round.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from model_export.augment import warp_depth, warp_image
from model_export.datasets.sample import GraspSample
from model_export.grasp import GraspRectangle
from model_export.labels import grasp_maps
from service.preprocess import Crop, PreprocessConfig, choose_crop, preprocess


@dataclass(frozen=True)
class Example:
    input: np.ndarray  # [C, S, S] float32
    rectangles: list[GraspRectangle]  # positives in model-input pixels
    crop: Crop


def load_frame(sample: GraspSample, mode: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Depth in metres and, unless the mode ignores colour, the R, G, B image."""
    return sample.load_depth_m(), (None if mode == "depth" else sample.load_rgb())


def make_example(sample: GraspSample, mode: str, cfg: PreprocessConfig,
                 matrix_fn: Callable[[Crop], np.ndarray] | None = None) -> Example:
    """Preprocess one sample; `matrix_fn(crop) -> 2x3` supplies an augmentation warp in frame pixels."""
    depth_m, rgb = load_frame(sample, mode)
    crop = choose_crop(depth_m.shape[0], depth_m.shape[1], cfg)
    rectangles = list(sample.positives)
    if matrix_fn is not None:
        matrix = matrix_fn(crop)
        depth_m = warp_depth(depth_m, matrix)
        rgb = None if rgb is None else warp_image(rgb, matrix)
        rectangles = [r.transformed(matrix) for r in rectangles]
    x = preprocess(depth_m, rgb, mode, cfg, crop)
    return Example(x, [r.mapped(crop.frame_to_model) for r in rectangles], crop)


def target_maps(example: Example, width_scale_px: float) -> np.ndarray:
    """[4, S, S] float32 targets in the network's output order (q, cos2, sin2, width)."""
    return np.stack(grasp_maps(example.rectangles, example.input.shape[-1], width_scale_px))
