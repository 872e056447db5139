"""Pure ASGI middleware that protects the service before any request reaches the pipeline.

- BodyLimit counts body bytes as they stream in and stops at the limit (413). Content-Length is only used to
  refuse early; a lying or absent header is caught by the count. The whole body must also arrive within a
  deadline (408), so slow uploads cannot hold in-flight slots and starve real requests.
- ConcurrencyLimit admits `max_in_flight` requests to inference routes and queues a few more for a bounded
  time; beyond that it sheds with 503 + Retry-After, so a burst is served and an overload cannot grow latency.
- ContentEncoding refuses bodies in an encoding the service does not decode (415).
- ApiKey compares the key in constant time (401 when configured and missing or wrong); probes and the static viewer
  page (`open_paths`) stay open.
Rejections are reported through a callback (metrics), never by printing.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import re
from collections import deque
from collections.abc import Callable, Iterable

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.errors import body_timeout, error_body, too_large

OPEN_PATHS = frozenset({"/healthz", "/readyz", "/metrics", "/v2/health/live", "/v2/health/ready"})
INFERENCE_PATHS = re.compile(r"^(/grasp|/v1/grasp|/v2/models/[^/]+(/versions/[^/]+)?/infer)$")


async def send_error(
    scope: Scope, send: Send, status: int, code: str, message: str, field: str | None = None, headers: Iterable = ()
) -> None:
    body = json.dumps(error_body(code, message, field, scope["path"])).encode()
    raw_headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw_headers += [(k.encode(), v.encode()) for k, v in headers]
    await send({"type": "http.response.start", "status": status, "headers": raw_headers})
    await send({"type": "http.response.body", "body": body})


def header(scope: Scope, name: bytes) -> bytes | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return value
    return None


class BodyLimit:
    def __init__(self, app: ASGIApp, max_bytes: int, on_reject: Callable[[str], None], timeout_s: float = 10.0) -> None:
        self.app, self.max_bytes, self.on_reject, self.timeout_s = app, max_bytes, on_reject, timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = header(scope, b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            self.on_reject("body_too_large")
            await send_error(scope, send, 413, "too_large", f"body exceeds {self.max_bytes} bytes", "body")
            return
        received, complete = 0, False
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.timeout_s

        async def counted() -> Message:
            nonlocal received, complete
            if complete:  # after the body only a disconnect can come: no deadline for that wait
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), max(deadline - loop.time(), 0.0))
            except TimeoutError:
                self.on_reject("body_timeout")
                raise body_timeout(f"the body did not arrive within {self.timeout_s:g} s") from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                complete = not message.get("more_body", False)
                if received > self.max_bytes:
                    self.on_reject("body_too_large")
                    raise too_large(f"body exceeds {self.max_bytes} bytes", "body")
            return message

        await self.app(scope, counted, send)


class ConcurrencyLimit:
    """At most `max_in_flight` requests on inference routes; up to `max_queue` more wait, first come first served,
    for at most `max_queue_delay_s`. Only what would wait longer, or finds the queue full, is shed (503 +
    Retry-After): a short burst is served, a sustained overload is refused fast instead of growing latency."""

    def __init__(
        self, app: ASGIApp, max_in_flight: int, retry_after_s: int, on_reject: Callable[[str], None],
        max_queue: int, max_queue_delay_s: float,
    ) -> None:
        self.app, self.max_in_flight, self.retry_after_s, self.on_reject = app, max_in_flight, retry_after_s, on_reject
        self.max_queue, self.max_queue_delay_s = max_queue, max_queue_delay_s
        self.in_flight = 0
        self.waiting: deque[asyncio.Future] = deque()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not INFERENCE_PATHS.match(scope["path"]):
            await self.app(scope, receive, send)
            return
        refusal = await self._admit()
        if refusal is not None:
            self.on_reject("overloaded")
            await send_error(scope, send, 503, "overloaded", refusal, None,
                             [("retry-after", str(self.retry_after_s))])
            return
        try:
            await self.app(scope, receive, send)
        finally:
            self._release()

    async def _admit(self) -> str | None:
        """None once the request holds a slot, else why it is refused."""
        if self.in_flight < self.max_in_flight and not self.waiting:
            self.in_flight += 1
            return None
        if len(self.waiting) >= self.max_queue:
            return f"{self.in_flight} requests in flight and {len(self.waiting)} queued; retry later"
        turn = asyncio.get_running_loop().create_future()
        self.waiting.append(turn)
        try:
            await asyncio.wait_for(asyncio.shield(turn), self.max_queue_delay_s)
        except TimeoutError:
            if self._leave(turn):  # the slot came just as the wait ended
                return None
            return f"no slot within the {1000 * self.max_queue_delay_s:g} ms queue delay; retry later"
        except asyncio.CancelledError:  # the client went away while queued
            if self._leave(turn):
                self._release()
            raise
        return None

    def _leave(self, turn: asyncio.Future) -> bool:
        """Take a request out of the queue; True when it was handed a slot meanwhile (it holds it now)."""
        if turn.done():
            return True
        self.waiting.remove(turn)
        return False

    def _release(self) -> None:
        """A finished request hands its slot to the longest-waiting one, or frees it."""
        if self.waiting:
            self.waiting.popleft().set_result(None)
        else:
            self.in_flight -= 1


class ContentEncoding:
    """A body must arrive as it was sent: one with a Content-Encoding the service does not decode (gzip, br, ...)
    is refused with 415 rather than read as if it were plain JSON or images."""

    def __init__(self, app: ASGIApp, on_reject: Callable[[str], None]) -> None:
        self.app, self.on_reject = app, on_reject

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        encoding = header(scope, b"content-encoding") if scope["type"] == "http" else None
        if encoding is not None and encoding.strip().lower() not in (b"", b"identity"):
            self.on_reject("unsupported_encoding")
            await send_error(scope, send, 415, "unsupported_media",
                             f"content-encoding {encoding.decode('latin-1')!r} is not decoded; send the body as is",
                             "content-encoding")
            return
        await self.app(scope, receive, send)


class ApiKey:
    def __init__(
        self, app: ASGIApp, key: str, on_reject: Callable[[str], None], open_paths: frozenset[str] = OPEN_PATHS
    ) -> None:
        self.app, self.key, self.on_reject, self.open_paths = app, key.encode(), on_reject, open_paths

    def _presented(self, scope: Scope) -> bytes:
        key = header(scope, b"x-api-key")
        if key is not None:
            return key
        auth = header(scope, b"authorization") or b""
        return auth[7:] if auth[:7].lower() == b"bearer " else b""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["path"] in self.open_paths:
            await self.app(scope, receive, send)
            return
        if not hmac.compare_digest(self._presented(scope), self.key):
            self.on_reject("unauthorized")
            await send_error(
                scope, send, 401, "unauthorized", "missing or wrong API key (X-API-Key or Authorization: Bearer)", None,
                [("www-authenticate", "Bearer")],
            )
            return
        await self.app(scope, receive, send)
