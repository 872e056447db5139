"""`window`: what running the network on the windows around the relief changes (`service.occupied`). For each
frame, the network runs on the whole view and on the windows; the table says how often the best grasp is the same
(within 1 px, same validity), how far Q on the relief inside the windows moved, and the time each took.
`--margin` tries another margin than the manifest's.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from bench.context import BenchContext
from bench.report import PressureWindow, table, write_result
from service.body import parse_body
from service.chord import MIN_CHORD_RELIEF_M
from service.geometry import Pinhole, rigid_transform
from service.occupied import Window, infer_windows, occupied_windows, view_windows
from service.pipeline import Frame, frame_grasps, model_input
from service.preprocess import View
from service.registry import LoadedModel, Registry


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--margin", type=int, help="window margin in model pixels (default: the manifest's)")


def compare(model: LoadedModel, x: np.ndarray, view: View, frame: Frame, windows: list[Window],
            depth_window_px: int) -> dict:
    """The network on the whole view and on `windows`: the best grasp of each, Q on the windows' relief, times."""
    t = time.perf_counter()
    whole = model.infer(x[None])
    whole_ms = (time.perf_counter() - t) * 1e3
    t = time.perf_counter()
    part = infer_windows(model.infer, x, windows)
    part_ms = (time.perf_counter() - t) * 1e3
    gripper = frame.request.options.gripper_geometry()
    a, b = (frame_grasps(m, model, view, frame, gripper, depth_window_px)[1][0] for m in (whole, part))
    inside = np.zeros(x.shape[1:], bool)
    for top, bottom, left, right in windows:
        inside[top:bottom, left:right] = True
    relief = inside & (view.height_m > MIN_CHORD_RELIEF_M)
    dq = np.abs(part["q"][0, 0] - whole["q"][0, 0])[relief]
    same = a["valid"] == b["valid"] and abs(a["pixel"]["u"] - b["pixel"]["u"]) <= 1 and \
        abs(a["pixel"]["v"] - b["pixel"]["v"]) <= 1
    return {"windows": len(windows), "share": round(float(inside.mean()), 3), "same_best": bool(same),
            "q_change_median": round(float(np.median(dq)), 4) if dq.size else 0.0,
            "q_change_max": round(float(dq.max()), 4) if dq.size else 0.0,
            "whole_ms": round(whole_ms, 1), "window_ms": round(part_ms, 1)}


def run(ctx: BenchContext) -> dict:
    settings = ctx.settings()
    registry = Registry.load(ctx.models_dir, settings)
    rows = []
    with PressureWindow() as pressure:
        for k, f in enumerate(ctx.frames):
            body, content_type = f.multipart(top_k=5, mode=ctx.args.mode)
            req = parse_body(body, content_type.encode())
            model = registry.choose(req.options.mode, True)
            k_ = f.intrinsics
            camera = Pinhole(k_["fx"], k_["fy"], k_["cx"], k_["cy"], f.depth_m.shape[1], f.depth_m.shape[0])
            frame = Frame(f.depth_m, f.rgb, camera, rigid_transform(f.T_base_camera), req)
            x, view = model_input(frame, model)
            windows = view_windows(model.manifest.preprocess, model.any_size, view)
            margin = getattr(ctx.args, "margin", None)
            if windows is not None and margin is not None:
                windows = occupied_windows(view.height_m, MIN_CHORD_RELIEF_M, margin)
            row: dict = {"frame": k, "model": model.manifest.name, "view": "x".join(map(str, x.shape[:0:-1])),
                         "window": windows is not None}
            if windows is not None:
                row.update(compare(model, x, view, frame, windows, settings.depth_window_px))
            rows.append(row)
    windowed = [r for r in rows if r["window"]]
    print(table(rows, ["frame", "model", "view", "window", "windows", "share", "same_best", "q_change_median",
                       "q_change_max", "whole_ms", "window_ms"]))
    summary = {
        "frames": len(rows), "windowed": len(windowed),
        "same_best": sum(r["same_best"] for r in windowed),
        "median_share": float(np.median([r["share"] for r in windowed])) if windowed else None,
        "median_q_change": float(np.median([r["q_change_median"] for r in windowed])) if windowed else None,
        "max_q_change": max((r["q_change_max"] for r in windowed), default=None),
        "median_speedup": float(np.median([r["whole_ms"] / r["window_ms"] for r in windowed])) if windowed else None,
    }
    print(json.dumps(summary))
    result = {**ctx.common(), "rows": rows, "summary": summary, "cpu_pressure": pressure.to_dict()}
    write_result(ctx.out_dir, "window", result)
    return result
