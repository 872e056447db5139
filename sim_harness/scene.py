"""A table with objects dropped on it and settled: the world both the generator and the harness start from.

The table top is the plane z = 0 of the world (= robot base) frame, centred on the origin. The scene
does not render and does not grasp; `Scene.mask` turns a rendered segmentation into the dataset's
mask convention (0 table/background, k = k-th object of `Scene.objects`).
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
    settle_max_s: float = 2.0
    settle_speed_mps: float = 0.002
    keep_radius_m: float = 0.15  # objects that roll further are removed
    texture_probability: float = 0.3


@dataclass
class Scene:
    table: int
    objects: list[LoadedObject]
    centre: np.ndarray  # xy of the objects' centroid on the table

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


def _table(physics: Physics, cfg: SceneConfig, rng: np.random.Generator, textures: list[int]) -> int:
    h = cfg.table_half_size_m
    rgba = (*colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.0, 0.4), rng.uniform(0.35, 0.95)), 1.0)
    table = physics.create_body([Part("box", half_extents=(h, h, 0.02))], 0.0, Pose((0.0, 0.0, -0.02)), rgba)
    if textures and rng.random() < cfg.texture_probability:
        physics.set_colour(table, (1.0, 1.0, 1.0, 1.0), texture=textures[int(rng.integers(len(textures)))])
    physics.set_dynamics(table, lateralFriction=0.8)
    return table


def _settle(physics: Physics, bodies: Sequence[int], cfg: SceneConfig) -> None:
    chunk = 24
    for _ in range(physics.seconds_to_steps(cfg.settle_max_s) // chunk):
        physics.step(chunk)
        if all(np.linalg.norm(physics.velocity(b)[0]) < cfg.settle_speed_mps for b in bodies):
            return


def build_scene(physics: Physics, loader: ObjectLoader, pool: Sequence[ObjectSpec], rng: np.random.Generator,
                textures: TextureBank | None = None, cfg: SceneConfig = SceneConfig()) -> Scene:
    """Resets the world, then drops and settles objects drawn from `pool` until at least one stays."""
    while True:
        physics.reset()
        texture_ids = textures.load(physics) if textures is not None else []
        table = _table(physics, cfg, rng, texture_ids)
        count = int(rng.integers(cfg.objects_per_scene[0], cfg.objects_per_scene[1] + 1))
        objects = []
        for i in range(count):
            spec = draw_spec(pool, rng)
            radius = 0.0 if i == 0 and count == 1 else cfg.drop_radius_m * np.sqrt(rng.random())
            phi = rng.uniform(-np.pi, np.pi)
            z = rng.uniform(*cfg.drop_height_m) + 0.05 * i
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
            if lo[2] < 0.0:  # lift it clear of the table before it is simulated
                physics.set_pose(objects[-1].body, Pose((pose.position[0], pose.position[1], z - lo[2] + 0.005),
                                                         pose.orientation))
        _settle(physics, [o.body for o in objects], cfg)
        kept = []
        for obj in objects:
            xy = np.asarray(physics.pose(obj.body).position[:2])
            if np.linalg.norm(xy) <= cfg.keep_radius_m and physics.pose(obj.body).position[2] > -0.01:
                kept.append(obj)
            else:
                physics.remove_body(obj.body)
        if kept:
            centre = np.mean([physics.pose(o.body).position[:2] for o in kept], axis=0)
            return Scene(table, kept, centre)
