"""One labelled scene seen from several cameras: its 3D grasps project consistently into every view."""
import math
from dataclasses import replace

import numpy as np
import pytest

from service.geometry import pixels_to_metres
from sim_harness.camera import SR300, Frame, look_at_pose, project
from sim_harness.dataset import project_grasps

GRASPS = [
    {"kind": "antipodal", "success": True, "top_m": [0.01, -0.02, 0.03], "axis": [math.cos(0.4), math.sin(0.4), 0.0],
     "width_m": 0.045, "chord_m": 0.045},
    {"kind": "random", "success": False, "top_m": [-0.03, 0.02, 0.0], "axis": [0.0, 1.0, 0.0],
     "width_m": 0.06, "chord_m": None},
]


def view(height_m: float, roll: float, fx: float = 474.0, table_m: float | None = None) -> Frame:
    """A camera above the table with a flat depth image (nothing hides the grasps unless `table_m` is nearer)."""
    intr = replace(SR300, fx=fx, fy=fx * 471 / 474)
    T = look_at_pose(np.zeros(3), height_m, 0.0, 0.0, roll)
    depth = np.full((intr.height, intr.width), height_m if table_m is None else table_m, np.float32)
    return Frame(np.zeros((intr.height, intr.width, 3), np.uint8), depth, np.zeros_like(depth, np.int32), intr, T)


@pytest.mark.parametrize("height_a, height_b, roll", [(0.30, 0.60, 0.0), (0.35, 0.55, 1.1)])
def test_one_scene_from_two_heights_gives_the_same_grasps(height_a, height_b, roll):
    seen = {}
    for h in (height_a, height_b):
        frame = view(h, roll)
        grasps = project_grasps(GRASPS, frame, 0.01)
        assert [ok for _, ok in grasps] == [True, False]  # same outcomes, nothing dropped
        for record, (g, _) in zip(GRASPS, grasps, strict=True):
            expected = project(np.array(record["top_m"]), frame.intrinsics, frame.T_base_camera)[0]
            assert math.hypot(g.u - expected[0], g.v - expected[1]) <= 1.0  # centre reprojection
            assert g.surface_depth_m == pytest.approx(h - record["top_m"][2], abs=1e-6)
            width_px = g.pixels(g.opening_m, g.angle, frame.intrinsics)
            assert pixels_to_metres(width_px, g.angle, g.surface_depth_m, frame.intrinsics.fx,
                                    frame.intrinsics.fy) == pytest.approx(record["width_m"], rel=1e-6)
        seen[h] = grasps
    for (a, _), (b, _) in zip(seen[height_a], seen[height_b], strict=True):
        wa = a.pixels(a.opening_m, a.angle, view(height_a, roll).intrinsics)
        wb = b.pixels(b.opening_m, b.angle, view(height_b, roll).intrinsics)
        assert wa * a.surface_depth_m == pytest.approx(wb * b.surface_depth_m, rel=0.02)  # widths scale with 1/z
        assert abs((a.angle - b.angle + math.pi / 2) % math.pi - math.pi / 2) < 1e-6  # one camera yaw: one angle


def test_a_grasp_behind_a_nearer_surface_or_outside_the_frame_is_dropped():
    hidden = project_grasps(GRASPS, view(0.45, 0.0, table_m=0.30), 0.01)
    assert hidden == []  # something 15 cm nearer than every grasp covers the whole view
    far = [{**GRASPS[0], "top_m": [1.0, 0.0, 0.03]}]
    assert project_grasps(far, view(0.45, 0.0), 0.01) == []
