"""When to try a request again: 503 (busy or not ready) and refused connections, with backoff.

Predictions have no side effects, so resending is safe; read timeouts are not retried because the
service may still be working on the first copy and a second would only add load.
"""

from __future__ import annotations

import email.utils
import time
from dataclasses import dataclass


def parse_retry_after(value: str | None, now: float | None = None) -> float | None:
    """Seconds to wait from a Retry-After header (delta-seconds or an HTTP date); None if absent or unreadable."""
    if not value:
        return None
    value = value.strip()
    if value.isdigit():
        return float(value)
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


@dataclass(frozen=True)
class RetryPolicy:
    """`retries` extra attempts; waits Retry-After when the service gives it, else exponential backoff."""

    retries: int = 3
    backoff_s: float = 0.25
    max_backoff_s: float = 4.0
    max_retry_after_s: float = 30.0

    def delay(self, attempt: int, retry_after: str | None = None) -> float:
        """Seconds to sleep before attempt number `attempt + 1` (attempt 0 is the first try)."""
        server = parse_retry_after(retry_after)
        if server is not None:
            return min(server, self.max_retry_after_s)
        return min(self.backoff_s * 2.0**attempt, self.max_backoff_s)
