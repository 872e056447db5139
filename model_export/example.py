"""One example as training and evaluation see it: the model input and the rectangles in model pixels.

The input comes from `service.preprocess` with the crop `service.preprocess.choose_crop` picks from
the frame alone (its shape, and for the metric view its depth and focal length), exactly as the service
prepares a request; the rectangles follow the same crop (and the augmentation warp, when one is given),
never the other way round. An augmentation warp is applied after the crop is chosen, so a metric crop keeps
the scale of the frame the camera took.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from model_export.augment import warp_depth, warp_image
from model_export.datasets.sample import GraspSample
from model_export.grasp import GraspRectangle
from model_export.labels import Targets, grasp_maps
from service.postprocess import PostprocessConfig, width_unit
from service.preprocess import Crop, PreprocessConfig, choose_crop, crop_resize, preprocess


@dataclass(frozen=True)
class Example:
    input: np.ndarray  # [C, S, S] float32
    rectangles: list[GraspRectangle]  # positives in model-input pixels
    crop: Crop
    negatives: list[GraspRectangle]  # tested failures in model-input pixels
    widths_m: list[float] | None = None  # each positive's jaw opening at contact, when the data has it
    px_per_m: float | None = None  # model pixels per metre at the reference depth (metric view)
    objects: np.ndarray | None = None  # [S, S] bool silhouettes of the objects, when the data has them
    robust: list[float] | None = None  # each positive's robustness (sim_harness robust-labels), when the data has it


def load_frame(sample: GraspSample, mode: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Depth in metres and, unless the mode ignores colour, the R, G, B image."""
    return sample.load_depth_m(), (None if mode == "depth" else sample.load_rgb())


def make_example(sample: GraspSample, mode: str, cfg: PreprocessConfig,
                 matrix_fn: Callable[[Crop], np.ndarray] | None = None, with_objects: bool = False) -> Example:
    """Preprocess one sample; `matrix_fn(crop) -> 2x3` supplies an augmentation warp in frame pixels;
    `with_objects` also follows the objects' mask through the same crop (for the loss weights)."""
    depth_m, rgb = load_frame(sample, mode)
    objects = sample.load_mask() if with_objects else None
    focal = sample.focal_px() if cfg.kind == "metric" else 0.0
    crop = choose_crop(depth_m, cfg, focal)
    positives, negatives = list(sample.positives), list(sample.negatives)
    if matrix_fn is not None:
        matrix = matrix_fn(crop)
        depth_m = warp_depth(depth_m, matrix)
        rgb = None if rgb is None else warp_image(rgb, matrix)
        positives = [r.transformed(matrix) for r in positives]
        negatives = [r.transformed(matrix) for r in negatives]
        if objects is not None:
            objects = warp_image(objects.astype(np.uint8), matrix, cv2.INTER_NEAREST) > 0
    x = preprocess(depth_m, rgb, mode, cfg, crop)
    if objects is not None:
        objects = crop_resize(objects.astype(np.uint8), crop, cv2.INTER_NEAREST) > 0
    return Example(x, [r.mapped(crop.frame_to_model) for r in positives], crop,
                   [r.mapped(crop.frame_to_model) for r in negatives],
                   None if sample.positive_widths_m is None else list(sample.positive_widths_m), cfg.model_px_per_m,
                   objects, None if sample.positive_robust is None else list(sample.positive_robust))


def target_maps(example: Example, post: PostprocessConfig, unlabelled_weight: float = 1.0,
                q_target: str = "any") -> np.ndarray:
    """[5, S, S] float32 targets in the network's output order (q, cos2, sin2, width) plus the Q loss weight."""
    unit = width_unit(post, example.px_per_m)
    if post.width_max_m is not None and example.widths_m is not None:
        widths = [w / post.width_max_m for w in example.widths_m]
    else:  # the rectangle's own opening, in units of the width map
        widths = [min(r.opening / unit, 1.0) for r in example.rectangles]
    near = object_region(example) if unlabelled_weight != 1.0 else None
    t: Targets = grasp_maps(example.rectangles, widths, example.negatives, example.input.shape[-1], near,
                            unlabelled_weight, q_target, example.robust)
    return np.stack([t.q, t.cos2, t.sin2, t.width, t.weight])


NEAR_OBJECT_PX = 41  # how far around objects an untested pixel may still be a grasp centre (about half an opening)


def object_region(example: Example) -> np.ndarray | None:
    """Pixels on or near an object, where an untested grasp may hold; None (everywhere) without a mask."""
    if example.objects is None:
        return None
    kernel = np.ones((NEAR_OBJECT_PX, NEAR_OBJECT_PX), np.uint8)
    return cv2.dilate(example.objects.astype(np.uint8), kernel).astype(bool)
