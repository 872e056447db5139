"""Closed-loop grasp trials: the paper's Algorithm 1 in simulation, with the planner reached only over HTTP.

One trial: drop and settle one object on the table, capture a noisy RGB-D frame from a camera looking down from the
given height, POST it to /grasp through `client/` with the intrinsics and `T_base_camera`, re-predict (fresh frame)
while the grasp is invalid or out of the robot's reach (at most `max_predictions` frames), then move above,
descend, close, lift and return home. `--scene` sets the trial beside a table's edge, in a bin or under a tilted
camera instead (`trial_scenes.py`); the request then carries that scene's support height as `table_z` and its
workspace. The robot always grasps top-down, as Algorithm 1: a grasp whose approach (the camera's optical axis) is
not vertical is executed top-down at its position and yaw. Success by the paper's rule: the gripper is not
completely closed at home. Strict success: the object is lifted at least 10 cm and touches both fingers. Robust:
success with quality > 0.5. Planning time: the server's `timing_ms.total` and the client's round trip.

Every trial's generator is seeded from (seed, height, index) alone, so a run is deterministic for a seed, runs of
different modes (and scenes) meet the same objects, and an interrupted run resumes where it stopped. Grasps are
executed as the dataset's labeller tested them (same depth into the object, same table clearance). Output:
trials.jsonl (one line per trial, enough to replay it), summary.json, table_i.md (Table I beside the paper's) and
table_i.png, written by `report.py`. Each record also carries what a failure's cause is read from: whether the
grasp centre lay on the object in the frame the planner saw (its segmentation), how far the object was pushed while
the gripper descended, before it closed, whether the pads touched it right after closing, and how far it moved
while they closed.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from client import Grasp, GraspClient, GraspResult
from client.overlay import draw_grasps, save_png
from service.chord import MIN_CHORD_RELIEF_M
from service.gripper import PANDA
from sim_harness.camera import CameraConfig, render
from sim_harness.catalogue import ObjectSpec, object_set
from sim_harness.noise import add_depth_noise
from sim_harness.objects import ObjectLoader, TextureBank
from sim_harness.oracle import OracleService, oracle_grasp
from sim_harness.physics import Physics, PhysicsConfig, Pose
from sim_harness.planner import add_planner_arguments, open_planner, planner_name
from sim_harness.report import record_in_manifests, write_report
from sim_harness.robot import ROBOT_KINDS, Robot, Workspace, make_robot
from sim_harness.scene import PLAIN_TABLE, Layout, build_scene
from sim_harness.trial_scenes import SCENES, draw_trial_scene

MODES = ("depth", "grey_depth", "rgbd")
PAPER_HEIGHTS_M = (0.35, 0.45, 0.55)


@dataclass(frozen=True)
class TrialConfig:
    heights_m: tuple[float, ...] = PAPER_HEIGHTS_M
    trials_per_height: int = 10
    mode: str = "rgbd"
    robot: str = "floating"
    seed: int = 0
    scene: str = "table"  # one of trial_scenes.SCENES
    max_predictions: int = 3  # Algorithm 1's re-prediction, at most this many frames per trial
    top_k: int = 5  # per frame, the best of this many grasps that is valid and reachable is executed (paper: 1)
    grasp_depth_m: float = PANDA.jaw_reach_m  # fingertips this far beyond the surface ...
    tip_clearance_m: float = MIN_CHORD_RELIEF_M  # ... but no closer to the table (as the labeller)
    pregrasp_m: float = 0.10
    # the clearance, added once: open to width_m + this; wider than the gripper minus this is too wide
    opening_margin_m: float = PANDA.opening_margin_m
    lift_m: float = 0.10  # raised this far after closing, then carried home
    approach_s: float = 1.0  # seconds per stage: to the pre-grasp pose,
    descend_s: float = 0.6  # down to the grasp,
    close_s: float = 0.5  # closing,
    lift_s: float = 0.6  # lifting,
    home_s: float = 0.8  # to the home pose,
    hold_s: float = 0.5  # and held there before the opening is read
    closed_opening_m: float = 0.003  # the paper's "completely closed"
    strict_lift_m: float = 0.10
    robust_quality: float = 0.5


def trial_key(mode: str, robot: str, height_m: float, index: int, scene: str = "table") -> str:
    """Unique within an output folder, so runs of every mode, robot and scene can share one (and one Table I);
    the table's keys are those runs had before there were other scenes, so its old runs resume."""
    where = "" if scene == "table" else f"{scene}_"
    return f"{mode}_{robot}_{where}h{round(height_m * 100):02d}_{index:03d}"


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _pose_dict(pose: Pose) -> dict[str, list[float]]:
    return {"position": list(pose.position), "orientation": list(pose.orientation)}


