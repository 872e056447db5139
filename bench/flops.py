"""`flops`: how close the network runs to this machine's compute limit.

Work per frame is 2 x the multiply-accumulates `model_export.params` counts on the real module (the figure
`python -m model_export params` prints). The limit is a float32 matrix multiply measured here: numpy, n = 4096,
with BLAS held to the ORT thread count (set in a child process, because BLAS reads its thread count once, at
import). Achieved FLOP/s = work / p50 of raw session.run, for fp32 and for int8 (int8 does the same number of
multiply-accumulates in integer units, so its ratio can exceed 1 against a float32 limit).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np
import onnxruntime as ort

from bench.context import BenchContext
from bench.model_source import ModelFiles
from bench.report import PressureWindow, latency_summary, table, write_result
from service.registry import session_options

MATMUL_N = 4096


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--matmul-n", type=int, default=MATMUL_N, help=f"matrix side of the limit test ({MATMUL_N})")


def matmul_gflops(n: int = MATMUL_N, repeats: int = 5) -> float:
    """Best of `repeats` float32 n x n matmuls, in GFLOP/s (2 n^3 operations each)."""
    rng = np.random.default_rng(0)
    a = rng.random((n, n), dtype=np.float32)
    b = rng.random((n, n), dtype=np.float32)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2.0 * n**3 / best / 1e9


def measured_limit(threads: int, n: int = MATMUL_N) -> float:
    env = {**os.environ, **{k: str(threads) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}}
    code = f"from bench.flops import matmul_gflops; print(matmul_gflops({n}))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         timeout=300)
    return float(out.stdout.strip().splitlines()[-1])


def model_macs(model: ModelFiles) -> int:
    from model_export.network import build_network
    from model_export.params import count_macs

    m = model.manifest
    return count_macs(build_network(m.arch, m.n_channels), m.n_channels, m.input_size)


def session_p50(model: ModelFiles, x: np.ndarray, threads: int, runs: int) -> dict:
    from service.settings import Settings

    session = ort.InferenceSession(str(model.onnx_path), session_options(Settings(intra_op_threads=threads)),
                                   providers=["CPUExecutionProvider"])
    feed = {model.manifest.input_name: x}
    for _ in range(3):
        session.run(None, feed)
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        session.run(None, feed)
        times.append(time.perf_counter() - t)
    return latency_summary(times)


def run(ctx: BenchContext) -> dict:
    x = ctx.inputs[0]
    side = ctx.model.manifest.input_size  # a convolutional network's work grows with the pixels it is shown
    macs = round(model_macs(ctx.model) * x.shape[2] * x.shape[3] / side**2)
    flops = 2 * macs
    runs = max(10, int(ctx.seconds * 8))
    n = getattr(ctx.args, "matmul_n", MATMUL_N)
    with PressureWindow() as pressure:
        limit = measured_limit(ctx.threads, n)
        rows = []
        for label, model in (("fp32", ctx.model), ("int8", ctx.variant("int8"))):
            lat = session_p50(model, x, ctx.threads, runs)
            achieved = flops / (lat["p50_ms"] / 1000.0) / 1e9
            rows.append({"variant": label, "p50_ms": lat["p50_ms"], "achieved_gflops": round(achieved, 1),
                         "fraction_of_matmul": round(achieved / limit, 3), "latency": lat})
        limit_again = measured_limit(ctx.threads, n)
    print(f"model: {macs / 1e9:.2f} GMAC = {flops / 1e9:.2f} GFLOP per {x.shape[3]}x{x.shape[2]} input; "
          f"float32 matmul limit "
          f"{limit:.0f} / {limit_again:.0f} GFLOP/s (before / after, n={n}, {ctx.threads} threads)")
    print(table(rows, ["variant", "p50_ms", "achieved_gflops", "fraction_of_matmul"]))
    result = {**ctx.common(), "macs_per_frame": macs, "flops_per_frame": flops,
              "matmul_gflops": {"before": round(limit, 1), "after": round(limit_again, 1), "n": n,
                                "threads": ctx.threads},
              "rows": rows, "pressure": pressure.to_dict()}
    path = write_result(ctx.out_dir, "flops", result)
    print(f"wrote {path}")
    return result
