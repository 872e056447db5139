"""Overload: at a multiple of the sustainable rate, excess requests must be shed fast with 503 + Retry-After,
accepted ones must keep their latency (p99 <= 3x unloaded), and the service must recover once load drops.

The sustainable rate is measured, not assumed: the throughput of one client sending its next request as soon as
the last is answered (the unloaded run), which no admission limit can distort. Recovery time is how long after
the load drops the first request starts from which on every request is accepted within the latency bound.
Whether the service recovered at all is judged in its own speed: every request is served again (no 503) within
RECOVERY_SERVICE_TIMES unloaded service times of the drop, and the low-load phase lasts at least twice that, so
the rule holds on a slower or busier CPU as it does on a fast one.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

from bench.load import Sample, open_loop, percentile_ms, sampled_closed_loop
from bench.report import pyplot, save_figure

P99_RATIO_LIMIT = 3.0
RECOVERY_SERVICE_TIMES = 25  # the admission queue and the requests in flight drain well within this


@dataclass
class OverloadConfig:
    factor: float = 4.0  # the overload offers this many times the sustainable rate ...
    overload_s: float = 10.0  # ... for this long
    recovery_s: float = 5.0  # then the load drops for at least this long ...
    recovery_factor: float = 0.5  # ... to this fraction of the sustainable rate
    unloaded_requests: int = 60  # requests, one at a time, that measure the sustainable rate and latency


def recovery_time_s(samples: list[Sample], drop_s: float, bound_s: float) -> float | None:
    """Seconds from the load drop to the first request after which all are 200 within bound_s."""
    after = [s for s in samples if s.start_s >= drop_s]
    good_from = None
    for s in after:
        if s.status == 200 and s.latency_s <= bound_s:
            good_from = s.start_s if good_from is None else good_from
        else:
            good_from = None
    return None if good_from is None else round(good_from - drop_s, 3)


def served_again_s(samples: list[Sample], drop_s: float) -> float | None:
    """Seconds from the load drop to the first request from which on every request is served (200)."""
    return recovery_time_s(samples, drop_s, float("inf"))


def measure(url: str, request: dict, cfg: OverloadConfig) -> dict:
    asyncio.run(sampled_closed_loop(url, request, 10))  # warm-up: connections, caches, allocator
    unloaded, elapsed = asyncio.run(sampled_closed_loop(url, request, cfg.unloaded_requests))
    sustainable = sum(s.status == 200 for s in unloaded) / elapsed
    rate = cfg.factor * sustainable
    service_s = percentile_ms(unloaded, 50) / 1000
    recovery_s = max(cfg.recovery_s, 2 * RECOVERY_SERVICE_TIMES * service_s)
    phases = [(rate, cfg.overload_s), (cfg.recovery_factor * sustainable, recovery_s)]
    samples = asyncio.run(open_loop(url, request, phases))
    loaded = [s for s in samples if s.start_s < cfg.overload_s]
    accepted = [s for s in loaded if s.status == 200]
    shed = [s for s in loaded if s.status == 503]
    unloaded_p99 = percentile_ms(unloaded, 99)
    accepted_p99 = percentile_ms(accepted, 99)
    return {
        "sustainable_rps": round(sustainable, 2),
        "offered_rps": round(rate, 2),
        "unloaded_p50_ms": percentile_ms(unloaded, 50),
        "unloaded_p99_ms": unloaded_p99,
        "requests": len(loaded),
        "accepted": len(accepted),
        "shed": len(shed),
        "other": sorted({str(s.status or s.error) for s in loaded if s.status not in (200, 503)}),
        "other_count": sum(s.status not in (200, 503) for s in loaded),
        "shed_rate": round(len(shed) / max(len(loaded), 1), 3),
        "shed_without_retry_after": sum(s.retry_after is None for s in shed),
        "shed_p50_ms": percentile_ms(shed, 50),
        "shed_p99_ms": percentile_ms(shed, 99),
        "accepted_p99_ms": accepted_p99,
        "p99_ratio": round(accepted_p99 / unloaded_p99, 2) if accepted and unloaded_p99 else None,
        "recovery_s": recovery_time_s(samples, cfg.overload_s, P99_RATIO_LIMIT * unloaded_p99 / 1000),
        "served_again_s": served_again_s(samples, cfg.overload_s),
        "recovery_phase_s": round(recovery_s, 3),
        "recovery_errors": sum(s.status != 200 for s in samples if s.start_s >= cfg.overload_s),
        "samples": [s.to_dict() for s in samples],
        "config": vars(cfg),
    }


def verdict(result: dict, latency_bars: bool = True) -> list[str]:
    """The bars of the issue that a result misses (empty: all met).

    `latency_bars=False` keeps only the behavioural ones (shed with Retry-After, nothing else, served again within
    RECOVERY_SERVICE_TIMES service times): latency ratios are figures for the benchmark on a quiet machine, not for
    a test suite on a shared one.
    """
    misses = []
    if result["shed"] == 0:
        misses.append("nothing was shed at the offered rate")
    if result["shed_without_retry_after"]:
        misses.append(f"{result['shed_without_retry_after']} 503s without Retry-After")
    if result["other_count"]:
        misses.append(f"{result['other_count']} answers neither 200 nor 503: {result['other']}")
    if latency_bars and result["shed"] and (result["shed_p50_ms"] > result["unloaded_p50_ms"]
                           or result["shed_p99_ms"] > P99_RATIO_LIMIT * result["unloaded_p99_ms"]):
        misses.append(f"shedding is slow: 503 p50 {result['shed_p50_ms']} ms, p99 {result['shed_p99_ms']} ms")
    if latency_bars and (result["p99_ratio"] is None or result["p99_ratio"] > P99_RATIO_LIMIT):
        misses.append(f"accepted p99 is {result['p99_ratio']}x the unloaded p99 (limit {P99_RATIO_LIMIT}x)")
    again, limit_s = result["served_again_s"], RECOVERY_SERVICE_TIMES * result["unloaded_p50_ms"] / 1000
    if again is None or again > limit_s:
        misses.append(f"not every request was served again within {RECOVERY_SERVICE_TIMES} service times "
                      f"({limit_s:.2f} s) of the load drop: {again}")
    if latency_bars and result["recovery_s"] is None:
        misses.append("latency did not return within the bound after the load dropped")
    return misses


def plot(result: dict, path) -> None:
    plt = pyplot()
    samples = result["samples"]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for status, colour in ((200, "tab:blue"), (503, "tab:orange")):
        pts = [(s["start_s"], s["latency_s"] * 1000) for s in samples if s["status"] == status]
        if pts:
            ax.scatter(*zip(*pts, strict=True), s=6, c=colour, label=f"{status}")
    other = [(s["start_s"], s["latency_s"] * 1000) for s in samples if s["status"] not in (200, 503)]
    if other:
        ax.scatter(*zip(*other, strict=True), s=10, c="tab:red", marker="x", label="other / error")
    ax.axvline(result["config"]["overload_s"], color="grey", ls="--", label="load drops")
    ax.axhline(P99_RATIO_LIMIT * result["unloaded_p99_ms"], color="tab:green", ls=":", label="3x unloaded p99")
    ax.set_yscale("log")
    ax.set_xlabel("request start (s)")
    ax.set_ylabel("latency (ms)")
    ax.set_title(f"{result['offered_rps']} req/s offered ({result['config']['factor']}x sustainable): "
                 f"shed {result['shed_rate']:.0%}, p99 ratio {result['p99_ratio']}")
    ax.legend(loc="upper right", fontsize=8)
    save_figure(fig, path)
