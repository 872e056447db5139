"""One labelled image of any dataset layout, and the errors its files can raise.

Loaders (`cornell.py`, `jacquard.py`) parse the labels eagerly, so a malformed file fails when
the dataset is opened, naming file and line, not hours into training; images are read lazily.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from model_export.grasp import GraspRectangle


class DatasetFormatError(ValueError):
    """A dataset file that cannot be parsed; the message names the file and, where it applies, the line."""


@dataclass(frozen=True)
class GraspSample:
    """Paths of one RGB-D image plus its positive (and negative) rectangles in frame pixels."""

    image_id: str
    object_id: str | None
    rgb_path: Path
    depth_path: Path
    positives: tuple[GraspRectangle, ...]
    negatives: tuple[GraspRectangle, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)
    positive_widths_m: tuple[float, ...] | None = None  # jaw opening at contact per positive, when the data has it
    positive_robust: tuple[float, ...] | None = None  # share of each positive's perturbed re-tests that held, if any
    mask_path: Path | None = None  # objects' silhouettes (non-zero), when the data has them

    def load_mask(self) -> np.ndarray | None:
        """H x W bool, True on objects; None when the dataset has no masks."""
        if self.mask_path is None:
            return None
        mask = cv2.imread(str(self.mask_path), cv2.IMREAD_UNCHANGED)
        if mask is None:
            raise DatasetFormatError(f"{self.mask_path}: cannot read mask")
        return mask > 0
    depth_reader: Callable[[Path], np.ndarray] | None = None

    def load_rgb(self) -> np.ndarray:
        """H x W x 3 uint8 in R, G, B order (OpenCV reads B, G, R)."""
        image = cv2.imread(str(self.rgb_path), cv2.IMREAD_COLOR)
        if image is None:
            raise DatasetFormatError(f"{self.rgb_path}: cannot read image")
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

    def focal_px(self) -> float:
        """Mean focal length of the camera that took the image (needed by the metric view)."""
        intrinsics = self.meta.get("intrinsics")
        if not intrinsics:
            raise DatasetFormatError(f"{self.image_id}: the metric view needs the camera's intrinsics (meta.json)")
        return (float(intrinsics["fx"]) + float(intrinsics["fy"])) / 2

    def load_depth_m(self) -> np.ndarray:
        """H x W float32 metres; 0 / NaN mark missing readings, left for the shared inpainting."""
        if self.depth_reader is not None:
            return self.depth_reader(self.depth_path)
        return read_depth_tiff(self.depth_path)


def read_depth_tiff(path: Path) -> np.ndarray:
    """A single-channel float32 TIFF in metres."""
    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if depth is None or depth.ndim != 2:
        raise DatasetFormatError(f"{path}: not a single-channel depth image")
    return depth.astype(np.float32, copy=False)
