"""Dataset loaders (Cornell layout incl. the synthetic generator's output, Jacquard) and splits."""
from __future__ import annotations

from pathlib import Path

from model_export.datasets.cornell import load_cornell
from model_export.datasets.jacquard import GRASPS_SUFFIX, load_jacquard
from model_export.datasets.sample import DatasetFormatError, GraspSample

LAYOUTS = ("auto", "cornell", "jacquard")


def load_dataset(root: str | Path, layout: str = "auto") -> list[GraspSample]:
    """All labelled images under root; `auto` picks Jacquard when any `*_grasps.txt` exists."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetFormatError(f"{root}: dataset folder does not exist")
    if layout == "auto":
        layout = "jacquard" if next(root.rglob(f"*{GRASPS_SUFFIX}"), None) else "cornell"
    if layout == "cornell":
        samples = load_cornell(root)
    elif layout == "jacquard":
        samples = load_jacquard(root)
    else:
        raise ValueError(f"unknown layout {layout!r}; expected one of {LAYOUTS}")
    if not samples:
        raise DatasetFormatError(f"{root}: no {layout} images found")
    return samples


__all__ = ["LAYOUTS", "DatasetFormatError", "GraspSample", "load_dataset"]
