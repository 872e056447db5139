"""The FastAPI application: routes, lifespan (models loaded and warmed up once) and middleware order.

`create_app(settings)` builds a self-contained app (its own registry, metrics and worker threads), so tests
and the CLI share one code path. Routes only move bytes: the request body goes untouched to a worker thread
where `GraspPipeline` does all the work, keeping the event loop free to accept and shed requests.
"""

from __future__ import annotations

import asyncio
import functools
import json
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST
from pydantic import BaseModel, Field
from starlette.routing import Match

from service import kserve, viewer
from service.access_log import AccessLog
from service.errors import ApiError, install_error_handlers
from service.limits import OPEN_PATHS, ApiKey, BodyLimit, ConcurrencyLimit, ContentEncoding
from service.metrics import Metrics
from service.pipeline import GraspPipeline
from service.registry import Registry
from service.schemas import (
    ErrorResponse,
    GraspMeta,
    GraspRequest,
    GraspResponse,
    Health,
    ModelInfo,
    ModelList,
    Readiness,
)
from service.schemas_v2 import V2InferRequest
from service.settings import Settings

VERSION = "1.0.0"
ERROR_STATUSES = (400, 401, 408, 413, 415, 422, 503)
GRASP_BODY = {
    "required": True,
    "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/GraspRequest"}},
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "required": ["depth", "request"],
                "properties": {
                    "depth": {"type": "string", "format": "binary", "description": "PNG / TIFF / NPY or raw bytes"},
                    "rgb": {"type": "string", "format": "binary", "description": "PNG / JPEG or raw rgb8 bytes"},
                    "request": {"$ref": "#/components/schemas/GraspMeta"},
                },
            },
            "encoding": {"request": {"contentType": "application/json"}},
        },
    },
}
EXTRA_SCHEMAS = (GraspRequest, GraspMeta, V2InferRequest)


class ServedModelInfo(ModelInfo):
    """A loaded model, with whether it answers its mode and why (the choice made at start-up)."""

    serves_mode: bool = Field(description="whether requests for its mode (options.mode, or a default) get this model")
    serves_mode_reason: str = Field(
        description="why it answers its mode or not, e.g. 'pinned by GRASP_VARIANT=int8' or 'start-up timing: int8 "
        "2.20x the throughput of its source with every core busy, ...'"
    )
    default_reason: dict[str, str] = Field(
        default_factory=dict, description="for each channel set in default_for, why this model is its default"
    )


class DefaultChoice(BaseModel):
    channels: str = Field(description="rgb+depth or depth: the channels a request sends")
    model: str | None = Field(description="the model answering such a request that names neither mode nor model")
    basis: str = Field(description="pinned (GRASP_DEFAULT_FOR_*), ranked, only, or none")
    reason: str


class ServedModelList(ModelList):
    models: list[ServedModelInfo]
    variant: str = Field(description="GRASP_VARIANT in force: auto (the start-up timing decides), float32, int8, fp16")
    defaults: list[DefaultChoice] = Field(description="the default model per channel set and why")


def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    return {s: {"model": ErrorResponse} for s in statuses}


def not_ready(registry: Registry, retry_after_s: int) -> ApiError:
    reason = "; ".join(registry.problems) or "models are loading"
    return ApiError(503, "not_ready", f"service not ready: {reason}", None, {"Retry-After": str(retry_after_s)})


def add_openapi(app: FastAPI) -> None:
    """The generated schema plus the request models that routes read from raw bytes (FastAPI cannot see them)."""

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for model in EXTRA_SCHEMAS:
                body = model.model_json_schema(ref_template="#/components/schemas/{model}")
                components.update(body.pop("$defs", {}))
                components[model.__name__] = body
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def route_label(app: FastAPI) -> Callable[[dict], str]:
    """Route template for metrics, also for requests refused by middleware before routing."""

    def label(scope: dict) -> str:
        route = scope.get("route")
        if route is not None:
            return route.path
        for candidate in (*app.router.routes, *kserve.router.routes):
            path = getattr(candidate, "path", None)  # included routers have none; their routes are listed
            if path is not None and candidate.matches(scope)[0] is Match.FULL:
                return path
        return "unmatched"

    return label


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        registry = await asyncio.to_thread(Registry.load, settings.model_dir, settings)
        # One thread per admitted request: decoding and pre/postprocessing of the next requests overlap the ones
        # inferring; the registry's `Cores` keeps ORT's threads to the cores.
        executor = ThreadPoolExecutor(settings.max_in_flight, thread_name_prefix="grasp-worker")
        loop = asyncio.get_running_loop()

        async def run_in_worker(fn: Callable, *args: Any) -> Any:
            return await loop.run_in_executor(executor, functools.partial(fn, *args))

        app.state.registry = registry
        pipeline = GraspPipeline(registry, settings, metrics)
        app.state.pipeline = pipeline
        app.state.run_in_worker = run_in_worker
        for m in registry.models.values():
            metrics.model_info.labels(m.name, m.manifest.mode, m.manifest.version, m.manifest.sha256).set(1)
        metrics.observe_choices(registry)
        metrics.ready.set(1 if registry.ready else 0)
        try:
            yield
        finally:
            metrics.ready.set(0)
            executor.shutdown(wait=True)
            pipeline.close()

    app = FastAPI(
        title="UG-Net V2 grasp service",
        version=VERSION,
        description="One RGB-D frame in, the best parallel-jaw grasps out (pixels, camera and robot base frame).",
        lifespan=lifespan,
    )
    app.state.registry = Registry(problems=["models are loading"])
    app.state.settings = settings
    app.state.metrics = metrics
    install_error_handlers(app, lambda reason: metrics.rejections.labels(reason).inc())
    add_routes(app, settings, metrics)
    app.include_router(kserve.router)
    app.include_router(viewer.router())
    add_openapi(app)
    reject = metrics.rejections.labels
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes, on_reject=lambda r: reject(r).inc(),
                       timeout_s=settings.body_timeout_s)
    app.add_middleware(
        ConcurrencyLimit, max_in_flight=settings.max_in_flight, retry_after_s=settings.retry_after_s,
        on_reject=lambda r: reject(r).inc(), max_queue=settings.max_queue,
        max_queue_delay_s=settings.max_queue_delay_ms / 1000,
    )
    app.add_middleware(ContentEncoding, on_reject=lambda r: reject(r).inc())  # before a slot is taken
    if settings.api_key is not None:
        app.add_middleware(ApiKey, key=settings.api_key.get_secret_value(), on_reject=lambda r: reject(r).inc(),
                           open_paths=OPEN_PATHS | viewer.PUBLIC_PATHS)
    app.add_middleware(AccessLog, metrics=metrics, route_label=route_label(app))
    return app


