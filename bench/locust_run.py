"""`locust`: a headless locust run against `python -m service`, with CSV, HTML and a PNG of the run.

Starts the server on a free loopback port, runs `bench/locustfile.py` for `--locust-seconds` with
`--locust-users` robots, then turns locust's CSV into JSON (requests/s, latency percentiles, shed share,
failures) and plots requests/s and latency over time. Bounded by locust's own --run-time.
"""
from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
from pathlib import Path

from bench.context import BenchContext
from bench.model_source import serving_folder
from bench.report import PressureWindow, pyplot, save_figure, table, write_result
from bench.server import ProcessMonitor, ServiceProcess

LOCUSTFILE = Path(__file__).resolve().parent / "locustfile.py"
SHED_NAME = "POST /grasp shed 503"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--locust-users", type=int, default=12,
                        help="simulated robots (default 12: past the service's 8 in flight, so shedding shows)")
    parser.add_argument("--locust-seconds", type=int, default=30, help="run time in seconds (default 30)")
    parser.add_argument("--spawn-rate", type=float, default=4.0, help="robots started per second (default 4)")


def read_stats(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def summarise(rows: list[dict]) -> dict[str, dict]:
    out = {}
    for row in rows:
        name = row["Name"]
        out[name] = {"requests": int(row["Request Count"]), "failures": int(row["Failure Count"]),
                     "requests_per_s": round(float(row["Requests/s"]), 3),
                     "p50_ms": float(row["50%"] or 0), "p95_ms": float(row["95%"] or 0),
                     "p99_ms": float(row["99%"] or 0), "mean_ms": round(float(row["Average Response Time"]), 2)}
    return out


def plot(history: Path, png: Path, title: str) -> None:
    plt = pyplot()
    rows = [r for r in read_stats(history) if r["Name"] == "Aggregated"]
    if not rows:
        return
    t0 = int(rows[0]["Timestamp"])
    t = [int(r["Timestamp"]) - t0 for r in rows]
    fig, (ax_rps, ax_lat) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax_rps.plot(t, [float(r["Requests/s"]) for r in rows], label="requests/s (all)")
    ax_rps.plot(t, [float(r["Failures/s"]) for r in rows], label="failures/s")
    ax_rps.plot(t, [int(r["User Count"]) for r in rows], "--", label="users")
    ax_rps.legend(fontsize=8)
    ax_rps.grid(alpha=0.3)
    for q in ("50%", "95%"):
        ax_lat.plot(t, [float(r[q]) if r[q] not in ("N/A", "") else float("nan") for r in rows], label=f"p{q[:-1]}")
    ax_lat.set(xlabel="seconds", ylabel="latency ms (all requests, incl. shed)")
    ax_lat.legend(fontsize=8)
    ax_lat.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    save_figure(fig, png)


def run(ctx: BenchContext) -> dict:
    users = getattr(ctx.args, "locust_users", 12)
    seconds = getattr(ctx.args, "locust_seconds", 30)
    spawn_rate = getattr(ctx.args, "spawn_rate", 4.0)
    folder = serving_folder(ctx.model, ctx.scratch)
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    prefix = ctx.out_dir / "locust"
    html = ctx.out_dir / "locust.html"
    env = {**os.environ, "BENCH_FRAMES": str(ctx.args.frames), "BENCH_SEED": str(ctx.args.seed),
           "PYTHONPATH": os.pathsep.join(filter(None, [str(Path(__file__).resolve().parent.parent),
                                                       os.environ.get("PYTHONPATH")]))}
    if ctx.args.data is not None:
        env["BENCH_DATA"] = str(ctx.args.data)
    with PressureWindow() as pressure, ServiceProcess(folder, "locust-service.log",
                                                      ctx.server_env()) as server:
        cmd = [sys.executable, "-m", "locust", "-f", str(LOCUSTFILE), "--headless", "--host", server.url,
               "-u", str(users), "-r", str(spawn_rate), "-t", f"{seconds}s", "--stop-timeout", "10",
               "--csv", str(prefix), "--html", str(html), "--only-summary", "--loglevel", "WARNING",
               "--exit-code-on-error", "0"]
        with ProcessMonitor(server.pid) as monitor:
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=seconds + 120)
    if done.returncode != 0:
        raise RuntimeError(f"locust exited with {done.returncode}: {done.stderr[-800:]}")
    stats = summarise(read_stats(Path(f"{prefix}_stats.csv")))
    ok = stats.get("POST /grasp", {"requests": 0, "failures": 0})
    shed = stats.get(SHED_NAME, {"requests": 0})
    total = ok["requests"] + shed["requests"]
    png = ctx.out_dir / "locust.png"
    plot(Path(f"{prefix}_stats_history.csv"), png, f"locust: {users} robots, {seconds} s, {ctx.model.manifest.name}")
    result = {**ctx.common(), "users": users, "seconds": seconds, "spawn_rate": spawn_rate, "stats": stats,
              "shed_share": round(shed["requests"] / total, 4) if total else 0.0,
              "failure_share": round(ok["failures"] / total, 4) if total else 0.0, "server": monitor.to_dict(),
              "files": [f"{prefix.name}_stats.csv", f"{prefix.name}_stats_history.csv", html.name, png.name],
              "pressure": pressure.to_dict()}
    rows = [{"name": k, **v} for k, v in stats.items()]
    print(table(rows, ["name", "requests", "failures", "requests_per_s", "p50_ms", "p95_ms", "p99_ms"]))
    print(f"shed {result['shed_share']:.1%}, failed {result['failure_share']:.1%}; server busy "
          f"{monitor.to_dict()['server_cores_busy']} cores, peak RSS {monitor.to_dict()['server_peak_rss_mb']} MiB")
    path = write_result(ctx.out_dir, "locust", result)
    print(f"wrote {path}, {html.name}, {png.name}")
    return result
