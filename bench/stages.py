"""`stages`: where the time of one request goes, in-process and over HTTP.

In-process, each stage of `service.pipeline` is called on its own and timed with perf_counter: body parsing,
image decoding, preprocessing (with its depth resample / inpaint / normalise parts), inference, postprocessing
(decoding the maps, validity, camera and robot frames) and JSON serialisation. Over HTTP, the client's latency is
set against the planning time the service reports (`timing_ms.total`, body received -> 5D grasp); the rest is
HTTP: receiving the body, routing, middleware, the thread hand-off and sending the answer. A second server runs
under cProfile, which profiles its main thread only, i.e. exactly the event loop that does the HTTP work while
the pipeline runs on a worker thread; its top functions say where that overhead goes.
"""
from __future__ import annotations

import json
import os
import pstats
import signal
import time
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from bench.context import BenchContext
from bench.load import HttpCaller
from bench.model_source import serving_folder
from bench.report import PressureWindow, latency_summary, table, write_result
from bench.server import ServiceProcess
from service.body import parse_body
from service.decode import decode_depth, decode_rgb
from service.pipeline import decode_frame, frame_grasps, infer_view, model_input
from service.preprocess import crop_resize, depth_view, inpaint_depth, resample_depth
from service.registry import Registry
from service.settings import Settings

STAGES = ("parse", "decode", "preprocess", "inference", "postprocess", "serialise")
PREPROCESS_PARTS = ("depth_resample", "depth_inpaint", "depth_view", "rgb_resize")
# the service's decoders against OpenCV's alone, on the same bytes (PNG frames take `service.png`'s fast path)
DECODE_PARTS = ("depth_decode", "depth_decode_opencv", "rgb_decode", "rgb_decode_opencv")


def time_request(registry: Registry, body: bytes, content_type: bytes, side: ThreadPoolExecutor,
                 settings: Settings) -> dict[str, float]:
    """One request through the pipeline's own functions, each stage timed separately (milliseconds)."""
    ms: dict[str, float] = {}
    last = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal last
        now = time.perf_counter()
        ms[stage] = (now - last) * 1000.0
        last = now

    req = parse_body(body, content_type)
    lap("parse")
    frame = decode_frame(req, settings, side)
    model = registry.choose(req.options.mode, frame.rgb is not None)
    lap("decode")
    x, view = model_input(frame, model)
    crop = view.crop
    lap("preprocess")
    out, _ = infer_view(model, x, view)
    lap("inference")
    _, grasps = frame_grasps(out, model, view, frame, req.options.gripper_geometry(), settings.depth_window_px)
    lap("postprocess")  # decoding, chords, validity and geometry: done together, one candidate at a time
    m = model.manifest
    json.dumps({"grasps": grasps, "frame": "base", "model": {"name": m.name, "sha256": m.sha256}, "timing_ms": ms})
    lap("serialise")
    # the preprocessing parts, timed apart on the same frame (not part of the sum above)
    cfg = m.preprocess
    t = time.perf_counter()
    small = resample_depth(frame.depth_m, crop)
    ms["depth_resample"] = (time.perf_counter() - t) * 1000.0
    t = time.perf_counter()
    inpaint_depth(small, cfg.inpaint_radius_px)
    ms["depth_inpaint"] = (time.perf_counter() - t) * 1000.0
    t = time.perf_counter()
    depth_view(frame.depth_m, crop, cfg)
    ms["depth_view"] = (time.perf_counter() - t) * 1000.0  # resample, support fit, inpaint and relief together
    t = time.perf_counter()
    if frame.rgb is not None:
        crop_resize(frame.rgb, crop)
    ms["rgb_resize"] = (time.perf_counter() - t) * 1000.0
    for name, image in (("depth", req.depth), ("rgb", req.rgb)):
        if image is None:
            continue
        t = time.perf_counter()
        if name == "depth":
            decode_depth(image.data, image.encoding, req.depth_scale, image.width, image.height, settings.max_pixels)
        else:
            decode_rgb(image.data, image.encoding, image.width, image.height, settings.max_pixels)
        ms[f"{name}_decode"] = (time.perf_counter() - t) * 1000.0
        t = time.perf_counter()
        cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_UNCHANGED)
        ms[f"{name}_decode_opencv"] = (time.perf_counter() - t) * 1000.0
    return ms


def in_process(ctx: BenchContext, repeats: int) -> dict:
    settings = ctx.settings(model_dir=serving_folder(ctx.model, ctx.scratch))
    registry = Registry.load(settings.model_dir, settings)
    if not registry.ready:
        raise RuntimeError(f"model did not load: {registry.problems}")
    samples: dict[str, dict[str, list[float]]] = {"multipart": defaultdict(list), "json": defaultdict(list)}
    bodies = {"multipart": [(b, ct.encode()) for b, ct in (f.multipart() for f in ctx.frames)],
              "json": [(f.json_body(), b"application/json") for f in ctx.frames]}
    with ThreadPoolExecutor(1) as side:
        for encoding, pairs in bodies.items():
            time_request(registry, *pairs[0], side, settings)  # warm-up
            for _ in tqdm(range(repeats), desc=f"stages {encoding}", unit="round", leave=False):
                for body, content_type in pairs:
                    ms = time_request(registry, body, content_type, side, settings)
                    for stage, value in ms.items():
                        samples[encoding][stage].append(value)
    result = {}
    for encoding, by_stage in samples.items():
        totals = np.sum([by_stage[s] for s in STAGES], axis=0)
        rows = {s: {"p50_ms": round(float(np.median(by_stage[s])), 3),
                    "mean_ms": round(float(np.mean(by_stage[s])), 3),
                    "share": round(float(np.mean(by_stage[s]) / totals.mean()), 4)}
                for s in (*STAGES, *PREPROCESS_PARTS, *DECODE_PARTS) if by_stage[s]}
        rows["total"] = {"p50_ms": round(float(np.median(totals)), 3), "mean_ms": round(float(totals.mean()), 3),
                         "share": 1.0}
        result[encoding] = rows
    return result


