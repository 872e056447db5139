"""GraspClient (sync) and AsyncGraspClient: POST /v1/grasp with retries, typed results, typed errors.

Both share request building and response handling; they differ only in how they wait. Nothing here
imports the rest of the repository: robot code needs only numpy, httpx and OpenCV to use it.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

import httpx
import numpy as np

from client.errors import GraspClientError, ResponseFormatError, ServiceUnavailableError, service_error
from client.request import WIRE_FORMATS, GraspRequest, build_request
from client.result import GraspResult, parse_result
from client.retry import RetryPolicy

GRASP_PATH = "/v1/grasp"
READY_PATH = "/readyz"


class ServiceUnreachableError(GraspClientError):
    """No connection could be made after every retry (service down, wrong URL)."""


class _ClientBase:
    def __init__(self, url: str, *, timeout: float | httpx.Timeout = 30.0, retry: RetryPolicy | None = None,
                 wire: str = "multipart", depth_encoding: str = "png", rgb_encoding: str = "png",
                 api_key: str | None = None, headers: dict[str, str] | None = None) -> None:
        if wire not in WIRE_FORMATS:
            raise ValueError(f"wire must be one of {WIRE_FORMATS}, got {wire!r}")
        self.url = url.rstrip("/")
        self.timeout = timeout
        self.retry = retry or RetryPolicy()
        self.wire = wire
        self.depth_encoding = depth_encoding
        self.rgb_encoding = rgb_encoding
        self.headers = dict(headers or {})
        if api_key:
            self.headers["X-API-Key"] = api_key

    def _request(self, depth: np.ndarray, intrinsics: Any, extrinsics: Any, rgb: np.ndarray | None,
                 depth_scale: float | None, options: dict[str, Any]) -> GraspRequest:
        return build_request(depth, intrinsics, extrinsics, rgb, depth_scale, self.depth_encoding,
                             self.rgb_encoding, options)

    def _should_retry(self, response: httpx.Response, attempt: int) -> bool:
        return response.status_code == 503 and attempt < self.retry.retries

    @staticmethod
    def _finish(response: httpx.Response, round_trip_ms: float) -> GraspResult:
        request_id = response.headers.get("x-request-id")
        try:
            body = response.json()
        except ValueError:
            body = None
        if response.status_code != 200:
            raise service_error(response.status_code, body, response.text, request_id)
        try:
            return parse_result(body, round_trip_ms, request_id)
        except (KeyError, TypeError, ValueError) as exc:
            raise ResponseFormatError(f"200 response does not follow the contract: {exc!r}") from exc

    def _unreachable(self, exc: httpx.TransportError) -> ServiceUnreachableError:
        return ServiceUnreachableError(f"cannot reach {self.url}: {exc}")


class GraspClient(_ClientBase):
    """Blocking client; use as a context manager so the connection pool is closed.

    >>> with GraspClient("http://127.0.0.1:8000") as c:          # doctest: +SKIP
    ...     result = c.predict(depth_m, {"fx": 474, "fy": 471, "cx": 320, "cy": 240}, T_base_camera)
    """

    def __init__(self, url: str, *, transport: httpx.BaseTransport | None = None, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        self._http = httpx.Client(base_url=self.url, timeout=self.timeout, headers=self.headers, transport=transport)

    def __enter__(self) -> GraspClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def predict(self, depth: np.ndarray, intrinsics: Any, extrinsics: Any = None, rgb: np.ndarray | None = None,
                *, depth_scale: float | None = None, **options: Any) -> GraspResult:
        """Best grasps for one frame. `options` are the contract's (`top_k`, `mode`, `roi`, `table_z`, ...)."""
        kwargs = self._request(depth, intrinsics, extrinsics, rgb, depth_scale, options).http_kwargs(self.wire)
        attempt = 0
        while True:
            start = time.perf_counter()
            try:
                response = self._http.post(GRASP_PATH, **kwargs)
            except httpx.ConnectError as exc:
                if attempt >= self.retry.retries:
                    raise self._unreachable(exc) from exc
                time.sleep(self.retry.delay(attempt))
                attempt += 1
                continue
            round_trip_ms = (time.perf_counter() - start) * 1e3
            if not self._should_retry(response, attempt):
                return self._finish(response, round_trip_ms)
            time.sleep(self.retry.delay(attempt, response.headers.get("retry-after")))
            attempt += 1

    def wait_until_ready(self, timeout_s: float = 60.0, poll_s: float = 0.25) -> None:
        """Block until GET /readyz answers 200 (model loaded and warmed up)."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                if self._http.get(READY_PATH, timeout=min(2.0, timeout_s)).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise ServiceUnavailableError(503, "not_ready", f"{self.url} not ready within {timeout_s:.0f} s")
            time.sleep(poll_s)


class AsyncGraspClient(_ClientBase):
    """Asyncio twin of GraspClient, for robot stacks that already run an event loop."""

    def __init__(self, url: str, *, transport: httpx.AsyncBaseTransport | None = None, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        self._http = httpx.AsyncClient(base_url=self.url, timeout=self.timeout, headers=self.headers,
                                       transport=transport)

    async def __aenter__(self) -> AsyncGraspClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self._http.aclose()

    async def predict(self, depth: np.ndarray, intrinsics: Any, extrinsics: Any = None,
                      rgb: np.ndarray | None = None, *, depth_scale: float | None = None,
                      **options: Any) -> GraspResult:
        """Same contract as GraspClient.predict."""
        kwargs = self._request(depth, intrinsics, extrinsics, rgb, depth_scale, options).http_kwargs(self.wire)
        attempt = 0
        while True:
            start = time.perf_counter()
            try:
                response = await self._http.post(GRASP_PATH, **kwargs)
            except httpx.ConnectError as exc:
                if attempt >= self.retry.retries:
                    raise self._unreachable(exc) from exc
                await asyncio.sleep(self.retry.delay(attempt))
                attempt += 1
                continue
            round_trip_ms = (time.perf_counter() - start) * 1e3
            if not self._should_retry(response, attempt):
                return self._finish(response, round_trip_ms)
            await asyncio.sleep(self.retry.delay(attempt, response.headers.get("retry-after")))
            attempt += 1
