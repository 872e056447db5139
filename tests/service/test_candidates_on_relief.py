"""When no peak of the selection map (Q smoothed widely, `select_sigma`) gives a valid grasp — a heap seen from afar
holds only a few such peaks, and the fingers of each may land on a neighbour — the peaks of Q itself on the relief
are tried next; where a valid grasp was found they are not (their sharper peaks sit on edges more often). Valid is
the whole response's: the view's rules and the base frame's."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from service.body import parse_body
from service.geometry import Pinhole, rigid_transform
from service.manifest import Manifest
from service.pipeline import Frame, frame_grasps, model_input
from service.postprocess import candidates
from service.preprocess import choose_crop, preprocess_view
from service.settings import DEFAULT_MODEL_DIR
from tests.real_scenes import CX, CY, FX, FY, HEIGHT, INTRINSICS, WIDTH, Box, Scene, camera_pose, render_depth

MANIFEST = Manifest.load(DEFAULT_MODEL_DIR / "ugnet_depth.json")
PRE, POST = MANIFEST.preprocess, MANIFEST.postprocess
BOX = Box(0.5, 0.0)  # 4 x 10 cm, its long side along the base's y axis


def view_of(scene: Scene):
    T = camera_pose((0.5, 0.0, 0.0), 0.45)
    depth = render_depth(scene, T)
    crop = choose_crop(depth, PRE, (FX + FY) / 2, whole=True)
    return preprocess_view(depth, None, "depth", PRE, crop)[1]


def blob(shape: tuple[int, int], row: float, col: float, sigma: float, amplitude: float) -> np.ndarray:
    rows, cols = np.mgrid[: shape[0], : shape[1]]
    return amplitude * np.exp(-((rows - row) ** 2 + (cols - col) ** 2) / (2 * sigma**2))


def maps(view, peaks: list[tuple[float, float, float, float]]):
    """Q of the given (row, col, sigma, amplitude) blobs; closing angle everywhere across the box (along u)."""
    shape = view.height_m.shape
    q = np.zeros(shape, np.float32)
    for row, col, sigma, amplitude in peaks:
        q = np.maximum(q, blob(shape, row, col, sigma, amplitude).astype(np.float32))
    return q, np.ones_like(q), np.zeros_like(q), np.full_like(q, 0.5)


def box_centre(view) -> tuple[float, float]:
    rows, cols = np.nonzero(view.height_m > 0.02)
    return float(rows.mean()), float(cols.mean())


def decoded(view, q_maps) -> list:
    """The candidates as serving draws them: the relief's peaks while none so far is valid."""
    found: list = []
    for g in candidates(*q_maps, POST, 64, 0.0, PRE.model_px_per_m, view=view,
                        look_further=lambda: all(g.reason is not None for g in found)):
        found.append(g)
    return found


def test_a_grasp_between_the_smoothed_peaks_is_found_when_none_of_them_is_valid():
    view = view_of(Scene([BOX]))
    row, col = box_centre(view)
    # the smoothed map's one peak lies on the bare table 5 cm beside the box; a sharp peak of Q sits on the box
    q_maps = maps(view, [(row, col + 0.05 * PRE.model_px_per_m, 25.0, 0.8), (row, col, 2.0, 0.9)])
    found = decoded(view, q_maps)
    assert found[0].reason == "no_object"
    valid = [g for g in found if g.reason is None]
    assert valid, [g.reason for g in found]
    assert math.hypot(valid[0].v - row, valid[0].u - col) < 5
    assert abs(valid[0].width_px / PRE.model_px_per_m - BOX.size_x) < 0.005  # measured across the box


def test_no_sharper_peaks_are_looked_for_once_a_smoothed_peak_is_valid():
    view = view_of(Scene([BOX, Box(0.5, 0.1)]))  # a second box 10 cm away along y (up in the image)
    row, col = box_centre(view)
    other = np.nonzero(view.height_m[: int(row) - 60] > 0.02)
    other_row, other_col = float(other[0].mean()), float(other[1].mean())
    q_maps = maps(view, [(row, col + 0.05 * PRE.model_px_per_m, 25.0, 0.8), (row, col, 2.0, 0.9),
                         (other_row, other_col, 12.0, 0.85)])
    found = decoded(view, q_maps)
    valid = [g for g in found if g.reason is None]
    assert valid and all(math.hypot(g.v - other_row, g.u - other_col) < 20 for g in valid)


def test_the_relief_is_searched_when_the_only_grasp_valid_in_the_view_is_too_wide_for_the_request(registry):
    """Validity is also the base frame's (the opening asked for, the workspace): a peak the view finds executable
    but the request's gripper cannot open to must not stop the search, or a heap returns no grasp at all."""
    wide, small = Box(0.5, 0.0, 0.07, 0.04), Box(0.5, 0.045, 0.03, 0.03)  # 1 cm apart along y
    T = camera_pose((0.5, 0.0, 0.0), 0.45)
    depth = render_depth(Scene([wide, small]), T)
    body = {"depth": {"data": "", "encoding": "png"}, "intrinsics": INTRINSICS, "extrinsics": T.tolist(),
            "options": {"top_k": 3, "model": "ugnet_depth", "max_width_m": 0.06}}
    req = parse_body(json.dumps(body).encode(), b"application/json")
    frame = Frame(depth, None, Pinhole(FX, FY, CX, CY, WIDTH, HEIGHT), rigid_transform(T.tolist()), req)
    depth_model = registry.models["ugnet_depth"]
    _, view = model_input(frame, depth_model)
    rows, cols = np.nonzero(view.height_m > 0.02)
    top = rows < rows.min() + 0.03 * PRE.model_px_per_m  # the small box is the upper one in the image (+y)
    row, col = rows[~top].mean(), cols[~top].mean()
    small_row, small_col = rows[top].mean(), cols[top].mean()
    # the smoothed map's one peak is on the wide box; a sharp peak of Q sits on the small box, on its slope
    q_maps = maps(view, [(row, col, 25.0, 0.8), (small_row, small_col, 2.0, 0.9)])
    outputs = {name: m[None, None] for name, m in zip(("q", "cos2", "sin2", "width"), q_maps, strict=True)}
    grasps = frame_grasps(outputs, depth_model, view, frame, req.options.gripper_geometry(), 5)[1]
    assert grasps[0]["valid"], [g["reason"] for g in grasps]
    assert grasps[0]["robot"]["y"] == pytest.approx(small.y, abs=0.01)
    assert grasps[0]["robot"]["width_m"] == pytest.approx(small.size_x, abs=0.005)
    assert any(g["reason"] == "too_wide" for g in grasps)
