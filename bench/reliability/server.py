"""The real server under test: `python -m service` in a child process on a loopback port.

Reliability figures only mean something against the process a deployment runs (uvicorn, its timeouts, its
signal handling), not an in-process test client, so every reliability bench and test starts one of these.
It captures the server's log to a file, samples its resident memory, and stops it the way an orchestrator does.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import psutil

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    """`with LiveServer(model_dir, env={...}) as s:` -> s.url, s.rss_bytes(), s.log_text(), s.terminate()."""

    def __init__(self, model_dir: Path, env: dict[str, str] | None = None, wait_ready: bool = True) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.wait_ready = wait_ready
        self.log_path = Path(tempfile.mkstemp(prefix=f"grasp-service-{self.port}-", suffix=".log")[1])
        self.env = {
            **os.environ, "PYTHONDONTWRITEBYTECODE": "1", "GRASP_MODEL_DIR": str(model_dir),
            "GRASP_INTRA_OP_THREADS": "1", "GRASP_WARMUP_RUNS": "1", **(env or {}),
        }
        self.argv = [sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", str(self.port)]
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> LiveServer:
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.argv, cwd=ROOT, env=self.env, stdout=self._log, stderr=subprocess.STDOUT)
        self.wait_until("ready" if self.wait_ready else "live", timeout_s=60)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.terminate(timeout_s=20)
        self._log.close()

    def wait_until(self, state: str, timeout_s: float) -> None:
        """Block until /readyz answers 200 ("ready") or /healthz does ("live"); fail if the process dies."""
        path = "/readyz" if state == "ready" else "/healthz"
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"service exited with {self.proc.returncode}:\n{self.log_text()}")
            try:
                if httpx.get(self.url + path, timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"service not {state} within {timeout_s} s:\n{self.log_text()}")

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def rss_bytes(self) -> int:
        return psutil.Process(self.proc.pid).memory_info().rss

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace")

    def terminate(self, timeout_s: float) -> int:
        """SIGTERM, as Kubernetes and `docker stop` send it; returns the exit status (kills past the timeout)."""
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
            raise
