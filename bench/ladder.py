"""`ladder`: the same frames up the stack, rung by rung, at concurrency 1, 2, 4 and 8.

Rungs: raw `session.run` on prepared inputs (the service's session options, and a 1-thread session whose
concurrent callers may use the cores better), int8 raw (both kinds: the service times a variant at both operating
points, see `service.variants`), fp16 raw, torch eager of the same network, the in-process
pipeline (raw body bytes -> response dict, on the service's worker pool), and HTTP multipart and HTTP JSON
against `python -m service` in a subprocess (and, at concurrency 1, multipart with raw 16UC1 / rgb8 images
instead of PNG: what decoding costs). The server gives a lone request every core and concurrent requests one core
each (`service.cores`), so its concurrency-4 rung is compared with the best raw rung of either kind.
The difference between two rungs is the cost of what the upper one adds. Concurrency 1 is measured in short
passes in alternating order (A B C ... C B A A B C ...) so that a machine growing busier or quieter during the run
biases no rung; higher concurrency runs every rung back to back. The server runs its shipped settings, whose
admission queue serves every level up to concurrency 8 (a 503 would show in the level's statuses); the
server's CPU time and RSS are recorded per level.
Goals are ratios of this one run (see GOALS).
"""
from __future__ import annotations

import argparse
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort
from tqdm import tqdm

from bench.context import BenchContext
from bench.load import Call, HttpCaller, LoadResult, closed_loop
from bench.model_source import ModelFiles, serving_folder
from bench.report import PressureWindow, latency_summary, pyplot, save_figure, table, write_result
from bench.server import ProcessMonitor, ServiceProcess
from service.metrics import Metrics
from service.pipeline import GraspPipeline
from service.registry import Registry, session_options

CONCURRENCY = (1, 2, 4, 8)
# ratio name: (comparison, goal); latency ratios are of p50 at concurrency 1
GOALS = {
    "http_multipart_p50_over_raw_p50": ("<=", 1.15),
    "http_json_p50_over_raw_p50": ("<=", 1.3),
    "http_multipart_rps_c4_over_best_raw_rps": (">=", 0.9),
    "ort_speedup_over_torch_eager": (">=", 1.5),
    "int8_speedup_over_fp32": (">=", 1.5),
    "int8_loaded_speedup_over_fp32": (">=", 1.5),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--concurrency", type=int, nargs="+", default=list(CONCURRENCY),
                        help="closed-loop callers per level (default 1 2 4 8; 1 is always measured)")


@dataclass
class Rung:
    name: str
    call: Call
    concurrencies: tuple[int, ...]
    server: ServiceProcess | None = None  # HTTP rungs: whose CPU and RSS to record


def session_call(model: ModelFiles, inputs: list[np.ndarray], options: ort.SessionOptions) -> Call:
    session = ort.InferenceSession(str(model.onnx_path), options, providers=["CPUExecutionProvider"])
    name = model.manifest.input_name

    def call(index: int, n: int) -> int:
        session.run(None, {name: inputs[(index + n) % len(inputs)]})
        return 200

    return call


def torch_call(model: ModelFiles, inputs: list[np.ndarray], threads: int) -> Call:
    """The same architecture in torch eager mode (random weights: cost does not depend on their values)."""
    import torch

    from model_export.network import build_network

    torch.set_num_threads(threads)
    network = build_network(model.manifest.arch, model.manifest.n_channels).eval()
    tensors = [torch.from_numpy(x) for x in inputs]

    def call(index: int, n: int) -> int:
        with torch.inference_mode():
            network(tensors[(index + n) % len(tensors)])
        return 200

    return call


def pipeline_call(ctx: BenchContext, folder: Path, bodies: list[tuple[bytes, str]]) -> tuple[Call, Callable]:
    """GraspPipeline.run on raw bodies, submitted to a pool as large as the service's worker pool."""
    import time

    settings = ctx.settings(model_dir=folder)
    registry = Registry.load(folder, settings)
    pipeline = GraspPipeline(registry, settings, Metrics())
    workers = ThreadPoolExecutor(settings.max_in_flight)
    encoded = [(b, ct.encode()) for b, ct in bodies]

    def call(index: int, n: int) -> int:
        body, content_type = encoded[(index + n) % len(encoded)]
        workers.submit(pipeline.run, body, content_type, time.perf_counter()).result()
        return 200

    def close() -> None:
        workers.shutdown()
        pipeline.close()

    return call, close


