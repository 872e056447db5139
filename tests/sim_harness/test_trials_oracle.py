"""Algorithm 1 over HTTP with the oracle planner: proves robot, frames and client without any model."""

import json
import math

import httpx
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from client import GraspClient
from sim_harness.catalogue import ObjectSpec
from sim_harness.oracle import OracleGrasp, OracleService, grasp_response
from sim_harness.physics import Part
from sim_harness.replay import replay_trials, tally
from sim_harness.report import write_report
from sim_harness.trials import TrialConfig, run_trials

SIMPLE_SHAPES = [  # all fit the 8 cm gripper less its 2 cm opening margin
    ObjectSpec("simple/box_4x8", parts=(Part("box", half_extents=(0.02, 0.04, 0.025)),)),
    ObjectSpec("simple/cylinder_r22", parts=(Part("cylinder", radius=0.022, length=0.06),)),
    ObjectSpec("simple/box_5x10", parts=(Part("box", half_extents=(0.025, 0.05, 0.015)),)),
    ObjectSpec("simple/cube_5", parts=(Part("box", half_extents=(0.025, 0.025, 0.025)),)),
]


LOOKING_DOWN = [[1, 0, 0, 0.5], [0, -1, 0, 0.0], [0, 0, -1, 0.45], [0, 0, 0, 1]]  # image up = base +y
BASE_META = {"intrinsics": {"fx": 474, "fy": 471, "cx": 320, "cy": 240}, "extrinsics": LOOKING_DOWN}


def oracle_run(tmp_path, robot, trials, heights=(0.35, 0.55), seed=1):
    cfg = TrialConfig(heights_m=heights, trials_per_height=trials, robot=robot, seed=seed)
    with OracleService() as oracle, GraspClient(oracle.url) as client:
        return run_trials(client, SIMPLE_SHAPES, cfg, tmp_path, oracle)


@pytest.mark.parametrize("robot,trials", [("floating", 4), ("panda", 3)])
def test_oracle_grasps_simple_shapes_with_strict_success(tmp_path, robot, trials):
    records = oracle_run(tmp_path, robot, trials)
    strict = np.mean([r["strict_success"] for r in records])
    assert len(records) == 2 * trials
    assert strict >= 0.9, [(r["object"], r["rejected"], r["lift_m"]) for r in records]
    assert all(r["success"] for r in records if r["strict_success"])  # strict implies the paper's rule
    assert all(r["centre_on_object"] for r in records if r["executed"])  # the oracle aims at the object


def test_run_is_deterministic_for_a_seed_and_resumes(tmp_path):
    first = oracle_run(tmp_path / "a", "floating", 2, heights=(0.45,))
    resumed = oracle_run(tmp_path / "b", "floating", 1, heights=(0.45,))
    resumed = oracle_run(tmp_path / "b", "floating", 2, heights=(0.45,))
    assert len((tmp_path / "b" / "trials.jsonl").read_text().splitlines()) == 2
    keys = ("trial", "object", "object_pose", "appearance", "grasp", "success", "strict_success")
    for a, b in zip(first, resumed, strict=True):
        assert {k: a[k] for k in keys} == {k: b[k] for k in keys}


def test_report_agrees_with_the_trial_log(tmp_path):
    records = oracle_run(tmp_path, "floating", 2)
    summary = write_report(records, tmp_path)
    logged = [json.loads(line) for line in (tmp_path / "trials.jsonl").read_text().splitlines()]
    run = summary["runs"][0]
    assert run["overall"]["trials"] == len(logged) == 4
    for cell in run["per_height"]:
        at = [r for r in logged if r["height_m"] == cell["height_m"]]
        assert cell["success_rate"] == pytest.approx(100 * np.mean([r["success"] for r in at]))
    table = (tmp_path / "table_i.md").read_text()
    assert "| 35 |" in table and "| 55 |" in table
    assert (tmp_path / "table_i.png").stat().st_size > 0


def test_invalid_grasps_are_re_predicted_at_most_n_times(tmp_path):
    calls = []

    def always_invalid(request):
        calls.append(1)
        meta = {"intrinsics": {"fx": 474, "fy": 471, "cx": 320, "cy": 240},
                "extrinsics": np.eye(4).tolist(), "options": {"table_z": 0.5}}
        body = grasp_response(OracleGrasp((0.5, 0.0, 0.01), 0.0, 0.04), meta)
        body["timing_ms"] = {"decode": 0, "preprocess": 0, "inference": 0, "postprocess": 0, "total": 1.0}
        return httpx.Response(200, json=body)

    cfg = TrialConfig(heights_m=(0.45,), trials_per_height=1, max_predictions=2)
    with GraspClient("http://planner", transport=httpx.MockTransport(always_invalid)) as client:
        [record] = run_trials(client, SIMPLE_SHAPES, cfg, tmp_path)
    assert len(calls) == 2 and record["predictions"] == 2
    assert record["rejected"] == ["below_table", "below_table"]
    assert not record["executed"] and not record["success"]


