"""torch Dataset over grasp samples: (input [C, S, S], targets [4, S, S]) pairs for training.

Augmentation randomness is drawn from (seed, epoch, index), not from a global stream, so an
epoch resumed half-way sees exactly the batches it would have seen without the interruption.
"""
from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from model_export.augment import AugmentConfig, random_affine
from model_export.datasets.sample import GraspSample
from model_export.example import make_example, target_maps
from service.postprocess import PostprocessConfig
from service.preprocess import Crop, PreprocessConfig


class GraspDataset(Dataset):
    def __init__(self, samples: list[GraspSample], mode: str, cfg: PreprocessConfig, post: PostprocessConfig,
                 augment: AugmentConfig | None = None, seed: int = 0, unlabelled_weight: float = 1.0) -> None:
        self.samples = samples
        self.mode = mode
        self.cfg = cfg
        self.post = post
        self.unlabelled_weight = unlabelled_weight
        self.augment = augment
        self.seed = seed
        self.epoch = 0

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
        targets = target_maps(example, self.post, self.unlabelled_weight)
        return torch.from_numpy(example.input), torch.from_numpy(targets)
