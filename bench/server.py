"""The service under test as a subprocess (`python -m service`) on a free loopback port, and its resource use.

Started exactly as an operator starts it, so HTTP figures include uvicorn, middleware and the real settings, and
reliability checks see the process a deployment runs (its timeouts, its signal handling), not a test client.
The server's log goes to a file under the system temp folder, kept after the run for diagnosis. It is stopped
the way an orchestrator stops it (SIGTERM). `ProcessMonitor` samples the server's RSS with psutil and reads its
CPU time around each measurement; the kernel's high-water mark (VmHWM) is recorded too, since sampling can miss
a short peak.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import psutil

ROOT = Path(__file__).resolve().parents[1]
LOG_DIR = Path(tempfile.gettempdir()) / "ugnet-bench-logs"
# a server started to be checked rather than measured: one ORT thread and one warm-up run start it quickly
CHECK_ENV = {"GRASP_INTRA_OP_THREADS": "1", "GRASP_WARMUP_RUNS": "1"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServiceProcess:
    """`with ServiceProcess(models_dir, log_name, env) as server:` -> server.url once /readyz answers 200.

    `env` overrides the inherited environment (GRASP_* settings). `wait_ready=False` only waits for /healthz,
    for a server that is meant never to turn ready (a broken model folder). `module` runs another entry point
    with the same flags (the profiled server of `stages`). The log is LOG_DIR/log_name, or one named for the
    port when no name is given.
    """

    def __init__(self, models_dir: Path, log_name: str | None = None, env: dict[str, str] | None = None,
                 module: str = "service", module_args: list[str] | None = None, wait_ready: bool = True,
                 ready_timeout_s: float = 120.0, stop_timeout_s: float = 30.0) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        LOG_DIR.mkdir(parents=True, exist_ok=True)
        if log_name is None:
            fd, name = tempfile.mkstemp(prefix=f"service-{self.port}-", suffix=".log", dir=LOG_DIR)
            os.close(fd)
            self.log_path = Path(name)
        else:
            self.log_path = LOG_DIR / log_name
        # no .pyc written into the checkout: the server writes only under the temp folder (read-only root)
        self.env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", **(env or {})}
        self.argv = [sys.executable, "-m", module, *(module_args or []), "--host", "127.0.0.1", "--port",
                     str(self.port), "--models", str(Path(models_dir).resolve())]
        self.wait_ready, self.ready_timeout_s, self.stop_timeout_s = wait_ready, ready_timeout_s, stop_timeout_s
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> ServiceProcess:
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.argv, cwd=ROOT, env=self.env, stdout=self._log, stderr=subprocess.STDOUT)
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
            self._log.close()

    def wait_until(self, state: str, timeout_s: float) -> None:
        """Block until /readyz answers 200 ("ready") or /healthz does ("live"); fail if the process dies."""
        path = "/readyz" if state == "ready" else "/healthz"
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"service exited with {self.proc.returncode}; {self.log_path}:\n{self.log_text()}")
            try:
                if httpx.get(self.url + path, timeout=1.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"service not {state} within {timeout_s:.0f} s; {self.log_path}:\n{self.log_text()}")

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def rss_bytes(self) -> int:
        return psutil.Process(self.pid).memory_info().rss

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


def vm_hwm_mb(pid: int) -> float | None:
    """Peak resident set size the kernel recorded for the process (Linux), in MiB."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return round(int(line.split()[1]) / 1024.0, 1)
    except OSError:
        return None
    return None


class ProcessMonitor:
    """`with ProcessMonitor(pid) as m: ...` then `m.to_dict()`: CPU seconds, mean cores busy, RSS peak."""

    def __init__(self, pid: int, interval_s: float = 0.05) -> None:
        self.process = psutil.Process(pid)
        self.interval_s = interval_s
        self.peak_rss = 0
        self._stop = threading.Event()

    def _sample(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.peak_rss = max(self.peak_rss, self.process.memory_info().rss)
            except psutil.Error:
                return

    def __enter__(self) -> ProcessMonitor:
        times = self.process.cpu_times()
        self.cpu0, self.t0 = times.user + times.system, time.perf_counter()
        self.peak_rss = self.process.memory_info().rss
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        times = self.process.cpu_times()
        self.cpu_s, self.wall_s = times.user + times.system - self.cpu0, time.perf_counter() - self.t0
        self.rss_end = self.process.memory_info().rss

    def to_dict(self) -> dict[str, float | None]:
        return {"server_cpu_s": round(self.cpu_s, 3), "server_cores_busy": round(self.cpu_s / self.wall_s, 2),
                "server_peak_rss_mb": round(self.peak_rss / 2**20, 1), "server_rss_end_mb": round(
                    self.rss_end / 2**20, 1), "server_vm_hwm_mb": vm_hwm_mb(self.process.pid)}
