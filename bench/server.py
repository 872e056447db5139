"""The service under test as a subprocess (`python -m service`) on a free loopback port, and its resource use.

Started exactly as an operator starts it, so HTTP figures include uvicorn, middleware and the real settings.
`ProcessMonitor` samples the server's RSS with psutil and reads its CPU time around each measurement; the
kernel's high-water mark (VmHWM) is recorded too, since sampling can miss a short peak.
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

LOG_DIR = Path(tempfile.gettempdir()) / "ugnet-bench-logs"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServiceProcess:
    """`with ServiceProcess(models_dir, log_name, env) as server:` -> server.url once /readyz answers 200.

    The server's output goes to LOG_DIR/log_name (the system temp folder), kept after the run for diagnosis.

    `module` runs another entry point with the same flags (the profiled server of `stages`).
    """

    def __init__(self, models_dir: Path, log_name: str, env: dict[str, str] | None = None,
                 module: str = "service", module_args: list[str] | None = None,
                 ready_timeout_s: float = 120.0) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.models_dir, self.log_path = models_dir, LOG_DIR / log_name
        self.env = {**os.environ, **(env or {})}
        self.module, self.module_args = module, module_args or []
        self.ready_timeout_s = ready_timeout_s
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> ServiceProcess:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "w")
        cmd = [sys.executable, "-m", self.module, *self.module_args, "--host", "127.0.0.1", "--port",
               str(self.port), "--models", str(self.models_dir)]
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, env=self.env)
        deadline = time.monotonic() + self.ready_timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                self._close_log()
                raise RuntimeError(f"service exited with {self.proc.returncode}; see {self.log_path}")
            try:
                if httpx.get(self.url + "/readyz", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        self.__exit__()
        raise RuntimeError(f"service not ready within {self.ready_timeout_s:.0f} s; see {self.log_path}")

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._close_log()

    def _close_log(self) -> None:
        if not self._log.closed:
            self._log.close()

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid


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
