"""Cluttered tables for the clutter-removal benchmark: a pile dropped from a box, or objects packed upright.

The two layouts of VGN's benchmark (Breyer et al., 2020): `pile` drops the objects one by one into a box standing
on the table, lifts the box away and lets the heap collapse; `packed` stands the objects upright, side by side,
without touching. Both start from `scene.py`'s table and settle the same way, and both keep only what ends up
inside the workspace square on the table (what the camera above the centre sees and the robot reaches), so a
round's count of placed objects is the count a planner can clear. Scenes depend only on the generator passed in.
This module renders nothing and grasps nothing.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from sim_harness.catalogue import ObjectSpec, draw_spec
from sim_harness.hulls import UnusableMesh
from sim_harness.objects import LoadedObject, ObjectLoader, TextureBank, random_appearance
from sim_harness.physics import Physics, Pose
from sim_harness.scene import Scene, SceneConfig, _settle, _table, open_box_parts

SCENE_KINDS = ("pile", "packed")


@dataclass(frozen=True)
class ClutterSceneConfig:
    workspace_half_m: float = 0.15  # objects outside this square about the table centre are not on the table
    box_half_m: float = 0.08  # pile: inner half-side of the box the objects are dropped into
    box_height_m: float = 0.16
    box_wall_m: float = 0.01
    drop_clearance_m: float = 0.05  # pile: each object starts this far above the heap's top
    box_lift_s: float = 1.0  # pile: the box rises by its height plus 5 cm in this time, then is removed
    packed_half_m: float = 0.07  # packed: object centres within this square first, then anywhere in the workspace
    packed_gap_m: float = 0.004  # packed: footprints (axis-aligned boxes) at least this far apart
    packed_tries: int = 40  # packed: positions tried per object before another object is drawn
    scene: SceneConfig = SceneConfig()


def inside_workspace(position: Sequence[float], cfg: ClutterSceneConfig) -> bool:
    """On the table (not fallen below it) and inside the workspace square."""
    return bool(max(abs(position[0]), abs(position[1])) <= cfg.workspace_half_m and position[2] > -0.01)


def settle_in_workspace(physics: Physics, objects: Sequence[LoadedObject],
                        cfg: ClutterSceneConfig) -> tuple[list[LoadedObject], list[LoadedObject]]:
    """Settles the objects and removes those that ended outside the workspace; (kept, removed). Settles again after
    each removal until nothing more leaves: what leant on a removed object moves once it is gone, and a frame taken
    before it comes to rest shows a scene that is not there (in piles of 10, one first frame in four)."""
    kept, removed = list(objects), []
    while kept:
        _settle(physics, [o.body for o in kept], cfg.scene)
        out = [o for o in kept if not inside_workspace(physics.pose(o.body).position, cfg)]
        if not out:
            break
        for obj in out:
            physics.remove_body(obj.body)
        kept = [o for o in kept if o not in out]
        removed += out
    return kept, removed


def _box(physics: Physics, cfg: ClutterSceneConfig) -> int:
    """Four static walls around the table centre (one compound body)."""
    walls = open_box_parts((cfg.box_half_m, cfg.box_half_m), cfg.box_height_m, cfg.box_wall_m)
    return physics.create_body(walls, 0.0, Pose((0.0, 0.0, 0.0)), (0.5, 0.5, 0.5, 1.0))


def _load(physics: Physics, loader: ObjectLoader, spec: ObjectSpec, pose: Pose, rng: np.random.Generator,
          texture_ids: list[int], cfg: ClutterSceneConfig) -> LoadedObject | None:
    appearance = random_appearance(spec, rng, len(texture_ids), cfg.scene.texture_probability)
    try:
        return loader.load(physics, spec, pose, appearance, texture_ids)
    except UnusableMesh:
        return None  # the rng has moved on, so the next draw differs and the scene stays reproducible


def _top_z(physics: Physics, objects: Sequence[LoadedObject]) -> float:
    return max((float(physics.aabb(o.body)[1][2]) for o in objects), default=0.0)


def _pile(physics: Physics, loader: ObjectLoader, pool: Sequence[ObjectSpec], count: int,
          rng: np.random.Generator, texture_ids: list[int], cfg: ClutterSceneConfig) -> list[LoadedObject]:
    box = _box(physics, cfg)
    objects: list[LoadedObject] = []
    while len(objects) < count:
        spec = draw_spec(pool, rng)
        xy = rng.uniform(-cfg.box_half_m / 3, cfg.box_half_m / 3, 2)
        orientation = tuple(Rotation.random(random_state=rng).as_quat())
        obj = _load(physics, loader, spec, Pose((xy[0], xy[1], 1.0), orientation), rng, texture_ids, cfg)
        if obj is None:
            continue
        lo, _ = physics.aabb(obj.body)
        z = 1.0 + _top_z(physics, objects) + cfg.drop_clearance_m - float(lo[2])  # its bottom above the heap
        physics.set_pose(obj.body, Pose((xy[0], xy[1], z), orientation))
        objects.append(obj)
        _settle(physics, [o.body for o in objects], cfg.scene)
    steps = physics.seconds_to_steps(cfg.box_lift_s)
    rise = cfg.box_height_m + 0.05
    for i in range(1, steps + 1):  # lifted, not deleted: the heap collapses as it would in a real box
        physics.set_pose(box, Pose((0.0, 0.0, rise * i / steps)))
        physics.step()
    physics.remove_body(box)
    return objects


def _footprint(physics: Physics, body: int) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = physics.aabb(body)
    return lo[:2], hi[:2]


def _packed(physics: Physics, loader: ObjectLoader, pool: Sequence[ObjectSpec], count: int,
            rng: np.random.Generator, texture_ids: list[int], cfg: ClutterSceneConfig) -> list[LoadedObject]:
    """Upright (each file's own up), random yaw, footprints apart; centres drawn in the packed square first (VGN's
    dense middle), then, for an object that found no room there, anywhere its footprint stays in the workspace (large
    objects: five of them do not fit in the square); an object that finds no room at all is dropped."""
    objects: list[LoadedObject] = []
    footprints: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(4 * count):  # draws, so that a set of large objects still ends
        if len(objects) == count:
            break
        spec = draw_spec(pool, rng)
        orientation = tuple(Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_quat())
        obj = _load(physics, loader, spec, Pose((0.0, 0.0, 1.0), orientation), rng, texture_ids, cfg)
        if obj is None:
            continue
        lo, hi = physics.aabb(obj.body)
        half, offset = (hi[:2] - lo[:2]) / 2, (hi[:2] + lo[:2]) / 2  # footprint about the body origin
        spread = np.maximum(cfg.workspace_half_m - half, cfg.packed_half_m)
        for attempt in range(2 * cfg.packed_tries):
            bound = cfg.packed_half_m if attempt < cfg.packed_tries else spread
            centre = rng.uniform(-bound, bound, 2)
            mine = (centre - half - cfg.packed_gap_m, centre + half + cfg.packed_gap_m)
            if all(np.any(mine[1] < a) or np.any(mine[0] > b) for a, b in footprints):
                xy = centre - offset
                physics.set_pose(obj.body, Pose((xy[0], xy[1], 1.0 - float(lo[2]) + 0.001), orientation))
                objects.append(obj)
                footprints.append(_footprint(physics, obj.body))
                break
        else:
            physics.remove_body(obj.body)
    return objects


def build_clutter(physics: Physics, loader: ObjectLoader, pool: Sequence[ObjectSpec], kind: str, count: int,
                  rng: np.random.Generator, textures: TextureBank | None = None,
                  cfg: ClutterSceneConfig = ClutterSceneConfig()) -> Scene:
    """Resets the world and builds a `pile` or `packed` scene of `count` objects drawn from `pool`, settled;
    objects that ended outside the workspace are removed. Tried again (the generator moved on) if none stayed."""
    if kind not in SCENE_KINDS:
        raise ValueError(f"scene must be one of {SCENE_KINDS}, got {kind!r}")
    build = _pile if kind == "pile" else _packed
    while True:
        physics.reset()
        texture_ids = textures.load(physics) if textures is not None else []
        table = _table(physics, cfg.scene, rng, texture_ids)
        kept, _ = settle_in_workspace(physics, build(physics, loader, pool, count, rng, texture_ids, cfg), cfg)
        if kept:
            centre = np.mean([physics.pose(o.body).position[:2] for o in kept], axis=0)
            return Scene(table, kept, centre, arrangement=kind)
