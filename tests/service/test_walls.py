"""The walls' rule on height maps drawn by hand (model pixels of 1 mm): what encloses more than twice the hand's
span or runs out of the view twice is a wall; a mug's rim, a ring a hand can lift by a side and a box cut by the
view's edge are not."""

from __future__ import annotations

import numpy as np

from service.manifest import Manifest
from service.postprocess import candidates
from service.preprocess import choose_crop, depth_view
from service.settings import DEFAULT_MODEL_DIR
from service.walls import wall_mask
from tests.real_scenes import FX, FY, Box, Scene, camera_pose, render_depth

ROWS, COLS = 400, 500
SPAN_PX = 80.0  # an 8 cm opening at 1 mm per pixel
FRAME = np.ones((ROWS, COLS), bool)


def ring(heights: np.ndarray, top: int, left: int, size: int, thick: int, height: float) -> None:
    heights[top:top + size, left:left + size] = height
    heights[top + thick:top + size - thick, left + thick:left + size - thick] = 0.0


def test_a_bin_enclosing_more_than_twice_the_hand_s_span_is_a_wall_and_what_lies_in_it_is_not():
    h = np.zeros((ROWS, COLS), np.float32)
    ring(h, 50, 100, 300, 12, 0.10)
    h[180:220, 230:330] = 0.03
    walls = wall_mask(h, FRAME, SPAN_PX)
    assert walls[55, 200] and walls[200, 105]
    assert not walls[200, 280].any()


def test_a_mug_s_rim_and_a_ring_a_little_wider_than_the_hand_opens_are_objects():
    h = np.zeros((ROWS, COLS), np.float32)
    ring(h, 150, 50, 70, 5, 0.09)  # a mug: 6 cm inside
    ring(h, 150, 250, 110, 10, 0.03)  # a flat square ring: 9 cm inside, more than the hand spans, liftable by a side
    assert not wall_mask(h, FRAME, SPAN_PX).any()


def test_a_wall_crossing_the_view_is_a_wall_and_a_box_cut_by_the_view_s_edge_is_not():
    h = np.zeros((ROWS, COLS), np.float32)
    h[:, 440:452] = 0.08
    h[0:40, 100:180] = 0.03  # cut by the top edge: it leaves the view once
    walls = wall_mask(h, FRAME, SPAN_PX)
    assert walls[:, 445].all()
    assert not walls[:, :400].any()


def test_a_bin_s_corner_leaving_the_view_on_two_sides_is_a_wall():
    h = np.zeros((ROWS, COLS), np.float32)
    h[:300, 400:412] = 0.08
    h[288:300, :412] = 0.08
    walls = wall_mask(h, FRAME, SPAN_PX)
    assert walls[100, 405] and walls[294, 50]


def test_a_box_leaning_on_a_wall_is_read_as_the_wall_the_safe_side():
    h = np.zeros((ROWS, COLS), np.float32)
    h[:, 440:452] = 0.08
    h[150:250, 400:440] = 0.04  # touching the wall, 4 cm lower than its rim
    h[150:250, 200:240] = 0.04  # the same box in the open
    walls = wall_mask(h, FRAME, SPAN_PX)
    assert walls[200, 445] and walls[160:240, 405:435].all() and not walls[:, 150:300].any()


def test_the_frame_s_padding_is_where_the_view_ends():
    """A wall ending 6 px before the map's edge, where the frame ends and padding begins, runs out of what was
    seen; the same wall ending well inside the frame does not."""
    h = np.zeros((ROWS, COLS), np.float32)
    h[6:ROWS - 6, 440:452] = 0.08
    padded = np.zeros((ROWS, COLS), bool)
    padded[6:ROWS - 6, 6:COLS - 6] = True
    assert wall_mask(h, padded, SPAN_PX)[:, 445].any()
    assert not wall_mask(h, FRAME, SPAN_PX).any()


def test_a_bin_s_rims_never_crowd_the_object_out_of_the_peaks():
    """Q high all along a bin's rims (as the network rates them) and lower on the box inside: the rims' peaks alone
    outnumber the pool of peaks a request looks at, yet the box is among the grasps, and no rim is."""
    manifest = Manifest.load(DEFAULT_MODEL_DIR / "ugnet_depth.json")
    cfg, post = manifest.preprocess, manifest.postprocess
    walls = [Box(0.345, 0.0, 0.01, 0.36, 0.10), Box(0.655, 0.0, 0.01, 0.36, 0.10),
             Box(0.5, -0.175, 0.32, 0.01, 0.10), Box(0.5, 0.175, 0.32, 0.01, 0.10)]
    depth = render_depth(Scene([Box(0.5, 0.0)], walls=walls), camera_pose((0.5, 0.0, 0.0), 0.50))
    crop = choose_crop(depth, cfg, (FX + FY) / 2, whole=True)
    _, view = depth_view(depth, crop, cfg)
    rims = view.height_m > 0.09
    box = (view.height_m > 0.02) & (view.height_m < 0.04)
    rows, cols = np.mgrid[: rims.shape[0], : rims.shape[1]]
    ripple = 0.9 + 0.1 * np.sin(2 * np.pi * (rows + cols) / 22)  # a peak every few centimetres along the rims
    q = np.where(rims, ripple, np.where(box, 0.6, 0.0)).astype(np.float32)
    zeros = np.zeros_like(q)
    found = list(candidates(q, np.ones_like(q), zeros, zeros + 0.3, post, px_per_m=cfg.model_px_per_m, view=view))
    valid = [g for g in found if g.reason is None]
    assert valid and all(box[int(round(g.v)), int(round(g.u))] for g in valid)
