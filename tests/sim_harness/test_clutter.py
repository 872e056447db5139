"""Clutter removal: the round's counting and stop rules, and tiny rounds over HTTP against the oracle."""

import json

import httpx
import numpy as np
import pytest

from client import GraspClient
from sim_harness.__main__ import main
from sim_harness.catalogue import ObjectSpec
from sim_harness.clutter import ClutterConfig, RoundTally, run_clutter, summarise, tally_round
from sim_harness.clutter_scene import ClutterSceneConfig, build_clutter
from sim_harness.objects import ObjectLoader
from sim_harness.oracle import OracleGrasp, OracleService, grasp_response
from sim_harness.physics import Part, Physics
from sim_harness.report import FAILURE_CAUSES, wilson_interval
from sim_harness.trials import TrialConfig

BOXES = [  # fit the 8 cm gripper less its 2 cm opening margin, stand upright
    ObjectSpec("simple/box_4x6", parts=(Part("box", half_extents=(0.02, 0.03, 0.025)),)),
    ObjectSpec("simple/cube_45", parts=(Part("box", half_extents=(0.0225, 0.0225, 0.0225)),)),
]


def line(round_key, attempt, placed, outcome, removed=(), lost=(), stop=None, cause=None, height=0.55):
    """A rounds.jsonl line as the runner writes it, reduced to what the counting reads."""
    executed = outcome != "refused"
    return {"round": round_key, "attempt": attempt, "height_m": height, "placed": placed, "executed": executed,
            "success": outcome == "success", "outcome": outcome, "removed": list(removed), "target": "a",
            "lifted": list(removed), "lost": list(lost), "stop": stop,
            "cause": "refused" if not executed else cause, "planning_ms": 10.0, "seconds": 1.0}


def test_a_round_stops_when_the_table_is_empty():
    tally = RoundTally(placed=2)
    assert tally.grasped(True, removed=1, lost=0) is None
    assert tally.remaining == 1
    assert tally.grasped(True, removed=1, lost=0) == "empty"
    assert (tally.attempts, tally.successes, tally.removed, tally.lost) == (2, 2, 2, 0)


def test_two_failures_in_a_row_stop_the_round_and_a_success_between_resets_the_count():
    tally = RoundTally(placed=3)
    assert tally.grasped(False, 0, 0) is None
    assert tally.grasped(True, 1, 0) is None
    assert tally.grasped(False, 0, 0) is None
    assert tally.grasped(False, 0, 0) == "consecutive_failures"
    assert (tally.attempts, tally.successes, tally.remaining) == (4, 1, 2)
    with pytest.raises(ValueError, match="already stopped"):
        tally.grasped(True, 1, 0)


def test_a_refusal_stops_the_round_without_counting_as_a_grasp():
    tally = RoundTally(placed=2)
    tally.grasped(True, 1, 0)
    assert tally.refused() == "no_grasp"
    assert (tally.attempts, tally.successes, tally.removed, tally.remaining) == (1, 1, 1, 1)


def test_objects_that_leave_the_table_otherwise_empty_it_without_being_cleared():
    tally = RoundTally(placed=3)
    assert tally.grasped(False, removed=0, lost=1) is None  # pushed off the workspace by a failed grasp
    assert tally.grasped(True, removed=2, lost=0) == "empty"  # one grasp lifted two objects: both removed
    assert (tally.removed, tally.lost, tally.successes, tally.attempts) == (2, 1, 1, 2)


def test_counting_rejects_impossible_grasps():
    with pytest.raises(ValueError, match="removes what it lifted"):
        RoundTally(placed=2).grasped(True, removed=0, lost=0)
    with pytest.raises(ValueError, match="removes what it lifted"):
        RoundTally(placed=2).grasped(False, removed=1, lost=0)
    with pytest.raises(ValueError, match="only 2 were on it"):
        RoundTally(placed=2).grasped(True, removed=2, lost=1)


