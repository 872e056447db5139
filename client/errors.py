"""Exceptions raised by the client, carrying the service's error body `{"error": {code, message, field}}`.

One class per status the contract names, so callers can catch "my input was wrong" (422) apart from
"try later" (503) without parsing strings.
"""

from __future__ import annotations

from typing import Any


class GraspClientError(Exception):
    """Base of everything the client raises on purpose."""


class ResponseFormatError(GraspClientError):
    """The service answered 200 with a body that does not follow the contract."""


class GraspServiceError(GraspClientError):
    """The service answered with an error status; `code`, `message` and `field` come from its body."""

    def __init__(self, status_code: int, code: str, message: str, field: str | None = None,
                 body: Any = None, request_id: str | None = None) -> None:
        self.status_code = status_code
        self.code = code
        self.message = message
        self.field = field
        self.body = body
        self.request_id = request_id
        where = f" (field {field})" if field else ""
        super().__init__(f"HTTP {status_code} {code}: {message}{where}")


class BadRequestError(GraspServiceError):
    """400: the body could not be parsed."""


class UnauthorizedError(GraspServiceError):
    """401: an API key is configured on the service and ours is missing or wrong."""


class PayloadTooLargeError(GraspServiceError):
    """413: body or pixel count over the service's limit."""


class UnsupportedMediaError(GraspServiceError):
    """415: content type or image encoding the service does not decode."""


class InvalidInputError(GraspServiceError):
    """422: well-formed but invalid values (size mismatch, bad intrinsics, non-rigid extrinsics, ...)."""


class ServiceUnavailableError(GraspServiceError):
    """503: still busy or not ready after every retry."""


_BY_STATUS: dict[int, type[GraspServiceError]] = {
    400: BadRequestError,
    401: UnauthorizedError,
    413: PayloadTooLargeError,
    415: UnsupportedMediaError,
    422: InvalidInputError,
    503: ServiceUnavailableError,
}


def service_error(status_code: int, body: Any, text: str, request_id: str | None = None) -> GraspServiceError:
    """The exception for an error response; falls back to the raw text when the body is not the contract's."""
    err = body.get("error") if isinstance(body, dict) else None
    if isinstance(err, dict):
        code = str(err.get("code") or status_code)
        message = str(err.get("message") or "")
        field = err.get("field")
    else:
        code, message, field = str(status_code), text[:500], None
    cls = _BY_STATUS.get(status_code, GraspServiceError)
    return cls(status_code, code, message, None if field is None else str(field), body, request_id)
