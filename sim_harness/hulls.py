"""Convex hulls of mesh objects, small enough for PyBullet's collision shapes and cached per file: the catalogue
sizes objects to the gripper from them and the loader collides with them.
"""
from __future__ import annotations

import functools

import numpy as np
from scipy.spatial import ConvexHull


class UnusableMesh(ValueError):
    """A mesh with no finite vertices (pybullet_data ships a few): the scene draws another object instead."""


@functools.lru_cache(maxsize=4096)
def simplified_hull(mesh_path: str, max_points: int = 48) -> np.ndarray:
    """At most `max_points` vertices of the mesh's convex hull, spread by farthest-point sampling.

    PyBullet's contact cost grows with the hull's face count: a 700-vertex hull resting on the table
    costs 1 ms per step, which would make labelling ten times slower than the gripper trials need.
    """
    with open(mesh_path) as f:
        vertices = np.array([[float(x) for x in line.split()[1:4]] for line in f if line.startswith("v ")])
    vertices = vertices[np.isfinite(vertices).all(axis=1)] if len(vertices) else vertices.reshape(0, 3)
    if len(vertices) < 4:
        raise UnusableMesh(f"{mesh_path}: fewer than 4 finite vertices")
    hull = vertices[ConvexHull(vertices).vertices]
    if len(hull) <= max_points:
        return hull
    chosen = [int(np.argmax(np.linalg.norm(hull - hull.mean(0), axis=1)))]
    distance = np.linalg.norm(hull - hull[chosen[0]], axis=1)
    while len(chosen) < max_points:
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(hull - hull[chosen[-1]], axis=1))
    return hull[chosen]