def test_summary_counts_grasps_and_cleared_objects_per_height_from_the_lines_alone():
    lines = [
        line("r0", 0, 3, "success", removed=["a"]),
        line("r0", 1, 3, "failure", cause="slipped"),
        line("r0", 2, 3, "success", removed=["b", "c"], stop="empty"),
        line("r1", 0, 2, "failure", cause="collision", lost=["d"]),
        line("r1", 1, 2, "failure", cause="missed_centre", stop="consecutive_failures"),
        line("r2", 1, 2, "refused", stop="no_grasp", height=0.35),  # out of order on purpose
        line("r2", 0, 2, "success", removed=["f"], height=0.35),
    ]
    summary = summarise(lines, {"scene": "pile"})
    assert (summary["attempts"], summary["successes"]) == (6, 3)
    assert summary["success_rate"] == pytest.approx(3 / 6)
    assert (summary["placed"], summary["removed"], summary["lost"]) == (7, 4, 1)
    assert summary["placed_per_round"] == [2, 3]
    assert summary["percent_cleared"] == pytest.approx(4 / 7)
    assert summary["success_ci95"] == pytest.approx([x / 100 for x in wilson_interval(3, 6)])
    assert summary["cleared_ci95"] == pytest.approx([x / 100 for x in wilson_interval(4, 7)])
    assert summary["stops"] == {"empty": 1, "no_grasp": 1, "consecutive_failures": 1}
    assert {c: n for c, n in summary["failures"].items() if n} == {"refused": 1, "missed_centre": 1, "collision": 1,
                                                                   "slipped": 1}
    assert set(summary["failures"]) == set(FAILURE_CAUSES)
    assert summary["refusals"] == 1 and summary["rounds_cleared"] == 1 and summary["multi_object_lifts"] == 1
    assert summary["lifted_other_than_target"] == 2  # every line aims at "a"; "b, c" and "f" were lifted
    keys = ("height_m", "attempts", "successes", "placed", "removed")
    low, high = ([row[k] for k in keys] for row in summary["per_height"])
    assert low == [0.35, 1, 1, 2, 1] and high == [0.55, 5, 2, 5, 3]


def test_a_log_that_disagrees_with_the_rules_or_ends_mid_round_is_refused():
    with pytest.raises(ValueError, match="counting says 'consecutive_failures'"):
        tally_round([line("r", 0, 3, "failure"), line("r", 1, 3, "failure")])
    with pytest.raises(ValueError, match="before it stopped"):
        tally_round([line("r", 0, 3, "success", removed=["a"])])


def test_packed_objects_stand_apart_and_a_pile_leaves_no_box_behind():
    loader = ObjectLoader()
    with Physics() as physics:
        packed = build_clutter(physics, loader, BOXES, "packed", 4, np.random.default_rng(1))
        assert len(packed.objects) == 4 and len(physics.body_ids()) == 5  # the table and the four
        for obj in packed.objects:
            up = physics.pose(obj.body).matrix()[:3, 2]
            assert up[2] > 0.99  # still upright after settling: nothing was stacked or leaned
        footprints = [physics.aabb(o.body) for o in packed.objects]
        for i, (lo_a, hi_a) in enumerate(footprints):
            for lo_b, hi_b in footprints[i + 1:]:
                assert np.any(hi_a[:2] < lo_b[:2]) or np.any(hi_b[:2] < lo_a[:2])
        pile = build_clutter(physics, loader, BOXES, "pile", 5, np.random.default_rng(2))
        assert len(physics.body_ids()) == 1 + len(pile.objects)  # the box was lifted away and removed
        half = ClutterSceneConfig().workspace_half_m
        for obj in pile.objects:
            assert np.all(np.abs(physics.pose(obj.body).position[:2]) <= half)
        assert max(physics.aabb(o.body)[0][2] for o in pile.objects) > 0.01  # something rests on another
    loader.close()


