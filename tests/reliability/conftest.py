"""Fixtures for the reliability tests: the service tests' tiny models and scene (imported, not copied), models
slow enough to hold requests in flight, and live `python -m service` processes on loopback.

The service tests' `model_dir`, `scene` and `kit` fixtures come from tests/service/conftest.py, loaded by path
because importlib mode gives conftest files no import name, and are re-exported here unchanged.
"""

from __future__ import annotations

import importlib.util
import socket
import statistics
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import httpx
import pytest

from bench.server import CHECK_ENV, ServiceProcess
from tests.tiny_models import build_slow_model

_spec = importlib.util.spec_from_file_location(
    "service_test_fixtures", Path(__file__).resolve().parents[1] / "service" / "conftest.py"
)
service_fixtures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(service_fixtures)

model_dir = service_fixtures.model_dir
scene = service_fixtures.scene
kit = service_fixtures.kit


@pytest.fixture(scope="session")
def slow_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("slow_models")
    build_slow_model(directory, "slow_depth", convs=8)
    return directory


@pytest.fixture(scope="session")
def drain_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """About a second per inference: long enough to SIGTERM a server with requests in flight."""
    directory = tmp_path_factory.mktemp("drain_models")
    build_slow_model(directory, "drain_depth", convs=96)
    return directory


@pytest.fixture(scope="module")
def live(model_dir: Path) -> Iterator[ServiceProcess]:
    """One `python -m service` per test module, serving the tiny models."""
    with ServiceProcess(model_dir, env=CHECK_ENV) as server:
        yield server


def raw_exchange(port: int, chunks: list[bytes], timeout_s: float = 30.0) -> bytes:
    """Send bytes as they are (no client-side framing or validation) and return the server's first response,
    stopping once it is complete (the server may keep the connection open afterwards)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as sock:
        try:
            for chunk in chunks:
                sock.sendall(chunk)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server answered and closed early; its answer is still in the receive buffer
        answer = b""
        try:
            while not response_complete(answer) and (data := sock.recv(65536)):
                answer += data
        except (ConnectionResetError, TimeoutError):
            pass
    return answer


def response_complete(answer: bytes) -> bool:
    head, sep, body = answer.partition(b"\r\n\r\n")
    if not sep:
        return False
    for line in head.split(b"\r\n")[1:]:
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            return len(body) >= int(value)
    return False


def status_of(answer: bytes) -> int | None:
    """HTTP status code of the first response in a raw answer, None when the server sent nothing."""
    if not answer.startswith(b"HTTP/1.1 "):
        return None
    return int(answer[9:12])


def service_time_s(url: str, body: dict, runs: int = 3) -> float:
    """Median wall time of an ordinary /grasp request on this machine, now: the unit that the tests' time bounds
    are stated in, so that they hold on a slower or busier CPU as they do on a fast one."""
    times = []
    with httpx.Client(timeout=60) as http:
        for _ in range(runs):
            t0 = time.perf_counter()
            assert http.post(url + "/grasp", json=body).status_code == 200
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


@pytest.fixture(scope="session")
def wire() -> SimpleNamespace:
    """Raw-socket and timing helpers for test modules (importlib mode gives them no import path to this file)."""
    return SimpleNamespace(exchange=raw_exchange, status_of=status_of, service_time_s=service_time_s)
