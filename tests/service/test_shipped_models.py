"""The models shipped in service/models are the product's defaults: complete, verified, and sensible."""

import base64
import json

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.manifest import Manifest
from service.registry import default_rank
from service.settings import DEFAULT_MODEL_DIR, Settings

MANIFESTS = sorted(DEFAULT_MODEL_DIR.glob("*.json"))


def box_scene(h: float = 0.45):
    """A 4 x 10 x 3 cm red box on a grey table, h below a top-down SR300-like camera."""
    fx, fy, cx, cy = 474.0, 471.0, 320.0, 240.0
    depth = np.full((480, 640), h, np.float32)
    bw, bl = int(0.04 * fx / h), int(0.10 * fy / h)
    box = np.s_[240 - bl // 2 : 240 + bl // 2, 320 - bw // 2 : 320 + bw // 2]
    depth[box] = h - 0.03
    depth += np.random.default_rng(0).normal(0, 0.001, depth.shape).astype(np.float32)
    rgb = np.full((480, 640, 3), 180, np.uint8)
    rgb[box] = (200, 40, 40)
    T = [[1, 0, 0, 0.5], [0, -1, 0, 0.0], [0, 0, -1, h], [0, 0, 0, 1]]
    return depth, rgb, {"fx": fx, "fy": fy, "cx": cx, "cy": cy}, T


def b64png(image: np.ndarray) -> str:
    return base64.b64encode(cv2.imencode(".png", image)[1].tobytes()).decode()


def test_every_mode_ships_with_a_verified_manifest():
    modes = {}
    for path in MANIFESTS:
        manifest = Manifest.load(path)
        manifest.verify(path)
        modes.setdefault(manifest.mode, []).append(manifest)
    assert {"depth", "grey_depth", "rgbd"} <= set(modes)
    for mode in ("depth", "grey_depth", "rgbd"):
        fp32 = [m for m in modes[mode] if "variant" not in m.training]
        assert fp32, f"no fp32 {mode} model"
        m = fp32[0]
        assert m.training["images"] > 0 and m.training["dataset"].get("seed") is not None
        assert m.evaluation, "measured figures missing"


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(Settings(model_dir=DEFAULT_MODEL_DIR, warmup_runs=1))) as c:
        yield c


@pytest.mark.parametrize("mode", ["depth", "grey_depth", "rgbd"])
def test_each_shipped_model_grasps_a_box_on_a_table(client, mode):
    depth, rgb, K, T = box_scene()
    body = {
        "depth": {"data": b64png((depth * 1000).astype(np.uint16)), "encoding": "png", "depth_scale": 0.001},
        "rgb": {"data": b64png(rgb[:, :, ::-1]), "encoding": "png"},
        "intrinsics": K, "extrinsics": T, "options": {"mode": mode},
    }
    r = client.post("/grasp", content=json.dumps(body), headers={"content-type": "application/json"})
    assert r.status_code == 200, r.text
    g = r.json()["grasps"][0]["robot"]
    assert abs(g["x"] - 0.5) < 0.03 and abs(g["y"]) < 0.06, g  # on the box
    assert 0.0 < g["z"] < 0.05 and 0.0 < g["width_m"] <= 0.12, g


def test_default_model_follows_the_channels_sent(client):
    depth, rgb, K, T = box_scene()
    d = {"data": b64png((depth * 1000).astype(np.uint16)), "encoding": "png", "depth_scale": 0.001}
    with_rgb = {"depth": d, "rgb": {"data": b64png(rgb[:, :, ::-1]), "encoding": "png"}, "intrinsics": K}
    registry = client.app.state.registry
    # Each mode is served by its float32 model or by the variant that earned the mode on this CPU; the default is the
    # best of those by closed-loop success where recorded, then object-wise accuracy (more channels first on a tie).
    served = [registry.by_mode(mode) for mode in ("rgbd", "grey_depth", "depth")]
    best = max(served, key=lambda m: default_rank(m.manifest))
    assert best.name.removesuffix("_int8") in {"ugnet_rgbd", "ugnet_grey_depth", "ugnet_depth"}
    assert client.post("/grasp", json=with_rgb).json()["model"]["name"] == best.name
    assert client.post("/grasp", json={"depth": d, "intrinsics": K}).json()["model"]["mode"] == "depth"


def test_shipped_models_are_small_fp32_or_quantised_files():
    assert MANIFESTS
    for path in MANIFESTS:
        assert (path.parent / Manifest.load(path).onnx_file).stat().st_size < 20 * 1024 * 1024