def http_split(ctx: BenchContext, folder: Path, requests: int) -> dict:
    """Client latency vs the service's planning time, sequentially (concurrency 1), per encoding."""
    out = {}
    with ServiceProcess(folder, "stages-service.log", ctx.server_env()) as server:
        for encoding in ("multipart", "json"):
            bodies = [f.multipart() for f in ctx.frames] if encoding == "multipart" else [
                (f.json_body(), "application/json") for f in ctx.frames]
            caller = HttpCaller(server.url, "/grasp", bodies)
            for i in range(3):
                caller(0, -1 - i)
            latencies = []
            for n in range(requests):
                t0 = time.perf_counter()
                status = caller(0, n)
                latencies.append(time.perf_counter() - t0)
                if status != 200:
                    raise RuntimeError(f"{encoding} request answered {status}")
            caller.close()
            server_total = [t["total"] for t in caller.server_ms]
            client = latency_summary(latencies)
            out[encoding] = {
                "client": client, "server_planning_p50_ms": round(float(np.median(server_total)), 3),
                "http_overhead_p50_ms": round(float(np.median(np.asarray(latencies) * 1000 - server_total)), 3),
                "server_stages_p50_ms": {k: round(float(np.median([t[k] for t in caller.server_ms])), 3)
                                         for k in caller.server_ms[0]},
            }
    return out


def event_loop_profile(ctx: BenchContext, folder: Path, requests: int, top: int = 15) -> dict:
    """cProfile of the server's main thread (the event loop: HTTP, routing, middleware) under c = 1 load."""
    profile_path = ctx.scratch / "service.prof"
    with ServiceProcess(folder, "stages-profiled-service.log", ctx.server_env(),
                        module="bench.profiled_service", module_args=[str(profile_path)]) as server:
        caller = HttpCaller(server.url, "/grasp", [f.multipart() for f in ctx.frames])
        for i in range(3):
            caller(0, -1 - i)
        os.kill(server.pid, signal.SIGUSR1)
        for n in range(requests):
            caller(0, n)
        os.kill(server.pid, signal.SIGUSR2)
        caller.close()
        deadline = time.monotonic() + 10
        while not profile_path.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
    stats = pstats.Stats(str(profile_path))
    rows = []
    idle_s = 0.0
    for (filename, line, function), (_, calls, tottime, cumtime, _) in stats.stats.items():  # type: ignore[attr-defined]
        where = f"{Path(filename).name}:{line}({function})"
        if "poll" in function and ("select" in filename or filename == "~"):
            idle_s += tottime
        rows.append({"function": where, "calls": calls, "tottime_ms_per_request": tottime * 1000 / requests,
                     "cumtime_ms_per_request": cumtime * 1000 / requests})
    rows.sort(key=lambda r: r["tottime_ms_per_request"], reverse=True)
    busy_s = stats.total_tt - idle_s  # type: ignore[attr-defined]
    return {"requests": requests, "main_thread_busy_ms_per_request": round(busy_s * 1000 / requests, 3),
            "note": "cProfile slows Python code about 1.5-2x; read shares, not absolute times",
            "top_by_tottime": [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()}
                               for r in rows if "poll" not in r["function"]][:top]}


def run(ctx: BenchContext) -> dict:
    repeats = max(2, int(ctx.seconds * 2))
    folder = serving_folder(ctx.model, ctx.scratch)
    requests = max(10, int(ctx.seconds * 10))
    with PressureWindow() as pressure:
        local = in_process(ctx, repeats)
        http = http_split(ctx, folder, requests)
        profile = event_loop_profile(ctx, folder, requests)
    rows = [{"stage": s, **{f"{e} p50 ms": local[e][s]["p50_ms"] for e in local},
             "share (multipart)": local["multipart"][s]["share"]}
            for s in (*STAGES, "total", *PREPROCESS_PARTS, *DECODE_PARTS) if s in local["multipart"]]
    print(table(rows, ["stage", "multipart p50 ms", "json p50 ms", "share (multipart)"]))
    http_rows = [{"encoding": e, "client p50 ms": h["client"]["p50_ms"], "planning p50 ms": h[
        "server_planning_p50_ms"], "HTTP overhead p50 ms": h["http_overhead_p50_ms"]} for e, h in http.items()]
    print(table(http_rows, ["encoding", "client p50 ms", "planning p50 ms", "HTTP overhead p50 ms"]))
    print(f"event loop busy {profile['main_thread_busy_ms_per_request']:.2f} ms per request (cProfile), top:")
    print(table(profile["top_by_tottime"][:8], ["function", "calls", "tottime_ms_per_request"]))
    result = {**ctx.common(), "in_process": local, "http": http, "event_loop_profile": profile,
              "pressure": pressure.to_dict()}
    path = write_result(ctx.out_dir, "stages", result)
    print(f"wrote {path}")
    return result
