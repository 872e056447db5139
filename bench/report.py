"""What every benchmark result carries: latency summaries, the machine, CPU pressure, a printed table, the JSON
and the PNG.

Latencies on a shared 2-core machine mean little without the contention they were measured under, so each
result records the kernel's CPU pressure ("some" stall share) over exactly the time it ran.
"""
from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PRESSURE_FILE = Path("/proc/pressure/cpu")
DEFAULT_RESULTS = Path(__file__).resolve().parent / "results"


def latency_summary(seconds: Sequence[float]) -> dict[str, float | int]:
    """p50 / p95 / p99 / mean in milliseconds of a list of latencies in seconds."""
    if not seconds:
        return {"n": 0}
    ms = np.asarray(seconds, dtype=np.float64) * 1000.0
    p50, p95, p99 = np.percentile(ms, [50, 95, 99])
    return {"n": int(ms.size), "p50_ms": round(float(p50), 3), "p95_ms": round(float(p95), 3),
            "p99_ms": round(float(p99), 3), "mean_ms": round(float(ms.mean()), 3)}


def read_pressure() -> dict[str, float] | None:
    """The "some" line of /proc/pressure/cpu: averages in percent, total stall time in microseconds."""
    try:
        for line in PRESSURE_FILE.read_text().splitlines():
            if line.startswith("some"):
                fields = dict(item.split("=") for item in line.split()[1:])
                return {k: float(v) for k, v in fields.items()}
    except OSError:
        return None
    return None


@dataclass
class PressureWindow:
    """CPU pressure before and after a measurement, and the stall share over exactly that window."""

    before: dict[str, float] | None = None
    after: dict[str, float] | None = None
    started: float = field(default_factory=time.monotonic)
    wall_s: float = 0.0

    def __enter__(self) -> PressureWindow:
        self.before, self.started = read_pressure(), time.monotonic()
        return self

    def __exit__(self, *exc: object) -> None:
        self.after, self.wall_s = read_pressure(), time.monotonic() - self.started

    def to_dict(self) -> dict[str, Any]:
        window = None
        if self.before and self.after and self.wall_s > 0:
            window = round(100.0 * (self.after["total"] - self.before["total"]) / (self.wall_s * 1e6), 2)
        return {"some_avg10_before": (self.before or {}).get("avg10"), "some_avg10_after": (self.after or {}).get(
            "avg10"), "some_percent_during": window, "wall_s": round(self.wall_s, 2),
            "note": "share of wall time some runnable task waited for a CPU; distrust timings above ~5 %"}


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def describe_machine() -> dict[str, Any]:
    """CPU model, core counts and library versions: what a figure needs to be compared with another."""
    model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    flags = ""
    try:
        flags = next((ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("flags")), "")
    except OSError:
        pass
    wanted = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_int8", "avx512_fp16")
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    return {
        "cpu": model or platform.processor(), "logical_cpus": os.cpu_count(), "usable_cpus": affinity,
        "isa": [f for f in wanted if f" {f}" in flags], "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": {p: _version(p) for p in ("numpy", "onnxruntime", "torch", "opencv-python-headless", "fastapi",
                                             "uvicorn", "locust")},
    }


def table(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    """A plain fixed-width table; floats with two decimals, missing cells as '-'."""
    def cell(value: Any) -> str:
        if value is None:
            return "-"
        if isinstance(value, float):
            return f"{value:.2f}"
        return str(value)

    cells = [[cell(row.get(c)) for c in columns] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) if cells else len(c) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(lines)


def write_result(out_dir: Path, name: str, result: dict[str, Any]) -> Path:
    """bench/results/NAME.json with the machine description added; written atomically."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.json"
    payload = {"benchmark": name, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": describe_machine(),
               **result}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=1) + "\n")
    tmp.replace(path)
    return path


def pyplot() -> ModuleType:
    """matplotlib.pyplot on the file-only Agg backend, imported at the first plot: runs that draw none skip it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Figure, path: Path) -> None:
    """Every benchmark's PNG alike (tight layout, 110 dpi); closed, so a long series of runs does not pile up."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
