"""`robust-labels`: re-tests each grasp that held in a generated dataset under the robot's own errors.

A grasp that held once may sit at the edge of what holds: the top grasps that fail in `verify` are mostly among
labelled grasps where some within 7 mm and 20 degrees held and some failed. For every scene of a dataset this
rebuilds the settled scene from its seed (as `verify` does), executes each grasp that held `--retests` more times,
each shifted across the approach by up to `--shift-mm` and turned about it by up to `--turn-deg` (uniform,
`labelling.perturb`; the defaults are about the network's own errors, wider than the 2 mm / 5 degrees the label
quality is measured with), and records `robust` — the share of its 1 + retests executions that held — on every
grasp of the scene file (0 for one that failed) with `robust_retests` and the perturbation. Each view's meta.json gets
`positive_robust`, in cpos order: the views' positives are the scene's held grasps that view sees
(`dataset.project_grasps` on its clean depth), re-projected and checked against the meta's `positive_width_m`.
`train --q-target robust` learns Q from it. Seeded per scene; resumable (a scene whose file and views already
carry the same re-tests is skipped); parallel over scenes with --workers.
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from service.camera import Pinhole
from sim_harness.camera import Frame
from sim_harness.dataset import image_stem, project_grasps, scene_path, scene_views, write_json_atomic
from sim_harness.gripper import tcp_pose
from sim_harness.labelling import execute_grasp, perturb
from sim_harness.physics import Pose
from sim_harness.verify import SceneCache, generator_config

ROBUST_STREAM = 104729  # a third seed word, so re-tests draw no number the scene or its views drew


def executed_pose(grasp: dict) -> Pose:
    """A scene file grasp's TCP pose as it was executed."""
    return tcp_pose(np.asarray(grasp["tcp_m"]), np.asarray(grasp["approach"]), np.asarray(grasp["axis"]))


def robust_shares(cache: SceneCache, grasps: list[dict], retests: int, rng: np.random.Generator, shift_m: float,
                  turn_deg: float) -> list[float]:
    """Share of 1 + `retests` executions that held, per grasp (the first is the labelled outcome; a failure is 0)."""
    shares = []
    for g in grasps:
        if not g["success"]:
            shares.append(0.0)
            continue
        held = 1
        for _ in range(retests):
            cache.physics.restore_state(cache.state)
            pose = perturb(executed_pose(g), rng, shift_m, turn_deg)
            held += execute_grasp(cache.physics, cache.gripper, pose, g["opening_m"], cache.bodies,
                                  cache.cfg.trial).success
        shares.append(round(held / (1 + retests), 4))
    return shares


def view_robust(data: Path, index: int, grasps: list[dict], occlusion_m: float, retests: int) -> tuple[Path, dict]:
    """One view's meta.json with `positive_robust` in cpos order, from the scene's grasps (each with `robust`)."""
    stem = image_stem(data, index)
    meta_path = Path(f"{stem}meta.json")
    meta = json.loads(meta_path.read_text())
    depth = cv2.imread(str(stem.parent / meta["clean_depth"]), cv2.IMREAD_UNCHANGED)
    frame = Frame(np.zeros((*depth.shape, 3), np.uint8), depth, np.zeros(depth.shape, np.int32),
                  Pinhole(**meta["intrinsics"]), np.asarray(meta["T_base_camera"]))
    positives = [g for g in grasps if g["success"] and project_grasps([g], frame, occlusion_m)]  # cpos order
    widths = [round(g["width_m"], 6) for g in positives]
    if len(positives) != meta["n_pos"] or not np.allclose(widths, meta["positive_width_m"], rtol=0, atol=2e-6):
        raise ValueError(f"{meta_path}: its positives are not the scene's held grasps this view sees "
                         f"({meta['n_pos']} in the meta, {len(positives)} re-projected)")
    meta["positive_robust"] = [g["robust"] for g in positives]
    meta["robust_retests"] = retests
    return meta_path, meta


_CACHE: SceneCache | None = None


def _init_worker(data: Path) -> None:
    global _CACHE
    cv2.setNumThreads(1)
    cfg, seed = generator_config(data)
    _CACHE = SceneCache(cfg, seed)


