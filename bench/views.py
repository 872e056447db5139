"""`views`: what seeing the whole frame costs. Per-request latency and throughput of the in-process pipeline on
640 x 480 frames at 35 / 45 / 55 / 70 cm, the whole frame at the trained scale (`view: whole`, the default) beside
one trained-size square at its centre (`view: square`, what the service answered before), measured in one run,
interleaved, on the model that serves the mode (an int8 variant where it does). The frames hold 1-3 boxes near the
centre, where the network runs on the window around them (`service.occupied`); `whole_spread` is the whole view of
frames with a box near each corner, whose window is the whole view: the cost when a table is full.

The whole view's input is the frame's rectangle at the trained scale (0.82 mm per model pixel), so its cost grows
with the frame's area at that scale, i.e. with the height: the table gives each height's input (width x height in
model pixels; `input_px` is its longer side) beside the time. Goal: the whole frame at 45 cm in at most 2.5x the
square's time.
"""
from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from bench.context import BenchContext
from bench.frames import BenchFrame, synthetic_frame
from bench.report import PressureWindow, latency_summary, table, write_result
from service.metrics import Metrics
from service.pipeline import GraspPipeline
from service.preprocess import choose_crop
from service.registry import Registry

HEIGHTS_M = (0.35, 0.45, 0.55, 0.70)
VIEWS = ("square", "whole", "whole_spread")  # the third: the whole view of frames with boxes near every corner
GOAL_RATIO_45 = 2.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--heights", type=float, nargs="+", default=list(HEIGHTS_M),
                        help="camera heights in metres (default 0.35 0.45 0.55 0.70)")


def run(ctx: BenchContext) -> dict:
    args = ctx.args
    settings = ctx.settings()
    registry = Registry.load(ctx.models_dir, settings)
    pipeline = GraspPipeline(registry, settings, Metrics())
    rng = np.random.default_rng(args.seed)
    heights = getattr(args, "heights", list(HEIGHTS_M))
    rows = []
    try:
        with ThreadPoolExecutor(settings.max_in_flight) as pool:
            for height in heights:
                count = max(2, args.frames // 2)
                frames = [synthetic_frame(rng, height) for _ in range(count)]
                spread = [synthetic_frame(rng, height, spread=True) for _ in range(count)]
                bodies = {view: [f.multipart(top_k=1, view=view.split("_")[0], mode=args.mode)
                                 for f in (spread if view == "whole_spread" else frames)] for view in VIEWS}
                for view in VIEWS:  # warm-up: each input size once
                    for body, content_type in bodies[view]:
                        pipeline.run(body, content_type.encode(), time.perf_counter())
                shapes = {view: input_shape(registry, args.mode, frames[0], view != "square") for view in VIEWS}
                rows += measure_height(pipeline, pool, bodies, shapes, height, ctx.seconds)
    finally:
        pipeline.close()
    by = {(r["height_m"], r["view"]): r for r in rows}
    ratios = {f"{h:.2f}": round(by[(h, "whole")]["p50_ms"] / by[(h, "square")]["p50_ms"], 2) for h in heights}
    spread = {f"{h:.2f}": round(by[(h, "whole_spread")]["p50_ms"] / by[(h, "square")]["p50_ms"], 2) for h in heights}
    print(table(rows, ["height_m", "view", "model", "input_shape", "p50_ms", "p95_ms", "requests_per_s",
                       "concurrent_per_s"]))
    result = {**ctx.common(), "rows": rows, "whole_over_square_p50": ratios, "spread_over_square_p50": spread,
              "goal_at_45cm": GOAL_RATIO_45}
    if "0.45" in ratios:
        result["goal_met"] = ratios["0.45"] <= GOAL_RATIO_45
        print(f"whole / square at 45 cm: {ratios['0.45']}x (goal <= {GOAL_RATIO_45}x); boxes at every corner: "
              f"{spread['0.45']}x")
    write_result(ctx.out_dir, "views", result)
    return result


def input_shape(registry: Registry, mode: str, frame: BenchFrame, whole: bool) -> tuple[int, int]:
    """Width and height, in pixels, of the input the network gets for this frame and view."""
    model = registry.choose(mode, True)
    focal = (frame.intrinsics["fx"] + frame.intrinsics["fy"]) / 2
    crop = choose_crop(frame.depth_m, model.manifest.preprocess, focal, None, whole and model.any_size)
    return crop.out_width, crop.out_height


def measure_height(pipeline: GraspPipeline, pool: ThreadPoolExecutor, bodies: dict, shapes: dict, height: float,
                   seconds: float) -> list[dict]:
    """Lone requests, the two views interleaved so that both see the same machine, then each view at
    concurrency 4 (throughput)."""
    latencies: dict[str, list[float]] = {view: [] for view in VIEWS}
    answers: dict[str, dict] = {}
    with PressureWindow() as window:
        deadline = time.perf_counter() + seconds * len(VIEWS)
        k = 0
        while time.perf_counter() < deadline or min(len(v) for v in latencies.values()) < 5:
            for view in VIEWS:
                body, content_type = bodies[view][k % len(bodies[view])]
                t = time.perf_counter()
                answers[view] = pipeline.run(body, content_type.encode(), t)
                latencies[view].append(time.perf_counter() - t)
            k += 1
    rows = []
    for view in VIEWS:
        encoded = [(b, ct.encode()) for b, ct in bodies[view]]
        started, n = time.perf_counter(), 0
        while time.perf_counter() - started < seconds or n < 8:
            jobs = [pool.submit(pipeline.run, *encoded[(n + i) % len(encoded)], time.perf_counter()) for i in range(4)]
            for job in jobs:
                job.result()
            n += 4
        concurrent = n / (time.perf_counter() - started)
        stats = latency_summary(latencies[view])
        rows.append({"height_m": height, "view": view, "model": answers[view]["model"]["name"],
                     "input_px": max(shapes[view]), "input_shape": "x".join(map(str, shapes[view])),
                     "p50_ms": stats["p50_ms"], "p95_ms": stats["p95_ms"],
                     "requests_per_s": round(1000.0 / stats["p50_ms"], 2), "concurrent_per_s": round(concurrent, 2),
                     "n": stats["n"], "cpu_pressure": window.to_dict()})
    return rows
