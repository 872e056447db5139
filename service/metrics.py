"""Prometheus metrics of one app instance, on its own registry (no process-global state, so tests can build
many apps). Names follow Prometheus conventions: base units, `_seconds` histograms, `_total` counters.
"""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

LATENCY_BUCKETS_S = (0.005, 0.01, 0.02, 0.03, 0.04, 0.05, 0.075, 0.1, 0.15, 0.25, 0.5, 1.0, 2.5, 5.0)


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "grasp_http_requests_total", "HTTP requests answered", ["route", "method", "status"], registry=self.registry
        )
        self.latency = Histogram(
            "grasp_http_request_duration_seconds",
            "HTTP request latency, first byte in to last byte out",
            ["route", "method", "status"],
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.in_flight = Gauge("grasp_http_requests_in_flight", "HTTP requests being served", registry=self.registry)
        self.stages = Histogram(
            "grasp_pipeline_stage_duration_seconds",
            "Grasp pipeline stage latency (decode, preprocess, inference, postprocess, total = planning time)",
            ["stage", "model"],
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.rejections = Counter(
            "grasp_rejections_total", "Requests refused, by reason", ["reason"], registry=self.registry
        )
        self.model_info = Gauge(
            "grasp_model_info", "Loaded models (value 1)", ["name", "mode", "version", "sha256"], registry=self.registry
        )
        self.ready = Gauge("grasp_ready", "1 when every model loaded and warmed up", registry=self.registry)

    def observe_stages(self, model: str, timing_ms: dict[str, float]) -> None:
        for stage, ms in timing_ms.items():
            self.stages.labels(stage, model).observe(ms / 1000.0)

    def render(self) -> bytes:
        return generate_latest(self.registry)