@dataclass
class Level:
    """All passes of one rung at one concurrency; percentiles are read from the union of their latencies."""

    rung: str
    concurrency: int
    results: list[LoadResult]
    monitors: list[dict]

    def to_dict(self) -> dict:
        latencies = [t for r in self.results for t in r.latencies_s]
        statuses: Counter = sum((r.statuses for r in self.results), Counter())
        wall = sum(r.wall_s for r in self.results)
        out = {"rung": self.rung, "concurrency": self.concurrency, **latency_summary(latencies),
               "requests_per_s": round(statuses.get(200, 0) / wall, 3) if wall else 0.0,
               "statuses": {str(k): v for k, v in sorted(statuses.items())}, "passes": len(self.results),
               "errors": [e for r in self.results for e in r.errors][:5]}
        if self.monitors:
            cpu = sum(m["server_cpu_s"] for m in self.monitors)
            out.update(server_cpu_s=round(cpu, 3), server_cores_busy=round(cpu / wall, 2) if wall else None,
                       server_peak_rss_mb=max(m["server_peak_rss_mb"] for m in self.monitors),
                       server_vm_hwm_mb=self.monitors[-1]["server_vm_hwm_mb"])
        return out


def measure(rung: Rung, level: Level, seconds: float, min_requests: int) -> None:
    if rung.server is not None:
        with ProcessMonitor(rung.server.pid) as monitor:
            level.results.append(closed_loop(rung.call, level.concurrency, seconds, min_requests))
        level.monitors.append(monitor.to_dict())
    else:
        level.results.append(closed_loop(rung.call, level.concurrency, seconds, min_requests))


def ratios(levels: list[dict]) -> dict:
    at = {(lv["rung"], lv["concurrency"]): lv for lv in levels}

    def p50(rung: str) -> float:
        return at[(rung, 1)]["p50_ms"]

    def best(prefix: str) -> dict:
        return max((lv for lv in levels if lv["rung"].startswith(prefix)), key=lambda lv: lv["requests_per_s"])

    best_raw = best("raw_fp32")
    figures = {
        "http_multipart_p50_over_raw_p50": p50("http_multipart") / p50("raw_fp32"),
        "http_json_p50_over_raw_p50": p50("http_json") / p50("raw_fp32"),
        "ort_speedup_over_torch_eager": p50("torch_eager") / p50("raw_fp32"),
        "int8_speedup_over_fp32": p50("raw_fp32") / p50("raw_int8"),
        "int8_loaded_speedup_over_fp32": best("raw_int8")["requests_per_s"] / best_raw["requests_per_s"],
        "fp16_speedup_over_fp32": p50("raw_fp32") / p50("raw_fp16"),
        "http_multipart_raw_images_p50_over_raw_p50": p50("http_multipart_raw") / p50("raw_fp32"),
        "pipeline_p50_over_raw_p50": p50("pipeline") / p50("raw_fp32"),
    }
    if ("http_multipart", 4) in at:
        figures["http_multipart_rps_c4_over_best_raw_rps"] = (at[("http_multipart", 4)]["requests_per_s"]
                                                               / best_raw["requests_per_s"])
    out = {}
    for name, value in figures.items():
        entry: dict = {"value": round(value, 3)}
        if name in GOALS:
            op, goal = GOALS[name]
            entry.update(goal=f"{op} {goal}", met=bool(value <= goal if op == "<=" else value >= goal))
        out[name] = entry
    out["best_raw_fp32"] = {"rung": best_raw["rung"], "concurrency": best_raw["concurrency"],
                            "requests_per_s": best_raw["requests_per_s"]}
    return out


def plot(levels: list[dict], path: Path, title: str) -> None:
    plt = pyplot()
    fig, (ax_lat, ax_rps) = plt.subplots(1, 2, figsize=(12, 4.5))
    for rung in dict.fromkeys(lv["rung"] for lv in levels):
        pts = sorted((lv for lv in levels if lv["rung"] == rung), key=lambda lv: lv["concurrency"])
        c = [lv["concurrency"] for lv in pts]
        line, = ax_lat.plot(c, [lv["p50_ms"] for lv in pts], "o-", label=f"{rung} p50")
        ax_lat.plot(c, [lv["p95_ms"] for lv in pts], "--", color=line.get_color(), alpha=0.6)
        ax_rps.plot(c, [lv["requests_per_s"] for lv in pts], "o-", color=line.get_color(), label=rung)
    ax_lat.set(xscale="log", xlabel="concurrent callers", ylabel="latency ms (solid p50, dashed p95)",
               title="latency vs concurrency")
    ax_rps.set(xscale="log", xlabel="concurrent callers", ylabel="requests / s", title="throughput")
    for ax in (ax_lat, ax_rps):
        ax.minorticks_off()
        ax.set_xticks(CONCURRENCY, [str(c) for c in CONCURRENCY])
        ax.grid(alpha=0.3)
    ax_lat.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    save_figure(fig, path)


