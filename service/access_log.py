"""JSON logs: one access line per request with its request id (echoed in X-Request-ID), plus request metrics.

The id is taken from the client's X-Request-ID when it is a sane token, so a robot can correlate its own logs;
anything else (too long, odd characters that could forge log lines) is replaced by a fresh one.
"""

from __future__ import annotations

import json
import logging
import re
import time
import uuid
from collections.abc import Callable

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.limits import header
from service.metrics import Metrics

SAFE_ID = re.compile(rb"^[A-Za-z0-9._:-]{1,128}$")
log = logging.getLogger("service.access")


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        line = {"ts": round(record.created, 3), "level": record.levelname.lower(), "logger": record.name}
        line["msg"] = record.getMessage()
        line.update(getattr(record, "fields", {}))
        if record.exc_info:
            line["exc"] = self.formatException(record.exc_info)
        return json.dumps(line)


def configure_logging(level: str) -> None:
    handler = logging.StreamHandler()
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


class AccessLog:
    def __init__(self, app: ASGIApp, metrics: Metrics, route_label: Callable[[Scope], str]) -> None:
        self.app, self.metrics, self.route_label = app, metrics, route_label

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = header(scope, b"x-request-id")
        request_id = given.decode() if given is not None and SAFE_ID.match(given) else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = request_id
        status = 500
        t0 = time.perf_counter()

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                message["headers"] = [*message.get("headers", []), (b"x-request-id", request_id.encode())]
            await send(message)

        self.metrics.in_flight.inc()
        try:
            await self.app(scope, receive, send_with_id)
        finally:
            self.metrics.in_flight.dec()
            seconds = time.perf_counter() - t0
            route = self.route_label(scope)
            method = scope["method"]
            self.metrics.requests.labels(route, method, str(status)).inc()
            self.metrics.latency.labels(route, method, str(status)).observe(seconds)
            client = scope.get("client")
            fields = {
                "request_id": request_id, "method": method, "path": scope["path"], "route": route,
                "status": status, "duration_ms": round(seconds * 1000, 2), "client": client[0] if client else None,
            }
            log.info("access", extra={"fields": fields})
