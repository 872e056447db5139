"""The load driver, the frames and the result helpers that every benchmark relies on."""
from __future__ import annotations

import time

import numpy as np
import pytest

from bench.frames import synthetic_frames
from bench.load import closed_loop
from bench.report import PressureWindow, latency_summary, table
from service.body import parse_body
from service.decode import decode_depth, decode_rgb


def test_closed_loop_stops_by_itself_and_keeps_only_successes_as_latencies() -> None:
    def call(index: int, n: int) -> int:
        time.sleep(0.002)
        return 503 if n % 2 else 200

    t0 = time.perf_counter()
    result = closed_loop(call, concurrency=3, seconds=0.1, min_requests=5)
    assert time.perf_counter() - t0 < 2.0
    assert result.statuses[200] == len(result.latencies_s) >= 5
    assert result.statuses[503] > 0
    assert result.to_dict()["requests_per_s"] > 0


def test_closed_loop_counts_exceptions_as_errors() -> None:
    def call(index: int, n: int) -> int:
        if n == 0:
            raise ConnectionError("refused")
        return 200

    result = closed_loop(call, concurrency=1, seconds=0.01, min_requests=2, warmup=0)
    assert result.statuses["error"] == 1 and "refused" in result.errors[0]


@pytest.mark.parametrize("raw", [False, True])
def test_multipart_body_decodes_to_the_frame_it_was_built_from(raw: bool) -> None:
    frame = synthetic_frames(1, seed=3)[0]
    body, content_type = frame.multipart(raw=raw, top_k=2)
    req = parse_body(body, content_type.encode())
    d, c = req.depth, req.rgb
    depth = decode_depth(d.data, d.encoding, req.depth_scale, d.width, d.height, 10**7)
    rgb = decode_rgb(c.data, c.encoding, c.width, c.height, 10**7)
    assert np.allclose(depth, np.round(frame.depth_m * 1000) / 1000, atol=1e-6)
    assert np.array_equal(rgb, frame.rgb)
    assert req.options.top_k == 2


def test_synthetic_frames_have_dropouts_and_are_reproducible() -> None:
    a, b = synthetic_frames(2, seed=5), synthetic_frames(2, seed=5)
    assert a[0].depth_m.shape == (480, 640)
    assert (a[0].depth_m == 0).any()
    assert a[0].depth_png == b[0].depth_png and a[1].rgb_png == b[1].rgb_png


def test_latency_summary_reads_percentiles_in_milliseconds() -> None:
    summary = latency_summary([i / 1000 for i in range(1, 101)])
    assert summary["n"] == 100
    assert summary["p50_ms"] == pytest.approx(50.5)
    assert summary["p99_ms"] == pytest.approx(99.01)


def test_pressure_window_and_table_render() -> None:
    with PressureWindow() as window:
        pass
    assert "some_percent_during" in window.to_dict()
    text = table([{"a": 1.234, "b": None}], ["a", "b"])
    assert "1.23" in text and "-" in text
