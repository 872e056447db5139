"""The sim-verified metric chooses grasps as the trials do: the request carries the table and the gripper's widest
opening, and grasps the service marks invalid are skipped, so top-1 is the grasp Algorithm 1 would execute."""
import json
import math

import cv2
import numpy as np
import pytest

from client.result import parse_result
from sim_harness import verify as verify_module
from sim_harness.dataset import image_stem
from sim_harness.labelling import TrialResult


def grasp(u: float, valid: bool, reason: str | None = None, width_m: float = 0.03) -> dict:
    return {"quality": 0.9, "valid": valid, "reason": reason,
            "pixel": {"u": u, "v": 240.0, "angle": 0.0, "width_px": 40.0},
            "camera": {"x": 0.0, "y": 0.0, "z": 0.5},
            "robot": {"x": 0.0, "y": 0.0, "z": 0.02, "yaw": 0.0, "width_m": width_m,
                      "quaternion": [1.0, 0.0, 0.0, 0.0], "approach": [0.0, 0.0, -1.0]}}


class FakeClient:
    def __init__(self, grasps: list[dict]) -> None:
        self.grasps, self.options = grasps, []

    def predict(self, depth, intrinsics, extrinsics=None, rgb=None, **options):
        self.options.append(options)
        body = {"grasps": self.grasps, "frame": "base", "timing_ms": {},
                "model": {"name": "m", "mode": "rgbd", "version": "1", "sha256": "0"}}
        return parse_result(body, 1.0)


class FakeScenes:
    """Stands in for the settled scene: a grasp holds when its centre is at u = 320."""
    executed: list[float] = []

    def __init__(self, cfg, seed) -> None:
        pass

    def load(self, scene_index: int) -> None:
        pass

    def lever_mm(self, g) -> float:
        return 5.0

    def execute(self, g, margin_m: float) -> TrialResult:
        FakeScenes.executed.append(g.pixel.u)
        held = g.pixel.u == 320.0
        return TrialResult(held, 1 if held else -1, 0.03, None if held else "dropped")

    def close(self) -> None:
        pass