def table_z_in_base(robot: Robot, support_z_m: float = 0.0) -> float:
    """Height of the support (the table top, world z = 0, or a bin's floor at `support_z_m`) in the base frame."""
    return float((np.linalg.inv(robot.base.matrix()) @ np.array([0.0, 0.0, support_z_m, 1.0]))[2])


DOWN = np.array([0.0, 0.0, -1.0])
VERTICAL_TOLERANCE = 1e-6  # an approach this close to DOWN is executed as it came


def top_down(g: Grasp) -> tuple[np.ndarray, tuple[float, ...]]:
    """(approach, quaternion) the robot executes `g` with: top-down, closing along the returned yaw.

    A camera looking straight down returns the vertical already, and it is used as returned; a tilted camera's
    grasp comes with its optical axis as the approach, and is turned to the vertical about its centre.
    """
    approach = np.asarray(g.robot.approach, float)
    if np.linalg.norm(approach - DOWN) <= VERTICAL_TOLERANCE:
        return approach, tuple(g.robot.quaternion)
    closing = np.array([math.cos(g.robot.yaw), math.sin(g.robot.yaw), 0.0])
    turned = Rotation.from_matrix(np.column_stack([closing, np.cross(DOWN, closing), DOWN]))
    return DOWN, tuple(float(q) for q in turned.as_quat())


def grasp_tcp(g: Grasp, table_z: float, cfg: TrialConfig) -> tuple[Pose, Pose]:
    """(pre-grasp, grasp) TCP poses in the base frame for a service grasp: top-down into the object, above the
    support."""
    approach, quat = top_down(g)
    target = np.array([g.robot.x, g.robot.y, g.robot.z]) + cfg.grasp_depth_m * approach
    target[2] = max(target[2], table_z + cfg.tip_clearance_m)
    return Pose(tuple(target - cfg.pregrasp_m * approach), quat), Pose(tuple(target), quat)


def _slid_m(position: Sequence[float], before: Sequence[float]) -> float:
    """How far an object's position is from an earlier one across the table (the horizontal distance)."""
    return float(np.linalg.norm(np.subtract(position, before)[:2]))


def _near(g: Grasp, others: Sequence[Grasp], radius_m: float) -> bool:
    """Whether `g`'s centre lies nearer than `radius_m` to any of `others`' (base frame)."""
    centre = np.array([g.robot.x, g.robot.y, g.robot.z])
    return any(np.linalg.norm(centre - [o.robot.x, o.robot.y, o.robot.z]) < radius_m for o in others)


