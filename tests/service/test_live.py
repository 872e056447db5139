"""The real server: the Dockerfile's exact CMD on a loopback port, called over HTTP; the Dockerfile itself is
linted with hadolint; and the runtime never imports torch or scipy."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from service.launcher import ServiceProcess

ROOT = Path(__file__).resolve().parents[2]
DOCKERFILE = ROOT / "Dockerfile"


def dockerfile_cmd() -> list[str]:
    lines = [line for line in DOCKERFILE.read_text().splitlines() if line.startswith("CMD ")]
    assert len(lines) == 1
    return json.loads(lines[0][4:])


def test_dockerfile_passes_hadolint():
    hadolint = shutil.which("hadolint") or str(Path(sys.executable).parent / "hadolint")
    result = subprocess.run([hadolint, str(DOCKERFILE)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr


def test_dockerfile_is_slim_non_root_and_checks_health():
    lines = DOCKERFILE.read_text().splitlines()
    assert "FROM python:3.11-slim" in lines
    assert any('".[serve]"' in line for line in lines if line.startswith("RUN pip install"))
    assert "USER 10001:10001" in lines and "EXPOSE 8000" in lines
    assert any(line.startswith("HEALTHCHECK") for line in lines) and "/healthz" in DOCKERFILE.read_text()
    assert dockerfile_cmd() == ["python", "-m", "service", "--host", "0.0.0.0", "--port", "8000"]


def test_runtime_does_not_import_torch_or_scipy():
    """The `serve` extra (the Docker image) has neither: importing the service must not need them."""
    code = "import sys, service.app, service.__main__; print(sorted({'torch', 'scipy'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_cli_help_explains_itself():
    out = subprocess.run([sys.executable, "-m", "service", "--help"], capture_output=True, text=True, cwd=ROOT,
                         timeout=120)
    assert out.returncode == 0 and "--models" in out.stdout and "GRASP_" in out.stdout


@pytest.fixture(scope="module")
def live_server(model_dir, tmp_path_factory):
    """The Dockerfile's CMD with this interpreter, its --host and --port overridden by the launcher's loopback ones
    (the last of a repeated flag wins), the model folder named by the environment as in the image."""
    env = {"GRASP_MODEL_DIR": str(model_dir), "GRASP_INTRA_OP_THREADS": "1", "GRASP_WARMUP_RUNS": "1"}
    log = tmp_path_factory.mktemp("live") / "service.log"
    with ServiceProcess(None, log, env, command=dockerfile_cmd()[1:], ready_timeout_s=60) as server:
        yield server


def test_live_server_answers_json_and_multipart_alike(live_server, kit, scene):
    url = live_server.url
    depth, rgb, K, T = scene
    with httpx.Client(base_url=url, timeout=30) as http:
        a = http.post("/grasp", json=kit.json_body(depth, rgb, K, T), headers={"x-request-id": "live-1"})
        meta = {"depth_scale": 0.001, "intrinsics": K, "extrinsics": T}
        b = http.post("/grasp", **kit.multipart(kit.png16(depth), kit.png8(rgb), meta))
        assert a.status_code == b.status_code == 200
        assert a.headers["x-request-id"] == "live-1"
        assert a.json()["grasps"] == b.json()["grasps"]
        assert "grasp_http_request_duration_seconds" in http.get("/metrics").text


def test_live_server_refuses_big_body_quickly_and_stays_up(live_server, kit, scene):
    """Quickly: within a few ordinary requests' time, measured here (the body is refused from its Content-Length)."""
    url = live_server.url
    t0 = time.perf_counter()
    assert httpx.post(url + "/grasp", json=kit.json_body(*scene), timeout=60).status_code == 200
    ordinary_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = httpx.post(url + "/grasp", content=b"{" + b" " * (60 * 1024 * 1024) + b"}",
                   headers={"content-type": "application/json"}, timeout=60)
    refused_s = time.perf_counter() - t0
    print(f"60 MB body refused in {refused_s / ordinary_s:.1f} ordinary requests")
    assert r.status_code == 413
    assert refused_s < 20 * ordinary_s
    assert httpx.get(url + "/healthz", timeout=5).status_code == 200


def test_live_server_logs_json_and_stops_cleanly_on_sigterm(live_server):
    httpx.get(live_server.url + "/healthz", headers={"x-request-id": "bye"}, timeout=5)
    returncode = live_server.terminate(30)
    out = live_server.log_text()
    assert returncode in (0, -signal.SIGTERM), out  # uvicorn re-raises the signal after a clean shutdown
    assert "Application shutdown complete." in out
    access = [json.loads(line) for line in out.splitlines() if line.startswith("{") and '"access"' in line]
    assert any(a["request_id"] == "bye" and a["route"] == "/healthz" and a["status"] == 200 for a in access)