def test_large_packed_objects_spread_over_the_workspace_rather_than_being_dropped():
    radius = 0.04  # a cylinder's footprint does not turn with its yaw
    tins = [ObjectSpec("simple/tin", parts=(Part("cylinder", radius=radius, length=0.04),))]
    cfg = ClutterSceneConfig()
    per_side = (2 * cfg.packed_half_m + 2 * radius) // (2 * radius + cfg.packed_gap_m)  # footprints in the square
    assert per_side**2 < 5
    loader = ObjectLoader()
    with Physics() as physics:
        packed = build_clutter(physics, loader, tins, "packed", 5, np.random.default_rng(3), cfg=cfg)
        assert len(packed.objects) == 5
        for obj in packed.objects:
            lo, hi = physics.aabb(obj.body)
            assert np.all(np.abs(lo[:2]) <= cfg.workspace_half_m) and np.all(np.abs(hi[:2]) <= cfg.workspace_half_m)
    loader.close()


def oracle_round(out, scene="pile", rounds=1, objects=2):
    cfg = ClutterConfig(scene=scene, objects_per_round=objects, rounds=rounds,
                        trial=TrialConfig(robot="floating", seed=4))
    with OracleService() as oracle, GraspClient(oracle.url) as client:
        return run_clutter(client, BOXES, cfg, out, oracle)


def test_oracle_clears_a_tiny_pile_and_each_line_says_what_left_the_table(tmp_path):
    lines = oracle_round(tmp_path)
    logged = [json.loads(x) for x in (tmp_path / "rounds.jsonl").read_text().splitlines()]
    assert logged == lines and [x["attempt"] for x in lines] == list(range(len(lines)))
    placed = lines[0]["placed"]
    assert placed == 2 and all(x["placed"] == placed for x in lines)
    for before, after in zip(lines, lines[1:], strict=False):  # the table shrinks by what each grasp took
        gone = set(before["removed"]) | set(before["lost"])
        assert set(after["on_table"]) == set(before["on_table"]) - gone
    assert all(x["stop"] is None for x in lines[:-1]) and lines[-1]["stop"] == "empty"
    for x in lines:
        assert x["outcome"] == ("success" if x["success"] else "failure") and x["executed"]
        assert x["removed"] == (x["lifted"] if x["success"] else [])
        assert x["grasp"]["valid"] and x["target"] in x["on_table"] and x["model"]["name"] == "oracle"
    assert sum(len(x["removed"]) for x in lines) == 2
    assert tally_round(lines).removed == 2


def test_a_planner_aiming_at_bare_table_fails_twice_and_its_failures_are_saved(tmp_path):
    def beside_the_objects(request):
        body = grasp_response(OracleGrasp((0.5, 0.2, 0.005), 0.0, 0.04), json.loads(request.content))  # base frame
        body["timing_ms"] = {"decode": 0, "preprocess": 0, "inference": 0, "postprocess": 0, "total": 1.0}
        return httpx.Response(200, json=body)

    cfg = ClutterConfig(scene="packed", objects_per_round=2, rounds=1, trial=TrialConfig(robot="floating", seed=1))
    with GraspClient("http://planner", transport=httpx.MockTransport(beside_the_objects), wire="json") as client:
        lines = run_clutter(client, BOXES, cfg, tmp_path)
    assert [x["outcome"] for x in lines] == ["failure", "failure"]
    assert [x["stop"] for x in lines] == [None, "consecutive_failures"]
    assert all(x["cause"] == "missed_centre" and not x["centre_on_object"] for x in lines)
    assert all((tmp_path / x["image"]).stat().st_size > 0 for x in lines)
    summary = summarise(lines)
    assert summary["success_rate"] == 0.0 and summary["percent_cleared"] == 0.0
    assert summary["failures"]["missed_centre"] == 2 and sum(summary["failures"].values()) == 2


