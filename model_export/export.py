"""Checkpoint -> NAME.onnx + NAME.json, the pair the service loads and nothing else.

The ONNX graph has input "input" [N, C, S, S] and outputs "q", "cos2", "sin2", "width"
[N, 1, S, S] with a dynamic batch axis. Export refuses to write a manifest unless onnxruntime
reproduces the torch outputs to `PARITY_TOLERANCE` on a random batch, so a shipped file is never
one that merely loads. The manifest records the pre/postprocessing constants from the checkpoint,
the training data and the measured evaluation figures; NAME.pt beside them holds the torch weights (no optimiser
state), for fine-tuning with `train --init-from NAME.pt`.
"""
from __future__ import annotations

import json
import logging
import warnings
from dataclasses import replace
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch

from model_export.checkpoint import configs_from_checkpoint, load_checkpoint, model_from_checkpoint, save_weights
from model_export.evaluate import manifest_figures, onnx_predictor
from model_export.graph import any_input_size, fuse_output_heads
from model_export.network import count_parameters
from service.manifest import INPUT_NAME, MODES, OUTPUT_NAMES, Manifest, sha256_file

OPSET = 18
PARITY_TOLERANCE = 1e-4


def export_onnx(model: torch.nn.Module, in_channels: int, input_size: int, path: str | Path,
                opset: int = OPSET) -> None:
    """Write the graph with all weights inside one file (no external data), its output heads fused into one
    convolution (`model_export.graph`)."""
    model.eval()
    example = torch.rand(2, in_channels, input_size, input_size)
    batch = torch.export.Dim("batch", min=1, max=1024)
    # The exporter logs one line per torchvision op it cannot register; this package never uses them.
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # deprecation notices from torch's own tracer
        torch.onnx.export(model, (example,), str(path), input_names=[INPUT_NAME], output_names=list(OUTPUT_NAMES),
                          opset_version=opset, dynamo=True, external_data=False, verbose=False,
                          dynamic_shapes={"x": {0: batch}})
    graph = onnx.load(str(path))
    if fuse_output_heads(graph) + any_input_size(graph):
        onnx.save(graph, str(path))


def parity(model: torch.nn.Module, onnx_path: str | Path, x: np.ndarray) -> float:
    """Largest absolute difference between torch and onnxruntime outputs on x."""
    with torch.no_grad():
        expected = [t.numpy() for t in model(torch.from_numpy(x))]
    actual = onnx_predictor(onnx_path)(x)
    return max(float(np.max(np.abs(a - e))) for a, e in zip(actual, expected, strict=True))


def evaluation_summary(state: dict[str, Any], report_paths: list[str | Path] | None) -> dict[str, Any]:
    """Figures for the manifest: `evaluate` reports when given (keyed by file stem when several), else the
    checkpoint's validation figures."""
    if report_paths:
        reports = {Path(p).stem: json.loads(Path(p).read_text()) for p in report_paths}
        trimmed = {stem: manifest_figures(r) for stem, r in reports.items()}
        return next(iter(trimmed.values())) if len(trimmed) == 1 else trimmed
    best = state.get("best") or {}
    return {"subset": "val", "images": len(state["split"]["val"]), "top1_accuracy": best.get("val_top1"),
            "top5_accuracy": best.get("val_top5"), "val_loss": best.get("val_loss"), "epoch": best.get("epoch")}


def package_version() -> str:
    try:
        return metadata.version("ugnet-grasp")
    except metadata.PackageNotFoundError:
        return "0"


def export(checkpoint: str | Path, out: str | Path, evaluation: list[str | Path] | None = None,
           name: str | None = None, version: str | None = None, seed: int = 0, width: str = "measured",
           select_sigma: float | None = None) -> Manifest:
    """Export, verify parity, and write the manifest beside the ONNX file. `width` (metric models): "measured"
    makes the service measure the opening in the input's relief, "network" read it from the width map; `select_sigma`
    sets the smoothing of Q that grasps are picked on (a decoding choice made on validation images)."""
    out = Path(out)
    if out.suffix != ".onnx":
        raise ValueError(f"{out}: the output must be a .onnx path")
    out.parent.mkdir(parents=True, exist_ok=True)
    state = load_checkpoint(checkpoint)
    model = model_from_checkpoint(state)
    pre, post = configs_from_checkpoint(state)
    if post.width_max_m is not None:
        post = replace(post, measure_width=width == "measured")
    if select_sigma is not None:
        post = replace(post, select_sigma=select_sigma)
    channels = MODES[state["mode"]]
    export_onnx(model, channels, pre.input_size, out)
    x = np.random.default_rng(seed).random((2, channels, pre.input_size, pre.input_size), dtype=np.float32)
    diff = parity(model, out, x)
    if diff > PARITY_TOLERANCE:
        out.unlink()
        raise RuntimeError(f"onnxruntime differs from torch by {diff:.2e} > {PARITY_TOLERANCE}; nothing written")
    sha = sha256_file(out)
    manifest = Manifest(
        name=name or out.stem, mode=state["mode"], onnx_file=out.name, sha256=sha,
        version=version or f"{package_version()}+{sha[:12]}", arch=state["arch"],
        input_size=pre.input_size, preprocess=pre, postprocess=post, parameters=count_parameters(model),
        opset=OPSET, training={**state["training"], "checkpoint": Path(checkpoint).name},
        evaluation={**evaluation_summary(state, evaluation), "onnx_parity_max_abs_diff": diff},
    )
    manifest.save(out.with_suffix(".json"))
    save_weights(state, out.with_suffix(".pt"))
    return manifest
