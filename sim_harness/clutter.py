"""Clutter removal: VGN's benchmark, grasping objects off a cluttered table until it is empty, over HTTP.

One round: build a `pile` (dropped into a box that is lifted away) or a `packed` scene (upright, side by side) of
`--objects-per-round` objects (`clutter_scene.py`), then repeat: capture a frame from the camera above the table
centre, ask the planner for a top-down grasp, execute it with the robot and remove whatever it lifted. The
capture-predict loop, the robot's execution and the success rule are the trials' (`trials.TrialRunner`): the best
of the top grasps that is valid and reachable, re-predicted on fresh frames at most `--max-predictions` times,
success = the gripper is not completely closed at home, here also with an object lifted. A round ends when the
table is empty, when no valid grasp comes back, or after two failed grasps in a row (VGN's rule). Unlike VGN's
planner, which has no memory, the round remembers where its grasps failed and takes a grasp centred within
`--avoid-failed` of one only when no other is executable (a failed grasp mostly leaves the scene as it was, and
the same frame gives the same grasp again); `--avoid-failed 0` plans as VGN does.

Rates are fractions in [0, 1] with Wilson 95 % intervals: `success_rate` = successful grasps / executed grasps
(a round's refusal is not a grasp: it ends the round and is counted apart), `percent_cleared` = objects removed by
successful grasps / objects placed (an object pushed off the workspace or carried away by a failed grasp is lost:
removed from the table but not cleared). Each failure has the trials' causes (`report.failure_cause`), read
against the object under the grasp centre (or, with none there, the nearest one).

Every round's scene is seeded by (seed, round) alone, so all heights meet the same scenes; the depth noise by
(seed, round, height). A round's lines are written to rounds.jsonl together once it ends, so an interrupted run
resumes at the first round not in the file. Output: rounds.jsonl (one line per grasp attempt or refusal),
summary.json, clutter.png, and failures/ (the frame the planner saw, RGB and depth, with the executed grasp drawn,
for each failed grasp; with the grasps it was refused on, for each refusal).
"""
from __future__ import annotations

import argparse
import json
import math
import time
from collections import Counter, defaultdict
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from client import Grasp, GraspClient
from client.overlay import draw_grasps, save_png
from sim_harness.camera import Frame, look_at_pose, render
from sim_harness.catalogue import ObjectSpec, object_set
from sim_harness.clutter_scene import SCENE_KINDS, ClutterSceneConfig, build_clutter, settle_in_workspace
from sim_harness.objects import LoadedObject
from sim_harness.oracle import OracleService
from sim_harness.planner import add_planner_arguments, open_planner, planner_name
from sim_harness.report import FAILURE_CAUSES, failure_cause, wilson_interval
from sim_harness.robot import ROBOT_KINDS, Robot, make_robot
from sim_harness.trials import (
    MODES,
    TrialConfig,
    TrialRunner,
    add_object_arguments,
    centre_on_object,
    read_records,
    table_z_in_base,
)

STOPS = ("empty", "no_grasp", "consecutive_failures")


@dataclass(frozen=True)
class ClutterConfig:
    scene: str = "pile"
    objects_per_round: int = 5
    rounds: int = 10
    heights_m: tuple[float, ...] = (0.55,)
    max_consecutive_failures: int = 2  # VGN's rule: two failed grasps in a row end the round
    lifted_m: float = 0.05  # an object this much higher after the grasp than before it was lifted
    avoid_failed_m: float = 0.02  # later grasps centred this near a failed one are taken only if nothing else is
    trial: TrialConfig = TrialConfig()  # mode, robot, seed, top-k, re-predictions, motion: as the trials
    layout: ClutterSceneConfig = ClutterSceneConfig()


def round_key(cfg: ClutterConfig, height_m: float, index: int) -> str:
    """Unique within an output folder for a mode, robot, layout and size, so different runs can share one."""
    t = cfg.trial
    return f"{t.mode}_{t.robot}_{cfg.scene}{cfg.objects_per_round}_h{round(height_m * 100):02d}_r{index:03d}"