@pytest.mark.parametrize(("avoid_m", "ranks"), [(0.02, [0, 1]), (0.0, [0, 0])])
def test_after_a_failure_the_round_tries_the_next_grasp_elsewhere(tmp_path, avoid_m, ranks):
    def two_spots_of_bare_table(request):
        sent = json.loads(request.content)
        spots = [grasp_response(OracleGrasp((0.5, y, 0.005), 0.0, 0.04), sent) for y in (0.2, -0.2)]
        body = {**spots[0], "grasps": [spot["grasps"][0] for spot in spots]}
        body["timing_ms"] = {"decode": 0, "preprocess": 0, "inference": 0, "postprocess": 0, "total": 1.0}
        return httpx.Response(200, json=body)

    cfg = ClutterConfig(scene="packed", objects_per_round=2, rounds=1, avoid_failed_m=avoid_m,
                        trial=TrialConfig(robot="floating", seed=1))
    with GraspClient("http://planner", transport=httpx.MockTransport(two_spots_of_bare_table), wire="json") as client:
        lines = run_clutter(client, BOXES, cfg, tmp_path)
    assert [x["outcome"] for x in lines] == ["failure", "failure"]
    assert [x["grasp_rank"] for x in lines] == ranks  # the same frame ranks the failed spot first again


def test_a_round_whose_grasps_are_all_invalid_ends_at_once_and_keeps_an_image_of_them(tmp_path):
    def below_the_table(request):
        body = grasp_response(OracleGrasp((0.5, 0.0, -0.01), 0.0, 0.04), json.loads(request.content))
        body["timing_ms"] = {"decode": 0, "preprocess": 0, "inference": 0, "postprocess": 0, "total": 1.0}
        return httpx.Response(200, json=body)

    cfg = ClutterConfig(scene="packed", objects_per_round=2, rounds=1, trial=TrialConfig(robot="floating", seed=1))
    with GraspClient("http://planner", transport=httpx.MockTransport(below_the_table), wire="json") as client:
        [only] = run_clutter(client, BOXES, cfg, tmp_path)
    assert only["outcome"] == "refused" and only["stop"] == "no_grasp" and only["cause"] == "refused"
    assert only["rejected"] == ["below_table"] * 3 and only["predictions"] == 3  # re-predicted as the trials do
    assert (tmp_path / only["image"]).stat().st_size > 0
    summary = summarise([only])
    assert summary["attempts"] == 0 and summary["success_rate"] is None and summary["refusals"] == 1
    assert summary["percent_cleared"] == 0.0


def test_the_command_resumes_and_writes_summary_and_plot(tmp_path):
    folder = tmp_path / "blocks"
    folder.mkdir()
    corners = [(x, y, z) for x in (-0.02, 0.02) for y in (-0.025, 0.025) for z in (-0.02, 0.02)]
    (folder / "block.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in corners) + "f 1 2 3\n")
    out = tmp_path / "out"
    argv = ["clutter", "--oracle", "--objects", str(folder), "--scene", "packed", "--objects-per-round", "2",
            "--rounds", "1", "--robot", "floating", "--seed", "3", "--out", str(out)]
    assert main(argv) == 0
    first = (out / "rounds.jsonl").read_text()
    assert main(argv) == 0  # everything asked for is there: nothing runs again
    assert (out / "rounds.jsonl").read_text() == first
    more = argv.copy()
    more[more.index("--rounds") + 1] = "2"
    assert main(more) == 0  # one more round: only it runs
    lines = [json.loads(x) for x in (out / "rounds.jsonl").read_text().splitlines()]
    assert (out / "rounds.jsonl").read_text().startswith(first) and {x["index"] for x in lines} == {0, 1}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["rounds"] == 2 and summary["placed"] == sum({x["round"]: x["placed"] for x in lines}.values())
    assert summary["attempts"] == sum(x["executed"] for x in lines)
    assert summary["config"]["objects"] == str(folder) and summary["config"]["resize_m"] is None
    assert summary["per_height"][0]["height_m"] == 0.55
    assert (out / "clutter.png").stat().st_size > 0
