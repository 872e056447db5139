"""Loading catalogue objects (`catalogue.py`) into a world with a random appearance: colour, procedural texture,
mass and friction, and meshes and URDFs scaled to a drawn size.
"""
from __future__ import annotations

import colorsys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from sim_harness.catalogue import ObjectSpec
from sim_harness.hulls import simplified_hull
from sim_harness.physics import Part, Physics, Pose


@dataclass(frozen=True)
class Appearance:
    scale: float | None  # largest horizontal extent in metres; None: the file's own size
    rgba: tuple[float, float, float, float]
    texture: int  # index into the texture bank, -1 for plain colour
    mass_kg: float
    friction: float


@dataclass
class LoadedObject:
    body: int
    spec: ObjectSpec
    appearance: Appearance


def _texture_image(kind: int, rng: np.random.Generator) -> np.ndarray:
    """Stripes, checkers, blotches, speckle, wood grain or tiles in two random colours, 64 x 64 RGB."""
    a, b = (np.array(colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.3, 1), rng.uniform(0.3, 1))) * 255
            for _ in range(2))
    u, v = np.meshgrid(np.arange(64), np.arange(64))
    period = rng.integers(4, 17)
    if kind == 0:
        sel = (u // period) % 2 == 0
    elif kind == 1:
        sel = ((u // period) + (v // period)) % 2 == 0
    elif kind == 2:
        sel = cv2.GaussianBlur(rng.random((64, 64)), (0, 0), 4) > 0.5
    elif kind == 3:
        sel = rng.random((64, 64)) > 0.5
    elif kind == 4:  # wood grain: wavy bands along v
        warp = cv2.GaussianBlur(rng.normal(0.0, 1.0, (64, 64)), (0, 0), 6) * 40.0
        sel = np.sin((u + warp) * 2 * np.pi / period) > 0.3
    else:  # tiles: a grout grid
        sel = (u % (2 * period) < 2) | (v % (2 * period) < 2)
    return np.where(sel[..., None], a, b).astype(np.uint8)


@dataclass
class TextureBank:
    """A fixed bank of procedural textures written once per process and loaded into each world."""

    count: int = 16
    seed: int = 0
    kinds: int = 4  # the first `kinds` patterns of `_texture_image` (6: wood grain and tiles too)
    _dir: tempfile.TemporaryDirectory = field(default_factory=tempfile.TemporaryDirectory, repr=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        self.paths = []
        for i in range(self.count):
            path = str(Path(self._dir.name) / f"texture_{i}.png")
            cv2.imwrite(path, cv2.cvtColor(_texture_image(i % self.kinds, rng), cv2.COLOR_RGB2BGR))
            self.paths.append(path)

    def load(self, physics: Physics) -> list[int]:
        """Texture ids for this world (call again after `Physics.reset`)."""
        return [physics.load_texture(p) for p in self.paths]


def random_appearance(spec: ObjectSpec, rng: np.random.Generator, texture_count: int,
                      texture_probability: float = 0.3) -> Appearance:
    h, s, v = rng.random(), rng.uniform(0.2, 1.0), rng.uniform(0.25, 1.0)
    rgba = (*colorsys.hsv_to_rgb(h, s, v), 1.0)
    textured = rng.random() < texture_probability and texture_count > 0
    texture = int(rng.integers(texture_count)) if textured else -1
    scale = None if spec.size_range_m is None else float(rng.uniform(*spec.size_range_m))
    return Appearance(scale=scale, rgba=rgba, texture=texture,
                      mass_kg=float(rng.uniform(0.05, 0.3)), friction=float(rng.uniform(0.7, 1.0)))


class ObjectLoader:
    """Loads specs into a world, scaling meshes and URDFs to the drawn size.

    Native sizes of URDFs are measured once in a private world, so loading never adds bodies to the
    caller's world and a scene depends only on its random draws, not on what was loaded before.
    """

    def __init__(self) -> None:
        self._native_extent: dict[str, float] = {}
        self._probe: Physics | None = None

    def close(self) -> None:
        if self._probe is not None:
            self._probe.close()
            self._probe = None

    def _native(self, spec: ObjectSpec) -> float:
        if spec.object_id not in self._native_extent:
            if spec.mesh:
                hull = simplified_hull(spec.mesh)
                extent = float(max(hull[:, :2].max(0) - hull[:, :2].min(0)))
            else:
                self._probe = self._probe or Physics()
                body = self._probe.load_urdf(spec.urdf, Pose((0.0, 0.0, 0.0)))
                lo, hi = self._probe.aabb(body)
                self._probe.remove_body(body)
                extent = float(max(hi[:2] - lo[:2]))
            self._native_extent[spec.object_id] = extent
        return self._native_extent[spec.object_id]

    def load(self, physics: Physics, spec: ObjectSpec, pose: Pose, appearance: Appearance,
             textures: list[int]) -> LoadedObject:
        """Procedural parts keep their size; meshes and URDFs get `appearance.scale` as largest horizontal extent
        (None: their own size)."""
        if spec.urdf or spec.mesh:
            scale = 1.0 if appearance.scale is None else appearance.scale / self._native(spec)
        if spec.urdf:
            body = physics.load_urdf(spec.urdf, pose, scale=scale)
        elif spec.mesh:
            hull = simplified_hull(spec.mesh) * scale
            centre = tuple(-hull.mean(0))  # body frame at the hull's centre, near the centre of mass
            collision = Part("mesh", vertices=tuple(map(tuple, hull)), position=centre)
            visual = Part("mesh", mesh_path=spec.mesh, mesh_scale=(scale,) * 3, position=centre)
            body = physics.create_body([collision], 0.1, pose, appearance.rgba, visual_parts=[visual])
        else:
            body = physics.create_body(list(spec.parts), 0.1, pose, appearance.rgba)
        if appearance.texture >= 0 and textures:  # the colour would tint the texture: keep it white
            physics.set_colour(body, (1.0, 1.0, 1.0, 1.0), texture=textures[appearance.texture % len(textures)])
        else:
            physics.set_colour(body, appearance.rgba)
        physics.set_dynamics(body, mass=appearance.mass_kg, lateralFriction=appearance.friction,
                             spinningFriction=0.002, rollingFriction=0.0001)
        return LoadedObject(body, spec, appearance)
