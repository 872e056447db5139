"""The service under test for benchmarks and reliability checks: `service.launcher`'s server with its log under the
system temp folder, and its resource use.

The log is kept after the run for diagnosis. `ProcessMonitor` samples the server's RSS with psutil and reads its
CPU time around each measurement; the kernel's high-water mark (VmHWM) is recorded too, since sampling can miss
a short peak.
"""
from __future__ import annotations

import os
import tempfile
import threading
import time
from pathlib import Path

import psutil

from service import launcher

ROOT = Path(__file__).resolve().parents[1]
LOG_DIR = Path(tempfile.gettempdir()) / "ugnet-bench-logs"
# a server started to be checked rather than measured: one ORT thread and one warm-up run start it quickly
CHECK_ENV = {"GRASP_INTRA_OP_THREADS": "1", "GRASP_WARMUP_RUNS": "1"}


def log_path(log_name: str | None) -> Path:
    """LOG_DIR/log_name, or a fresh file there when no name is given (servers of one test run side by side)."""
    LOG_DIR.mkdir(parents=True, exist_ok=True)
    if log_name is not None:
        return LOG_DIR / log_name
    fd, name = tempfile.mkstemp(prefix="service-", suffix=".log", dir=LOG_DIR)
    os.close(fd)
    return Path(name)


class ServiceProcess(launcher.ServiceProcess):
    """`with ServiceProcess(models_dir, log_name, env) as server:` -> server.url once /readyz answers 200.

    The launcher's server, logging to `log_path(log_name)`. `module` runs another entry point with the same flags
    (the profiled server of `stages`); `rss_bytes` is what soak and hostile-input checks watch.
    """

    def __init__(self, models_dir: Path, log_name: str | None = None, env: dict[str, str] | None = None,
                 module: str = "service", module_args: list[str] | None = None, wait_ready: bool = True,
                 ready_timeout_s: float = 120.0, stop_timeout_s: float = 30.0) -> None:
        super().__init__(models_dir, log_path(log_name), env, ["-m", module, *(module_args or [])], wait_ready,
                         ready_timeout_s, stop_timeout_s)

    def rss_bytes(self) -> int:
        return psutil.Process(self.pid).memory_info().rss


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
