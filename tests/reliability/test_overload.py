"""Overload against the live server with its shipped settings: 4x the sustainable rate for a few seconds.

The full-length run with figures and plot is `python -m bench.reliability overload`; this is its short form.
Nothing here depends on the machine's speed: rates are multiples of the measured sustainable rate and recovery is
judged in measured service times."""

from __future__ import annotations

from bench.load import Sample, synthetic_request
from bench.reliability.overload import RECOVERY_SERVICE_TIMES, OverloadConfig, measure, served_again_s, verdict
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


def overload_result(statuses_after_drop: list[int], service_ms: float) -> dict:
    """A result whose requests after the drop (at 1 s) start one service time apart."""
    service_s = service_ms / 1000
    samples = [Sample(0.5, 0.001, 503, "1"), Sample(0.6, service_s, 200, None)]
    samples += [Sample(1.0 + k * service_s, service_s, code, None) for k, code in enumerate(statuses_after_drop)]
    return {"shed": 1, "shed_without_retry_after": 0, "other_count": 0, "other": [], "unloaded_p50_ms": service_ms,
            "served_again_s": served_again_s(samples, 1.0), "recovery_s": None}


def test_recovery_is_judged_in_service_times_not_seconds():
    backlog = RECOVERY_SERVICE_TIMES - 5
    for service_ms in (20.0, 200.0):  # a fast and a ten times slower machine: the same verdict
        assert verdict(overload_result([503] * backlog + [200] * 30, service_ms), latency_bars=False) == []
        late = verdict(overload_result([503] * (RECOVERY_SERVICE_TIMES + 5) + [200] * 30, service_ms),
                       latency_bars=False)
        assert late and "service times" in late[0]
        assert verdict(overload_result([200] * 30 + [503], service_ms), latency_bars=False)  # shed at the end
