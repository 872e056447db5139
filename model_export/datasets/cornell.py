"""Cornell grasp dataset layout, as published and as the synthetic generator writes it.

Per image `pcdXXXX`: `pcdXXXXr.png` (RGB), `pcdXXXXd.tiff` (float32 metres) or, when the TIFF is
absent, the point cloud `pcdXXXX.txt` (PCD v0.7 ascii), and `pcdXXXXcpos.txt` / `pcdXXXXcneg.txt`
(4 "x y" lines per rectangle). Published Cornell puts them in folders 01..10; any folder depth is
accepted. The generator adds `pcdXXXXmeta.json` ("intrinsics", "T_base_camera", "height_m",
"object_ids", first = the main object, used for object-wise splits; "positive_width_m", each positive's jaw
opening at contact in cpos order, the metric width label; "positive_robust", where `sim_harness robust-labels`
has run, each positive's share of perturbed re-tests that held, in cpos order); its other extras
(`pcdXXXXd_clean.tiff`, `pcdXXXXmask.png`) are not inputs and are ignored by the strict names below.
"""
from __future__ import annotations

import json
import re
import warnings
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from model_export.datasets.sample import DatasetFormatError, GraspSample
from model_export.grasp import GraspRectangle

RGB_NAME = re.compile(r"^pcd(\d+)r\.png$")


def load_cornell(root: str | Path) -> list[GraspSample]:
    """Every image under root with an RGB file and a positive-rectangle file, sorted by id."""
    root = Path(root)
    samples = []
    for rgb_path in sorted(root.rglob("pcd*r.png")):
        match = RGB_NAME.match(rgb_path.name)
        if not match:
            continue
        stem = rgb_path.with_name(f"pcd{match.group(1)}")
        pos_path = Path(f"{stem}cpos.txt")
        if not pos_path.exists():
            continue
        neg_path = Path(f"{stem}cneg.txt")
        meta_path = Path(f"{stem}meta.json")
        meta = _read_meta(meta_path) if meta_path.exists() else {}
        object_ids = meta.get("object_ids") or []
        tiff_path, pcd_path = Path(f"{stem}d.tiff"), Path(f"{stem}.txt")
        if tiff_path.exists():
            depth_path, reader = tiff_path, None
        elif pcd_path.exists():
            depth_path, reader = pcd_path, partial(depth_from_pcd_cached, rgb_path=rgb_path)
        else:
            raise DatasetFormatError(f"{rgb_path}: neither {tiff_path.name} nor {pcd_path.name} exists")
        positives = tuple(read_rectangles(pos_path))
        widths = meta.get("positive_width_m")
        if widths is not None and len(widths) != len(positives):
            raise DatasetFormatError(f"{meta_path}: positive_width_m has {len(widths)} widths for "
                                     f"{len(positives)} rectangles in {pos_path.name}")
        robust = meta.get("positive_robust")
        if robust is not None and len(robust) != len(positives):
            raise DatasetFormatError(f"{meta_path}: positive_robust has {len(robust)} values for "
                                     f"{len(positives)} rectangles in {pos_path.name}")
        samples.append(GraspSample(
            image_id=stem.relative_to(root).as_posix(),
            object_id=str(object_ids[0]) if object_ids else None,
            rgb_path=rgb_path,
            depth_path=depth_path,
            positives=positives,
            negatives=tuple(read_rectangles(neg_path)) if neg_path.exists() else (),
            meta=meta,
            depth_reader=reader,
            positive_widths_m=None if widths is None else tuple(float(w) for w in widths),
            positive_robust=None if robust is None else tuple(float(r) for r in robust),
            mask_path=mask_path if (mask_path := Path(f"{stem}mask.png")).exists() else None,
        ))
    return samples


