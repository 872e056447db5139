"""`python -m bench.reliability {fuzz,overload,soak}`: reliability benches against a real `python -m service`.

Each subcommand starts the service on a loopback port with the models of --models, runs, prints its figures,
writes JSON (and a PNG plot for overload and soak) under --out, stops the service with SIGTERM, and exits
non-zero when the bar of the issue is missed. Runs are seeded; a result file that exists is kept unless
--force, so an interrupted series of runs resumes where it stopped.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import httpx
from tqdm import tqdm

from bench.server import CHECK_ENV, ROOT, ServiceProcess

DEFAULT_MODELS = ROOT / "service" / "models"
DEFAULT_OUT = ROOT / "bench" / "results"


def server_env(args: argparse.Namespace) -> dict[str, str]:
    env = {**CHECK_ENV, "GRASP_INTRA_OP_THREADS": str(args.threads)}
    if args.max_in_flight is not None:
        env["GRASP_MAX_IN_FLIGHT"] = str(args.max_in_flight)
    return env


def write(result: dict, path: Path, server: ServiceProcess) -> None:
    """JSON result, stamped with the models it was measured on (name, version, sha256)."""
    models = httpx.get(server.url + "/v1/models", timeout=10).json()["models"]
    result["served_models"] = [{k: m[k] for k in ("name", "version", "sha256")} for m in models]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")


def run_fuzz(args: argparse.Namespace, server: ServiceProcess) -> bool:
    from bench.reliability.fuzz import fuzz

    with tqdm(total=args.cases, desc="fuzz cases", unit="case") as bar:
        result = fuzz(server.url, args.cases, seed=args.seed, progress=bar.update)
    result["server_alive"] = server.alive()
    summary = {k: result[k] for k in ("cases", "operations", "server_errors", "schema_violations", "statuses")}
    print(json.dumps(summary))
    write(result, args.out / "reliability_fuzz.json", server)
    return result["server_errors"] == 0 and result["schema_violations"] == 0 and result["server_alive"]


def run_overload(args: argparse.Namespace, server: ServiceProcess) -> bool:
    from bench.load import synthetic_request
    from bench.reliability.overload import OverloadConfig, measure, plot, verdict

    cfg = OverloadConfig(factor=args.factor, overload_s=args.seconds, recovery_s=args.recovery_seconds)
    with tqdm(total=1, desc=f"overload {args.factor}x for {args.seconds} s") as bar:
        result = measure(server.url, synthetic_request(), cfg)
        bar.update(1)
    result["misses"] = verdict(result)
    print(json.dumps({k: v for k, v in result.items() if k != "samples"}))
    write(result, args.out / "reliability_overload.json", server)
    plot(result, args.out / "reliability_overload.png")
    return not result["misses"]


def run_soak(args: argparse.Namespace, server: ServiceProcess) -> bool:
    import asyncio

    from bench.load import sampled_closed_loop, synthetic_request
    from bench.reliability.soak import plot, soak

    request = synthetic_request()
    unloaded, elapsed = asyncio.run(sampled_closed_loop(server.url, request, 30))
    rate = args.rate_fraction * sum(s.status == 200 for s in unloaded) / elapsed
    seconds = args.minutes * 60
    with tqdm(total=round(seconds), desc=f"soak at {rate:.1f} req/s", unit="s") as bar:
        result = soak(server.url, request, rate, seconds, server.rss_bytes,
                      tick=lambda now: bar.update(round(now) - bar.n))
    print(json.dumps({k: v for k, v in result.items() if k != "rss_mib"}))
    write(result, args.out / "reliability_soak.json", server)
    plot(result, args.out / "reliability_soak.png")
    return result["passed"]


RUNS = {"fuzz": run_fuzz, "overload": run_overload, "soak": run_soak}
RESULT_FILES = {"fuzz": "reliability_fuzz.json", "overload": "reliability_overload.json",
                "soak": "reliability_soak.json"}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--models", type=Path, default=DEFAULT_MODELS,
                        help="folder of NAME.onnx + NAME.json pairs to serve (default: service/models)")
    common.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where JSON and PNG results go")
    common.add_argument("--threads", type=int, default=1, help="GRASP_INTRA_OP_THREADS of the server (default 1)")
    common.add_argument("--max-in-flight", type=int, default=None,
                        help="GRASP_MAX_IN_FLIGHT of the server (default: the service's own default)")
    common.add_argument("--seed", type=int, default=0, help="seed of the generated data")
    common.add_argument("--force", action="store_true", help="run again even if the result file exists")
    parser = argparse.ArgumentParser(
        prog="python -m bench.reliability",
        description="Reliability benches against a live `python -m service` on loopback: schema fuzzing, "
        "overload shedding and a memory soak. Each exits 1 when the issue's bar is missed.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    fuzz = sub.add_parser("fuzz", parents=[common], help="schemathesis over the whole OpenAPI schema",
                          description="Generated requests to every operation and media type; "
                          "bar: zero 5xx and zero response-schema violations.")
    fuzz.add_argument("--cases", type=int, default=2000, help="generated requests in total (default 2000)")
    over = sub.add_parser("overload", parents=[common], help="open-loop load at a multiple of the sustainable rate",
                          description="Bar: excess shed fast with 503 + Retry-After, accepted p99 <= 3x "
                          "unloaded p99, recovery once the load drops.")
    over.add_argument("--factor", type=float, default=4.0, help="offered rate / sustainable rate (default 4)")
    over.add_argument("--seconds", type=float, default=10.0, help="length of the overload phase (default 10)")
    over.add_argument("--recovery-seconds", type=float, default=5.0,
                      help="low-load phase after it (default 5; at least 50 unloaded service times)")
    soak = sub.add_parser("soak", parents=[common], help="steady load for minutes; RSS growth and errors",
                          description="Bar: RSS growth < 5 % after warm-up and no error at all.")
    soak.add_argument("--minutes", type=float, default=3.0, help="duration (default 3; the issue's bar is 30)")
    soak.add_argument("--rate-fraction", type=float, default=0.5,
                      help="offered rate as a fraction of the measured sustainable rate (default 0.5)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    result_file = args.out / RESULT_FILES[args.command]
    if result_file.exists() and not args.force:
        print(f"{result_file} exists; --force runs {args.command} again")
        return 0
    with ServiceProcess(args.models, env=server_env(args)) as server:
        ok = RUNS[args.command](args, server)
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
