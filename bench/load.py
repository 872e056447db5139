"""Load generation: a timed closed loop over any call for the benchmarks, and sampled /grasp load for the
reliability benches.

`closed_loop`: `concurrency` callers each send their next request as soon as the last one returns, bounded by
wall time and a minimum request count, so every level stops by itself. The same driver runs every rung of the
ladder (raw session.run, in-process pipeline, HTTP), so the rungs differ only in what they call. Callers are
threads: session.run, OpenCV and socket reads release the GIL, and the HTTP callers hold pre-built bodies, so
the driver costs little CPU next to the service it measures.

`sampled_closed_loop` and `open_loop` send one fixed /grasp request and record every request with its start
time, latency, status and Retry-After, so the reliability figures (shed rate, percentiles, recovery) are
computed from the samples. Open loop (requests start on a fixed schedule whatever the answers) is what overload
means: a closed loop slows down with the server and never overloads it.
"""
from __future__ import annotations

import asyncio
import http.client
import json
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from urllib.parse import urlsplit

import httpx
import numpy as np

from bench.frames import synthetic_frame
from bench.report import latency_summary

# call(caller_index, request_index) -> status (200 on success); any exception counts as an error
Call = Callable[[int, int], int]


@dataclass
class LoadResult:
    concurrency: int
    wall_s: float
    latencies_s: list[float] = field(default_factory=list)
    statuses: Counter = field(default_factory=Counter)
    errors: list[str] = field(default_factory=list)

    @property
    def ok(self) -> int:
        return self.statuses.get(200, 0)

    def to_dict(self) -> dict:
        return {"concurrency": self.concurrency, **latency_summary(self.latencies_s),
                "requests_per_s": round(self.ok / self.wall_s, 3) if self.wall_s else 0.0,
                "statuses": {str(k): v for k, v in sorted(self.statuses.items())},
                "errors": self.errors[:5], "wall_s": round(self.wall_s, 3)}


def closed_loop(call: Call, concurrency: int, seconds: float, min_requests: int = 10,
                warmup: int = 1) -> LoadResult:
    """Run callers until `seconds` have passed and at least `min_requests` succeeded; latencies of 200s only."""
    lock = threading.Lock()
    result = LoadResult(concurrency, 0.0)
    start = threading.Barrier(concurrency + 1)
    stop_at = [0.0]

    def caller(index: int) -> None:
        for i in range(warmup):
            call(index, -1 - i)
        start.wait()
        n = 0
        while True:
            with lock:
                if time.perf_counter() >= stop_at[0] and result.ok >= min_requests:
                    return
            t0 = time.perf_counter()
            try:
                status = call(index, n)
            except Exception as exc:  # every failure is counted and reported, never raised mid-run
                with lock:
                    result.statuses["error"] += 1
                    result.errors.append(f"{type(exc).__name__}: {exc}")
                n += 1
                continue
            elapsed = time.perf_counter() - t0
            with lock:
                result.statuses[status] += 1
                if status == 200:
                    result.latencies_s.append(elapsed)
            n += 1

    threads = [threading.Thread(target=caller, args=(i,), daemon=True) for i in range(concurrency)]
    for t in threads:
        t.start()
    start.wait()
    began = time.perf_counter()
    stop_at[0] = began + seconds
    for t in threads:
        t.join()
    result.wall_s = time.perf_counter() - began
    return result


class HttpCaller:
    """One keep-alive connection per caller, posting pre-built bodies: `caller(i, n)` sends body n mod len."""

    def __init__(self, url: str, path: str, bodies: list[tuple[bytes, str]], timeout_s: float = 60.0) -> None:
        parts = urlsplit(url)
        self.host, self.port, self.path = parts.hostname or "127.0.0.1", parts.port or 80, path
        self.bodies, self.timeout_s = bodies, timeout_s
        self.local = threading.local()
        self.opened: list[http.client.HTTPConnection] = []
        self.server_ms: list[dict[str, float]] = []

    def connection(self) -> http.client.HTTPConnection:
        conn = getattr(self.local, "conn", None)
        if conn is None:
            conn = http.client.HTTPConnection(self.host, self.port, timeout=self.timeout_s)
            self.local.conn = conn
            self.opened.append(conn)
        return conn

    def __call__(self, index: int, n: int) -> int:
        body, content_type = self.bodies[(index + n) % len(self.bodies)]
        conn = self.connection()
        try:
            conn.request("POST", self.path, body=body, headers={"Content-Type": content_type})
            response = conn.getresponse()
            payload = response.read()
        except (OSError, http.client.HTTPException):
            conn.close()
            self.local.conn = None
            raise
        if response.status == 200 and n >= 0:  # the service's own stage timings (body received -> 5D grasp)
            self.server_ms.append(json.loads(payload).get("timing_ms", {}))
        return response.status

    def close(self) -> None:
        for conn in self.opened:
            conn.close()
        self.opened.clear()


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


def async_client(url: str, timeout_s: float = 60.0) -> httpx.AsyncClient:
    return httpx.AsyncClient(base_url=url, timeout=timeout_s,
                             limits=httpx.Limits(max_connections=2000, max_keepalive_connections=200))


async def sampled_closed_loop(url: str, kwargs: dict, requests: int,
                              concurrency: int = 1) -> tuple[list[Sample], float]:
    """`concurrency` clients each sending the next request when the last one is answered; returns samples and
    the elapsed wall time."""
    samples: list[Sample] = []
    async with async_client(url) as http:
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
    async with async_client(url) as http:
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
