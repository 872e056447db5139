"""The scenes a closed-loop trial can be set in, as real cameras see them: `table` (the paper's: the object on a wide
table, the camera looking straight down at it), `table_edge` (the table ends a few centimetres beside the object and
the floor lies 70 cm below, in view beyond the edge), `bin` (the object inside an open bin on the table),
`bin_unbounded` (the same bin, the request carrying the robot's whole workspace: a robot that does not know where
its bin stands, so only the service's walls rule keeps the fingers off the rims) and `tilted` (the table, seen by a
camera tilted 30 degrees from the vertical at the same distance).

A trial's scene is drawn from its seed alone (which edge and how far, which way the camera leans), from a generator
of its own, so the object, its drop and the sensor noise are the same in every scene. The scene says where the
physical layout stands (`scene.Layout`, built by `scene.build_scene`), where the camera is, how high the support the
object stands on is and which workspace a careful user would send with the request: the robot's, cut to the table
top beyond an edge; in a bin, its inside less half a finger pad's width along each wall, where no grasp of an object
can be centred (a pad there would be in the wall) but a grasp across a wall's rim would be. It builds, renders and
grasps nothing itself.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from service.gripper import PANDA
from sim_harness.camera import look_at_pose
from sim_harness.robot import Robot, Workspace
from sim_harness.scene import PLAIN_TABLE, SIDES, Bin, Layout, SceneConfig, edge_layout

SCENES = ("table", "table_edge", "bin", "bin_unbounded", "tilted")


@dataclass(frozen=True)
class TrialSceneConfig:
    edge_distance_m: tuple[float, float] = (0.05, 0.09)  # table_edge: the object's centre to the edge
    floor_below_m: float = 0.70  # table_edge: the floor this far below the table top
    bin: Bin = Bin()
    bin_wall_clearance_m: float = PANDA.pad_width_m / 2  # bin: grasp centres at least this far from the walls
    tilt_deg: float = 30.0  # tilted: the optical axis this far from the vertical
    table_half_m: float = SceneConfig().table_half_size_m


@dataclass(frozen=True)
class TrialScene:
    """One trial's scene: its physical layout, and where the camera leans (`tilted`) or the edge runs."""

    name: str
    layout: Layout = PLAIN_TABLE
    edge_side: str | None = None  # table_edge: the side of the drop point the table ends on
    edge_distance_m: float | None = None
    tilt_towards: str | None = None  # tilted: the camera is moved off the vertical towards this side
    cfg: TrialSceneConfig = field(default=TrialSceneConfig(), repr=False)

    def camera_pose(self, height_m: float) -> np.ndarray:
        """`T_world_camera`: aimed at the drop point from `height_m` (straight down, or tilted at that distance)."""
        if self.tilt_towards is None:
            return look_at_pose(np.zeros(3), height_m)
        tilt = math.radians(self.cfg.tilt_deg)
        dx, dy = SIDES[self.tilt_towards]
        return look_at_pose(np.zeros(3), height_m * math.cos(tilt), tilt, math.atan2(dy, dx))

    def workspace(self, robot: Robot) -> Workspace:
        """The workspace the request carries: the robot's, cut to the support's footprint (in the base frame)."""
        ws = robot.workspace
        if (self.layout.bin is None and self.edge_side is None) or self.name == "bin_unbounded":
            return ws
        if self.layout.bin is not None:
            hx, hy = (half - self.cfg.bin_wall_clearance_m for half in self.layout.bin.inner_half_m)
            lo_w, hi_w = (-hx, -hy, self.layout.support_z_m), (hx, hy, self.layout.support_z_m)
        else:
            (cx, cy), h = self.layout.table_centre_m, self.cfg.table_half_m
            lo_w, hi_w = (cx - h, cy - h, 0.0), (cx + h, cy + h, 0.0)
        corners = np.array([[x, y, z, 1.0] for x in (lo_w[0], hi_w[0]) for y in (lo_w[1], hi_w[1])
                            for z in (lo_w[2], hi_w[2])])
        in_base = (np.linalg.inv(robot.base.matrix()) @ corners.T).T[:, :3]
        lo, hi = np.maximum(in_base.min(axis=0), ws.min), np.minimum(in_base.max(axis=0), ws.max)
        if self.layout.bin is not None:
            hi[2] = ws.max[2]  # the bin's inside, from its floor up to what the robot reaches
        else:
            lo[2], hi[2] = ws.min[2], ws.max[2]
        return Workspace(tuple(float(v) for v in lo), tuple(float(v) for v in hi))

    def describe(self) -> dict[str, Any]:
        """What a trial record keeps of its scene beyond the name."""
        if self.name == "table_edge":
            return {"edge_side": self.edge_side, "edge_distance_m": self.edge_distance_m,
                    "floor_below_m": self.layout.floor_below_m}
        if self.layout.bin is not None:
            b = self.layout.bin
            return {"inner_m": [2 * b.inner_half_m[0], 2 * b.inner_half_m[1]], "wall_height_m": b.wall_height_m,
                    "floor_m": b.floor_m, "wall_clearance_m": self.cfg.bin_wall_clearance_m}
        if self.name == "tilted":
            return {"tilt_deg": self.cfg.tilt_deg, "tilt_towards": self.tilt_towards,
                    "tilt_axis": "base y" if self.tilt_towards in ("+x", "-x") else "base x"}
        return {}


def draw_trial_scene(name: str, seed: list[int], cfg: TrialSceneConfig = TrialSceneConfig()) -> TrialScene:
    """The scene `name` of the trial seeded by `seed`: the same for the same seed, whatever else the trial draws."""
    if name not in SCENES:
        raise ValueError(f"scene must be one of {SCENES}, got {name!r}")
    if name == "table":
        return TrialScene(name, cfg=cfg)
    rng = np.random.default_rng([*seed, SCENES.index(name)])
    if name in ("bin", "bin_unbounded"):
        return TrialScene(name, Layout(bin=cfg.bin), cfg=cfg)
    side = list(SIDES)[int(rng.integers(len(SIDES)))]
    if name == "tilted":
        return TrialScene(name, tilt_towards=side, cfg=cfg)
    distance = float(rng.uniform(*cfg.edge_distance_m))
    return TrialScene(name, edge_layout(side, distance, cfg.floor_below_m, cfg.table_half_m),
                      edge_side=side, edge_distance_m=distance, cfg=cfg)
