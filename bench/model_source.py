"""Which model a benchmark measures: the trained one in `--models DIR`, or a stand-in of the same cost.

Benchmarks measure the rgbd UG-Net V2 of `--models` (default service/models). Where that folder holds no trained
model yet, a randomly initialised UG-Net V2 is exported with `model_export.export` into a scratch folder: the
same graph and the same arithmetic, so its timings are the trained model's (only accuracy differs, and no
benchmark here measures accuracy). Results record which source was used. int8 / fp16 variants come from the
folder when found there, else are made from the measured model by `model_export.quantize`.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.manifest import Manifest, ManifestError


@dataclass(frozen=True)
class ModelFiles:
    manifest_path: Path
    manifest: Manifest
    source: str  # "trained, in DIR/" or "random-init stand-in" or "made here from ..."
    folder: Path | None = None  # where a trained model was found; its variants are looked for there

    @property
    def onnx_path(self) -> Path:
        return self.manifest.onnx_path(self.manifest_path)

    def describe(self) -> dict:
        m = self.manifest
        return {"name": m.name, "mode": m.mode, "arch": m.arch, "variant": m.training.get("variant", "fp32"),
                "sha256": m.sha256[:12], "onnx_bytes": self.onnx_path.stat().st_size, "source": self.source}


def shown(folder: Path) -> str:
    """A folder as a reader can find it: relative to the working directory when inside it, else by name."""
    try:
        return folder.resolve().relative_to(Path.cwd()).as_posix()
    except ValueError:
        return folder.name


def find_model(models_dir: Path, mode: str = "rgbd", variant: str | None = None,
               arch: str = "ugnet_v2") -> ModelFiles | None:
    """The first model of that architecture, mode and variant (None = the float32 original) whose checksum
    holds."""
    if not models_dir.is_dir():
        return None
    for path in sorted(models_dir.glob("*.json")):
        try:
            manifest = Manifest.load(path)
            manifest.verify(path)
        except ManifestError:
            continue
        if manifest.mode == mode and manifest.arch == arch and manifest.training.get("variant") == variant:
            return ModelFiles(path, manifest, f"trained, in {shown(models_dir)}/", models_dir)
    return None


def random_model(scratch: Path, mode: str = "rgbd", arch: str = "ugnet_v2", seed: int = 0) -> ModelFiles:
    """Export a randomly initialised network through the real export path (checkpoint -> ONNX + manifest)."""
    import torch

    from model_export.checkpoint import save_checkpoint
    from model_export.export import export
    from model_export.network import build_network
    from service.manifest import MODES
    from service.postprocess import PostprocessConfig
    from service.preprocess import PreprocessConfig

    scratch.mkdir(parents=True, exist_ok=True)
    stem = f"bench_{mode}" if arch == "ugnet_v2" else f"bench_{arch}_{mode}"
    onnx_path = scratch / f"{stem}.onnx"
    if onnx_path.with_suffix(".json").exists():
        manifest = Manifest.load(onnx_path.with_suffix(".json"))
        return ModelFiles(onnx_path.with_suffix(".json"), manifest, "random-init stand-in")
    torch.manual_seed(seed)
    network = build_network(arch, MODES[mode])
    state = {"model": network.state_dict(), "arch": arch, "mode": mode,
             "preprocess": PreprocessConfig().to_dict(), "postprocess": PostprocessConfig().to_dict(),
             "training": {"data": "none: random initial weights, for timing only", "seed": seed},
             "split": {"val": []}, "best": {}}
    checkpoint = scratch / f"{stem}.pt"
    save_checkpoint(checkpoint, state)
    manifest = export(checkpoint, onnx_path, name=stem, version="random-init")
    return ModelFiles(onnx_path.with_suffix(".json"), manifest, "random-init stand-in")


def resolve_model(models_dir: Path, scratch: Path, mode: str = "rgbd") -> ModelFiles:
    found = find_model(models_dir, mode)
    if found is not None:
        return found
    print(f"no {mode} model in {models_dir.name}/: timing a randomly initialised UG-Net V2 (same graph, same cost)")
    return random_model(scratch, mode)


def resolve_variant(model: ModelFiles, scratch: Path, variant: str,
                    calibration: list[np.ndarray]) -> ModelFiles:
    """A variant of the same mode beside `model`, or one made here from it (int8 calibrated on `calibration`)."""
    from model_export.quantize import make_variant

    if model.folder is not None:
        found = find_model(model.folder, model.manifest.mode, variant)
        if found is not None:
            return found
    path = scratch / f"{model.onnx_path.stem}_{variant}.json"
    if path.exists():
        return ModelFiles(path, Manifest.load(path), f"made here from {model.manifest.name}")
    onnx_path, manifest = make_variant(model.onnx_path, variant, calibration, out_dir=scratch)
    return ModelFiles(onnx_path.with_suffix(".json"), manifest, f"made here from {model.manifest.name}")


def serving_folder(model: ModelFiles, scratch: Path) -> Path:
    """A folder holding only this model, so a server started on it serves exactly what is being measured."""
    folder = scratch / f"serve_{model.manifest.name}"
    folder.mkdir(parents=True, exist_ok=True)
    for src in (model.manifest_path, model.onnx_path):
        dst = folder / src.name
        if not dst.exists():
            shutil.copyfile(src, dst)
    return folder