class TrialRunner:
    """Runs trials in one simulator, sending every frame to the planner at `client` (None to replay recorded
    grasps only, see `sim_harness.replay`)."""

    def __init__(self, client: GraspClient | None, specs: list[ObjectSpec], cfg: TrialConfig,
                 oracle: OracleService | None = None, snapshot_dir: Path | None = None, gui: bool = False):
        self.client = client
        self.specs = specs
        self.cfg = cfg
        self.oracle = oracle
        self.snapshot_dir = snapshot_dir
        self.physics = Physics(PhysicsConfig(gui=gui))
        self.loader = ObjectLoader()
        self.textures = TextureBank(seed=cfg.seed)
        self.camera = CameraConfig()
        self._order = np.random.default_rng(cfg.seed).permutation(len(specs))

    def close(self) -> None:
        self.physics.close()

    def predict(self, robot: Robot, body: int, T_world_camera: np.ndarray, table_z: float,
                rng: np.random.Generator, workspace: Workspace | None = None,
                avoid: Sequence[Grasp] = (), avoid_m: float = 0.0) -> tuple[GraspResult, Any, list[str]]:
        """Algorithm 1's capture-predict loop; returns the last result, the accepted grasp (or None), rejections.

        `body` is only read by the oracle planner, which plans on it from the simulator's ground truth. The request
        carries `workspace` (default: the robot's). A grasp centred within `avoid_m` of one in `avoid` (grasps that
        failed on this scene) is passed over for the next executable one, and taken only when a frame has no
        other: a robot does not drive its fingers again where they just slipped while something else can go."""
        workspace = workspace or robot.workspace
        T_base_camera = np.linalg.inv(robot.base.matrix()) @ T_world_camera
        rejected: list[str] = []
        for _ in range(self.cfg.max_predictions):
            frame = render(self.physics, T_world_camera, self.camera)
            depth = add_depth_noise(frame.depth_m, frame.rgb, frame.intrinsics, rng)
            if self.oracle is not None:
                self.oracle.set_grasp(oracle_grasp(self.physics, body, robot.base))
            result = self.client.predict(
                depth, asdict(frame.intrinsics), T_base_camera, None if self.cfg.mode == "depth" else frame.rgb,
                mode=self.cfg.mode, top_k=self.cfg.top_k, table_z=table_z, workspace=workspace.to_wire(),
                max_width_m=robot.max_opening_m - self.cfg.opening_margin_m)
            reasons = [self._rejection(g, robot, table_z) for g in result.grasps]
            executable = [rank for rank, reason in enumerate(reasons) if reason is None]
            elsewhere = [rank for rank in executable if not _near(result.grasps[rank], avoid, avoid_m)]
            if executable:
                rank = (elsewhere or executable)[0]
                return result, (result.grasps[rank], frame, rank), rejected
            rejected.append(reasons[0] if reasons else "no_grasp")
        return result, None, rejected

    def _rejection(self, g: Grasp, robot: Robot, table_z: float) -> str | None:
        """Why Algorithm 1 would not execute this grasp, or None."""
        if g.robot is None:
            return "no_grasp"
        if not g.valid:
            return g.reason or "invalid"
        if not all(robot.reachable(pose) for pose in grasp_tcp(g, table_z, self.cfg)):
            return "unreachable"
        return None

    def scene(self, index: int, rng: np.random.Generator, layout: Layout = PLAIN_TABLE) -> tuple[ObjectSpec, Any]:
        """The trial's object, dropped and settled in a fresh world laid out as `layout`: the same for the same
        index, rng state and layout."""
        spec = self.specs[self._order[index % len(self.specs)]]
        return spec, build_scene(self.physics, self.loader, [spec], rng, self.textures, layout=layout).objects[0]

    def run(self, height_m: float, index: int) -> dict[str, Any]:
        """One trial; returns its record (everything needed to replay and judge it)."""
        cfg, physics = self.cfg, self.physics
        started = time.perf_counter()
        seed = [cfg.seed, round(height_m * 1000), index]
        rng = np.random.default_rng(seed)
        where = draw_trial_scene(cfg.scene, seed)
        spec, obj = self.scene(index, rng, where.layout)
        robot = make_robot(cfg.robot, physics)
        start_pose = physics.pose(obj.body)
        table_z = table_z_in_base(robot, where.layout.support_z_m)
        T_world_camera = where.camera_pose(height_m)
        result, accepted, rejected = self.predict(robot, obj.body, T_world_camera, table_z, rng,
                                                  where.workspace(robot))
        record: dict[str, Any] = {
            "trial": trial_key(cfg.mode, cfg.robot, height_m, index, cfg.scene), "height_m": height_m,
            "index": index, "seed": seed, "mode": cfg.mode, "robot": cfg.robot,
            "scene": cfg.scene, "scene_layout": where.describe(), "object": spec.object_id,
            "appearance": asdict(obj.appearance), "object_pose": _pose_dict(start_pose),
            "T_base_camera": (np.linalg.inv(robot.base.matrix()) @ T_world_camera).tolist(),
            "predictions": len(rejected) + (accepted is not None), "rejected": rejected,
            "model": asdict(result.model),
            "planning_ms": _finite(result.timing.total_ms), "round_trip_ms": result.timing.round_trip_ms,
            "grasp": None, "grasp_rank": None,
            "executed": False, "opening_m": None, "lift_m": 0.0, "fingers_touching": [False, False],
            "success": False, "strict_success": False, "robust": False,
        }
        if accepted is not None:
            g, frame, rank = accepted
            record["grasp"], record["grasp_rank"] = asdict(g), rank
            record["centre_on_object"] = centre_on_object(frame.segmentation, g.pixel.u, g.pixel.v, obj.body)
            if self.snapshot_dir is not None:
                save_png(str(self.snapshot_dir / f"{record['trial']}.png"), draw_grasps(frame.rgb, [g]))
            record.update(self.execute(robot, obj.body, g, table_z, start_pose))
        record["seconds"] = time.perf_counter() - started
        return record

    def execute(self, robot: Robot, body: int, g: Grasp, table_z: float, start_pose: Pose,
                others: Sequence[int] = ()) -> dict[str, Any]:
        """Algorithm 1's open-loop grasp: approach, descend, close, lift, return home; its outcome fields.
        `others` are the objects beside `body` (clutter), on which a finger may come down too."""
        cfg = self.cfg
        pre, tcp = grasp_tcp(g, table_z, cfg)
        robot.reset_home(float(np.clip(g.robot.width_m + cfg.opening_margin_m, 0.0, robot.max_opening_m)))
        robot.move_to(pre, cfg.approach_s)
        moved = _slid_m(self.physics.pose(body).position, start_pose.position)
        robot.move_to(tcp, cfg.descend_s)
        before_close = self.physics.pose(body).position
        pushed = _slid_m(before_close, start_pose.position)
        on_top = robot.finger_on_top([body, *others])
        robot.close(cfg.close_s)
        gripped = any(robot.touching(body))
        moved_while_closing = _slid_m(self.physics.pose(body).position, before_close)
        robot.move_to(Pose((tcp.position[0], tcp.position[1], tcp.position[2] + cfg.lift_m), tcp.orientation),
                      cfg.lift_s)
        robot.move_to(robot.home, cfg.home_s)
        self.physics.step(self.physics.seconds_to_steps(cfg.hold_s))
        opening = robot.opening()
        lift = self.physics.pose(body).position[2] - start_pose.position[2]
        touching = list(robot.touching(body))
        success = opening > cfg.closed_opening_m
        return {"executed": True, "opening_m": opening, "lift_m": lift, "fingers_touching": touching,
                "moved_before_descent_m": moved, "pushed_before_close_m": pushed, "finger_on_top": on_top,
                "touching_after_close": gripped,
                "moved_while_closing_m": moved_while_closing,
                "success": success, "strict_success": bool(lift >= cfg.strict_lift_m and all(touching)),
                "robust": bool(success and g.quality > cfg.robust_quality)}


