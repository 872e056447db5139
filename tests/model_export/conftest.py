"""Tiny datasets written on the fly: top-down box scenes in the Cornell and Jacquard layouts."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from model_export.datasets.cornell import write_rectangles
from model_export.datasets.jacquard import grasp_line
from model_export.grasp import GraspRectangle
from model_export.labels import polygon_mask

TABLE_M = 0.5
BOX_HEIGHT_M = 0.03


@dataclass
class Scene:
    depth_m: np.ndarray
    rgb: np.ndarray
    box: GraspRectangle  # the box's footprint in frame pixels
    positives: list[GraspRectangle]
    negatives: list[GraspRectangle]


def box_scene(rng: np.random.Generator, height: int = 120, width: int = 160) -> Scene:
    """A box lying on a table; positives close across its short side, negatives along its long side."""
    u = rng.uniform(0.4, 0.6) * width
    v = rng.uniform(0.4, 0.6) * height
    angle = rng.uniform(-math.pi / 2, math.pi / 2)
    short, long = rng.uniform(10, 16), rng.uniform(30, 44)
    box = GraspRectangle.from_grasp(u, v, angle, short, long)
    inside = polygon_mask_frame(box, height, width)
    depth = np.full((height, width), TABLE_M, np.float32)
    depth[inside] -= BOX_HEIGHT_M
    depth += rng.normal(0, 0.0005, depth.shape).astype(np.float32)
    rgb = np.full((height, width, 3), 170, np.uint8)
    rgb[inside] = (200, 40, 40)
    along = np.array([math.sin(angle), math.cos(angle)])
    positives = [GraspRectangle.from_grasp(u + t * along[0], v + t * along[1], angle, short + 12, 8)
                 for t in (-0.25 * long, 0.0, 0.25 * long)]
    negatives = [GraspRectangle.from_grasp(u, v, angle + math.pi / 2, long + 12, 8)]
    return Scene(depth, rgb, box, positives, negatives)


def polygon_mask_frame(rectangle: GraspRectangle, height: int, width: int) -> np.ndarray:
    side = max(height, width)
    return polygon_mask(rectangle, side)[:height, :width]


def write_cornell(root: Path, n: int, seed: int = 0, meta: bool = False, pcd: bool = False) -> list[Scene]:
    """Cornell layout in folders 01, 02, ...: pcdXXXXr.png, d.tiff (or .txt point cloud), cpos, cneg."""
    rng = np.random.default_rng(seed)
    scenes = []
    for i in range(n):
        scene = box_scene(rng)
        folder = root / f"{i // 5 + 1:02d}"
        folder.mkdir(parents=True, exist_ok=True)
        stem = folder / f"pcd{i:04d}"
        cv2.imwrite(f"{stem}r.png", cv2.cvtColor(scene.rgb, cv2.COLOR_RGB2BGR))
        if pcd:
            write_pcd(Path(f"{stem}.txt"), scene.depth_m)
        else:
            cv2.imwrite(f"{stem}d.tiff", scene.depth_m)
        write_rectangles(Path(f"{stem}cpos.txt"), scene.positives)
        write_rectangles(Path(f"{stem}cneg.txt"), scene.negatives)
        if meta:
            Path(f"{stem}meta.json").write_text(json.dumps({
                "intrinsics": {"fx": 100.0, "fy": 100.0, "cx": 80.0, "cy": 60.0},
                "T_base_camera": np.eye(4).tolist(), "height_m": TABLE_M, "object_ids": [f"obj{i % 3}", "distractor"]}))
            cv2.imwrite(f"{stem}d_clean.tiff", scene.depth_m)
            cv2.imwrite(f"{stem}mask.png", np.zeros(scene.depth_m.shape, np.uint8))
        scenes.append(scene)
    return scenes


def write_pcd(path: Path, depth_m: np.ndarray) -> None:
    """A Cornell-style ascii PCD: millimetre points along each pixel's ray, indexed by row * width + col."""
    height, width = depth_m.shape
    rows, cols = np.mgrid[0:height, 0:width]
    ray = np.stack([(cols - width / 2) / 100.0, (rows - height / 2) / 100.0, np.ones_like(rows, float)], -1)
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    points = ray * depth_m[..., None] * 1000.0
    header = ["# .PCD v.7 - Point Cloud Data file format", "VERSION .7", "FIELDS x y z rgb index",
              "SIZE 4 4 4 4 4", "TYPE F F F F U", "COUNT 1 1 1 1 1", f"WIDTH {height * width}", "HEIGHT 1",
              "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {height * width}", "DATA ascii"]
    lines = [f"{x:.6f} {y:.6f} {z:.6f} 4.2108e+06 {r * width + c}"
             for (r, c), (x, y, z) in zip(np.ndindex(height, width), points.reshape(-1, 3), strict=True)]
    path.write_text("\n".join(header + lines) + "\n")


def write_jacquard(root: Path, n: int, seed: int = 0) -> list[Scene]:
    """Jacquard layout: <id>/<i>_<id>_RGB.png, _perfect_depth.tiff, _grasps.txt; two images per object."""
    rng = np.random.default_rng(seed)
    scenes = []
    for i in range(n):
        scene = box_scene(rng)
        object_id = f"obj{i // 2:03d}"
        folder = root / object_id
        folder.mkdir(parents=True, exist_ok=True)
        prefix = folder / f"{i % 2}_{object_id}"
        cv2.imwrite(f"{prefix}_RGB.png", cv2.cvtColor(scene.rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(f"{prefix}_perfect_depth.tiff", scene.depth_m)
        Path(f"{prefix}_grasps.txt").write_text("\n".join(grasp_line(r) for r in scene.positives) + "\n")
        scenes.append(scene)
    return scenes


@pytest.fixture
def writers() -> SimpleNamespace:
    """The dataset builders above, for tests (conftest itself is not importable under importlib mode)."""
    return SimpleNamespace(write_cornell=write_cornell, write_jacquard=write_jacquard, write_pcd=write_pcd,
                           box_scene=box_scene)


@pytest.fixture
def cornell_dir(tmp_path: Path) -> Path:
    root = tmp_path / "cornell"
    write_cornell(root, 6, meta=True)
    return root


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(data folder, run folder) of one short training run at 64 px, shared by export/evaluate tests."""
    from model_export.train import TrainConfig, train

    base = tmp_path_factory.mktemp("trained")
    data = base / "data"
    write_cornell(data, 10, meta=True)
    (data / "dataset.json").write_text(json.dumps({"generator_version": "1.0.0", "seed": 7, "args": {"images": 10},
                                                    "per_image": [{"positives": 3}] * 10}))
    run = base / "run"
    train(TrainConfig(data=str(data), mode="rgbd", out=str(run), epochs=1, batch_size=2, input_size=64))
    return data, run
