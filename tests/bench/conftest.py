"""A small model with the real interface (input [N, 4, 304, 304], outputs q, cos2, sin2, width) and a tiny
Cornell-layout dataset, both written to pytest's tmp dirs, so the benchmarks and the variants can be exercised
in seconds. The model is tests/tiny_models.py's shallow U-Net: the operators of UG-Net V2.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.tiny_models import build_small_unet


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder as the service reads it: small_rgbd.onnx + small_rgbd.json (arch named for the torch rungs)."""
    folder = tmp_path_factory.mktemp("models")
    build_small_unet(folder, "small_rgbd")
    return folder


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four 160 x 120 Cornell-layout frames: a box on a table, one positive rectangle across it."""
    root = tmp_path_factory.mktemp("dataset")
    folder = root / "01"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(4):
        stem = folder / f"pcd{100 + i:04d}"
        depth = np.full((120, 160), 0.5, np.float32)
        u, v = int(rng.integers(60, 100)), int(rng.integers(40, 80))
        depth[v - 15:v + 15, u - 6:u + 6] = 0.47
        rgb = np.full((120, 160, 3), 170, np.uint8)
        rgb[v - 15:v + 15, u - 6:u + 6] = (200, 40, 40)
        cv2.imwrite(f"{stem}r.png", rgb[:, :, ::-1])
        cv2.imwrite(f"{stem}d.tiff", depth)
        corners = [(u - 12, v - 4), (u + 12, v - 4), (u + 12, v + 4), (u - 12, v + 4)]
        Path(f"{stem}cpos.txt").write_text("".join(f"{x} {y}\n" for x, y in corners))
    return root
