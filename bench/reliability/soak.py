"""Soak: steady open-loop load for a long time; the bar is RSS growth < 5 % and not a single error.

Resident memory is sampled from the server process while the load runs. Growth is measured from the sample
taken once the warm-up share of the run is over (allocator pools, caches and lazy imports have settled by then)
to the last sample, so a one-off start-up allocation is not mistaken for a leak.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from bench.load import Sample, open_loop, percentile_ms
from bench.report import pyplot, save_figure

RSS_GROWTH_LIMIT = 0.05
WARMUP_FRACTION = 0.1


async def _sample_rss(rss_bytes: Callable[[], int], seconds: float, every_s: float,
                      out: list[tuple[float, int]], tick: Callable[[float], None] | None) -> None:
    t0 = time.perf_counter()
    while (now := time.perf_counter() - t0) <= seconds:
        out.append((round(now, 2), rss_bytes()))
        if tick is not None:
            tick(now)
        await asyncio.sleep(every_s)


async def _soak(url: str, request: dict, rate: float, seconds: float, rss_bytes: Callable[[], int],
                every_s: float, tick) -> tuple[list[Sample], list[tuple[float, int]]]:
    rss: list[tuple[float, int]] = []
    samples, _ = await asyncio.gather(open_loop(url, request, [(rate, seconds)]),
                                      _sample_rss(rss_bytes, seconds, every_s, rss, tick))
    rss.append((round(seconds, 2), rss_bytes()))
    return samples, rss


def soak(url: str, request: dict, rate: float, seconds: float, rss_bytes: Callable[[], int],
         every_s: float = 5.0, tick: Callable[[float], None] | None = None) -> dict:
    samples, rss = asyncio.run(_soak(url, request, rate, seconds, rss_bytes, every_s, tick))
    settled = next(b for t, b in rss if t >= WARMUP_FRACTION * seconds)
    growth = (rss[-1][1] - settled) / settled
    errors = [s for s in samples if s.status != 200]
    return {
        "seconds": seconds,
        "rate_rps": round(rate, 2),
        "requests": len(samples),
        "errors": len(errors),
        "error_kinds": sorted({str(s.status or s.error) for s in errors}),
        "p50_ms": percentile_ms(samples, 50),
        "p99_ms": percentile_ms(samples, 99),
        "rss_settled_mib": round(settled / 2**20, 2),
        "rss_final_mib": round(rss[-1][1] / 2**20, 2),
        "rss_growth": round(growth, 4),
        "rss_mib": [(t, round(b / 2**20, 2)) for t, b in rss],
        "passed": growth < RSS_GROWTH_LIMIT and not errors,
    }


def plot(result: dict, path) -> None:
    plt = pyplot()
    t, mib = zip(*result["rss_mib"], strict=True)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, mib, marker=".", label="server RSS")
    ax.axhline(result["rss_settled_mib"] * (1 + RSS_GROWTH_LIMIT), color="tab:red", ls=":", label="+5 % of settled")
    ax.axvline(WARMUP_FRACTION * result["seconds"], color="grey", ls="--", label="warm-up ends")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("RSS (MiB)")
    ax.set_title(f"soak {result['seconds'] / 60:.1f} min at {result['rate_rps']} req/s: growth "
                 f"{result['rss_growth']:+.1%}, {result['errors']} errors of {result['requests']}")
    ax.legend(fontsize=8)
    save_figure(fig, path)
