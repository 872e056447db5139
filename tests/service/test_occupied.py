"""The network runs on the windows around the view's relief: on the 16 px grid, with their margin, one for objects
lying together and one each for objects apart, the whole view where relief covers most of it or is absent, and the
same best grasp as on the whole view."""

from __future__ import annotations

import base64
import json

import cv2
import numpy as np
import pytest

from service.body import parse_body
from service.geometry import Pinhole, rigid_transform
from service.occupied import GRID_PX, bounding_window, infer_windows, merge_windows, occupied_windows, view_windows
from service.pipeline import Frame, frame_grasps, infer_view, model_input
from tests.real_scenes import CX, CY, FX, FY, HEIGHT, INTRINSICS, WIDTH, Box, Scene, camera_pose, render_depth


def test_the_window_holds_the_relief_and_its_margin_on_the_grid():
    h = np.zeros((480, 640), np.float32)
    h[200:260, 300:340] = 0.03
    h[10, 10] = 0.05  # a flying pixel: no part
    [(top, bottom, left, right)] = occupied_windows(h, 0.01, 64)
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
    top, bottom, left, right = bounding_window(view_windows(model.manifest.preprocess, True, view))
    row, col = (np.array(view.height_m.shape) - 1) / 2  # the flat box stands at the view's centre
    assert top < row < bottom and left < col < right


def test_objects_apart_get_a_window_each_and_objects_together_share_one():
    h = np.zeros((480, 640), np.float32)
    corners = [(20, 60, 20, 60), (20, 60, 580, 620), (420, 460, 20, 60), (420, 460, 580, 620)]
    for top, bottom, left, right in corners:
        h[top:bottom, left:right] = 0.03
    windows = occupied_windows(h, 0.01, 64)
    assert windows is not None and len(windows) == 4
    for (top, bottom, left, right), w in zip(corners, windows, strict=True):  # ordered top to bottom, left to right
        assert w[0] <= max(top - 64, 0) and w[1] >= min(bottom + 64, 480)
        assert w[2] <= max(left - 64, 0) and w[3] >= min(right + 64, 640)
    assert sum((w[1] - w[0]) * (w[3] - w[2]) for w in windows) < 0.4 * h.size
    h[:] = 0
    h[200:240, 200:240] = h[200:240, 260:300] = 0.03  # 2 cm apart: their margins overlap, one window
    [(top, bottom, left, right)] = occupied_windows(h, 0.01, 64)
    assert left <= 200 - 64 and right >= 300 + 64


def test_no_window_without_relief_or_where_relief_covers_most_of_the_view():
    h = np.zeros((480, 640), np.float32)
    assert occupied_windows(h, 0.01, 64) is None
    h[20:460:110, :] = 0.03  # a row of objects every 11 cm: their windows cover the view
    assert occupied_windows(h, 0.01, 64) is None


def test_windows_that_overlap_or_cost_no_more_together_are_joined():
    assert merge_windows([(0, 32, 0, 32), (16, 48, 16, 48)]) == [(0, 48, 0, 48)]  # overlapping
    assert merge_windows([(0, 32, 0, 32), (0, 32, 32, 64)]) == [(0, 32, 0, 64)]  # side by side: no more pixels
    assert merge_windows([(0, 32, 0, 32), (64, 96, 64, 96)]) == [(0, 32, 0, 32), (64, 96, 64, 96)]  # apart
    # joining two makes a rectangle that now overlaps the third: all three become one
    assert merge_windows([(0, 32, 0, 32), (0, 32, 32, 64), (16, 64, 48, 96)]) == [(0, 64, 0, 96)]


def test_the_network_sees_only_the_windows_and_their_maps_land_in_zero_maps_of_the_view():
    x = np.random.default_rng(0).random((4, 96, 128), np.float32)
    seen = []

    def infer(batch: np.ndarray) -> dict[str, np.ndarray]:
        seen.append(batch)
        return {"q": np.full((1, 1, *batch.shape[2:]), len(seen), np.float32)}
    maps = infer_windows(infer, x, [(16, 48, 32, 80), (64, 96, 96, 128)])
    assert seen[0].shape == (1, 4, 32, 48) and seen[0].flags.c_contiguous and seen[1].shape == (1, 4, 32, 32)
    assert np.array_equal(seen[0][0], x[:, 16:48, 32:80]) and np.array_equal(seen[1][0], x[:, 64:96, 96:128])
    q = maps["q"]
    assert q.shape == (1, 1, 96, 128) and q.sum() == 32 * 48 + 2 * 32 * 32
    assert (q[0, 0, 16:48, 32:80] == 1).all() and (q[0, 0, 64:96, 96:128] == 2).all()
    assert infer_windows(infer, x, None)["q"].shape == (1, 1, 96, 128) and seen[2].shape == (1, 4, 96, 128)
    assert bounding_window([(16, 48, 32, 80), (64, 96, 96, 128)]) == (16, 96, 32, 128)


@pytest.mark.parametrize("name", ["ugnet_depth", "ugnet_depth_int8"])
@pytest.mark.parametrize("boxes", [
    [Box(0.5, 0.0)], [Box(0.62, -0.1, 0.03, 0.07, 0.05)], [Box(0.4, 0.12, 0.06, 0.05)],
    [Box(0.5 + dx, dy, 0.03, 0.05, 0.04) for dx in (-0.16, 0.16) for dy in (-0.12, 0.12)],  # near the four corners
])
def test_the_windows_give_the_whole_view_s_best_grasps(registry, name, boxes):
    if name not in registry.models:
        pytest.skip(f"{name} is not served on this machine")
    model = registry.models[name]
    T = camera_pose((0.5, 0.0, 0.0), 0.45)
    depth = render_depth(Scene(boxes), T)
    png = cv2.imencode(".png", np.round(depth * 1000).astype(np.uint16))[1].tobytes()
    body = {"depth": {"data": base64.b64encode(png).decode(), "encoding": "png", "depth_scale": 0.001},
            "intrinsics": INTRINSICS, "extrinsics": T.tolist(), "options": {"top_k": 3, "model": name}}
    req = parse_body(json.dumps(body).encode(), b"application/json")
    frame = Frame(depth, None, Pinhole(FX, FY, CX, CY, WIDTH, HEIGHT), rigid_transform(T.tolist()), req)
    x, view = model_input(frame, model)
    windowed, windows = infer_view(model, x, view)
    whole = model.infer(x[None])
    assert windows is not None and len(windows) == len(boxes)
    assert sum((w[1] - w[0]) * (w[3] - w[2]) for w in windows) < 0.3 * len(boxes) * x.shape[1] * x.shape[2]
    gripper = req.options.gripper_geometry()
    best = [frame_grasps(maps, model, view, frame, gripper, 5)[1] for maps in (windowed, whole)]
    assert best[0][0]["valid"] and best[1][0]["valid"]
    assert best[0][0]["pixel"]["u"] == pytest.approx(best[1][0]["pixel"]["u"], abs=1.0)
    assert best[0][0]["pixel"]["v"] == pytest.approx(best[1][0]["pixel"]["v"], abs=1.0)
    assert best[0][0]["robot"]["width_m"] == pytest.approx(best[1][0]["robot"]["width_m"], abs=0.002)