@dataclass
class RoundTally:
    """The counting of one round, apart from physics: what was placed, removed, lost, and when the round stops."""

    placed: int
    max_consecutive_failures: int = 2
    attempts: int = 0
    successes: int = 0
    removed: int = 0  # objects lifted off the table by successful grasps
    lost: int = 0  # objects that left the table otherwise (pushed out, fell off, carried away by a failed grasp)
    consecutive_failures: int = 0
    stop: str | None = None

    @property
    def remaining(self) -> int:
        return self.placed - self.removed - self.lost

    def grasped(self, success: bool, removed: int, lost: int) -> str | None:
        """Counts one executed grasp that removed `removed` objects (what a successful grasp lifted) while `lost`
        others left the table; returns why the round stops now, or None."""
        if self.stop is not None:
            raise ValueError(f"the round has already stopped ({self.stop})")
        if success != (removed > 0):
            raise ValueError("a successful grasp removes what it lifted (at least one object); a failed one none")
        if removed + lost > self.remaining:
            raise ValueError(f"{removed + lost} objects left the table but only {self.remaining} were on it")
        self.attempts += 1
        self.successes += bool(success)
        self.removed += removed
        self.lost += lost
        self.consecutive_failures = 0 if success else self.consecutive_failures + 1
        if self.remaining == 0:
            self.stop = "empty"
        elif self.consecutive_failures >= self.max_consecutive_failures:
            self.stop = "consecutive_failures"
        return self.stop

    def refused(self) -> str:
        """No valid, reachable grasp came back: the round stops (not counted as a grasp)."""
        if self.stop is not None:
            raise ValueError(f"the round has already stopped ({self.stop})")
        self.stop = "no_grasp"
        return self.stop


def tally_round(lines: list[dict[str, Any]], max_consecutive_failures: int = 2) -> RoundTally:
    """A round's tally rebuilt from its rounds.jsonl lines (in order), checking that they tell a whole round."""
    tally = RoundTally(lines[0]["placed"], max_consecutive_failures)
    for line in lines:
        if line["executed"]:
            tally.grasped(line["success"], len(line["removed"]), len(line["lost"]))
        else:
            tally.refused()
        if tally.stop != line["stop"]:
            raise ValueError(f"{line['round']} attempt {line['attempt']}: the log says stop={line['stop']!r}, "
                             f"the counting says {tally.stop!r}")
    if tally.stop is None:
        raise ValueError(f"{lines[0]['round']}: the round's lines end before it stopped")
    return tally


def _fraction_interval(successes: int, trials: int) -> list[float] | None:
    interval = wilson_interval(successes, trials)
    return None if interval is None else [interval[0] / 100.0, interval[1] / 100.0]


def _median(values: list[float | None]) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.median(v)) if v else None


def _group(rounds: dict[str, list[dict[str, Any]]], max_consecutive_failures: int) -> dict[str, Any]:
    tallies = [tally_round(lines, max_consecutive_failures) for lines in rounds.values()]
    lines = [line for ls in rounds.values() for line in ls]
    attempts, successes = sum(t.attempts for t in tallies), sum(t.successes for t in tallies)
    placed, removed = sum(t.placed for t in tallies), sum(t.removed for t in tallies)
    causes = Counter(line["cause"] for line in lines if line["cause"] is not None)
    stops = Counter(t.stop for t in tallies)
    executed = [line for line in lines if line["executed"]]
    return {
        "rounds": len(tallies), "placed": placed,
        "placed_per_round": [min(t.placed for t in tallies), max(t.placed for t in tallies)] if tallies else None,
        "removed": removed, "lost": sum(t.lost for t in tallies),
        "attempts": attempts, "successes": successes, "refusals": stops["no_grasp"],
        "success_rate": successes / attempts if attempts else None,
        "success_ci95": _fraction_interval(successes, attempts),
        "percent_cleared": removed / placed if placed else None,
        "cleared_ci95": _fraction_interval(removed, placed),
        "rounds_cleared": sum(t.removed == t.placed for t in tallies),
        "stops": {s: stops[s] for s in STOPS},
        "failures": {c: causes[c] for c in FAILURE_CAUSES},
        "multi_object_lifts": sum(len(line["lifted"]) > 1 for line in executed),
        "lifted_other_than_target": sum(line["success"] and line["target"] not in line["lifted"] for line in executed),
        "planning_ms_median": _median([line["planning_ms"] for line in lines]),
        "seconds_per_attempt": float(np.mean([line["seconds"] for line in lines])) if lines else None,
    }


