"""A table with objects dropped on it and settled: the world both the generator and the harness start from.

The table top is the plane z = 0 of the world (= robot base) frame, centred on the origin unless a `Layout` moves
it. A layout also says what else stands around the drop point (the origin): a floor plane below the table, so that
a table's edge beside the objects shows the floor beyond it, or an open bin on the table, whose floor the objects
are dropped onto. The scene does not render and does not grasp; `Scene.mask` turns a rendered segmentation into
the dataset's mask convention (0 table/background, k = k-th object of `Scene.objects`).
"""
from __future__ import annotations

import colorsys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from sim_harness.catalogue import ObjectSpec, draw_spec
from sim_harness.hulls import UnusableMesh
from sim_harness.objects import LoadedObject, ObjectLoader, TextureBank, random_appearance
from sim_harness.physics import Part, Physics, Pose


@dataclass(frozen=True)
class SceneConfig:
    objects_per_scene: tuple[int, int] = (1, 1)  # inclusive range; (2, 5) for clutter
    table_half_size_m: float = 0.4
    drop_radius_m: float = 0.08  # clutter objects are dropped within this radius of the centre
    drop_height_m: tuple[float, float] = (0.04, 0.12)
    tilted_drop_probability: float = 0.3  # otherwise dropped upright with a random yaw
    settle_max_s: float = 3.0
    settle_speed_mps: float = 0.002
    settle_spin_rad_s: float = 0.05  # and turning no faster: a rocking body is slow at the end of each swing
    # rolling resistance of what objects stand on (table, floor, bin; a torque arm in metres, Bullet's
    # rollingFriction): without it a cylinder or mug lying on its side rolls on for more than 10 s
    support_rolling_friction_m: float = 5e-4
    keep_radius_m: float = 0.15  # objects that roll further are removed
    texture_probability: float = 0.3  # of each object
    table_texture_probability: float = 0.3


@dataclass(frozen=True)
class Bin:
    """An open box standing on the table, centred on the drop point: a floor slab and four walls (metres)."""

    # the inside, 30 x 34 cm: the Panda's hand is 20 cm long and goes in below the rim to grasp low objects, so it
    # fits at any yaw over grasps up to 4 cm from the centre (in a 20 x 25 cm bin it fits nowhere at every yaw)
    inner_half_m: tuple[float, float] = (0.15, 0.17)
    wall_height_m: float = 0.08  # from the table
    wall_m: float = 0.01
    floor_m: float = 0.003  # a plastic bin's floor: the objects stand this far above the table
    rgba: tuple[float, float, float, float] = (0.25, 0.45, 0.7, 1.0)


@dataclass(frozen=True)
class Layout:
    """Where the table stands and what stands around the drop point; the default is the plain table."""

    table_centre_m: tuple[float, float] = (0.0, 0.0)
    floor_below_m: float | None = None  # a floor plane this far below the table top
    bin: Bin | None = None
    floor_rgba: tuple[float, float, float, float] = (0.45, 0.42, 0.38, 1.0)

    @property
    def kind(self) -> str:
        """`table`, `table_edge` (a floor below in view) or `bin`."""
        return "bin" if self.bin is not None else "table_edge" if self.floor_below_m is not None else "table"

    @property
    def support_z_m(self) -> float:
        """Height of what the objects stand on: the table top or the bin's floor."""
        return self.bin.floor_m if self.bin is not None else 0.0

    def holds(self, position: Sequence[float], table_half_m: float) -> bool:
        """Whether a settled object at `position` still stands on the support (on the table, inside the bin)."""
        x, y, z = position
        if self.bin is not None:
            hx, hy = self.bin.inner_half_m
            return bool(abs(x) <= hx and abs(y) <= hy and z > self.support_z_m - 0.01)
        cx, cy = self.table_centre_m
        return bool(abs(x - cx) <= table_half_m and abs(y - cy) <= table_half_m and z > self.support_z_m - 0.01)


PLAIN_TABLE = Layout()
SIDES = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}


def edge_layout(side: str, distance_m: float, floor_below_m: float, table_half_m: float,
                floor_rgba: tuple[float, float, float, float] = Layout.floor_rgba) -> Layout:
    """The table moved so that its edge runs `distance_m` from the drop point on `side` (a key of SIDES), with the
    floor `floor_below_m` below it."""
    dx, dy = SIDES[side]
    offset = table_half_m - distance_m
    return Layout(table_centre_m=(-offset * dx, -offset * dy), floor_below_m=floor_below_m, floor_rgba=floor_rgba)


@dataclass
class Scene:
    table: int
    objects: list[LoadedObject]
    centre: np.ndarray  # xy of the objects' centroid on the table
    layout: Layout = PLAIN_TABLE
    arrangement: str = "drop"  # how the objects were placed: dropped, or a clutter benchmark's pile or packed scene

    @property
    def object_ids(self) -> list[str]:
        return [o.spec.object_id for o in self.objects]

    def mask(self, segmentation: np.ndarray) -> np.ndarray:
        """PyBullet segmentation -> uint8 mask: 0 table/background, k for the k-th object."""
        body = segmentation & ((1 << 24) - 1)  # strip link bits if link indices were requested
        mask = np.zeros(segmentation.shape, np.uint8)
        for k, obj in enumerate(self.objects, start=1):
            mask[body == obj.body] = k
        return mask


