"""`python -m bench SUBCOMMAND`: performance benchmarks of the grasp service (see each --help).

All of them are bounded (they stop by themselves), reach the service over loopback only, print a table and
write JSON under bench/results/ (plus PNG plots for ladder and locust). `all` runs every one in order; the
whole set takes about six minutes on a 2-core machine and ends with bench/results/summary.md.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

from bench.report import DEFAULT_RESULTS
from service.manifest import MODES
from service.settings import DEFAULT_MODEL_DIR

BENCHMARKS = {
    "stages": ("bench.stages", "where the time of one request goes: decode, preprocess, inference, "
                               "postprocess (with validity), serialisation; and the HTTP overhead, profiled"),
    "ladder": ("bench.ladder", "raw session.run -> in-process pipeline -> HTTP multipart -> HTTP JSON, plus "
                               "torch eager and int8, at concurrency 1, 2, 4, 8; server CPU and RSS; the goal "
                               "ratios; latency-vs-concurrency PNG"),
    "flops": ("bench.flops", "model FLOPs per frame against this machine's measured float32 matmul FLOP/s"),
    "locust": ("bench.locust_run", "headless locust run posting real frames (503 counted as shed); CSV, HTML "
                                   "and PNG report"),
    "architectures": ("bench.architectures", "UG-Net V2 beside the GG-CNN2 and GR-ConvNet baselines: parameters, "
                                             "GMAC, ONNX size, raw and pipeline latency, offline accuracy"),
    "ort-tuning": ("bench.ort_tuning", "sweep onnxruntime session options on raw session.run and say which the "
                                       "service should use"),
    "views": ("bench.views", "the whole frame at the trained scale beside one trained-size square, at 35 / 45 / "
                             "55 / 70 cm: latency, throughput and input size"),
    "window": ("bench.window", "the network on the window around the relief against the whole view: the same best "
                               "grasp, Q on the relief, time"),
    "oip": ("bench.oip", "Open Inference Protocol with tritonclient: one frame as JSON and as binary tensor data, "
                         "against raw session.run"),
}


def add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--models", type=Path, default=DEFAULT_MODEL_DIR,
                        help="folder of NAME.onnx + NAME.json (default service/models); without a model of --mode "
                             "a randomly initialised UG-Net V2 of the same cost is timed instead")
    parser.add_argument("--mode", choices=sorted(MODES), default="rgbd", help="which model to measure (rgbd)")
    parser.add_argument("--data", type=Path,
                        help="dataset folder (generator output) to take frames from; default synthetic frames")
    parser.add_argument("--frames", type=int, default=8, help="distinct frames sent in turn (default 8)")
    parser.add_argument("--seconds", type=float, default=3.0,
                        help="measuring time per level (default 3; the full set then takes about 6 minutes)")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1,
                        help="onnxruntime intra-op threads for raw sessions and the server (default: all cores)")
    parser.add_argument("--out", type=Path, default=DEFAULT_RESULTS, help="results folder (default bench/results)")
    parser.add_argument("--seed", type=int, default=0, help="picks and draws the frames")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_text) in BENCHMARKS.items():
        p = sub.add_parser(name, help=help_text, description=help_text[0].upper() + help_text[1:] + ".")
        add_common(p)
        extra = getattr(importlib.import_module(module), "add_arguments", None)
        if extra is not None:
            extra(p)
    p = sub.add_parser("all", help="every benchmark in turn with the shared options",
                       description="Run " + ", ".join(BENCHMARKS) + " in turn, each with its defaults.")
    add_common(p)
    for module, _ in BENCHMARKS.values():
        extra = getattr(importlib.import_module(module), "add_arguments", None)
        if extra is not None:
            extra(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    from bench.context import BenchContext

    args = build_parser().parse_args(argv)
    names = list(BENCHMARKS) if args.command == "all" else [args.command]
    results = {}
    with BenchContext(args) as ctx:
        for name in names:
            print(f"\n== {name} ==", flush=True)
            results[name] = importlib.import_module(BENCHMARKS[name][0]).run(ctx)
    if args.command == "all":
        from bench.summary import write_summary

        print(f"wrote {write_summary(args.out, results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
