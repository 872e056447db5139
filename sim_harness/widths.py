"""`widths`: are the service's grasps true in metres? Boxes and cylinders of 2-7 cm, never trained on, seen from
several heights and cameras; each top grasp's width_m is compared with the true chord across the object along the
grasp's own closing axis.

Every case is a box (short side 2-7 cm, long side 4-6 cm more) or an upright cylinder (diameter 2-7 cm) alone on
a table, at a random yaw and up to 2 cm off the optical axis, seen straight down with the simulated sensor noise.
A grasp is "on the object" when its centre lies inside the object's footprint. Writes widths.json and prints a
table: per height and camera, the share of top grasps on the object and the median and 90th-percentile |width_m -
chord| of those. Needs a running service (--server) or a model folder to serve (--serve).
"""
from __future__ import annotations

import argparse
import json
import math
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from client import GraspClient
from service.camera import Pinhole
from sim_harness.camera import SR300, CameraConfig, look_at_pose, render
from sim_harness.noise import add_depth_noise
from sim_harness.physics import Part, Physics, Pose
from sim_harness.planner import add_planner_arguments, open_planner

CAMERAS = {
    "sr300": SR300,  # 640 x 480, fx 474: the training camera
    "d435": Pinhole(fx=615.0, fy=615.0, cx=640.0, cy=360.0, width=1280, height=720),
    "wide": Pinhole(fx=920.0, fy=920.0, cx=640.0, cy=360.0, width=1280, height=720),
}


@dataclass(frozen=True)
class Case:
    shape: str  # "box" or "cylinder"
    size_m: float  # the box's short side or the cylinder's diameter
    long_m: float  # the box's long side (the diameter for a cylinder)
    yaw: float
    offset: tuple[float, float]


def draw_case(rng: np.random.Generator) -> Case:
    shape = "box" if rng.random() < 0.5 else "cylinder"
    size = float(rng.uniform(0.02, 0.07))
    long = size + float(rng.uniform(0.04, 0.06)) if shape == "box" else size
    offset = tuple(map(float, rng.uniform(-0.02, 0.02, 2)))
    return Case(shape, size, long, float(rng.uniform(-math.pi, math.pi)), offset)


def chord(case: Case, x: float, y: float, yaw: float) -> tuple[bool, float]:
    """(centre inside the footprint, length of the footprint along the line through (x, y) at yaw)."""
    c, s = math.cos(case.yaw), math.sin(case.yaw)
    px, py = x - case.offset[0], y - case.offset[1]
    if case.shape == "cylinder":
        radius = case.size_m / 2
        ax, ay = math.cos(yaw), math.sin(yaw)
        distance = abs(px * ay - py * ax)
        return bool(math.hypot(px, py) <= radius), 2 * math.sqrt(max(radius**2 - distance**2, 0.0))
    # box frame: u along the short side (the object's x), w along the long side
    u, w = px * c + py * s, -px * s + py * c
    du, dw = math.cos(yaw - case.yaw), math.sin(yaw - case.yaw)
    half = (case.size_m / 2, case.long_m / 2)
    inside = bool(abs(u) <= half[0] and abs(w) <= half[1])
    lo, hi = -math.inf, math.inf
    for p, d, h in ((u, du, half[0]), (w, dw, half[1])):
        if abs(d) < 1e-12:
            if abs(p) > h:
                return inside, 0.0
            continue
        a, b = (-h - p) / d, (h - p) / d
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    return inside, max(hi - lo, 0.0)


def place(physics: Physics, case: Case, rng: np.random.Generator) -> None:
    physics.reset()
    grey = float(rng.uniform(0.4, 0.9))
    physics.create_body([Part("box", half_extents=(0.4, 0.4, 0.02))], 0.0, Pose((0.0, 0.0, -0.02)),
                        (grey, grey, grey * 0.9, 1.0))
    tall = float(rng.uniform(0.03, 0.06))
    if case.shape == "box":
        part = Part("box", half_extents=(case.size_m / 2, case.long_m / 2, tall / 2))
    else:
        part = Part("cylinder", radius=case.size_m / 2, length=tall)
    orientation = (0.0, 0.0, math.sin(case.yaw / 2), math.cos(case.yaw / 2))
    colour = (*rng.uniform(0.1, 0.9, 3), 1.0)
    physics.create_body([part], 0.0, Pose((case.offset[0], case.offset[1], tall / 2), orientation), colour)