def label_scene(job: tuple[Path, int, dict, int, int]) -> int:
    """Re-tests one scene's held grasps and writes the scene file, then its views; returns its views' count."""
    data, scene, test, images, views_per_scene = job
    retests = test["retests"]
    cache = _CACHE
    path = scene_path(data, scene)
    content = json.loads(path.read_text())
    cache.load(scene)
    rng = np.random.default_rng([cache.seed, scene, ROBUST_STREAM])
    shares = robust_shares(cache, content["grasps"], retests, rng, test["shift_mm"] / 1000, test["turn_deg"])
    for g, share in zip(content["grasps"], shares, strict=True):
        g["robust"], g["robust_retests"] = share, retests
    content["robust_retests"], content["robust_perturbation"] = retests, test
    views = [view_robust(data, i, content["grasps"], cache.cfg.occlusion_m, retests)
             for i in scene_views(scene, views_per_scene, images)]
    write_json_atomic(path, content)  # the scene first: a view is only done once its scene is
    for meta_path, meta in views:
        write_json_atomic(meta_path, meta)
    return len(views)


def is_done(data: Path, scene: int, test: dict, views: list[int]) -> bool:
    if json.loads(scene_path(data, scene).read_text()).get("robust_perturbation") != test:
        return False
    return all(json.loads(Path(f"{image_stem(data, i)}meta.json").read_text()).get("robust_retests") == test["retests"]
               for i in views)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", type=Path, required=True, help="a dataset written by `python -m sim_harness dataset`")
    parser.add_argument("--retests", type=int, default=2, help="perturbed re-executions per grasp that held")
    parser.add_argument("--shift-mm", type=float, default=4.0, help="largest shift across the approach (default 4)")
    parser.add_argument("--turn-deg", type=float, default=10.0, help="largest turn about the approach (default 10)")
    parser.add_argument("--images", type=int, default=None, help="only the scenes of the first N images")
    parser.add_argument("--workers", type=int, default=2)


def run(args: argparse.Namespace) -> int:
    data: Path = args.data
    summary = json.loads((data / "dataset.json").read_text())
    images = min(args.images or summary["images"], summary["images"])
    k = summary["views_per_scene"]
    test = {"retests": args.retests, "shift_mm": args.shift_mm, "turn_deg": args.turn_deg}
    scenes = [s for s in range(math.ceil(images / k)) if not is_done(data, s, test, scene_views(s, k, images))]
    jobs = [(data, s, test, images, k) for s in scenes]
    t0 = time.perf_counter()
    progress = tqdm(total=len(jobs), desc="scenes", unit="scene")
    if args.workers <= 1:
        _init_worker(data)
        for job in jobs:
            label_scene(job)
            progress.update()
    else:
        with multiprocessing.get_context("spawn").Pool(args.workers, _init_worker, (data,)) as pool:
            for _ in pool.imap_unordered(label_scene, jobs):
                progress.update()
    progress.close()
    report = robustness_summary(data, math.ceil(images / k))
    report.update(**test, seconds=round(time.perf_counter() - t0, 1), scenes_labelled=len(jobs))
    (data / "robustness.json").write_text(json.dumps(report, indent=1))
    print(f"{report['held']} grasps that held, re-tested {args.retests}x each (up to {args.shift_mm} mm, "
          f"{args.turn_deg} deg): {report['all_held']:.1%} held every "
          f"time, mean share {report['mean_share']:.3f} ({len(jobs)} scenes in {report['seconds']} s)")
    return 0


def robustness_summary(data: Path, scenes: int) -> dict:
    shares = [g["robust"] for s in range(scenes) for g in json.loads(scene_path(data, s).read_text())["grasps"]
              if g["success"] and "robust" in g]
    histogram = np.unique(shares, return_counts=True)
    return {"held": len(shares), "all_held": float(np.mean(np.asarray(shares) == 1.0)) if shares else 0.0,
            "mean_share": float(np.mean(shares)) if shares else 0.0,
            "shares": {str(v): int(n) for v, n in zip(*histogram, strict=True)}}
