"""Load generation for the reliability benches: one fixed /grasp request, sent closed-loop or open-loop.

Open loop (requests start on a fixed schedule whatever the answers) is what overload means: a closed loop
slows down with the server and never overloads it. Every request is recorded with its start time, latency,
status and Retry-After, so the figures (shed rate, percentiles, recovery) are computed from the samples.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import asdict, dataclass

import httpx
import numpy as np

from bench.frames import synthetic_frame


@dataclass
class Sample:
    start_s: float
    latency_s: float
    status: int | None  # None: transport error (reset, refused, timeout)
    retry_after: str | None
    error: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def synthetic_request(seed: int = 0) -> dict:
    """httpx keyword arguments of one multipart /grasp request on the benches' synthetic table-top frame."""
    body, content_type = synthetic_frame(np.random.default_rng(seed)).multipart()
    return {"content": body, "headers": {"content-type": content_type}}


async def _one(http: httpx.AsyncClient, kwargs: dict, t0: float, samples: list[Sample]) -> None:
    start = time.perf_counter()
    try:
        r = await http.post("/grasp", **kwargs)
        samples.append(Sample(start - t0, time.perf_counter() - start, r.status_code, r.headers.get("retry-after")))
    except httpx.HTTPError as exc:
        samples.append(Sample(start - t0, time.perf_counter() - start, None, None, type(exc).__name__))


def client(url: str, timeout_s: float = 60.0) -> httpx.AsyncClient:
    return httpx.AsyncClient(base_url=url, timeout=timeout_s,
                             limits=httpx.Limits(max_connections=2000, max_keepalive_connections=200))


async def closed_loop(url: str, kwargs: dict, requests: int, concurrency: int = 1) -> tuple[list[Sample], float]:
    """`concurrency` clients each sending the next request when the last one is answered; returns samples and
    the elapsed wall time."""
    samples: list[Sample] = []
    async with client(url) as http:
        t0 = time.perf_counter()
        remaining = iter(range(requests))

        async def worker() -> None:
            for _ in remaining:
                await _one(http, kwargs, t0, samples)

        await asyncio.gather(*(worker() for _ in range(concurrency)))
        return samples, time.perf_counter() - t0


async def open_loop(url: str, kwargs: dict, phases: list[tuple[float, float]]) -> list[Sample]:
    """Requests on a fixed schedule: phases of (rate per second, seconds), back to back. Start times in the
    samples are relative to the start of the first phase."""
    samples: list[Sample] = []
    async with client(url) as http:
        t0 = time.perf_counter()
        tasks = []
        phase_start = 0.0
        for rate, seconds in phases:
            for k in range(int(rate * seconds)):
                due = phase_start + k / rate
                delay = t0 + due - time.perf_counter()
                if delay > 0:
                    await asyncio.sleep(delay)
                tasks.append(asyncio.create_task(_one(http, kwargs, t0, samples)))
            phase_start += seconds
        await asyncio.gather(*tasks)
    return sorted(samples, key=lambda s: s.start_s)


def percentile_ms(samples: list[Sample], q: float) -> float | None:
    latencies = [s.latency_s for s in samples]
    return round(float(np.percentile(latencies, q)) * 1000, 2) if latencies else None
