"""Jacquard dataset layout: `<id>/<i>_<id>_RGB.png`, `_perfect_depth.tiff` (or `_stereo_depth.tiff`)
and `_grasps.txt` with one `x;y;theta_deg;opening;jaw` line per grasp.

Jacquard measures theta clockwise as displayed (y down); conventions.md measures counter-clockwise,
so the angle is negated here, once. The object id is the `<id>` folder.
"""
from __future__ import annotations

import math
from pathlib import Path

from model_export.datasets.sample import DatasetFormatError, GraspSample
from model_export.grasp import GraspRectangle

GRASPS_SUFFIX = "_grasps.txt"
DEPTH_SUFFIXES = ("_perfect_depth.tiff", "_stereo_depth.tiff")


def load_jacquard(root: str | Path, depth_suffixes: tuple[str, ...] = DEPTH_SUFFIXES) -> list[GraspSample]:
    """Every image under root with RGB, a depth TIFF (first suffix found wins) and a grasps file."""
    root = Path(root)
    samples = []
    for grasps_path in sorted(root.rglob(f"*{GRASPS_SUFFIX}")):
        prefix = grasps_path.name[: -len(GRASPS_SUFFIX)]
        rgb_path = grasps_path.with_name(prefix + "_RGB.png")
        depth_path = next((grasps_path.with_name(prefix + s) for s in depth_suffixes
                           if grasps_path.with_name(prefix + s).exists()), None)
        if not rgb_path.exists() or depth_path is None:
            raise DatasetFormatError(f"{grasps_path}: missing {rgb_path.name} or a depth TIFF beside it")
        samples.append(GraspSample(
            image_id=grasps_path.parent.relative_to(root).joinpath(prefix).as_posix(),
            object_id=grasps_path.parent.name,
            rgb_path=rgb_path,
            depth_path=depth_path,
            positives=tuple(read_grasps(grasps_path)),
        ))
    return samples


def read_grasps(path: Path) -> list[GraspRectangle]:
    rectangles = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            x, y, theta_deg, opening, jaw = (float(v) for v in line.strip().split(";"))
        except ValueError:
            raise DatasetFormatError(f"{path}:{number}: expected 'x;y;theta_deg;opening;jaw', got {line!r}") from None
        rectangles.append(GraspRectangle.from_grasp(x, y, -math.radians(theta_deg), opening, jaw))
    return rectangles


def grasp_line(rectangle: GraspRectangle) -> str:
    """One `_grasps.txt` line for a rectangle (inverse of `read_grasps`)."""
    u, v = rectangle.centre
    return f"{u!r};{v!r};{-math.degrees(rectangle.angle)!r};{rectangle.opening!r};{rectangle.jaw!r}"
