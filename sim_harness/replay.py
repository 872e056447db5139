"""Replay: execute the grasps of a recorded trial run again with another robot, to tell what lost them.

Each recorded trial's scene is rebuilt from its seed and scene (same object, layout, resting pose and look) and the
grasp the planner chose then is executed again, without asking the planner, by `--robot`. With the labeller's
floating gripper (`--robot floating`) this separates the two causes a Panda failure can have: a grasp the floating
gripper holds was lost by the hand (finger shape, control), one it drops too was a poor grasp. Writes
OUT/replay.json: per trial both outcomes, and the counts of trials held by both, by the original robot only, by the
replay only, and by neither.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from client.result import parse_grasp
from sim_harness.catalogue import ObjectSpec, object_set
from sim_harness.report import scene_of
from sim_harness.robot import ROBOT_KINDS, make_robot
from sim_harness.trial_scenes import draw_trial_scene
from sim_harness.trials import TrialConfig, TrialRunner, read_records, table_z_in_base


def replay_trials(records: list[dict[str, Any]], specs: list[ObjectSpec], cfg: TrialConfig,
                  robot_kind: str) -> list[dict[str, Any]]:
    """Re-executes every executed trial of `records` (one run's: its seed and config) with `robot_kind`."""
    seeds = {r["seed"][0] for r in records}
    if len(seeds) > 1:
        raise ValueError(f"records of several runs (seeds {sorted(seeds)}): replay one run at a time")
    runner = TrialRunner(None, specs, replace(cfg, seed=seeds.pop()) if seeds else cfg)
    out = []
    try:
        for record in tqdm([r for r in records if r["executed"]], desc=f"replay with {robot_kind}", unit="trial"):
            where = draw_trial_scene(scene_of(record), record["seed"])
            spec, obj = runner.scene(record["index"], np.random.default_rng(record["seed"]), where.layout)
            if spec.object_id != record["object"]:
                raise ValueError(f"{record['trial']}: the object set gives {spec.object_id}, the run had "
                                 f"{record['object']}; pass the run's --objects")
            robot = make_robot(robot_kind, runner.physics)
            start = runner.physics.pose(obj.body)
            table_z = table_z_in_base(robot, where.layout.support_z_m)
            again = runner.execute(robot, obj.body, parse_grasp(record["grasp"]), table_z, start)
            out.append({"trial": record["trial"], "object": record["object"], "height_m": record["height_m"],
                        "robot": record["robot"], "success": record["success"], "replay_robot": robot_kind,
                        "replay_success": again["success"], "replay_opening_m": again["opening_m"],
                        "replay_lift_m": again["lift_m"]})
    finally:
        runner.close()
    return out


def tally(replays: list[dict[str, Any]]) -> dict[str, int]:
    """Trials held by both robots, by the original only, by the replay only, by neither."""
    names = {(True, True): "both", (True, False): "original_only", (False, True): "replay_only",
             (False, False): "neither"}
    counts = Counter(names[(r["success"], r["replay_success"])] for r in replays)
    return {name: counts.get(name, 0) for name in names.values()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", type=Path, required=True,
                        help="a trials output folder (its trials.jsonl and summary.json)")
    parser.add_argument("--robot", choices=ROBOT_KINDS, default="floating",
                        help="robot that executes the recorded grasps again (default floating: the labeller's)")
    parser.add_argument("--mode", help="replay only the trials of this mode (default: all in the folder)")
    parser.add_argument("--objects", help="object set of the run (default: the one its summary.json names)")
    parser.add_argument("--out", type=Path, help="output folder (default: the run folder)")


def run(args: argparse.Namespace) -> int:
    config = json.loads((args.run / "summary.json").read_text()).get("config", {})
    known = TrialConfig.__dataclass_fields__
    cfg = TrialConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in config.items() if k in known})
    records = [r for r in read_records(args.run / "trials.jsonl") if args.mode in (None, r["mode"])]
    replays = replay_trials(records, object_set(args.objects or config.get("objects", "test")), cfg, args.robot)
    counts = tally(replays)
    out = args.out or args.run
    out.mkdir(parents=True, exist_ok=True)
    (out / "replay.json").write_text(json.dumps({"run": str(args.run), "robot": args.robot, "mode": args.mode,
                                                 "counts": counts, "trials": replays}, indent=1))
    print(f"{len(replays)} grasps re-executed with {args.robot}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0