def run(ctx: BenchContext) -> dict:
    concurrencies = tuple(sorted({1, *getattr(ctx.args, "concurrency", CONCURRENCY)}))
    model, inputs = ctx.model, ctx.inputs
    int8, fp16 = ctx.variant("int8"), ctx.variant("fp16")
    settings = ctx.settings()
    one_thread = ctx.settings(intra_op_threads=1)
    folder = serving_folder(model, ctx.scratch)
    multipart = [f.multipart() for f in ctx.frames]
    json_bodies = [(f.json_body(), "application/json") for f in ctx.frames]
    raw_bodies = [f.multipart(raw=True) for f in ctx.frames]
    pipe, close_pipe = pipeline_call(ctx, folder, multipart)
    main_server = ServiceProcess(folder, "ladder-service.log", ctx.server_env())
    with PressureWindow() as pressure, main_server as server:
        rungs = [
            Rung("raw_fp32", session_call(model, inputs, session_options(settings)), concurrencies),
            Rung("raw_fp32_1thread", session_call(model, inputs, session_options(one_thread)), concurrencies),
            Rung("raw_int8", session_call(int8, inputs, session_options(settings)), concurrencies),
            Rung("raw_int8_1thread", session_call(int8, inputs, session_options(one_thread)), concurrencies),
            Rung("raw_fp16", session_call(fp16, inputs, session_options(settings)), (1,)),
            Rung("torch_eager", torch_call(model, inputs, ctx.threads), (1,)),
            Rung("pipeline", pipe, concurrencies),
            Rung("http_multipart", HttpCaller(server.url, "/grasp", multipart), concurrencies, server=server),
            Rung("http_json", HttpCaller(server.url, "/grasp", json_bodies), concurrencies, server=server),
            Rung("http_multipart_raw", HttpCaller(server.url, "/grasp", raw_bodies), (1,), server=server),
        ]
        c1 = [r for r in rungs if 1 in r.concurrencies]
        passes = max(2, 2 * round(ctx.seconds))  # short mirrored passes: drift in load hits every rung alike
        plan = [(r, 1, ctx.seconds / passes, 3) for k in range(passes) for r in (c1 if k % 2 == 0 else c1[::-1])]
        plan += [(r, c, ctx.seconds, 10) for c in concurrencies if c > 1 for r in rungs if c in r.concurrencies]
        by_level: dict[tuple[str, int], Level] = {}
        for rung, c, seconds, min_requests in tqdm(plan, desc="ladder", unit="level"):
            level = by_level.setdefault((rung.name, c), Level(rung.name, c, [], []))
            measure(rung, level, seconds, min_requests)
        for rung in rungs:
            if isinstance(rung.call, HttpCaller):
                rung.call.close()
    close_pipe()
    levels = [lv.to_dict() for lv in by_level.values()]
    levels.sort(key=lambda lv: ([r.name for r in rungs].index(lv["rung"]), lv["concurrency"]))
    figures = ratios(levels)
    columns = ["rung", "concurrency", "p50_ms", "p95_ms", "p99_ms", "requests_per_s", "server_cores_busy",
               "server_peak_rss_mb"]
    print(table(levels, columns))
    print(table([{"ratio": k, **v} for k, v in figures.items() if "value" in v], ["ratio", "value", "goal", "met"]))
    png = ctx.out_dir / "ladder.png"
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    plot(levels, png, f"{model.manifest.name} ({model.source}); {ctx.frames_and_source[1]}; "
                      f"{ctx.threads} ORT threads")
    result = {**ctx.common(), "int8_model": int8.describe(), "fp16_model": fp16.describe(), "server_settings": {
        "intra_op_threads": settings.intra_op_threads, "max_queue": settings.max_queue,
        "allow_spinning": settings.allow_spinning, "max_in_flight": settings.max_in_flight},
        "seconds_per_level": ctx.seconds, "levels": levels, "ratios": figures, "plot": png.name,
        "pressure": pressure.to_dict()}
    path = write_result(ctx.out_dir, "ladder", result)
    print(f"wrote {path} and {png}")
    return result