def _table(physics: Physics, cfg: SceneConfig, rng: np.random.Generator, textures: list[int],
           centre_m: tuple[float, float] = (0.0, 0.0)) -> int:
    h = cfg.table_half_size_m
    rgba = (*colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.0, 0.4), rng.uniform(0.35, 0.95)), 1.0)
    table = physics.create_body([Part("box", half_extents=(h, h, 0.02))], 0.0,
                                Pose((centre_m[0], centre_m[1], -0.02)), rgba)
    if textures and rng.random() < cfg.table_texture_probability:
        physics.set_colour(table, (1.0, 1.0, 1.0, 1.0), texture=textures[int(rng.integers(len(textures)))])
    _support_dynamics(physics, table, cfg)
    return table


def _support_dynamics(physics: Physics, body: int, cfg: SceneConfig) -> None:
    """A support's friction: sliding, and rolling (Bullet applies the support's rolling friction times the
    object's sliding friction at their contacts, so the fingers' contacts with the object are unchanged)."""
    physics.set_dynamics(body, lateralFriction=0.8, rollingFriction=cfg.support_rolling_friction_m)


def open_box_parts(inner_half_m: tuple[float, float], height_m: float, wall_m: float,
                   floor_m: float = 0.0) -> list[Part]:
    """Four walls `height_m` high around an inside of 2 x `inner_half_m` (and a floor slab when `floor_m` > 0),
    standing on z = 0 of the body frame."""
    hx, hy = inner_half_m
    t, z = wall_m / 2, height_m / 2
    walls = [Part("box", half_extents=(hx + 2 * t, t, z), position=(0.0, s * (hy + t), z)) for s in (-1, 1)]
    walls += [Part("box", half_extents=(t, hy, z), position=(s * (hx + t), 0.0, z)) for s in (-1, 1)]
    if floor_m > 0:
        walls.append(Part("box", half_extents=(hx, hy, floor_m / 2), position=(0.0, 0.0, floor_m / 2)))
    return walls


def _surroundings(physics: Physics, layout: Layout, cfg: SceneConfig) -> None:
    """The layout's floor and bin (static, in the layout's colours: they draw nothing from the scene's generator)."""
    if layout.floor_below_m is not None:
        floor = physics.create_body([Part("box", half_extents=(3.0, 3.0, 0.01))], 0.0,
                                    Pose((0.0, 0.0, -layout.floor_below_m - 0.01)), layout.floor_rgba)
        _support_dynamics(physics, floor, cfg)
    if layout.bin is not None:
        b = layout.bin
        box = physics.create_body(open_box_parts(b.inner_half_m, b.wall_height_m, b.wall_m, b.floor_m), 0.0,
                                  Pose((0.0, 0.0, 0.0)), b.rgba)
        _support_dynamics(physics, box, cfg)


def _settle(physics: Physics, bodies: Sequence[int], cfg: SceneConfig) -> None:
    chunk = 24
    for _ in range(physics.seconds_to_steps(cfg.settle_max_s) // chunk):
        physics.step(chunk)
        if all(np.linalg.norm(linear) < cfg.settle_speed_mps and np.linalg.norm(angular) < cfg.settle_spin_rad_s
               for linear, angular in map(physics.velocity, bodies)):
            return


def build_scene(physics: Physics, loader: ObjectLoader, pool: Sequence[ObjectSpec], rng: np.random.Generator,
                textures: TextureBank | None = None, cfg: SceneConfig = SceneConfig(),
                layout: Layout = PLAIN_TABLE) -> Scene:
    """Resets the world, then drops and settles objects drawn from `pool` onto the layout's support until at least
    one stays on it."""
    support_z = layout.support_z_m
    while True:
        physics.reset()
        texture_ids = textures.load(physics) if textures is not None else []
        table = _table(physics, cfg, rng, texture_ids, layout.table_centre_m)
        _surroundings(physics, layout, cfg)
        count = int(rng.integers(cfg.objects_per_scene[0], cfg.objects_per_scene[1] + 1))
        objects = []
        for i in range(count):
            spec = draw_spec(pool, rng)
            radius = 0.0 if i == 0 and count == 1 else cfg.drop_radius_m * np.sqrt(rng.random())
            phi = rng.uniform(-np.pi, np.pi)
            z = rng.uniform(*cfg.drop_height_m) + 0.05 * i + support_z
            if rng.random() < cfg.tilted_drop_probability:
                orientation = Rotation.random(random_state=rng).as_quat()
            else:
                orientation = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_quat()
            pose = Pose((radius * np.cos(phi), radius * np.sin(phi), z), tuple(orientation))
            appearance = random_appearance(spec, rng, len(texture_ids), cfg.texture_probability)
            try:
                objects.append(loader.load(physics, spec, pose, appearance, texture_ids))
            except UnusableMesh:
                continue  # the rng has moved on, so the next draw differs and the scene stays reproducible
            lo, hi = physics.aabb(objects[-1].body)
            if lo[2] < support_z:  # lift it clear of the support before it is simulated
                physics.set_pose(objects[-1].body, Pose((pose.position[0], pose.position[1],
                                                          z - (lo[2] - support_z) + 0.005),
                                                         pose.orientation))
        _settle(physics, [o.body for o in objects], cfg)
        kept = []
        for obj in objects:
            position = physics.pose(obj.body).position
            if np.linalg.norm(position[:2]) <= cfg.keep_radius_m and layout.holds(position, cfg.table_half_size_m):
                kept.append(obj)
            else:
                physics.remove_body(obj.body)
        if kept:
            centre = np.mean([physics.pose(o.body).position[:2] for o in kept], axis=0)
            return Scene(table, kept, centre, layout)
