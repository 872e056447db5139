"""Prometheus metrics of one app instance, on its own registry (no process-global state, so tests can build
many apps). Names follow Prometheus conventions: base units, `_seconds` histograms, `_total` counters.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

if TYPE_CHECKING:
    from service.registry import Registry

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
        # What answers, decided once at start-up, and why: a deployment can alert on a model changing across restarts.
        self.mode_model = Gauge(
            "grasp_mode_model_info", "Model answering each mode (value 1): variant float32 / int8 / fp16, basis pinned "
            "(GRASP_VARIANT), timing (start-up timing), accuracy, untimed, refused or only, reason in words",
            ["mode", "model", "variant", "basis", "reason"], registry=self.registry,
        )
        self.default_model = Gauge(
            "grasp_default_model_info", "Model answering requests that name neither mode nor model, per channel set "
            "(value 1): basis pinned (GRASP_DEFAULT_FOR_*), ranked or only, reason in words",
            ["channels", "model", "mode", "basis", "reason"], registry=self.registry,
        )
        self.variant_speedup = Gauge(
            "grasp_variant_speedup_ratio", "A variant's speed over its float32 source's, timed at start-up: load busy "
            "(every core running one single-thread inference) or lone (one inference on all cores)",
            ["model", "load"], registry=self.registry,
        )

    def observe_stages(self, model: str, timing_ms: dict[str, float]) -> None:
        for stage, ms in timing_ms.items():
            self.stages.labels(stage, model).observe(ms / 1000.0)

    def observe_choices(self, registry: Registry) -> None:
        """What the registry chose (by mode and by channel set) and the timing it had, once after loading."""
        for mode, choice in registry.modes.items():
            self.mode_model.labels(mode, choice.model.name, choice.model.kind, choice.basis, choice.reason).set(1)
        for model in registry.models.values():
            if model.speed is not None:
                self.variant_speedup.labels(model.name, "busy").set(model.speed.loaded)
                self.variant_speedup.labels(model.name, "lone").set(model.speed.lone)
        for channels, choice in registry.defaults.items():
            if choice.model is not None:
                self.default_model.labels(channels, choice.model.name, choice.model.manifest.mode, choice.basis,
                                          choice.reason).set(1)

    def render(self) -> bytes:
        return generate_latest(self.registry)
