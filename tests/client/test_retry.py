import email.utils

import pytest

from client.retry import RetryPolicy, parse_retry_after


def test_retry_after_seconds_and_http_date():
    assert parse_retry_after("3") == 3.0
    date = email.utils.formatdate(1_000_010.0, usegmt=True)
    assert parse_retry_after(date, now=1_000_000.0) == pytest.approx(10.0)
    assert parse_retry_after(None) is None
    assert parse_retry_after("soon") is None


def test_server_retry_after_wins_over_backoff_but_is_capped():
    policy = RetryPolicy(backoff_s=0.1, max_retry_after_s=5.0)
    assert policy.delay(0, "2") == 2.0
    assert policy.delay(0, "120") == 5.0


def test_backoff_doubles_up_to_its_cap():
    policy = RetryPolicy(backoff_s=0.1, max_backoff_s=0.3)
    assert [policy.delay(a) for a in range(4)] == pytest.approx([0.1, 0.2, 0.3, 0.3])