def centre_on_object(segmentation: np.ndarray, u: float, v: float, body: int) -> bool:
    """Whether the frame pixel nearest (u, v) shows the object (PyBullet's segmentation holds body ids)."""
    rows, cols = segmentation.shape
    col, row = int(round(u)), int(round(v))
    return bool(0 <= row < rows and 0 <= col < cols and segmentation[row, col] == body)


def read_records(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def run_trials(client: GraspClient, specs: list[ObjectSpec], cfg: TrialConfig, out_dir: Path,
               oracle: OracleService | None = None, snapshots: bool = False, gui: bool = False
               ) -> list[dict[str, Any]]:
    """Runs every (height, index) not yet in `out_dir/trials.jsonl`, appending one line per trial."""
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / "trials.jsonl"
    records = read_records(log)
    done = {r["trial"] for r in records}
    todo = [(h, i) for h in cfg.heights_m for i in range(cfg.trials_per_height)
            if trial_key(cfg.mode, cfg.robot, h, i, cfg.scene) not in done]
    snapshot_dir = out_dir / "snapshots" if snapshots else None
    if snapshot_dir is not None:
        snapshot_dir.mkdir(exist_ok=True)
    runner = TrialRunner(client, specs, cfg, oracle, snapshot_dir, gui)
    try:
        with log.open("a") as f, tqdm(todo, desc=f"trials {cfg.mode}/{cfg.robot}/{cfg.scene}", unit="trial") as bar:
            for height, index in bar:
                line = json.dumps(runner.run(height, index), allow_nan=False)
                f.write(line + "\n")
                f.flush()
                records.append(json.loads(line))  # as a resumed run would read it back
                bar.set_postfix(success=f"{np.mean([r['success'] for r in records]):.2f}")
    finally:
        runner.close()
    return records


def add_object_arguments(parser: argparse.ArgumentParser) -> None:
    """`--objects SET` and `--resize LO HI`, shared by trials and clutter."""
    parser.add_argument("--objects", default="test",
                        help="object set: test (random_urdfs ids ending in 0, never trained on; default), dev (the "
                             "other ids, fitted to the gripper as test is: for working out planner rules), shapes, "
                             "toys, adversarial, adversarial_dev (its twin drawn from other seeds: for working "
                             "out rules for such objects), random_urdfs_train, or a folder of URDF/OBJ files (kept "
                             "at their native size)")
    parser.add_argument("--resize", type=float, nargs=2, metavar=("LO_M", "HI_M"),
                        help="draw each mesh or URDF object's largest horizontal extent from [LO_M, HI_M] metres "
                             "(default: a folder keeps its objects' native size, named sets their own sizes)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of `python -m sim_harness trials`."""
    add_planner_arguments(parser, "plan from the object's true shape (no model): checks robot, frames and client")
    add_object_arguments(parser)
    parser.add_argument("--heights", type=float, nargs="+", default=list(PAPER_HEIGHTS_M),
                        help="camera heights above the table in metres (default: the paper's 0.35 0.45 0.55)")
    parser.add_argument("--trials", type=int, default=10, help="trials per height (default 10)")
    parser.add_argument("--mode", choices=MODES, default="rgbd", help="model input the service should use")
    parser.add_argument("--robot", choices=ROBOT_KINDS, default="floating",
                        help="panda (Franka Panda, IK) or floating (parallel-jaw gripper alone, faster)")
    parser.add_argument("--seed", type=int, default=0, help="seed; a run is deterministic for a seed")
    parser.add_argument("--scene", choices=SCENES, default="table",
                        help="table (the paper's, default), table_edge (the table ends 5-9 cm beside the object, "
                             "the floor 70 cm below in view), bin (inside a 30 x 34 cm bin with 8 cm walls; its "
                             "inside, less 1 cm along the walls, is the request's workspace), bin_unbounded (the "
                             "same bin, the request carrying the robot's whole workspace) or tilted (the camera "
                             "30 degrees off the vertical at the same distance; the robot still grasps top-down)")
    parser.add_argument("--max-predictions", type=int, default=3,
                        help="frames to try per trial while the grasp is invalid or unreachable (default 3)")
    parser.add_argument("--top-k", type=int, default=5,
                        help="grasps asked per frame; the best valid, reachable one is executed (default 5; the "
                             "paper's Algorithm 1 is 1)")
    parser.add_argument("--out", type=Path, required=True,
                        help="output folder: trials.jsonl, summary.json, table_i.md, table_i.png; "
                             "re-running resumes, and runs of other modes or robots add to the same table")
    parser.add_argument("--wire", choices=("multipart", "json"), default="multipart", help="request encoding")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per request (default 60)")
    parser.add_argument("--snapshots", action="store_true", help="save each trial's camera image with its grasp")
    parser.add_argument("--gui", action="store_true", help="open the PyBullet window")
    parser.add_argument("--record", action="store_true",
                        help="with --serve: write the figures of each served model into its manifest "
                             "(evaluation.closed_loop), which the service ranks its default models by; only the "
                             "table scene's figures are written there")


def run(args: argparse.Namespace) -> int:
    """Runs `python -m sim_harness trials`; prints the Table I markdown at the end."""
    cfg = TrialConfig(heights_m=tuple(args.heights), trials_per_height=args.trials, mode=args.mode,
                      robot=args.robot, seed=args.seed, scene=args.scene, max_predictions=args.max_predictions,
                      top_k=args.top_k)
    specs = object_set(args.objects, args.resize)
    args.out.mkdir(parents=True, exist_ok=True)
    with ExitStack() as stack:
        url, oracle = open_planner(args, stack)
        client = stack.enter_context(GraspClient(url, timeout=args.timeout, wire=args.wire))
        records = run_trials(client, specs, cfg, args.out, oracle, args.snapshots, args.gui)
    config = {**asdict(cfg), "objects": args.objects, "resize_m": args.resize,
              "planner": planner_name(args)}
    summary = write_report(records, args.out, config)
    if args.record and args.serve:
        print("closed-loop figures recorded in", record_in_manifests(summary, Path(args.serve), args.objects))
    print((args.out / "table_i.md").read_text())
    return 0