def summarise(lines: list[dict[str, Any]], config: dict[str, Any] | None = None,
              max_consecutive_failures: int = 2) -> dict[str, Any]:
    """Overall and per-height figures from rounds.jsonl lines alone (every line of a round, in order)."""
    rounds: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for line in lines:
        rounds[line["round"]].append(line)
    by_height: dict[float, dict[str, list[dict[str, Any]]]] = defaultdict(dict)
    for key, ls in rounds.items():
        by_height[round(ls[0]["height_m"], 3)][key] = sorted(ls, key=lambda x: x["attempt"])
    ordered = {k: v for h in by_height.values() for k, v in h.items()}
    return {**_group(ordered, max_consecutive_failures),
            "per_height": [{"height_m": h, **_group(rs, max_consecutive_failures)}
                           for h, rs in sorted(by_height.items())],
            "config": config or {},
            "rules": {"success_rate": "successful grasps / executed grasps (fraction; refusals end a round and "
                                      "are counted apart)",
                      "percent_cleared": "objects removed by successful grasps / objects placed (fraction)",
                      "success": "gripper not completely closed at home (paper) with an object lifted",
                      "round_ends": "table empty, no valid grasp returned, or "
                                    f"{max_consecutive_failures} failed grasps in a row",
                      "intervals": "Wilson 95 %"}}