def test_the_best_valid_grasp_of_the_top_k_is_executed(tmp_path):
    asked = []

    def first_below_table(request):
        meta = json.loads(request.content) if request.headers["content-type"].startswith("application/json") else None
        asked.append(meta)
        options = {"table_z": 0.02}
        body = grasp_response(OracleGrasp((0.5, 0.0, 0.01), 0.0, 0.04), {**BASE_META, "options": options})
        body["grasps"] += grasp_response(OracleGrasp((0.5, 0.0, 0.03), 0.0, 0.04),
                                         {**BASE_META, "options": options})["grasps"]
        body["timing_ms"] = {"decode": 0, "preprocess": 0, "inference": 0, "postprocess": 0, "total": 1.0}
        return httpx.Response(200, json=body)

    cfg = TrialConfig(heights_m=(0.45,), trials_per_height=1, top_k=2)
    with GraspClient("http://planner", transport=httpx.MockTransport(first_below_table), wire="json") as client:
        [record] = run_trials(client, SIMPLE_SHAPES, cfg, tmp_path)
    assert asked[0]["options"]["top_k"] == 2
    assert asked[0]["options"]["max_width_m"] == pytest.approx(0.06)  # 8 cm less the opening margin
    assert record["rejected"] == [] and record["predictions"] == 1 and record["grasp_rank"] == 1
    assert record["grasp"]["robot"]["z"] == pytest.approx(0.03)


def test_oracle_response_follows_the_pixel_and_yaw_conventions():
    T = [[1, 0, 0, 0.5], [0, -1, 0, 0.0], [0, 0, -1, 0.45], [0, 0, 0, 1]]  # looking down, image up = base +y
    request = {"intrinsics": {"fx": 474.0, "fy": 471.0, "cx": 320.0, "cy": 240.0}, "extrinsics": T,
               "options": {"table_z": 0.0, "workspace": {"min": [0, -1, -1], "max": [1, 1, 1]}}}
    g = grasp_response(OracleGrasp((0.55, 0.02, 0.05), 0.3, 0.04), request)["grasps"][0]
    assert g["valid"]
    assert g["pixel"]["u"] == pytest.approx(320 + 474 * 0.05 / 0.40)
    assert g["pixel"]["v"] == pytest.approx(240 - 471 * 0.02 / 0.40)
    # counter-clockwise in the image = towards base +y, in pixels (fx != fy)
    assert g["pixel"]["angle"] == pytest.approx(math.atan2(471 * math.sin(0.3), 474 * math.cos(0.3)))
    assert g["pixel"]["width_px"] == pytest.approx(474 * 0.04 / 0.40, rel=0.01)
    assert g["robot"]["approach"] == pytest.approx([0, 0, -1])
    assert g["camera"]["z"] == pytest.approx(0.40)
    closing = Rotation.from_quat(g["robot"]["quaternion"]).as_matrix()[:, 0]
    assert closing == pytest.approx([math.cos(0.3), math.sin(0.3), 0.0], abs=1e-9)


def test_a_replay_with_the_same_robot_repeats_every_outcome_and_another_robot_replays_the_same_scenes(tmp_path):
    records = oracle_run(tmp_path, "panda", 2, heights=(0.45,), seed=3)
    cfg = TrialConfig(heights_m=(0.45,), trials_per_height=2, robot="panda", seed=3)
    same = replay_trials(records, SIMPLE_SHAPES, cfg, "panda")
    assert [r["replay_success"] for r in same] == [r["success"] for r in records if r["executed"]]
    assert tally(same)["original_only"] == tally(same)["replay_only"] == 0
    other = replay_trials(records, SIMPLE_SHAPES, cfg, "floating")
    assert [r["object"] for r in other] == [r["object"] for r in same]
    assert all(r["replay_robot"] == "floating" for r in other)
    with pytest.raises(ValueError, match="object set"):
        replay_trials(records, SIMPLE_SHAPES[::-1], cfg, "panda")
