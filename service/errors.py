"""The error shape of the API: {"error": {"code", "message", "field"}} with the status that fits.

Bad input is always a 4xx naming the offending field; only a bug in the service may produce a 500, and the
generic handler still answers in this shape so clients parse one format. The Open Inference Protocol's routes
(/v2...) answer in the shape that protocol fixes, {"error": "<message>"} with the field named in the message,
because its clients (tritonclient, the KServe SDK) read `error` as a string.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

log = logging.getLogger("service.errors")


class ApiError(Exception):
    """An answer to bad input or an unavailable service, raised anywhere below the routes."""

    def __init__(
        self, status: int, code: str, message: str, field: str | None = None, headers: dict[str, str] | None = None
    ) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message
        self.field = field
        self.headers = headers or {}


def malformed(message: str, field: str | None = None) -> ApiError:
    return ApiError(400, "malformed", message, field)


def unsupported(message: str, field: str | None = None) -> ApiError:
    return ApiError(415, "unsupported_media", message, field)


def invalid(message: str, field: str | None = None, code: str = "invalid_value") -> ApiError:
    return ApiError(422, code, message, field)


def too_large(message: str, field: str | None = None) -> ApiError:
    return ApiError(413, "too_large", message, field)


def body_timeout(message: str) -> ApiError:
    return ApiError(408, "body_timeout", message, "body")


def error_body(code: str, message: str, field: str | None = None, path: str = "") -> dict:
    if path == "/v2" or path.startswith("/v2/"):
        return {"error": f"{field}: {message}" if field else message}
    return {"error": {"code": code, "message": message, "field": field}}


def error_response(
    request: Request, status: int, code: str, message: str, field: str | None = None, headers=None
) -> JSONResponse:
    body = error_body(code, message, field, request.scope["path"])
    return JSONResponse(body, status_code=status, headers=headers)


def loc_to_field(loc: tuple | list) -> str | None:
    """('body', 'intrinsics', 'fx') -> 'intrinsics.fx'; the transport prefix means nothing to a client."""
    parts = [str(p) for p in loc if p not in ("body", "query", "path", "header")]
    return ".".join(parts) or None


def validation_error(exc_errors: list[dict], prefix: str = "") -> ApiError:
    """First pydantic error as a 422 naming its field (prefix: where the JSON came from, e.g. 'request')."""
    first = exc_errors[0] if exc_errors else {"loc": (), "msg": "invalid request"}
    field = loc_to_field(first.get("loc", ()))
    if prefix:
        field = f"{prefix}.{field}" if field else prefix
    return invalid(str(first.get("msg", "invalid value")), field)


def install_error_handlers(app: FastAPI, on_reject: Callable[[str], None]) -> None:
    """JSON error handlers; on_reject(code) counts every refused request by reason."""

    async def on_api_error(request: Request, exc: ApiError) -> JSONResponse:
        on_reject(exc.code)
        return error_response(request, exc.status, exc.code, exc.message, exc.field, exc.headers)

    async def on_validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        err = validation_error(list(exc.errors()))
        on_reject(err.code)
        return error_response(request, err.status, err.code, err.message, err.field)

    async def on_http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return error_response(request, exc.status_code, code, str(exc.detail), None, getattr(exc, "headers", None))

    async def on_crash(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error", exc_info=exc)
        return error_response(request, 500, "internal", "internal error")

    app.add_exception_handler(ApiError, on_api_error)
    app.add_exception_handler(RequestValidationError, on_validation)
    app.add_exception_handler(StarletteHTTPException, on_http)
    app.add_exception_handler(Exception, on_crash)
