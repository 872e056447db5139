"""Overload against the live server with its shipped settings: 4x the sustainable rate for a few seconds.

The full-length run with figures and plot is `python -m bench.reliability overload`; this is its short form."""

from __future__ import annotations

from bench.load import synthetic_request
from bench.reliability.overload import OverloadConfig, measure, verdict
from bench.server import CHECK_ENV, ServiceProcess


def test_4x_overload_is_shed_with_retry_after_and_the_service_recovers(slow_model_dir):
    """Behaviour only; the latency bars (503 fast, accepted p99 <= 3x unloaded) are `python -m bench.reliability
    overload`'s figures, measured on a quiet machine rather than asserted in a shared CI run."""
    with ServiceProcess(slow_model_dir, env=CHECK_ENV) as server:
        result = measure(server.url, synthetic_request(),
                         OverloadConfig(factor=4.0, overload_s=3.0, recovery_s=2.0, unloaded_requests=20))
        assert server.alive()
    figures = {k: v for k, v in result.items() if k != "samples"}
    print(figures)
    assert verdict(result, latency_bars=False) == [], figures
