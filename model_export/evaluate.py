"""The rectangle metric of GG-CNN and GR-ConvNet, run through the serving decoder.

A prediction counts as correct when its top grasp (top-1; any of the top five for top-5) has
IoU > 0.25 with some positive rectangle and an angle within 30 degrees of it, angles mod pi.
Inputs come from `service.preprocess` and grasps from `service.postprocess.decode_grasps`, the
code the service runs, so a figure measured here is the figure the service delivers. Grasps and
rectangles are compared in model-input pixels; the crop is a uniform scale plus a shift, which
leaves IoU and angles unchanged, so this equals comparing them in frame pixels.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from model_export.datasets.sample import GraspSample
from model_export.example import Example, make_example
from model_export.grasp import GraspRectangle, grasp_matches
from service.manifest import OUTPUT_NAMES
from service.postprocess import PixelGrasp, PostprocessConfig, decode_grasps
from service.preprocess import PreprocessConfig, input_relief_m

METRIC = "top grasp has IoU > 0.25 with a positive rectangle and angle difference < 30 deg (mod pi)"
TOP_K = 5

# [N, C, S, S] float32 -> (q, cos2, sin2, width), each [N, 1, S, S]
Predictor = Callable[[np.ndarray], tuple[np.ndarray, ...]]


@dataclass(frozen=True)
class Score:
    top1: bool
    top5: bool
    grasps: list[PixelGrasp]


def score_maps(maps: tuple[np.ndarray, ...], example: Example, post: PostprocessConfig,
               pre: PreprocessConfig) -> Score:
    """Decode one image's [1, S, S] maps (widths measured in its input where the model does so) and check its
    top-1 and top-5 grasps against the positives."""
    q, cos2, sin2, width = (np.asarray(m)[0] for m in maps)
    grasps = decode_grasps(q, cos2, sin2, width, post, top_k=TOP_K, px_per_m=example.px_per_m,
                           height_m=input_relief_m(example.input, pre))
    hits = [grasp_matches(GraspRectangle.from_pixel_grasp(g), example.rectangles) for g in grasps]
    return Score(top1=bool(hits[:1] and hits[0]), top5=any(hits), grasps=grasps)


def evaluate(predict: Predictor, samples: list[GraspSample], mode: str, pre: PreprocessConfig,
             post: PostprocessConfig, batch_size: int = 4, progress: bool = True) -> dict:
    """Top-1 / top-5 accuracy over samples plus a per-image record."""
    records = []
    batches = range(0, len(samples), batch_size)
    for start in tqdm(batches, desc="evaluate", unit="batch", disable=not progress):
        chunk = samples[start:start + batch_size]
        examples = [make_example(sample, mode, pre) for sample in chunk]
        outputs = predict(np.stack([e.input for e in examples]))
        for i, (sample, example) in enumerate(zip(chunk, examples, strict=True)):
            score = score_maps(tuple(o[i] for o in outputs), example, post, pre)
            best = score.grasps[0] if score.grasps else None
            records.append({
                "image_id": sample.image_id,
                "top1": score.top1,
                "top5": score.top5,
                "grasp": None if best is None else {"u": best.u, "v": best.v, "angle": best.angle,
                                                    "width_px": best.width_px, "width_m": best.width_m,
                                                    "quality": best.quality},
            })
    n = len(records)
    return {
        "metric": METRIC,
        "images": n,
        "top1_accuracy": sum(r["top1"] for r in records) / n if n else 0.0,
        "top5_accuracy": sum(r["top5"] for r in records) / n if n else 0.0,
        "per_image": records,
    }


def torch_predictor(model, threads: int | None = None) -> Predictor:
    """Eval-mode torch forward pass as a numpy predictor."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    model.eval()

    def predict(x: np.ndarray) -> tuple[np.ndarray, ...]:
        with torch.no_grad():
            return tuple(t.numpy() for t in model(torch.from_numpy(x)))

    return predict


def onnx_predictor(path: str | Path, threads: int = 2) -> Predictor:
    """onnxruntime CPU session; the thread count is explicit because ORT otherwise takes every core."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    input_name = session.get_inputs()[0].name
    output_names = list(OUTPUT_NAMES)

    def predict(x: np.ndarray) -> tuple[np.ndarray, ...]:
        return tuple(session.run(output_names, {input_name: x}))

    return predict


def write_report(report: dict, path: str | Path) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(report, indent=1) + "\n")


def manifest_figures(report: dict) -> dict:
    """An `evaluate` report as a manifest keeps it: the figures, without the per-image records."""
    return {k: v for k, v in report.items() if k != "per_image"}


def record_evaluation(manifest_path: str | Path, key: str, report: dict) -> None:
    """Write `report` into a manifest's evaluation under `key`, in place of the single flat report an export with
    one `--evaluation` file leaves there (a new measurement replaces it); keyed reports and closed-loop figures stay."""
    path = Path(manifest_path)
    manifest = json.loads(path.read_text())
    evaluation = manifest.get("evaluation") or {}
    if "top1_accuracy" in evaluation:
        evaluation = {k: v for k, v in evaluation.items() if isinstance(v, dict)}
    evaluation[key] = manifest_figures(report)
    manifest["evaluation"] = evaluation
    path.write_text(json.dumps(manifest, indent=2) + "\n")
