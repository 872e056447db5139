"""`all` ends by writing bench/results/summary.md: the figures of the run as Markdown tables for the README."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from bench.report import describe_machine


def md_table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    def cell(v: Any) -> str:
        return "-" if v is None else f"{v:.2f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def write_summary(out_dir: Path, results: dict[str, dict]) -> Path:
    m = describe_machine()
    parts = [
        "# Benchmark summary",
        f"Machine: {m['cpu']}, {m['usable_cpus']} usable CPUs ({', '.join(m['isa'])}), Python {m['python']}, "
        f"onnxruntime {m['versions']['onnxruntime']}, torch {m['versions']['torch']}.",
    ]
    any_result = next(iter(results.values()), {})
    if any_result:
        model = any_result["model"]
        parts.append(f"Model: {model['name']} ({model['arch']}, {model['mode']}, {model['source']}); "
                     f"frames: {any_result['frames']}; {any_result['intra_op_threads']} intra-op threads.")
    pressure = {name: r["pressure"]["some_percent_during"] for name, r in results.items() if "pressure" in r}
    parts.append("CPU pressure during each benchmark (share of time some task waited for a CPU; above ~5 % the "
                 "machine was contended): " + ", ".join(f"{k} {v} %" for k, v in pressure.items()) + ".")
    if "ladder" in results:
        ladder = results["ladder"]
        parts += ["## Ladder", md_table(ladder["levels"], ["rung", "concurrency", "p50_ms", "p95_ms", "p99_ms",
                                                           "requests_per_s", "server_cores_busy",
                                                           "server_peak_rss_mb"]),
                  md_table([{"ratio": k, **v} for k, v in ladder["ratios"].items() if "value" in v],
                           ["ratio", "value", "goal", "met"]), f"![latency vs concurrency]({ladder['plot']})"]
    if "stages" in results:
        local = results["stages"]["in_process"]
        rows = [{"stage": s, "multipart p50 ms": local["multipart"][s]["p50_ms"],
                 "json p50 ms": local["json"][s]["p50_ms"], "share": local["multipart"][s]["share"]}
                for s in local["multipart"]]
        http = results["stages"]["http"]
        parts += ["## Stages (in process)", md_table(rows, ["stage", "multipart p50 ms", "json p50 ms", "share"]),
                  md_table([{"encoding": e, "client p50 ms": h["client"]["p50_ms"],
                             "planning p50 ms": h["server_planning_p50_ms"],
                             "HTTP overhead p50 ms": h["http_overhead_p50_ms"]} for e, h in http.items()],
                           ["encoding", "client p50 ms", "planning p50 ms", "HTTP overhead p50 ms"])]
    if "flops" in results:
        f = results["flops"]
        parts += ["## FLOPs", f"{f['flops_per_frame'] / 1e9:.2f} GFLOP per frame; float32 matmul limit "
                  f"{f['matmul_gflops']['before']:.0f} GFLOP/s (n = {f['matmul_gflops']['n']}).",
                  md_table(f["rows"], ["variant", "p50_ms", "achieved_gflops", "fraction_of_matmul"])]
    if "architectures" in results:
        parts += ["## Architectures (same frames, same pipeline)",
                  md_table(results["architectures"]["rows"],
                           ["arch", "name", "source", "parameters", "gmac_per_frame", "onnx_mb", "raw_p50_ms",
                            "pipeline_p50_ms", "top1_image_wise", "top1_object_wise"])]
    if "ort-tuning" in results:
        t = results["ort-tuning"]
        parts += ["## ORT session options", md_table(t["configs"], ["config", "p50_ms", "p95_ms", "vs_service"]),
                  f"Recommendation: {t['recommendation']}.",
                  md_table(t["memory"], ["config", "rss_batch1_mb", "rss_after_big_batch_mb", "big_batch_error"])]
    if "locust" in results:
        lo = results["locust"]
        parts += ["## Locust", md_table([{"name": k, **v} for k, v in lo["stats"].items()],
                                        ["name", "requests", "failures", "requests_per_s", "p50_ms", "p95_ms"]),
                  f"{lo['users']} robots for {lo['seconds']} s: shed {lo['shed_share']:.1%}, failed "
                  f"{lo['failure_share']:.1%}."]
    path = out_dir / "summary.md"
    path.write_text("\n\n".join(parts) + "\n")
    return path
