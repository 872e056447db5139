"""Whether a variant (int8, fp16) serves its mode in place of its float32 source, decided on the CPU it runs on.

A variant earns that only where it is clearly faster at a negligible accuracy cost: at least MIN_SPEEDUP times the
throughput of its source here with every core busy, timed at start-up, never slower for a lone request, and at no
more than MAX_COST_POINTS of top-1 as its manifest records. Throughput is what a faster model buys a replica (how
many robots it serves before queueing), and it is measured the way the service runs under load: one single-thread
inference per core at once. A lone request runs on all cores, where int8's float islands (the up-convolutions)
parallelise less well, so its gain there is smaller; it is timed too, so that no request gets slower. int8 speed
depends on the CPU's instructions (VNNI, AMX), so the same files may serve int8 on one machine and float32 on
another; accuracy is the same on both, which the variant's load-time check (`service.selfcheck`) makes sure of.

The timing itself varies between start-ups: a variant near the bar may serve after one restart and not the next, and
with it the default model for RGB + depth. A deployment that wants the same answers every time pins the choice
(GRASP_VARIANT=float32, int8 or fp16): the pin replaces the timing, never the accuracy bar nor the load-time check.
`verdict` says, for each variant, whether it serves and why, in words the log, /v1/models and /metrics repeat.
This module times and judges; it does not pick among models (`service.registry` does).
"""

from __future__ import annotations

import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import onnxruntime as ort

from service.manifest import Manifest

MIN_SPEEDUP = 1.5
MAX_COST_POINTS = 1.0


def cost_points(manifest: Manifest) -> float | None:
    """Top-1 points the variant loses against its source, as measured when it was made; None if never measured."""
    value = (manifest.evaluation or {}).get("top1_cost_points")
    return float(value) if isinstance(value, int | float) else None


def eligible(manifest: Manifest) -> bool:
    """A variant whose accuracy cost is recorded and small enough to be worth timing."""
    cost = cost_points(manifest)
    return manifest.training.get("variant") is not None and cost is not None and cost <= MAX_COST_POINTS


@dataclass(frozen=True)
class Speed:
    """A variant's speed over its source's on this CPU: `loaded` with every core running its own single-thread
    inference, `lone` for one inference on all cores."""

    loaded: float
    lone: float

    @property
    def earns_mode(self) -> bool:
        return self.loaded >= MIN_SPEEDUP and self.lone >= 1.0

    def __str__(self) -> str:
        return f"{self.loaded:.2f}x the throughput of its source with every core busy, {self.lone:.2f}x alone"


@dataclass(frozen=True)
class Verdict:
    """Whether a variant serves its mode in place of its source, on what basis (a word for metric labels:
    pinned, timing, accuracy, untimed) and why, in a sentence."""

    serves: bool
    basis: str
    reason: str


def verdict(manifest: Manifest, speed: Speed | None, pin: str) -> Verdict:
    """The rule of this module for one variant, with `pin` the GRASP_VARIANT setting (auto: the timing decides)."""
    kind = manifest.training.get("variant")
    timed = f" (start-up timing: {kind} {speed})" if speed is not None else ""
    if pin == "float32":
        return Verdict(False, "pinned", f"pinned by GRASP_VARIANT=float32{timed}")
    if pin != "auto" and kind != pin:
        return Verdict(False, "pinned", f"pinned by GRASP_VARIANT={pin}; this variant is {kind}")
    if not eligible(manifest):
        cost = cost_points(manifest)
        worth = "unrecorded" if cost is None else f"{cost:.2f} points, above {MAX_COST_POINTS:g}"
        pinned = f"pinned by GRASP_VARIANT={pin}, but " if pin != "auto" else ""
        return Verdict(False, "accuracy", f"{pinned}its top-1 cost is {worth}")
    if pin != "auto":
        return Verdict(True, "pinned", f"pinned by GRASP_VARIANT={pin}{timed}")
    if speed is None:
        return Verdict(False, "untimed", "not timed at start-up (GRASP_VARIANT_TIMING_RUNS=0, or its source is not "
                                         "loaded)")
    timing = f"start-up timing: {kind} {speed}"
    if speed.earns_mode:
        return Verdict(True, "timing", f"{timing} (meets >= {MIN_SPEEDUP:g}x busy, >= 1x alone)")
    return Verdict(False, "timing", f"{timing} (needs >= {MIN_SPEEDUP:g}x busy and >= 1x alone)")


def _median_ratio(times: dict[str, list[float]]) -> float:
    return statistics.median(times["source"]) / statistics.median(times["variant"])


def speed(source: dict[int, ort.InferenceSession], variant: dict[int, ort.InferenceSession], manifest: Manifest,
          runs: int) -> Speed:
    """Median source time over median variant time at both operating points, runs alternated so that a busy moment
    slows both alike. Sessions are keyed by intra-op threads, as the registry holds them: the widest serves a lone
    request, the single-thread one runs once per core at once (only the lone figure exists on one core)."""
    shape = (1, manifest.n_channels, manifest.input_size, manifest.input_size)
    feed = {manifest.input_name: np.zeros(shape, np.float32)}
    names = manifest.output_names
    cores = max(source)
    lone: dict[str, list[float]] = {"source": [], "variant": []}
    loaded: dict[str, list[float]] = {"source": [], "variant": []}
    with ThreadPoolExecutor(cores) as pool:
        for _ in range(runs):
            for key, sessions in (("source", source), ("variant", variant)):
                t0 = time.perf_counter()
                sessions[cores].run(names, feed)
                lone[key].append(time.perf_counter() - t0)
                if cores > 1:
                    t0 = time.perf_counter()
                    list(pool.map(lambda _, s=sessions[1]: s.run(names, feed), range(cores)))
                    loaded[key].append(time.perf_counter() - t0)
    alone = _median_ratio(lone)
    return Speed(loaded=_median_ratio(loaded) if cores > 1 else alone, lone=alone)