def one_image_dataset(root):
    config = {"objects": "test", "scene": {"objects_per_scene": [1, 1]}, "gripper": {"max_opening_m": 0.08}}
    (root / "dataset.json").write_text(json.dumps({"seed": 7, "config": config}))
    stem = image_stem(root, 0)
    stem.parent.mkdir(parents=True)
    cv2.imwrite(f"{stem}d.tiff", np.full((480, 640), 0.5, np.float32))
    cv2.imwrite(f"{stem}r.png", np.zeros((480, 640, 3), np.uint8))
    meta = {"intrinsics": {"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0}, "T_base_camera": np.eye(4).tolist(),
            "scene": 0, "height_m": 0.5, "object_ids": ["shapes/box_0"], "scene_file": "scenes/scene00000.json"}
    (stem.parent / f"{stem.name}meta.json").write_text(json.dumps(meta))
    (root / "scenes").mkdir()
    (root / "scenes" / "scene00000.json").write_text(json.dumps({"grasps": [labelled(0.003, 0.0, True)]}))


def labelled(x: float, yaw: float, success: bool) -> dict:
    """A labelled grasp of a scene file (base frame)."""
    return {"success": success, "top_m": [x, 0.0, 0.02], "axis": [math.cos(yaw), math.sin(yaw), 0.0]}


def test_invalid_grasps_are_skipped_and_the_request_carries_the_table_and_the_widest_opening(tmp_path, monkeypatch):
    monkeypatch.setattr(verify_module, "SceneCache", FakeScenes)
    FakeScenes.executed = []
    one_image_dataset(tmp_path)
    client = FakeClient([grasp(100.0, False, "too_wide", 0.09), grasp(320.0, True), grasp(200.0, True)])
    (record,) = verify_module.verify(client, tmp_path, [0], "rgbd", 0.02)
    assert FakeScenes.executed == [320.0]  # the invalid first grasp is never executed
    assert record["top1"] and record["top5"]
    assert record["invalid"] == ["too_wide"] and record["width_m"] == 0.03
    assert record["neighbourhood"] == "held"  # the scene's one labelled grasp, 3 mm away along the same axis
    (options,) = client.options
    assert options["table_z"] == 0.0 and abs(options["max_width_m"] - 0.06) < 1e-12


def test_an_image_whose_grasps_are_all_invalid_fails(tmp_path, monkeypatch):
    monkeypatch.setattr(verify_module, "SceneCache", FakeScenes)
    FakeScenes.executed = []
    one_image_dataset(tmp_path)
    (record,) = verify_module.verify(FakeClient([grasp(320.0, False, "below_table")]), tmp_path, [0], "rgbd", 0.02)
    assert FakeScenes.executed == [] and not record["top1"] and not record["top5"]
    assert record["quality"] is None and record["neighbourhood"] is None
    assert record["top1_failure"] == "no_valid_grasp"


def test_a_lost_top_grasp_records_the_stage_it_was_lost_in(tmp_path, monkeypatch):
    monkeypatch.setattr(verify_module, "SceneCache", FakeScenes)
    FakeScenes.executed = []
    one_image_dataset(tmp_path)
    (record,) = verify_module.verify(FakeClient([grasp(100.0, True), grasp(320.0, True)]), tmp_path, [0], "rgbd", 0.02)
    assert FakeScenes.executed == [100.0, 320.0] and not record["top1"] and record["top5"]
    assert record["top1_failure"] == "dropped"  # the first grasp's loss, though the second held
    held = {"top1": True, "top1_failure": None}
    assert verify_module.failures([record, held, {**record, "top1_failure": "empty"}]) == {"empty": 1, "dropped": 1}


def test_the_labelled_neighbourhood_counts_grasps_near_in_place_and_closing_direction():
    g = parse_result({"grasps": [grasp(320.0, True)], "frame": "base", "timing_ms": {},
                      "model": {"name": "m", "mode": "rgbd", "version": "1", "sha256": "0"}}, 1.0).grasps[0]
    assert verify_module.labelled_neighbourhood(g, []) == "untested"
    assert verify_module.labelled_neighbourhood(g, [labelled(0.02, 0.0, True)]) == "untested"  # 2 cm away
    assert verify_module.labelled_neighbourhood(g, [labelled(0.0, 1.0, True)]) == "untested"  # closing 57 deg off
    assert verify_module.labelled_neighbourhood(g, [labelled(0.0, math.pi - 0.1, True)]) == "held"  # same axis
    assert verify_module.labelled_neighbourhood(g, [labelled(0.0, 0.0, True), labelled(0.004, 0.1, False)]) == "mixed"
    assert verify_module.labelled_neighbourhood(g, [labelled(-0.005, 0.0, False)]) == "failed"
    records = [{"top1": ok, "neighbourhood": n} for ok, n in ((True, "held"), (False, "held"), (False, "failed"))]
    assert verify_module.by_neighbourhood(records) == {"held": {"images": 2, "top1_success": 0.5},
                                                      "failed": {"images": 1, "top1_success": 0.0}}


def test_the_offset_is_taken_to_the_nearest_labelled_success_in_place_and_direction():
    g = parse_result({"grasps": [grasp(320.0, True)], "frame": "base", "timing_ms": {},
                      "model": {"name": "m", "mode": "rgbd", "version": "1", "sha256": "0"}}, 1.0).grasps[0]
    assert verify_module.nearest_held(g, [labelled(0.0, 0.0, False)]) is None  # no success to be near
    far_but_aligned, near_but_turned = labelled(0.006, 0.0, True), labelled(0.001, math.radians(60), True)
    assert verify_module.nearest_held(g, [near_but_turned, far_but_aligned, labelled(0.0, 0.0, False)]) == {
        "mm": 6.0, "deg": 0.0}  # (6/7)^2 < (1/7)^2 + (60/20)^2; the failure at the centre does not count
    records = [{"top1": True, "nearest_held": {"mm": 1.0, "deg": 2.0}},
               {"top1": True, "nearest_held": {"mm": 3.0, "deg": 4.0}},
               {"top1": False, "nearest_held": {"mm": 5.0, "deg": 20.0}}, {"top1": False, "nearest_held": None}]
    assert verify_module.offsets(records) == {"held": {"images": 2, "median_mm": 2.0, "median_deg": 3.0},
                                             "failed": {"images": 1, "median_mm": 5.0, "median_deg": 20.0}}


def test_the_lever_is_the_distance_of_the_nearest_centre_of_mass_from_the_closing_line():
    from dataclasses import replace
    from types import SimpleNamespace

    cache = SimpleNamespace(masses=[np.array([0.0, 0.0]), np.array([0.5, 0.0])])  # two settled centres of mass
    g = FakeClient([grasp(320.0, True)]).predict(None, None).grasps[0]
    along = replace(g, robot=replace(g.robot, x=0.03, y=0.01, yaw=0.0))  # closing along x
    assert verify_module.SceneCache.lever_mm(cache, along) == pytest.approx(10.0)  # 1 cm off the line, not 3 cm
    across = replace(g, robot=replace(g.robot, x=0.03, y=0.01, yaw=math.pi / 2))
    assert verify_module.SceneCache.lever_mm(cache, across) == pytest.approx(30.0)  # the far body is not the one
