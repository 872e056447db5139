"""Hard training shapes: the kinds of object the held-out misses are (long, heavy-ended, multi-part), drawn
procedurally in the spirit of EGAD so that there are many distinct ones, each fixed by its id.

- `composites/*`: two to four boxes and cylinders joined into one rigid body — hammers (a handle with a head at
  one end), bottles lying down (a wide body and a narrow neck), tools (a box with a bar), and random chains whose
  links meet at random angles in the plane. Non-convex as a whole; each part is its own convex collision shape, so
  no convex decomposition is needed.
- `superquadrics/*`: superellipsoids (|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) = 1 with exponents
  in [0.25, 1] (from box-like to ellipsoids: convex, so their hull is exact), up to 14 cm long and 7 cm across.
  Written as OBJ meshes once per process into a temporary folder and loaded at their own size.

The catalogue (`catalogue.py`) puts both in the `train_real` set; neither is ever a test object.
"""
from __future__ import annotations

import functools
import math
import tempfile
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from sim_harness.physics import Part

COMPOSITE_COUNTS = {"hammer": 40, "bottle": 30, "tool": 30, "chain": 60}
SUPERQUADRIC_COUNT = 120
LYING = tuple(Rotation.from_euler("y", 90, degrees=True).as_quat())  # a cylinder's axis along body x


def _bar(radius: float, length: float, x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> Part:
    """A cylinder lying along the direction `yaw` in the body's xy plane."""
    q = (Rotation.from_euler("z", yaw) * Rotation.from_quat(LYING)).as_quat()
    return Part("cylinder", radius=radius, length=length, position=(x, y, z), orientation=tuple(q))


def composite_parts(kind: str, rng: np.random.Generator) -> tuple[Part, ...]:
    """One composite of `kind`, body frame near its middle, z up."""
    if kind == "hammer":  # a thin handle; the head, wider than the handle, at one end
        length, r = rng.uniform(0.10, 0.17), rng.uniform(0.008, 0.014)
        head = (rng.uniform(0.02, 0.035), rng.uniform(0.05, 0.09), rng.uniform(0.02, 0.035))
        return _bar(r, length), Part.box(*head, x=length / 2 + head[0] / 2 - 0.004)
    if kind == "bottle":  # a wide body lying down with a narrow neck
        r, length = rng.uniform(0.022, 0.035), rng.uniform(0.07, 0.12)
        neck_r, neck = rng.uniform(0.008, 0.013), rng.uniform(0.025, 0.045)
        return _bar(r, length), _bar(neck_r, neck, x=length / 2 + neck / 2 - 0.002, z=neck_r - r)
    if kind == "tool":  # a box grip with a bar sticking out of it (a screwdriver, a brush)
        grip = (rng.uniform(0.04, 0.08), rng.uniform(0.018, 0.03), rng.uniform(0.018, 0.03))
        r, bar = rng.uniform(0.004, 0.009), rng.uniform(0.04, 0.10)
        return Part.box(*grip), _bar(r, bar, x=grip[0] / 2 + bar / 2 - 0.002, z=r - grip[2] / 2)
    if kind == "chain":  # 2-4 links end to end at random angles
        parts, x, y, heading = [], 0.0, 0.0, 0.0
        height = rng.uniform(0.015, 0.04)
        for _ in range(int(rng.integers(2, 5))):
            length, thick = rng.uniform(0.03, 0.08), rng.uniform(0.012, 0.03)
            cx, cy = x + math.cos(heading) * length / 2, y + math.sin(heading) * length / 2
            if rng.random() < 0.5:
                parts.append(Part.box(length, thick, height, cx, cy, yaw=heading))
            else:
                radius = min(thick, height) / 2
                parts.append(_bar(radius, length, cx, cy, radius - height / 2, yaw=heading))
            x, y = cx + math.cos(heading) * length / 2, cy + math.sin(heading) * length / 2
            heading += rng.uniform(-2.0, 2.0)
        mx, my = np.mean([q.position[0] for q in parts]), np.mean([q.position[1] for q in parts])
        return tuple(replace(q, position=(q.position[0] - mx, q.position[1] - my, q.position[2])) for q in parts)
    raise ValueError(f"unknown composite kind {kind!r}")


def superquadric_vertices(a: float, b: float, c: float, e1: float, e2: float,
                          steps: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a superellipsoid with half axes a, b, c (latitude-longitude grid)."""
    def power(x: np.ndarray, e: float) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    eta = np.linspace(-np.pi / 2, np.pi / 2, steps + 1)[1:-1]
    omega = np.linspace(-np.pi, np.pi, 2 * steps, endpoint=False)
    e, w = np.meshgrid(eta, omega, indexing="ij")
    ring = np.stack([a * power(np.cos(e), e1) * power(np.cos(w), e2), b * power(np.cos(e), e1) * power(np.sin(w), e2),
                     c * power(np.sin(e), e1)], axis=-1).reshape(-1, 3)
    vertices = np.vstack([ring, [[0.0, 0.0, -c], [0.0, 0.0, c]]])
    rows, cols = len(eta), len(omega)
    faces = []
    for i in range(rows - 1):
        for j in range(cols):
            p, q = i * cols + j, i * cols + (j + 1) % cols
            faces += [(p, q, q + cols), (p, q + cols, p + cols)]
    bottom, top = len(vertices) - 2, len(vertices) - 1
    for j in range(cols):
        faces.append((bottom, (j + 1) % cols, j))
        faces.append((top, (rows - 1) * cols + j, (rows - 1) * cols + (j + 1) % cols))
    return vertices, np.array(faces)


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"f {i + 1} {j + 1} {k + 1}" for i, j, k in faces]
    path.write_text("\n".join(lines) + "\n")


@functools.lru_cache(maxsize=1)
def _mesh_folder() -> tempfile.TemporaryDirectory:
    """One folder per process for the superquadric meshes (written from their ids; removed when the process ends)."""
    return tempfile.TemporaryDirectory(prefix="superquadrics_")


def superquadric_mesh(name: str) -> str:
    """The OBJ of superquadric `name`, written on first use; its shape is drawn from a generator seeded by the
    name."""
    path = Path(_mesh_folder().name) / f"{name}.obj"
    if not path.exists():
        rng = np.random.default_rng(zlib.crc32(f"superquadrics/{name}".encode()))
        a = rng.uniform(0.02, 0.07)
        b, c = rng.uniform(0.01, min(a, 0.035)), rng.uniform(0.01, 0.035)
        _write_obj(path, *superquadric_vertices(a, b, c, rng.uniform(0.25, 1.0), rng.uniform(0.25, 1.0)))
    return str(path)