def plot(summary: dict[str, Any], path: Path) -> None:
    """Per height: success rate and share cleared with their intervals; beside it, the failures by cause."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["per_height"]
    fig, (bars, causes) = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    x = np.arange(len(rows))
    for k, (label, key, ci, colour) in enumerate([("grasp success", "success_rate", "success_ci95", "tab:blue"),
                                                  ("cleared", "percent_cleared", "cleared_ci95", "tab:green")]):
        values = np.array([np.nan if r[key] is None else 100 * r[key] for r in rows])
        low = [0.0 if r[ci] is None else v - 100 * r[ci][0] for r, v in zip(rows, values, strict=True)]
        high = [0.0 if r[ci] is None else 100 * r[ci][1] - v for r, v in zip(rows, values, strict=True)]
        bars.bar(x + (k - 0.5) * 0.38, values, 0.38, yerr=[low, high], capsize=4, label=label, color=colour)
        for xi, r in zip(x, rows, strict=True):
            counts = f"{r['successes']}/{r['attempts']}" if key == "success_rate" else f"{r['removed']}/{r['placed']}"
            bars.text(xi + (k - 0.5) * 0.38, 3, counts, ha="center", fontsize=8, color="white")
    config = summary.get("config", {})
    bars.set_xticks(x, [f"{r['height_m'] * 100:.0f} cm\n{r['rounds']} rounds" for r in rows])
    bars.set(ylim=(0, 110), ylabel="% (95 % interval)",
             title=f"clutter removal: {config.get('scene', '')} of {config.get('objects_per_round', '')}, "
                   f"{config.get('mode', '')} / {config.get('robot', '')}")
    bars.legend(loc="lower right", fontsize=8)
    failures = {c: n for c, n in summary["failures"].items() if n}
    names = list(failures) or ["none"]
    causes.barh(names, [failures.get(n, 0) for n in names], height=0.5, color="tab:red")
    causes.set(title=f"failures by cause ({summary['attempts'] - summary['successes']} failed, "
                     f"{summary['refusals']} refusals)", xlabel="count")
    causes.invert_yaxis()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def relief_rgb(depth_m: np.ndarray, table_depth_m: float, least_span_m: float = 0.02) -> np.ndarray:
    """Depth as height above the table over the colour map: the table dark blue, the highest point seen red."""
    height = np.clip(table_depth_m - np.nan_to_num(depth_m, nan=table_depth_m), 0.0, None)
    scaled = height / max(float(height.max()), least_span_m)
    return cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_JET)[:, :, ::-1].copy()


def failure_image(frame: Frame, grasps: list[Grasp], height_m: float, caption: str, zoom_px: int = 100) -> np.ndarray:
    """The frame the planner saw with grasps drawn (green valid, red not): the whole RGB frame, then RGB and depth
    (rendered, before the sensor noise; as height above the table) zoomed on the first grasp, under a caption."""
    rgb, relief = draw_grasps(frame.rgb, grasps), draw_grasps(relief_rgb(frame.depth_m, height_m), grasps)
    rows, cols = frame.depth_m.shape
    u = int(np.clip(round(grasps[0].pixel.u), zoom_px, cols - zoom_px))
    v = int(np.clip(round(grasps[0].pixel.v), zoom_px, rows - zoom_px))
    zoomed = [cv2.resize(np.ascontiguousarray(image[v - zoom_px:v + zoom_px, u - zoom_px:u + zoom_px]), (rows, rows),
                         interpolation=cv2.INTER_NEAREST) for image in (rgb, relief)]
    image = np.hstack([rgb, *zoomed])
    band = np.zeros((28, image.shape[1], 3), np.uint8)
    cv2.putText(band, caption, (8, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return np.vstack([band, image])


@dataclass
class _Table:
    """The objects still on the table in one round."""

    objects: list[LoadedObject]
    by_body: dict[int, LoadedObject] = field(init=False)

    def __post_init__(self) -> None:
        self.by_body = {o.body: o for o in self.objects}

    def take(self, bodies: list[int]) -> list[str]:
        taken = [self.by_body.pop(b) for b in bodies]
        self.objects = [o for o in self.objects if o.body in self.by_body]
        return [o.spec.object_id for o in taken]


class ClutterRunner:
    """Runs clutter-removal rounds in the simulator of a `TrialRunner` (its camera, planner call and execution)."""

    def __init__(self, client: GraspClient, specs: list[ObjectSpec], cfg: ClutterConfig,
                 oracle: OracleService | None = None, failure_dir: Path | None = None, gui: bool = False):
        self.cfg = cfg
        self.trials = TrialRunner(client, specs, cfg.trial, oracle, gui=gui)
        self.specs = specs
        self.failure_dir = failure_dir

    def close(self) -> None:
        self.trials.close()

    def _target(self, frame: Frame, g: Grasp, robot: Robot, table: _Table) -> LoadedObject:
        """The object under the grasp centre in the frame the planner saw, else the one nearest to it."""
        rows, cols = frame.segmentation.shape
        col, row = int(round(g.pixel.u)), int(round(g.pixel.v))
        if 0 <= row < rows and 0 <= col < cols and int(frame.segmentation[row, col]) in table.by_body:
            return table.by_body[int(frame.segmentation[row, col])]
        centre = (robot.base.matrix() @ np.array([g.robot.x, g.robot.y, g.robot.z, 1.0]))[:2]
        physics = self.trials.physics
        return min(table.objects, key=lambda o: float(np.linalg.norm(physics.pose(o.body).position[:2] - centre)))

    def run_round(self, height_m: float, index: int) -> list[dict[str, Any]]:
        """One round at one height; returns its lines (the last one carries why it stopped)."""
        cfg, trials = self.cfg, self.trials
        physics = trials.physics
        scene = build_clutter(physics, trials.loader, self.specs, cfg.scene, cfg.objects_per_round,
                              np.random.default_rng([cfg.trial.seed, index]), trials.textures, cfg.layout)
        rng = np.random.default_rng([cfg.trial.seed, index, round(height_m * 1000)])
        robot = make_robot(cfg.trial.robot, physics)
        table_z = table_z_in_base(robot)
        T_world_camera = look_at_pose(np.zeros(3), height_m)
        table = _Table(list(scene.objects))
        tally = RoundTally(len(table.objects), cfg.max_consecutive_failures)
        key = round_key(cfg, height_m, index)
        lines: list[dict[str, Any]] = []
        failed: list[Grasp] = []
        while tally.stop is None:
            started = time.perf_counter()
            on_table = [o.spec.object_id for o in table.objects]
            topmost = max(table.objects, key=lambda o: float(physics.aabb(o.body)[1][2]))  # the oracle's pick
            result, accepted, rejected = trials.predict(robot, topmost.body, T_world_camera, table_z, rng,
                                                        avoid=failed, avoid_m=cfg.avoid_failed_m)
            line: dict[str, Any] = {
                "round": key, "index": index, "height_m": height_m, "attempt": len(lines), "scene": cfg.scene,
                "mode": cfg.trial.mode, "robot": cfg.trial.robot, "seed": [cfg.trial.seed, index],
                "placed": tally.placed, "on_table": on_table, "model": asdict(result.model),
                "predictions": len(rejected) + (accepted is not None), "rejected": rejected,
                "planning_ms": result.timing.total_ms if math.isfinite(result.timing.total_ms) else None,
                "round_trip_ms": result.timing.round_trip_ms,
                "grasp": None, "grasp_rank": None, "quality": None, "executed": False, "success": False,
                "target": None, "lifted": [], "removed": [], "lost": [], "image": None,
            }
            if accepted is None:
                tally.refused()
                if result.grasps and self.failure_dir is not None:  # the world has not moved since that frame
                    frame = render(physics, T_world_camera, trials.camera)
                    name = f"{key}_a{len(lines):02d}_refused.png"
                    reasons = ", ".join(g.reason or ("unreachable" if g.valid else "invalid") for g in result.grasps)
                    save_png(str(self.failure_dir / name),
                             failure_image(frame, list(result.grasps), height_m,
                                           f"{key} attempt {len(lines)}: refused ({reasons})"))
                    line["image"] = f"{self.failure_dir.name}/{name}"
            else:
                line.update(self._attempt(robot, accepted, table_z, table))
                tally.grasped(line["success"], len(line["removed"]), len(line["lost"]))
                assert tally.remaining == len(table.objects), (tally, line)
                if not line["success"]:
                    failed.append(accepted[0])
                if not line["success"] and self.failure_dir is not None:
                    g, frame, _ = accepted
                    name = f"{key}_a{line['attempt']:02d}.png"
                    cause = failure_cause(line)
                    save_png(str(self.failure_dir / name),
                             failure_image(frame, [g], height_m, f"{key} attempt {line['attempt']}: {cause}; target "
                                           f"{line['target']}, quality {g.quality:.2f}, rank {line['grasp_rank']}, "
                                           f"width {g.robot.width_m * 100:.1f} cm"))
                    line["image"] = f"{self.failure_dir.name}/{name}"
            line["outcome"] = "success" if line["success"] else ("failure" if line["executed"] else "refused")
            line["cause"] = failure_cause(line)
            line["stop"] = tally.stop
            line["seconds"] = time.perf_counter() - started
            lines.append(line)
        return lines

    def _attempt(self, robot: Robot, accepted: tuple[Grasp, Frame, int], table_z: float,
                 table: _Table) -> dict[str, Any]:
        """Executes the accepted grasp as the trials do; takes what it lifted and what left the table off it."""
        physics, cfg = self.trials.physics, self.cfg
        g, frame, rank = accepted
        target = self._target(frame, g, robot, table)
        before = {o.body: physics.pose(o.body).position[2] for o in table.objects}
        outcome = self.trials.execute(robot, target.body, g, table_z, physics.pose(target.body),
                                      [o.body for o in table.objects if o.body != target.body])
        lifted = [b for b, z in before.items() if physics.pose(b).position[2] - z >= cfg.lifted_m]
        success = bool(outcome["success"] and lifted)
        lifted_ids = table.take(lifted)
        for body in lifted:
            physics.remove_body(body)
        robot.reset_home()
        _, out = settle_in_workspace(physics, table.objects, cfg.layout)
        lost_ids = table.take([o.body for o in out])
        return {**outcome, "success": success, "gripper_success": outcome["success"], "grasp": asdict(g),
                "grasp_rank": rank, "quality": g.quality, "target": target.spec.object_id,
                "centre_on_object": centre_on_object(frame.segmentation, g.pixel.u, g.pixel.v, target.body),
                "lifted": lifted_ids, "removed": lifted_ids if success else [],
                "lost": lost_ids + ([] if success else lifted_ids)}


def run_clutter(client: GraspClient, specs: list[ObjectSpec], cfg: ClutterConfig, out_dir: Path,
                oracle: OracleService | None = None, gui: bool = False) -> list[dict[str, Any]]:
    """Runs every (height, round) not yet in `out_dir/rounds.jsonl`; returns the lines of this config's rounds."""
    out_dir.mkdir(parents=True, exist_ok=True)
    failure_dir = out_dir / "failures"
    failure_dir.mkdir(exist_ok=True)
    log = out_dir / "rounds.jsonl"
    wanted = {round_key(cfg, h, i) for h in cfg.heights_m for i in range(cfg.rounds)}
    lines = [line for line in read_records(log) if line["round"] in wanted]
    done = {line["round"] for line in lines}
    todo = [(h, i) for h in cfg.heights_m for i in range(cfg.rounds) if round_key(cfg, h, i) not in done]
    runner = ClutterRunner(client, specs, cfg, oracle, failure_dir, gui)
    try:
        desc = f"clutter {cfg.scene} of {cfg.objects_per_round}"
        with log.open("a") as f, tqdm(todo, desc=desc, unit="round") as bar:
            for height, index in bar:
                written = "".join(json.dumps(line, allow_nan=False) + "\n" for line in runner.run_round(height, index))
                f.write(written)  # a round's lines at once: a round in the file is a whole round
                f.flush()
                lines += [json.loads(x) for x in written.splitlines()]
                grasps = [x for x in lines if x["executed"]]
                rounds = {x["round"]: x["placed"] for x in lines}
                bar.set_postfix(success=f"{sum(x['success'] for x in grasps)}/{len(grasps)}",
                                cleared=f"{sum(len(x['removed']) for x in lines)}/{sum(rounds.values())}")
    finally:
        runner.close()
    return lines


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of `python -m sim_harness clutter`."""
    add_planner_arguments(parser, "plan on the topmost object's true shape (no model): checks the benchmark itself")
    add_object_arguments(parser)
    parser.add_argument("--scene", choices=SCENE_KINDS, default="pile",
                        help="pile: dropped into a box that is lifted away; packed: upright, side by side")
    parser.add_argument("--objects-per-round", type=int, default=5, help="objects placed per round (default 5)")
    parser.add_argument("--rounds", type=int, default=10, help="rounds per height (default 10)")
    parser.add_argument("--heights", type=float, nargs="+", default=[0.55],
                        help="camera heights above the table in metres (default 0.55); every height meets the "
                             "same scenes")
    parser.add_argument("--mode", choices=MODES, default="rgbd", help="model input the service should use")
    parser.add_argument("--robot", choices=ROBOT_KINDS, default="panda",
                        help="panda (Franka Panda, IK; default) or floating (parallel-jaw gripper alone, faster)")
    parser.add_argument("--seed", type=int, default=0, help="seed; a run is deterministic for a seed")
    parser.add_argument("--max-predictions", type=int, default=3,
                        help="frames to try per grasp while the grasp is invalid or unreachable (default 3)")
    parser.add_argument("--top-k", type=int, default=5,
                        help="grasps asked per frame; the best valid, reachable one is executed (default 5)")
    parser.add_argument("--avoid-failed", type=float, default=0.02, metavar="METRES",
                        help="after a failed grasp, pass over grasps centred within this distance of it while "
                             "another is executable (default 0.02; 0: plan without memory of failures, as VGN)")
    parser.add_argument("--out", type=Path, required=True,
                        help="output folder: rounds.jsonl, summary.json, clutter.png, failures/; re-running resumes")
    parser.add_argument("--wire", choices=("multipart", "json"), default="multipart", help="request encoding")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per request (default 60)")
    parser.add_argument("--gui", action="store_true", help="open the PyBullet window")


def run(args: argparse.Namespace) -> int:
    """Runs `python -m sim_harness clutter`; prints the overall figures at the end."""
    trial = TrialConfig(heights_m=tuple(args.heights), mode=args.mode, robot=args.robot, seed=args.seed,
                        max_predictions=args.max_predictions, top_k=args.top_k)
    cfg = ClutterConfig(scene=args.scene, objects_per_round=args.objects_per_round, rounds=args.rounds,
                        heights_m=tuple(args.heights), avoid_failed_m=args.avoid_failed, trial=trial)
    specs = object_set(args.objects, args.resize)
    args.out.mkdir(parents=True, exist_ok=True)
    with ExitStack() as stack:
        url, oracle = open_planner(args, stack)
        client = stack.enter_context(GraspClient(url, timeout=args.timeout, wire=args.wire))
        lines = run_clutter(client, specs, cfg, args.out, oracle, args.gui)
    config = {"scene": cfg.scene, "objects_per_round": cfg.objects_per_round, "rounds": cfg.rounds,
              "heights_m": list(cfg.heights_m), "mode": trial.mode, "robot": trial.robot, "seed": trial.seed,
              "top_k": trial.top_k, "max_predictions": trial.max_predictions,
              "max_consecutive_failures": cfg.max_consecutive_failures, "lifted_m": cfg.lifted_m,
              "avoid_failed_m": cfg.avoid_failed_m,
              "layout": asdict(cfg.layout), "objects": args.objects,
              "resize_m": args.resize, "planner": planner_name(args)}
    summary = summarise(lines, config, cfg.max_consecutive_failures)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    plot(summary, args.out / "clutter.png")
    interval = summary["success_ci95"] or [math.nan, math.nan]
    cleared = summary["cleared_ci95"] or [math.nan, math.nan]
    print(f"clutter {cfg.scene} of {cfg.objects_per_round}, {summary['rounds']} rounds: "
          f"success {summary['successes']}/{summary['attempts']} = {summary['success_rate'] or 0:.3f} "
          f"[{interval[0]:.3f}, {interval[1]:.3f}], cleared {summary['removed']}/{summary['placed']} = "
          f"{summary['percent_cleared'] or 0:.3f} [{cleared[0]:.3f}, {cleared[1]:.3f}]; "
          f"failures { {c: n for c, n in summary['failures'].items() if n} }; stops {summary['stops']}")
    return 0
