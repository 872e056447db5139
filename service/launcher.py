"""The service as a child process (`python -m service`) on a free loopback port: the one launcher that the
harness's `--serve`, the benchmarks and the live-server tests start it with.

Started exactly as an operator starts it, so what is measured or checked includes uvicorn, middleware and the real
settings, and stopped the way an orchestrator stops it (SIGTERM). Standard library only, so every extra that drives
a server (sim, bench, dev) can use it; it must not import the app, onnxruntime or the client.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Sequence
from pathlib import Path
from typing import IO

LOOPBACK = "127.0.0.1"
_DIRECT = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # loopback never goes through a proxy
# the folder holding the `service` package: `-m service` finds this checkout whatever the caller's folder
PACKAGE_PARENT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port nothing listens on now; the child binds it a moment later (another process rarely wins the race)."""
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


class ServiceProcess:
    """`with ServiceProcess(models_dir, log_path) as server:` -> `server.url` once /readyz answers 200.

    `command` is what follows the interpreter (`-m service` by default; the Dockerfile's CMD, or a profiled entry
    point, take the same flags); `--host`, `--port` and, when `models_dir` is given, `--models` are appended, and
    the last of a repeated flag wins. `env` overrides the inherited environment (GRASP_* settings).
    `wait_ready=False` only waits for /healthz, for a server meant never to turn ready (a broken model folder).
    The child's output goes to `log_path`, which is kept for diagnosis.
    """

    def __init__(self, models_dir: Path | str | None, log_path: Path, env: dict[str, str] | None = None,
                 command: Sequence[str] = ("-m", "service"), wait_ready: bool = True,
                 ready_timeout_s: float = 120.0, stop_timeout_s: float = 30.0) -> None:
        self.port = free_port()
        self.url = f"http://{LOOPBACK}:{self.port}"
        self.log_path = Path(log_path)
        # no .pyc written into the checkout: the server writes only its log (the checkout may be read-only)
        self.env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", **(env or {})}
        models = [] if models_dir is None else ["--models", str(Path(models_dir).resolve())]
        self.argv = [sys.executable, *command, "--host", LOOPBACK, "--port", str(self.port), *models]
        self.wait_ready, self.ready_timeout_s, self.stop_timeout_s = wait_ready, ready_timeout_s, stop_timeout_s
        self.proc: subprocess.Popen | None = None
        self._log: IO[str] | None = None

    def __enter__(self) -> ServiceProcess:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = self.log_path.open("w")
        self.proc = subprocess.Popen(self.argv, cwd=PACKAGE_PARENT, env=self.env, stdout=self._log,
                                     stderr=subprocess.STDOUT)
        try:
            self.wait_until("ready" if self.wait_ready else "live", self.ready_timeout_s)
        except RuntimeError:
            self._stop(strict=False)
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self._stop(strict=exc_type is None)

    def _stop(self, strict: bool) -> None:
        """SIGTERM if still running; a server that outlives stop_timeout_s is killed, and that is an error
        unless (not strict) another one is already on its way."""
        try:
            if self.alive():
                self.terminate(self.stop_timeout_s)
        except subprocess.TimeoutExpired:
            if strict:
                raise
        finally:
            if self._log is not None:
                self._log.close()

    def answers(self, path: str) -> bool:
        """Whether `path` answers 200 now (any other status, a refused connection or a timeout is no)."""
        try:
            with _DIRECT.open(self.url + path, timeout=1.0) as response:
                return response.status == 200
        except (urllib.error.URLError, OSError):
            return False

    def wait_until(self, state: str, timeout_s: float) -> None:
        """Block until /readyz answers 200 ("ready") or /healthz does ("live"); fail if the process dies."""
        path = "/readyz" if state == "ready" else "/healthz"
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"service exited with {self.proc.returncode}; {self.log_path}:\n{self.log_text()}")
            if self.answers(path):
                return
            time.sleep(0.1)
        raise RuntimeError(f"service not {state} within {timeout_s:.0f} s; {self.log_path}:\n{self.log_text()}")

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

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