def measure(client: GraspClient, physics: Physics, heights: list[float], cameras: list[str], cases: int,
            mode: str, seed: int) -> list[dict]:
    records = []
    for camera in cameras:
        intr = CAMERAS[camera]
        for h in heights:
            rng = np.random.default_rng([seed, int(round(h * 1000)), len(camera)])
            for i in range(cases):
                case = draw_case(rng)
                place(physics, case, rng)
                T = look_at_pose(np.zeros(3), h, 0.0, 0.0, float(rng.uniform(-math.pi, math.pi)))
                frame = render(physics, T, CameraConfig(intrinsics=intr))
                depth = add_depth_noise(frame.depth_m, frame.rgb, intr, rng)
                result = client.predict(depth, asdict(intr), T, None if mode == "depth" else frame.rgb, mode=mode,
                                        top_k=1)
                record = {"camera": camera, "height_m": h, "case": i, "shape": case.shape, "size_m": case.size_m}
                if result.grasps:
                    g = result.grasps[0].robot
                    inside, true = chord(case, g.x, g.y, g.yaw)
                    record.update(on_object=inside, width_m=g.width_m, chord_m=float(true), error_m=g.width_m - true)
                else:
                    record.update(on_object=False, width_m=None, chord_m=None, error_m=None)
                records.append(record)
    return records


def summarise(records: list[dict]) -> list[dict]:
    rows = []
    for camera in dict.fromkeys(r["camera"] for r in records):
        for h in dict.fromkeys(r["height_m"] for r in records if r["camera"] == camera):
            group = [r for r in records if r["camera"] == camera and r["height_m"] == h]
            errors = np.abs([r["error_m"] for r in group if r["on_object"]])
            rows.append({"camera": camera, "height_m": h, "cases": len(group),
                         "on_object": sum(r["on_object"] for r in group) / len(group),
                         "median_abs_error_mm": float(np.median(errors) * 1000) if errors.size else None,
                         "p90_abs_error_mm": float(np.percentile(errors, 90) * 1000) if errors.size else None})
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| camera | height | cases | top grasp on the object | median abs(width_m - chord) | p90 |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        med = "-" if r["median_abs_error_mm"] is None else f"{r['median_abs_error_mm']:.1f} mm"
        p90 = "-" if r["p90_abs_error_mm"] is None else f"{r['p90_abs_error_mm']:.1f} mm"
        lines.append(f"| {r['camera']} | {r['height_m'] * 100:.0f} cm | {r['cases']} | {r['on_object']:.0%} | "
                     f"{med} | {p90} |")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_planner_arguments(parser)
    parser.add_argument("--heights", type=float, nargs="+", default=[0.35, 0.45, 0.55, 0.70],
                        help="camera heights in metres (default 0.35 0.45 0.55 0.70)")
    parser.add_argument("--cameras", nargs="+", choices=sorted(CAMERAS), default=["sr300"],
                        help="sr300 (640x480, fx 474), d435 (1280x720, fx 615), wide (1280x720, fx 920)")
    parser.add_argument("--cases", type=int, default=20, help="objects per height and camera (default 20)")
    parser.add_argument("--mode", choices=("depth", "grey_depth", "rgbd"), default="rgbd")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="folder for widths.json (and service.log)")


def run(args: argparse.Namespace) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    physics = Physics()
    with ExitStack() as stack:
        url, _ = open_planner(args, stack)
        client = stack.enter_context(GraspClient(url, timeout=120.0))
        records = measure(client, physics, args.heights, args.cameras, args.cases, args.mode, args.seed)
    physics.close()
    rows = summarise(records)
    (args.out / "widths.json").write_text(json.dumps({"config": {k: str(v) for k, v in vars(args).items()
                                                                  if k != "func"},
                                                       "summary": rows, "records": records}, indent=1))
    print(table(rows))
    return 0
