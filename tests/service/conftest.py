"""The service tests' models (tiny_depth and tiny_rgbd from tests/tiny_models.py; `registry`: the shipped ones), a
synthetic scene, and the request builders, for test modules as the `kit` fixture.

The tiny models' Q map is 1 - normalised depth (nearest surface best), so a box on a table attracts the grasp
like a trained network would; `kit.build_model(..., q=kit.peak_map(...))` models output fixed maps for exact
geometry checks. Everything is written to pytest's tmp dirs, never into service/models.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.registry import Registry
from service.settings import DEFAULT_MODEL_DIR, Settings
from tests.tiny_models import build_model, peak_map


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("models")
    build_model(directory, "tiny_depth", "depth")
    build_model(directory, "tiny_rgbd", "rgbd")
    return directory


@pytest.fixture(scope="session")
def registry() -> Registry:
    """The shipped models, loaded once, for tests that run the pipeline's stages on them directly."""
    return Registry.load(DEFAULT_MODEL_DIR, Settings(model_dir=DEFAULT_MODEL_DIR, warmup_runs=0))


def make_client(model_dir: Path, **overrides) -> TestClient:
    settings = {"warmup_runs": 1, "intra_op_threads": 1, **overrides}
    return TestClient(create_app(Settings(model_dir=model_dir, **settings)))


@pytest.fixture(scope="module")
def client(model_dir: Path):
    with make_client(model_dir) as c:
        yield c


def scene_frame(h: float = 0.45, w: int = 640, hh: int = 480):
    """Top-down frame: table h below the camera, a 4 x 10 x 3 cm box in the middle (as the acceptance check)."""
    fx, fy, cx, cy = 474.0, 471.0, w / 2, hh / 2
    depth = np.full((hh, w), h, np.float32)
    u0, v0 = int(cx), int(cy)
    bw, bl = int(0.04 * fx / h), int(0.10 * fy / h)
    depth[v0 - bl // 2 : v0 + bl // 2, u0 - bw // 2 : u0 + bw // 2] = h - 0.03
    depth += np.random.default_rng(0).normal(0, 0.001, depth.shape).astype(np.float32)
    rgb = np.full((hh, w, 3), 180, np.uint8)
    rgb[v0 - bl // 2 : v0 + bl // 2, u0 - bw // 2 : u0 + bw // 2] = (200, 40, 40)
    K = {"fx": fx, "fy": fy, "cx": cx, "cy": cy}
    T = [[1, 0, 0, 0.5], [0, -1, 0, 0.0], [0, 0, -1, h], [0, 0, 0, 1]]
    return depth, rgb, K, T


def png16(depth_m: np.ndarray) -> bytes:
    return cv2.imencode(".png", np.clip(depth_m * 1000, 0, 65535).astype(np.uint16))[1].tobytes()


def png8(rgb: np.ndarray) -> bytes:
    return cv2.imencode(".png", rgb[:, :, ::-1])[1].tobytes()


def b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


def json_body(depth, rgb, K, T, **options) -> dict:
    body = {
        "depth": {"data": b64(png16(depth)), "encoding": "png", "depth_scale": 0.001},
        "intrinsics": K,
        "extrinsics": T,
        "options": options,
    }
    if rgb is not None:
        body["rgb"] = {"data": b64(png8(rgb)), "encoding": "png"}
    return body


def multipart(depth_bytes: bytes, rgb_bytes: bytes | None, meta: dict) -> dict:
    files = {"depth": ("depth.png", depth_bytes, "application/octet-stream")}
    if rgb_bytes is not None:
        files["rgb"] = ("rgb.png", rgb_bytes, "application/octet-stream")
    return {"files": files, "data": {"request": json.dumps(meta)}}


@pytest.fixture(scope="session")
def scene():
    return scene_frame()


@pytest.fixture(scope="session")
def kit() -> SimpleNamespace:
    """The helpers above, for test modules (importlib mode gives them no import path to this file)."""
    return SimpleNamespace(
        build_model=build_model, peak_map=peak_map, make_client=make_client, scene_frame=scene_frame,
        png16=png16, png8=png8, b64=b64, json_body=json_body, multipart=multipart,
    )