def add_routes(app: FastAPI, settings: Settings, metrics: Metrics) -> None:
    async def grasp(request: Request) -> Response:
        registry: Registry = request.app.state.registry
        if not registry.ready:
            raise not_ready(registry, settings.retry_after_s)
        body = await request.body()
        t0 = time.perf_counter()
        content_type = request.headers.get("content-type", "").encode("latin-1")
        result = await request.app.state.run_in_worker(request.app.state.pipeline.run, body, content_type, t0)
        return Response(json.dumps(result), media_type="application/json")

    for path, summary in (("/grasp", "Best grasps for one frame"), ("/v1/grasp", "Best grasps for one frame (v1)")):
        app.add_api_route(
            path, grasp, methods=["POST"], summary=summary, response_model=None,
            responses={200: {"model": GraspResponse}, **error_responses(*ERROR_STATUSES)},
            openapi_extra={"requestBody": GRASP_BODY}, tags=["grasp"],
        )

    @app.get("/healthz", response_model=Health, tags=["operations"])
    async def healthz() -> dict:
        """The process is alive (says nothing about models)."""
        return {"status": "ok"}

    @app.get("/readyz", response_model=Readiness, responses={503: {"model": Readiness}}, tags=["operations"])
    async def readyz(request: Request) -> JSONResponse:
        """Every model loaded, checked and warmed up; 503 with the reason otherwise."""
        registry: Registry = request.app.state.registry
        body = {"ready": registry.ready, "models": sorted(registry.models), "reason": "; ".join(registry.problems)}
        if registry.ready:
            return JSONResponse({**body, "reason": None})
        return JSONResponse(body, status_code=503, headers={"Retry-After": str(settings.retry_after_s)})

    @app.get(
        "/metrics", tags=["operations"], response_class=Response,
        responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}, "description": "Prometheus"}},
    )
    async def prometheus() -> Response:
        return Response(metrics.render(), media_type=CONTENT_TYPE_LATEST)

    @app.get("/v1/models", response_model=ServedModelList, responses=error_responses(401), tags=["operations"])
    async def models(request: Request) -> dict:
        """Loaded models with their manifests (mode, input size, training data, measured accuracy) and execution
        provider, which model answers each mode and each channel set and why; models that failed their load-time
        check on this CPU are listed apart with the reason."""
        registry: Registry = request.app.state.registry
        defaults = registry.defaults  # by channel set; empty while loading
        return {
            "models": [
                {
                    "name": m.name, "mode": m.manifest.mode, "version": m.manifest.version, "sha256": m.manifest.sha256,
                    "channels": m.manifest.channels, "input_size": m.manifest.input_size, "arch": m.manifest.arch,
                    "parameters": m.manifest.parameters, "provider": m.provider,
                    "speedup_vs_source": m.speed.loaded if m.speed else None,
                    "lone_speedup_vs_source": m.speed.lone if m.speed else None,
                    "default_for": [k for k, d in defaults.items() if d.model is m],
                    "serves_mode": registry.modes[m.manifest.mode].model is m,
                    "serves_mode_reason": registry.mode_reason(m),
                    "default_reason": {k: d.reason for k, d in defaults.items() if d.model is m},
                    "manifest": m.manifest.to_dict(),
                }
                for m in registry.models.values()
            ],
            "variant": registry.variant,
            "defaults": [{"channels": k, "model": d.model.name if d.model else None, "basis": d.basis,
                          "reason": d.reason} for k, d in defaults.items()],
            "refused": [{"name": name, "reason": reason} for name, reason in sorted(registry.refused.items())],
        }
