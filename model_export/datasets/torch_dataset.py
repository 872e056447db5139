"""torch Dataset over grasp samples: (input [C, S, S], targets [4, S, S]) pairs for training.

Augmentation randomness is drawn from (seed, epoch, index), not from a global stream, so an
epoch resumed half-way sees exactly the batches it would have seen without the interruption.
With `train_crop`, each example is a square window of the prepared input and its targets (a fully
convolutional network trains on windows and infers on the whole input): mostly around a positive, so the
compute goes to the objects rather than to bare table.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch.utils.data import Dataset

from model_export.augment import AugmentConfig, random_affine
from model_export.datasets.sample import GraspSample
from model_export.example import make_example, target_maps
from service.postprocess import PostprocessConfig
from service.preprocess import Crop, PreprocessConfig


@dataclass(eq=False)
class GraspDataset(Dataset):
    samples: list[GraspSample]
    mode: str
    cfg: PreprocessConfig
    post: PostprocessConfig
    augment: AugmentConfig | None = None
    seed: int = 0
    unlabelled_weight: float = 1.0
    train_crop: int = 0
    q_target: str = "any"
    epoch: int = field(default=0, init=False)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        matrix_fn = None
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, self.epoch, index])
            augment = self.augment

            def matrix_fn(crop: Crop) -> np.ndarray:
                return random_affine(rng, augment, crop)

        example = make_example(self.samples[index], self.mode, self.cfg, matrix_fn,
                               with_objects=self.unlabelled_weight != 1.0)
        x, targets = example.input, target_maps(example, self.post, self.unlabelled_weight, self.q_target)
        if self.train_crop:
            rng = np.random.default_rng([self.seed, self.epoch, index, 1])
            row, col = window_origin(targets[0] > 0.5, self.train_crop, rng)
            window = np.s_[:, row:row + self.train_crop, col:col + self.train_crop]
            x, targets = np.ascontiguousarray(x[window]), np.ascontiguousarray(targets[window])
        return torch.from_numpy(x), torch.from_numpy(targets)


POSITIVE_WINDOW_SHARE = 0.8  # windows placed around a positive pixel; the rest anywhere


def window_origin(positive: np.ndarray, side: int, rng: np.random.Generator) -> tuple[int, int]:
    """Top-left corner of a side x side window: around a random positive pixel (jittered by a quarter side) with
    probability POSITIVE_WINDOW_SHARE when there is one, else uniform."""
    size = positive.shape[0]
    rows, cols = np.nonzero(positive)
    if len(rows) and rng.random() < POSITIVE_WINDOW_SHARE:
        k = int(rng.integers(len(rows)))
        jitter = rng.integers(-side // 4, side // 4 + 1, size=2)
        centre = np.array([rows[k], cols[k]]) + jitter
    else:
        centre = rng.integers(side // 2, size - side // 2 + 1, size=2)
    row, col = (int(np.clip(c - side // 2, 0, size - side)) for c in centre)
    return row, col
