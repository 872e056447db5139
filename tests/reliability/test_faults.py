"""Faults a deployment meets: broken model files, slow clients, and SIGTERM with requests in flight.

Each runs against a real `python -m service` process, because what matters is the process: that it stays up,
says why in its log, reports not-ready to the orchestrator, and drains before it exits.
"""

from __future__ import annotations

import json
import shutil
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from bench.server import CHECK_ENV, ServiceProcess

PROMPT_FACTOR = 20  # "promptly": within this many ordinary requests, measured in the same test


def break_model(model_dir: Path, target: Path, damage: str) -> None:
    """Copy tiny_depth into target, then damage it the way deployments do."""
    shutil.copy(model_dir / "tiny_depth.json", target)
    onnx = target / "tiny_depth.onnx"
    if damage == "missing":
        return
    shutil.copy(model_dir / "tiny_depth.onnx", onnx)
    if damage == "truncated":
        onnx.write_bytes(onnx.read_bytes()[: onnx.stat().st_size // 2])
    elif damage == "truncated, manifest re-hashed":  # the checksum passes, so onnxruntime itself must refuse it
        from service.manifest import Manifest, sha256_file

        onnx.write_bytes(onnx.read_bytes()[: onnx.stat().st_size // 2])
        manifest = Manifest.load(target / "tiny_depth.json")
        manifest.sha256 = sha256_file(onnx)
        manifest.save(target / "tiny_depth.json")
    elif damage == "replaced":
        shutil.copy(model_dir / "tiny_rgbd.onnx", onnx)


@pytest.mark.parametrize(
    ("damage", "logged"),
    [
        ("missing", "model file missing"),
        ("truncated", "does not match manifest"),
        ("truncated, manifest re-hashed", "onnxruntime cannot open it"),
        ("replaced", "does not match manifest"),
    ],
)
def test_broken_model_file_is_logged_not_ready_and_no_crash(model_dir, tmp_path, damage, logged):
    break_model(model_dir, tmp_path, damage)
    with ServiceProcess(tmp_path, env=CHECK_ENV, wait_ready=False) as server:
        ready = httpx.get(server.url + "/readyz", timeout=5)
        grasp = httpx.post(server.url + "/grasp", json={}, timeout=5)
        assert ready.status_code == 503 and logged in ready.json()["reason"]
        assert grasp.status_code == 503 and grasp.headers["retry-after"]
        assert httpx.get(server.url + "/healthz", timeout=5).status_code == 200
        assert server.alive()
        lines = [json.loads(line) for line in server.log_text().splitlines() if line.startswith("{")]
    errors = [line for line in lines if line["level"] == "error" and line["logger"] == "service.registry"]
    assert len(errors) == 1 and logged in errors[0]["msg"] and "tiny_depth" in errors[0]["msg"]


def open_slow(port: int, first: bytes) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    sock.sendall(first)
    return sock


def test_slowloris_headers_do_not_take_the_service_down(live, kit, scene, wire):
    """200 connections that dribble their headers a byte at a time; real requests are still served promptly, i.e.
    within a few ordinary requests' time as measured before the slow connections opened."""
    depth, rgb, K, T = scene
    body = kit.json_body(depth, rgb, K, T)
    unit_s = wire.service_time_s(live.url, body)
    socks = [open_slow(live.port, b"POST /grasp HTTP/1.1\r\nHost: x\r\nX-Slow: ") for _ in range(200)]
    try:
        with httpx.Client(base_url=live.url, timeout=60) as http:
            took = []
            for _ in range(3):
                for sock in socks:
                    sock.sendall(b"a")
                t0 = time.perf_counter()
                assert http.post("/grasp", json=body).status_code == 200
                assert http.get("/healthz").status_code == 200
                took.append(time.perf_counter() - t0)
        print(f"under slowloris: {[round(t / unit_s, 1) for t in took]} ordinary requests")
        assert sorted(took)[1] < PROMPT_FACTOR * unit_s, f"median {sorted(took)[1]:.3f} s vs {unit_s:.3f} s unloaded"
    finally:
        for sock in socks:
            sock.close()
    assert live.alive()


def test_slow_request_bodies_do_not_starve_real_requests(live, kit, scene):
    """More stalled uploads than the in-flight limit and the queue (4 + 4): a body that never finishes may not hold a
    slot forever."""
    depth, rgb, K, T = scene
    head = b"POST /grasp HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 100000\r\n\r\n{"
    socks = [open_slow(live.port, head) for _ in range(12)]
    try:
        deadline = time.monotonic() + 20
        status = None
        while time.monotonic() < deadline:
            for sock in socks:
                try:
                    sock.sendall(b" ")
                except OSError:
                    pass  # the server gave up on this upload: what a body timeout should do
            status = httpx.post(live.url + "/grasp", json=kit.json_body(depth, rgb, K, T), timeout=10).status_code
            if status == 200:
                break
            time.sleep(1)
        assert status == 200, "stalled uploads still hold every in-flight slot after 20 s"
    finally:
        for sock in socks:
            sock.close()


def test_idle_keep_alive_connections_are_closed_by_the_server(live):
    """uvicorn's keep-alive timeout is what frees the sockets of clients that went quiet."""
    with socket.create_connection(("127.0.0.1", live.port), timeout=30) as sock:
        sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        answer = b""
        while not answer.endswith(b'{"status":"ok"}'):
            answer += sock.recv(65536)
        assert answer.startswith(b"HTTP/1.1 200")
        t0 = time.perf_counter()
        assert sock.recv(65536) == b""  # closed by the server
        assert time.perf_counter() - t0 < 15


def wait_in_flight(url: str, n: int, timeout_s: float = 10) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        metrics = httpx.get(url + "/metrics", timeout=5).text
        line = next(m for m in metrics.splitlines() if m.startswith("grasp_http_requests_in_flight "))
        if float(line.split()[1]) >= n + 1:  # the /metrics request itself is in flight too
            return
        time.sleep(0.02)
    raise AssertionError(f"{n} requests never were in flight together")


def test_sigterm_stops_readiness_drains_in_flight_requests_then_exits(drain_model_dir, kit, scene):
    """Readiness goes false at once (new connections refused), the requests already accepted finish with 200,
    and only then does the process exit, with status 0."""
    depth, _, K, T = scene
    body = kit.json_body(depth, None, K, T)
    with ServiceProcess(drain_model_dir, env={**CHECK_ENV, "GRASP_MAX_IN_FLIGHT": "8"}) as server:
        done: list[tuple[int, float]] = []

        def grasp() -> None:
            r = httpx.post(server.url + "/grasp", json=body, timeout=60)
            done.append((r.status_code, time.monotonic()))

        with ThreadPoolExecutor(4) as pool:
            for _ in range(4):
                pool.submit(grasp)
            wait_in_flight(server.url, 4)  # all four accepted: one inferring, three waiting for the core
            assert not done
            sigterm_at = time.monotonic()
            server.proc.send_signal(15)
            not_ready_at = None
            while not_ready_at is None and not done:  # "at once": before the first accepted request finishes
                try:
                    if httpx.get(server.url + "/readyz", timeout=0.5).status_code != 200:
                        not_ready_at = time.monotonic()
                except httpx.TransportError:
                    not_ready_at = time.monotonic()
                time.sleep(0.05)
        rc = server.proc.wait(30)
        exited_at = time.monotonic()
    assert not_ready_at is not None and not_ready_at > sigterm_at
    assert [status for status, _ in done] == [200] * 4
    assert all(not_ready_at < finished < exited_at for _, finished in done)
    assert rc == 0