def read_rectangles(path: Path) -> list[GraspRectangle]:
    """Rectangles of a cpos/cneg file; a rectangle with a NaN corner is skipped with a warning."""
    corners: list[tuple[float, float]] = []
    first_lines: list[int] = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        fields = line.split()
        try:
            if len(fields) != 2:
                raise ValueError
            x, y = float(fields[0]), float(fields[1])
        except ValueError:
            raise DatasetFormatError(f"{path}:{number}: expected 'x y', got {line!r}") from None
        if len(corners) % 4 == 0:
            first_lines.append(number)
        corners.append((x, y))
    if len(corners) % 4:
        raise DatasetFormatError(f"{path}:{first_lines[-1]}: rectangle has {len(corners) % 4} of 4 corners")
    rectangles = []
    for index, first_line in enumerate(first_lines):
        points = np.array(corners[4 * index: 4 * index + 4])
        if not np.isfinite(points).all():
            warnings.warn(f"{path}:{first_line}: skipping rectangle with NaN corners", stacklevel=2)
            continue
        rectangles.append(GraspRectangle(points))
    return rectangles


def write_rectangles(path: Path, rectangles: list[GraspRectangle]) -> None:
    """Cornell text format; repr() floats so that reading back gives the same numbers exactly."""
    lines = [f"{x!r} {y!r}" for rectangle in rectangles for x, y in rectangle.points.tolist()]
    path.write_text("\n".join(lines) + "\n")


def _read_meta(path: Path) -> dict:
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetFormatError(f"{path}:{exc.lineno}: {exc.msg}") from None
    if not isinstance(meta, dict):
        raise DatasetFormatError(f"{path}: expected a JSON object")
    return meta


def depth_from_pcd(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """Depth image from a Cornell PCD file, the way GG-CNN and GR-ConvNet generate their TIFFs.

    Each point's `index` field is the pixel (row * width + col) the Kinect registered it to, so no
    intrinsics are needed; the value is the point's distance from the camera, millimetres -> metres.
    Pixels without a point stay 0 (no reading).
    """
    lines = path.read_text().splitlines()
    fields: list[str] = []
    data_line = None
    for number, line in enumerate(lines, start=1):
        key, _, value = line.partition(" ")
        if key == "FIELDS":
            fields = value.split()
        elif key == "DATA":
            if value.strip() != "ascii":
                raise DatasetFormatError(f"{path}:{number}: only ascii PCD data is supported, got {value!r}")
            data_line = number
            break
    if data_line is None or not {"x", "y", "z", "index"} <= set(fields):
        raise DatasetFormatError(f"{path}: not a PCD file with FIELDS x y z ... index and DATA ascii")
    columns = [fields.index(name) for name in ("x", "y", "z", "index")]
    points = []
    for number, line in enumerate(lines[data_line:], start=data_line + 1):
        values = line.split()
        if not values:
            continue
        if len(values) != len(fields):
            raise DatasetFormatError(f"{path}:{number}: expected {len(fields)} values, got {len(values)}")
        try:
            points.append([float(values[c]) for c in columns])
        except ValueError:
            raise DatasetFormatError(f"{path}:{number}: non-numeric value in {line!r}") from None
    depth = np.zeros(shape, np.float32)
    if points:
        cloud = np.array(points)
        index = cloud[:, 3].astype(np.int64)
        inside = (index >= 0) & (index < shape[0] * shape[1])
        range_m = np.linalg.norm(cloud[inside, :3], axis=1) / 1000.0
        depth.reshape(-1)[index[inside]] = range_m
    depth[~np.isfinite(depth)] = 0.0
    return depth


def depth_from_pcd_cached(path: Path, rgb_path: Path) -> np.ndarray:
    """Parse the point cloud once and keep `pcdXXXXd.tiff` beside it, as the community scripts do.

    The depth image takes the shape of the registered RGB image. Parsing takes about a second per
    image, which would otherwise dominate every epoch; a read-only folder just means parsing again.
    """
    rgb = cv2.imread(str(rgb_path), cv2.IMREAD_UNCHANGED)
    if rgb is None:
        raise DatasetFormatError(f"{rgb_path}: cannot read image")
    depth = depth_from_pcd(path, rgb.shape[:2])
    cv2.imwrite(str(path.with_name(path.stem + "d.tiff")), depth)
    return depth
