"""`ort-tuning`: onnxruntime session options swept on raw session.run, and the ones the service should use.

One factor at a time away from the service's own options (`service.registry.session_options`): intra-op
threads, thread spinning, graph optimisation level, CPU memory arena, sequential vs parallel execution, and a
fixed batch dimension. All sessions live side by side and are run in interleaved rounds, so load drifting on a
shared machine spreads over every configuration alike. Also measured: throughput of one 2-thread session vs
two concurrent callers on 1-thread sessions (what the service runs for concurrent requests), session start-up with and
without a saved optimised model, and RSS after a large batch (does the arena ratchet; does a fixed shape stop it),
each memory probe in a fresh process so one does not inherit another's heap.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, replace

import numpy as np
import onnxruntime as ort
from tqdm import tqdm

from bench.context import BenchContext
from bench.load import closed_loop
from bench.report import PressureWindow, latency_summary, table, write_result
from service.registry import session_options
from service.settings import Settings

LEVELS = {"disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL, "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
          "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED, "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL}
MIN_NOISE = 0.03  # a configuration must beat the service's by more than this (or the control's spread, if larger)
BATCH_DIM = "batch"  # the exporter's name of the dynamic batch axis


@dataclass(frozen=True)
class OrtConfig:
    name: str
    threads: int
    spinning: bool = False
    level: str = "all"
    arena: bool = True
    parallel: bool = False
    fixed_batch: bool = False

    def options(self) -> ort.SessionOptions:
        options = session_options(Settings(intra_op_threads=self.threads, allow_spinning=self.spinning))
        options.graph_optimization_level = LEVELS[self.level]
        options.enable_cpu_mem_arena = self.arena
        if self.parallel:
            options.execution_mode = ort.ExecutionMode.ORT_PARALLEL
            options.inter_op_num_threads = 2
        if self.fixed_batch:
            options.add_free_dimension_override_by_name(BATCH_DIM, 1)
        return options

    def session(self, onnx_path: str) -> ort.InferenceSession:
        return ort.InferenceSession(onnx_path, self.options(), providers=["CPUExecutionProvider"])


def sweep(threads: int) -> list[OrtConfig]:
    """The service's options, an identical control (its spread is the noise floor), then one change each."""
    base = OrtConfig("service", threads)
    other = 1 if threads > 1 else 2
    return [base, replace(base, name="service (control)"), replace(base, name=f"threads={other}", threads=other),
            replace(base, name="spinning on", spinning=True),
            *(replace(base, name=f"opt {lv}", level=lv) for lv in ("disable", "basic", "extended")),
            replace(base, name="arena off", arena=False), replace(base, name="parallel", parallel=True),
            replace(base, name="fixed batch=1", fixed_batch=True)]


