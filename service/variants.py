"""Whether a variant (int8, fp16) serves its mode in place of its float32 source, decided on the CPU it runs on.

A variant earns that only where it is clearly faster at a negligible accuracy cost: at least MIN_SPEEDUP times as
fast as its source here, timed at start-up, at no more than MAX_COST_POINTS of top-1 as its manifest records. int8
speed depends on the CPU's instructions (VNNI, AMX), so the same files may serve int8 on one machine and float32 on
another; accuracy is the same on both, which the variant's load-time check (`service.selfcheck`) makes sure of.
"""

from __future__ import annotations

import statistics
import time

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


def speedup(source: ort.InferenceSession, variant: ort.InferenceSession, manifest: Manifest, runs: int) -> float:
    """Median source time over median variant time, runs alternated so that a busy moment slows both alike."""
    shape = (1, manifest.n_channels, manifest.input_size, manifest.input_size)
    feed = {manifest.input_name: np.zeros(shape, np.float32)}
    times: dict[str, list[float]] = {"source": [], "variant": []}
    for _ in range(runs):
        for key, session in (("source", source), ("variant", variant)):
            t0 = time.perf_counter()
            session.run(manifest.output_names, feed)
            times[key].append(time.perf_counter() - t0)
    return statistics.median(times["source"]) / statistics.median(times["variant"])
