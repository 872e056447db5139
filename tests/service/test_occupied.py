"""The network runs on the window around the view's relief: on the 16 px grid, with its margin, the whole view
where relief is spread over most of it or absent, and the same best grasp as on the whole view."""

from __future__ import annotations

import base64
import json

import cv2
import numpy as np
import pytest

from service.body import parse_body
from service.geometry import Pinhole, rigid_transform
from service.occupied import GRID_PX, infer_window, occupied_window, view_window
from service.pipeline import Frame, frame_grasps, infer_view, model_input
from tests.real_scenes import CX, CY, FX, FY, HEIGHT, INTRINSICS, WIDTH, Box, Scene, camera_pose, render_depth


def test_the_window_holds_the_relief_and_its_margin_on_the_grid():
    h = np.zeros((480, 640), np.float32)
    h[200:260, 300:340] = 0.03
    h[10, 10] = 0.05  # a flying pixel: no part
    top, bottom, left, right = occupied_window(h, 0.01, 64)
    assert all(a % GRID_PX == 0 for a in (top, bottom, left, right))
    assert top <= 200 - 64 and bottom >= 260 + 64 and left <= 300 - 64 and right >= 340 + 64
    assert bottom - top < 260 - 200 + 2 * 64 + 2 * GRID_PX and right - left < 40 + 2 * 64 + 2 * GRID_PX


def test_a_flat_object_a_chord_can_be_measured_on_is_inside_the_window(registry):
    """A 6 mm high object is relief a grasp is valid on (over 4 mm), though under the view's 1 cm object level."""
    model = registry.models["ugnet_depth"]
    T = camera_pose((0.5, 0.0, 0.0), 0.70)
    flat, tall = Box(0.5, 0.0, 0.01, 0.05, 0.006), Box(0.5 - 0.25, 0.0, 0.04, 0.04, 0.04)
    depth = render_depth(Scene([flat, tall]), T)
    body = {"depth": {"data": "", "encoding": "png"}, "intrinsics": INTRINSICS, "options": {"model": "ugnet_depth"}}
    req = parse_body(json.dumps(body).encode(), b"application/json")
    frame = Frame(depth, None, Pinhole(FX, FY, CX, CY, WIDTH, HEIGHT), rigid_transform(T.tolist()), req)
    _, view = model_input(frame, model)
    top, bottom, left, right = view_window(model.manifest.preprocess, True, view)
    row, col = (np.array(view.height_m.shape) - 1) / 2  # the flat box stands at the view's centre
    assert top < row < bottom and left < col < right


def test_no_window_without_relief_or_where_relief_spreads_over_the_view():
    h = np.zeros((480, 640), np.float32)
    assert occupied_window(h, 0.01, 64) is None
    h[20:60, 20:60] = h[420:460, 580:620] = 0.03
    assert occupied_window(h, 0.01, 64) is None


def test_the_network_sees_only_the_window_and_its_maps_land_in_zero_maps_of_the_view():
    x = np.random.default_rng(0).random((4, 96, 128), np.float32)
    seen = []

    def infer(batch: np.ndarray) -> dict[str, np.ndarray]:
        seen.append(batch)
        return {"q": np.ones((1, 1, *batch.shape[2:]), np.float32)}
    maps = infer_window(infer, x, (16, 48, 32, 80))
    assert seen[0].shape == (1, 4, 32, 48) and seen[0].flags.c_contiguous
    assert np.array_equal(seen[0][0], x[:, 16:48, 32:80])
    assert maps["q"].shape == (1, 1, 96, 128) and maps["q"].sum() == 32 * 48
    assert maps["q"][0, 0, 16:48, 32:80].all()
    assert infer_window(infer, x, None)["q"].shape == (1, 1, 96, 128) and seen[1].shape == (1, 4, 96, 128)


@pytest.mark.parametrize("name", ["ugnet_depth", "ugnet_depth_int8"])
@pytest.mark.parametrize("box", [Box(0.5, 0.0), Box(0.62, -0.1, 0.03, 0.07, 0.05), Box(0.4, 0.12, 0.06, 0.05)])
def test_the_window_gives_the_whole_view_s_best_grasps(registry, name, box):
    if name not in registry.models:
        pytest.skip(f"{name} is not served on this machine")
    model = registry.models[name]
    T = camera_pose((0.5, 0.0, 0.0), 0.45)
    depth = render_depth(Scene([box]), T)
    png = cv2.imencode(".png", np.round(depth * 1000).astype(np.uint16))[1].tobytes()
    body = {"depth": {"data": base64.b64encode(png).decode(), "encoding": "png", "depth_scale": 0.001},
            "intrinsics": INTRINSICS, "extrinsics": T.tolist(), "options": {"top_k": 3, "model": name}}
    req = parse_body(json.dumps(body).encode(), b"application/json")
    frame = Frame(depth, None, Pinhole(FX, FY, CX, CY, WIDTH, HEIGHT), rigid_transform(T.tolist()), req)
    x, view = model_input(frame, model)
    windowed, window = infer_view(model, x, view)
    whole = model.infer(x[None])
    assert window is not None and (window[1] - window[0]) * (window[3] - window[2]) < 0.3 * x.shape[1] * x.shape[2]
    gripper = req.options.gripper_geometry()
    best = [frame_grasps(maps, model, view, frame, gripper, 5)[1] for maps in (windowed, whole)]
    assert best[0][0]["valid"] and best[1][0]["valid"]
    assert best[0][0]["pixel"]["u"] == pytest.approx(best[1][0]["pixel"]["u"], abs=1.0)
    assert best[0][0]["pixel"]["v"] == pytest.approx(best[1][0]["pixel"]["v"], abs=1.0)
    assert best[0][0]["robot"]["width_m"] == pytest.approx(best[1][0]["robot"]["width_m"], abs=0.002)
