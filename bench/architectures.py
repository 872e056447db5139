"""`architectures`: UG-Net V2 beside the GG-CNN2 and GR-ConvNet baselines on the same frames (Table II).

Per architecture: parameters, multiply-accumulates per frame, ONNX size, raw session.run latency, and planning
time through the service's in-process pipeline (multipart body in, grasps out), with the offline accuracy its
manifest records. Trained models are looked up in the --models folder and the --baselines folders (and their
subfolders); an architecture with no trained model there is timed as a random-init stand-in of the same graph,
which the result says. Rungs run in short mirrored passes so drifting machine load hits every model alike.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import onnxruntime as ort

from bench.context import BenchContext
from bench.flops import model_macs
from bench.ladder import pipeline_call, session_call
from bench.load import Call, LoadResult, closed_loop
from bench.model_source import ModelFiles, find_model, random_model, serving_folder
from bench.report import PressureWindow, latency_summary, table, write_result
from service.registry import session_options

ARCHS = ("ugnet_v2", "ggcnn2", "grconvnet")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--baselines", type=Path, nargs="*", default=[Path("runs/baselines")],
                        help="folders (searched with their subfolders) holding trained baseline models "
                             "(default runs/baselines, where scripts/train_baselines.sh exports them)")
    parser.add_argument("--archs", nargs="+", choices=ARCHS, default=list(ARCHS),
                        help="architectures to compare (default: all three)")


def model_folders(models_dir: Path, baselines: list[Path]) -> list[Path]:
    folders = [models_dir]
    for root in baselines:
        if root.is_dir():
            folders += [root, *sorted(p for p in root.rglob("*") if p.is_dir())]
    return folders


def find_arch(folders: list[Path], scratch: Path, mode: str, arch: str) -> ModelFiles:
    for folder in folders:
        found = find_model(folder, mode, arch=arch)
        if found is not None:
            return found
    print(f"no trained {arch} {mode} model found: timing a random-init stand-in (same graph, same cost)")
    return random_model(scratch, mode, arch)


def describe(model: ModelFiles) -> dict:
    m = model.manifest
    evaluation = m.evaluation or {}
    return {"arch": m.arch, **model.describe(), "parameters": m.parameters,
            "gmac_per_frame": round(model_macs(model) / 1e9, 3),
            "onnx_mb": round(model.onnx_path.stat().st_size / 1e6, 2),
            "top1_image_wise": evaluation.get("image_wise", {}).get("top1_accuracy"),
            "top1_object_wise": evaluation.get("object_wise", {}).get("top1_accuracy")}


def run(ctx: BenchContext) -> dict:
    folders = model_folders(ctx.models_dir, getattr(ctx.args, "baselines", [Path("runs/baselines")]))
    archs = getattr(ctx.args, "archs", ARCHS)
    models = [find_arch(folders, ctx.scratch, ctx.args.mode, arch) for arch in archs]
    bodies = [f.multipart() for f in ctx.frames]
    options: ort.SessionOptions = session_options(ctx.settings())
    calls: list[tuple[str, int, Call]] = []
    closers = []
    for i, model in enumerate(models):
        calls.append(("raw", i, session_call(model, ctx.inputs_for(model), options)))
        pipe, close = pipeline_call(ctx, serving_folder(model, ctx.scratch), bodies)
        calls.append(("pipeline", i, pipe))
        closers.append(close)
    passes = max(2, 2 * round(ctx.seconds))
    results: dict[tuple[str, int], list[LoadResult]] = {}
    with PressureWindow() as pressure:
        for k in range(passes):
            for rung, i, call in calls if k % 2 == 0 else calls[::-1]:
                results.setdefault((rung, i), []).append(closed_loop(call, 1, ctx.seconds / passes, 3))
    for close in closers:
        close()
    rows = []
    for i, model in enumerate(models):
        row = describe(model)
        for rung in ("raw", "pipeline"):
            lat = latency_summary([t for r in results[(rung, i)] for t in r.latencies_s])
            row[f"{rung}_p50_ms"], row[f"{rung}_p95_ms"] = lat["p50_ms"], lat["p95_ms"]
        rows.append(row)
    print(table(rows, ["arch", "name", "source", "parameters", "gmac_per_frame", "onnx_mb", "raw_p50_ms",
                       "pipeline_p50_ms", "top1_image_wise", "top1_object_wise"]))
    result = {**ctx.common(), "mode": ctx.args.mode, "seconds_per_rung": ctx.seconds, "rows": rows,
              "pressure": pressure.to_dict()}
    path = write_result(ctx.out_dir, "architectures", result)
    print(f"wrote {path}")
    return result