def interleaved(sessions: dict[str, ort.InferenceSession], feeds: list[dict], runs: int, burst: int = 3,
                ) -> dict[str, list[float]]:
    times: dict[str, list[float]] = {name: [] for name in sessions}
    for s in sessions.values():
        s.run(None, feeds[0])
    rounds = max(1, runs // burst)
    for r in tqdm(range(rounds), desc="ort-tuning", unit="round", leave=False):
        order = list(sessions) if r % 2 == 0 else list(sessions)[::-1]
        for name in order:
            for k in range(burst):
                feed = feeds[(r * burst + k) % len(feeds)]
                t = time.perf_counter()
                sessions[name].run(None, feed)
                times[name].append(time.perf_counter() - t)
    return times


def wins_both_halves(candidate: list[float], service: list[float], noise: float) -> bool:
    """Faster than the service by more than `noise` in the first and in the second half of the rounds alike.

    On a shared machine one burst of load can make any configuration look better; a real gain holds in both.
    """
    half = min(len(candidate), len(service)) // 2
    if half == 0:
        return False
    return all(np.median(c) < (1 - noise) * np.median(s)
               for c, s in ((candidate[:half], service[:half]), (candidate[half:], service[half:])))


def memory_probe(onnx_path: str, config: dict, channels: int, size: int, big_batch: int) -> dict:
    """RSS (MiB) after batch-1 runs, after one batch of `big_batch`, and after batch-1 runs again."""
    import psutil

    cfg = OrtConfig(**config)
    session = cfg.session(onnx_path)
    me = psutil.Process()
    one = {session.get_inputs()[0].name: np.random.default_rng(0).random((1, channels, size, size), np.float32)}
    for _ in range(3):
        session.run(None, one)
    before = me.memory_info().rss
    big_error = None
    try:
        session.run(None, {k: np.repeat(v, big_batch, axis=0) for k, v in one.items()})
    except Exception as exc:  # a fixed shape refuses the batch: that is the figure, not a failure
        big_error = type(exc).__name__
    after_big = me.memory_info().rss
    for _ in range(3):
        session.run(None, one)
    return {"config": cfg.name, "rss_batch1_mb": round(before / 2**20, 1),
            "rss_after_big_batch_mb": round(after_big / 2**20, 1),
            "rss_batch1_again_mb": round(me.memory_info().rss / 2**20, 1), "big_batch": big_batch,
            "big_batch_error": big_error}


def memory_probes(onnx_path: str, configs: list[OrtConfig], channels: int, size: int, big_batch: int) -> list[dict]:
    out = []
    for cfg in configs:
        code = ("import json, sys; from bench.ort_tuning import memory_probe; "
                "print(json.dumps(memory_probe(*json.loads(sys.argv[1]))))")
        args = json.dumps([onnx_path, asdict(cfg), channels, size, big_batch])
        done = subprocess.run([sys.executable, "-c", code, args], capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            raise RuntimeError(f"memory probe {cfg.name} failed: {done.stderr[-500:]}")
        out.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return out


def startup(onnx_path: str, threads: int, scratch_path: str) -> dict:
    """Session creation: optimising at load (level all) vs loading a saved, already optimised model."""
    base = OrtConfig("service", threads)
    options = base.options()
    options.optimized_model_filepath = scratch_path
    options.log_severity_level = 3  # ORT warns that a level-'all' model is hardware-specific; the note says so
    t = time.perf_counter()
    ort.InferenceSession(onnx_path, options, providers=["CPUExecutionProvider"])
    optimise_s = time.perf_counter() - t
    saved = replace(base, level="disable").options()
    t = time.perf_counter()
    ort.InferenceSession(scratch_path, saved, providers=["CPUExecutionProvider"])
    saved_s = time.perf_counter() - t
    return {"create_optimising_ms": round(optimise_s * 1000, 1), "create_from_saved_ms": round(saved_s * 1000, 1),
            "note": "a saved model with level 'all' holds hardware-specific (NCHWc) kernels: save it on the host"}


def run(ctx: BenchContext) -> dict:
    onnx_path = str(ctx.model.onnx_path)
    name = ctx.model.manifest.input_name
    feeds = [{name: x} for x in ctx.inputs]
    runs = max(12, int(ctx.seconds * 6))
    configs = sweep(ctx.threads)
    with PressureWindow() as pressure:
        sessions = {c.name: c.session(onnx_path) for c in configs}
        times = interleaved(sessions, feeds, runs)
        rows = [{"config": c.name, **latency_summary(times[c.name]), **{k: v for k, v in asdict(c).items()
                                                                        if k != "name"}} for c in configs]
        base_p50 = rows[0]["p50_ms"]
        for row in rows:
            row["vs_service"] = round(row["p50_ms"] / base_p50, 3)
        noise = max(MIN_NOISE, 2 * abs(rows[1]["vs_service"] - 1))
        for row in rows:
            row["wins_both_halves"] = wins_both_halves(times[row["config"]], times["service"], noise)
        winners = [r for r in rows[2:] if r["wins_both_halves"]]
        combined = None
        if len(winners) > 1:
            merged = OrtConfig("service", ctx.threads)
            for r in winners:
                c = next(c for c in configs if c.name == r["config"])
                changed = {k: v for k, v in asdict(c).items() if k != "name" and v != getattr(configs[0], k)}
                merged = replace(merged, **changed)
            combined = replace(merged, name="combined winners")
            pair = {"service": sessions["service"], combined.name: combined.session(onnx_path)}
            both = interleaved(pair, feeds, runs)
            combined_row = {"config": combined.name, **latency_summary(both[combined.name]),
                            "vs_service": round(float(np.median(both[combined.name]) / np.median(both["service"])),
                                                3), **{k: v for k, v in asdict(combined).items() if k != "name"},
                            "wins_both_halves": wins_both_halves(both[combined.name], both["service"], noise)}
            rows.append(combined_row)
        del sessions
        one_thread = OrtConfig("1 thread", 1).session(onnx_path)
        full = OrtConfig("service", ctx.threads).session(onnx_path)

        def on(session: ort.InferenceSession):
            return lambda i, n: (session.run(None, feeds[(i + n) % len(feeds)]), 200)[1]

        throughput = {
            f"1 caller, {ctx.threads}-thread session": closed_loop(on(full), 1, ctx.seconds).to_dict(),
            f"{ctx.threads} callers, 1-thread session": closed_loop(on(one_thread), ctx.threads,
                                                                    ctx.seconds).to_dict(),
        }
        del one_thread, full
        start = startup(onnx_path, ctx.threads, str(ctx.scratch / "optimised.onnx"))
        m = ctx.model.manifest
        memory = memory_probes(onnx_path, [OrtConfig("arena on", ctx.threads), OrtConfig("arena off", ctx.threads,
                               arena=False), OrtConfig("fixed batch=1", ctx.threads, fixed_batch=True)],
                               m.n_channels, m.input_size, 8)
    candidates = [rows[0], *rows[2:]]
    best = min(candidates, key=lambda r: r["p50_ms"])
    recommended = best if best.get("wins_both_halves", True) and best is not rows[0] else rows[0]
    print(table(rows, ["config", "p50_ms", "p95_ms", "vs_service", "wins_both_halves", "n"]))
    print(table([{"setup": k, **v} for k, v in throughput.items()], ["setup", "p50_ms", "requests_per_s"]))
    print(f"session start: optimise at load {start['create_optimising_ms']} ms, saved optimised model "
          f"{start['create_from_saved_ms']} ms")
    print(table(memory, ["config", "rss_batch1_mb", "rss_after_big_batch_mb", "rss_batch1_again_mb",
                         "big_batch_error"]))
    verdict = ("keep the service's options" if recommended is rows[0] else
               f"use '{recommended['config']}' ({recommended['vs_service']:.2f}x the service's p50)")
    print(f"best: {best['config']} ({best['p50_ms']:.1f} ms, {best['vs_service']:.2f}x); recommendation: {verdict}"
          f" (a change must beat the service by {noise:.0%}, twice the control's spread or at least {MIN_NOISE:.0%},"
          " in both halves of the rounds)")
    result = {**ctx.common(), "configs": rows, "best": best["config"], "recommendation": verdict,
              "noise_threshold": round(noise, 3), "throughput": throughput, "startup": start, "memory": memory,
              "pressure": pressure.to_dict()}
    path = write_result(ctx.out_dir, "ort_tuning", result)
    print(f"wrote {path}")
    return result
