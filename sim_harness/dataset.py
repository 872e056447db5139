"""`dataset`: writes a Cornell-layout grasp dataset whose labels were executed in simulation.

Each image is a settled scene seen by an SR300-like camera from 30-60 cm; its positive and
negative rectangles are grasp candidates that held or failed when the floating gripper tried them.
Image i is drawn from the seed sequence (seed, i) alone, so the dataset is the same whatever the
worker count, and a rerun skips images whose files are all there. Layout per image n = 100 + i in
folder f"{n // 100:02d}": pcd{n}r.png, d.tiff (noisy, 0 = no reading), d_clean.tiff, mask.png,
cpos.txt, cneg.txt, meta.json; plus dataset.json, noise_vs_height.{png,json} and samples/ at the root.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from sim_harness.camera import CameraConfig, Frame, look_at_pose, render
from sim_harness.grasp_sampling import ImageGrasp, SamplingConfig, sample_candidates
from sim_harness.gripper import Gripper, GripperConfig
from sim_harness.labelling import Labels, TrialConfig, label_grasps
from sim_harness.noise import NoiseConfig, add_depth_noise, noise_curve, plot_noise_curve
from sim_harness.objects import ObjectLoader, TextureBank, object_set
from sim_harness.physics import Physics
from sim_harness.scene import Scene, SceneConfig, build_scene

GENERATOR_VERSION = "1.0.0"
FIRST_IMAGE = 100  # Cornell numbers its images from pcd0100
SUFFIXES = ("r.png", "d.tiff", "d_clean.tiff", "mask.png", "cpos.txt", "cneg.txt", "meta.json")
TIFF_FLAGS = [cv2.IMWRITE_TIFF_COMPRESSION, cv2.IMWRITE_TIFF_COMPRESSION_ADOBE_DEFLATE,
              cv2.IMWRITE_TIFF_PREDICTOR, cv2.IMWRITE_TIFF_PREDICTOR_FLOATINGPOINT]


@dataclass(frozen=True)
class GeneratorConfig:
    objects: str = "train"
    heights_m: tuple[float, float] = (0.30, 0.60)
    tilt_max_deg: float = 5.0
    aim_jitter_m: float = 0.03  # the camera aims this far from the objects' centre at most
    retests: int = 3  # perturbed re-tests of positives and of negatives per image
    min_positives: int = 3
    max_attempts: int = 3  # new scenes drawn for an image with fewer positives than that
    scene: SceneConfig = field(default_factory=SceneConfig)
    sampling: SamplingConfig = field(default_factory=lambda: SamplingConfig(antipodal=24, random=8))
    trial: TrialConfig = field(default_factory=TrialConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)


def image_stem(out: Path, index: int) -> Path:
    n = FIRST_IMAGE + index
    return out / f"{n // 100:02d}" / f"pcd{n:04d}"


def is_complete(out: Path, index: int) -> bool:
    stem = image_stem(out, index)
    return all(Path(f"{stem}{s}").exists() for s in SUFFIXES)


@dataclass
class _Attempt:
    scene: Scene
    frame: Frame
    height_m: float
    labels: Labels
    timing_s: dict


class ImageGenerator:
    """One simulation world that renders and labels images; one per worker process."""

    def __init__(self, cfg: GeneratorConfig) -> None:
        self.cfg = cfg
        self.physics = Physics()
        self.loader = ObjectLoader()
        self.textures = TextureBank()
        self.pool = object_set(cfg.objects)

    def close(self) -> None:
        self.loader.close()
        self.physics.close()

    def _attempt(self, rng: np.random.Generator) -> _Attempt:
        cfg = self.cfg
        t0 = time.perf_counter()
        scene = build_scene(self.physics, self.loader, self.pool, rng, self.textures, cfg.scene)
        t1 = time.perf_counter()
        height = float(rng.uniform(*cfg.heights_m))
        aim = np.r_[scene.centre + rng.uniform(-cfg.aim_jitter_m, cfg.aim_jitter_m, 2), 0.0]
        T = look_at_pose(aim, height, np.deg2rad(rng.uniform(0.0, cfg.tilt_max_deg)), rng.uniform(-np.pi, np.pi),
                         rng.uniform(-np.pi, np.pi))
        light = np.r_[rng.normal(0.0, 1.0, 2), rng.uniform(2.0, 4.0)]
        frame = render(self.physics, T, cfg.camera, light_direction=light)
        t2 = time.perf_counter()
        gripper = Gripper(self.physics, cfg.gripper)
        state = self.physics.save_state()
        grasps = sample_candidates(scene.mask(frame.segmentation), frame.depth_m, frame.intrinsics, rng, cfg.sampling)
        labels = label_grasps(self.physics, gripper, state, grasps, frame.intrinsics, T,
                              [o.body for o in scene.objects], rng, cfg.retests, cfg.trial)
        self.physics.remove_state(state)
        t3 = time.perf_counter()
        return _Attempt(scene, frame, height, labels, {"settle": t1 - t0, "render": t2 - t1, "trials": t3 - t2})

    def generate(self, seed: int, index: int, out: Path) -> dict:
        """Renders, labels and writes image `index`; returns its meta.json content."""
        rng = np.random.default_rng([seed, index])
        best, timing, attempts = None, {"settle": 0.0, "render": 0.0, "trials": 0.0}, 0
        while attempts < self.cfg.max_attempts:
            attempts += 1
            attempt = self._attempt(rng)
            timing = {k: timing[k] + attempt.timing_s[k] for k in timing}
            if best is None or sum(attempt.labels.success) > sum(best.labels.success):
                best = attempt
            if sum(best.labels.success) >= self.cfg.min_positives:
                break
        t0 = time.perf_counter()
        frame = best.frame
        noisy = add_depth_noise(frame.depth_m, frame.rgb, frame.intrinsics, rng, self.cfg.noise)
        timing["noise"] = time.perf_counter() - t0
        meta = self._write(out, index, seed, best, noisy, attempts, timing)
        return meta

    def _write(self, out: Path, index: int, seed: int, attempt: _Attempt, noisy: np.ndarray, attempts: int,
               timing: dict) -> dict:
        t0 = time.perf_counter()
        stem = image_stem(out, index)
        stem.parent.mkdir(parents=True, exist_ok=True)
        frame, labels = attempt.frame, attempt.labels
        cv2.imwrite(f"{stem}r.png", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(f"{stem}d.tiff", noisy.astype(np.float32), TIFF_FLAGS)
        cv2.imwrite(f"{stem}d_clean.tiff", frame.depth_m.astype(np.float32), TIFF_FLAGS)
        cv2.imwrite(f"{stem}mask.png", attempt.scene.mask(frame.segmentation))
        positives = [g for g, s in zip(labels.grasps, labels.success, strict=True) if s]
        negatives = [g for g, s in zip(labels.grasps, labels.success, strict=True) if not s]
        _write_rectangles(Path(f"{stem}cpos.txt"), positives, frame, self.cfg.gripper.finger_width_m)
        _write_rectangles(Path(f"{stem}cneg.txt"), negatives, frame, self.cfg.gripper.finger_width_m)
        timing["write"] = time.perf_counter() - t0
        meta = {
            "intrinsics": frame.intrinsics.to_dict(),
            "T_base_camera": frame.T_base_camera.tolist(),
            "height_m": attempt.height_m,
            "object_ids": attempt.scene.object_ids,
            "object_set": self.cfg.objects,
            "noise": self.cfg.noise.to_dict(),
            "clean_depth": f"{stem.name}d_clean.tiff",
            "seed": seed,
            "index": index,
            "n_pos": len(positives),
            "n_neg": len(negatives),
            "candidates": {k: sum(g.kind == k for g in labels.grasps) for k in ("antipodal", "random")},
            "retest": {"positive": labels.retest_positive, "negative": labels.retest_negative},
            "attempts": attempts,
            "timing_s": timing,
            "generator_version": GENERATOR_VERSION,
        }
        tmp = Path(f"{stem}meta.json.tmp")
        tmp.write_text(json.dumps(meta, indent=1))
        os.replace(tmp, f"{stem}meta.json")  # written last: its presence marks a finished image
        return meta


def _write_rectangles(path: Path, grasps: list[ImageGrasp], frame: Frame, finger_width_m: float) -> None:
    lines = []
    for g in grasps:
        corners = g.corners(frame.intrinsics, finger_width_m)
        corners[:, 0] = np.clip(corners[:, 0], 0.0, frame.intrinsics.width - 1.0)
        corners[:, 1] = np.clip(corners[:, 1], 0.0, frame.intrinsics.height - 1.0)
        lines += [f"{x:.2f} {y:.2f}" for x, y in corners]
    path.write_text("".join(line + "\n" for line in lines))


_WORKER: ImageGenerator | None = None  # one world per worker process, created by the pool initializer


def _init_worker(cfg: GeneratorConfig) -> None:
    global _WORKER
    cv2.setNumThreads(1)
    _WORKER = ImageGenerator(cfg)


def _generate(job: tuple[int, int, Path]) -> dict:
    return _WORKER.generate(*job)


def write_samples(out: Path, indices: list[int]) -> list[str]:
    """rgb | depth | labels (green: held, red: failed) PNGs for a quick look at the data."""
    paths = []
    (out / "samples").mkdir(exist_ok=True)
    for i in indices:
        stem = image_stem(out, i)
        rgb = cv2.imread(f"{stem}r.png")
        depth = cv2.imread(f"{stem}d.tiff", cv2.IMREAD_UNCHANGED)
        valid = depth > 0
        lo, hi = (np.percentile(depth[valid], [1, 99]) if valid.any() else (0.0, 1.0))
        grey = np.clip((depth - lo) / max(hi - lo, 1e-6) * 255, 0, 255).astype(np.uint8)
        depth_vis = cv2.applyColorMap(255 - grey, cv2.COLORMAP_VIRIDIS)
        depth_vis[~valid] = 0
        labelled = rgb.copy()
        for suffix, colour in (("cneg.txt", (0, 0, 255)), ("cpos.txt", (0, 200, 0))):
            values = np.array([float(x) for x in Path(f"{stem}{suffix}").read_text().split()]).reshape(-1, 4, 2)
            for rect in values:
                cv2.polylines(labelled, [np.round(rect).astype(np.int32)], True, colour, 1, cv2.LINE_AA)
                cv2.line(labelled, tuple(np.round(rect[0]).astype(int)), tuple(np.round(rect[1]).astype(int)),
                         colour, 2, cv2.LINE_AA)
        path = out / "samples" / f"{stem.name}_sample.png"
        cv2.imwrite(str(path), np.hstack([rgb, depth_vis, labelled]))
        paths.append(str(path.relative_to(out)))
    return paths


def generation_runs(out: Path, run_s: float, generated: int, workers: int | None) -> dict:
    """Every run that generated images (a resumed dataset has several), so the rate survives a no-op rerun."""
    previous = out / "dataset.json"
    runs = json.loads(previous.read_text()).get("run", {}).get("runs", []) if previous.exists() else []
    if generated:
        runs.append({"images_generated": generated, "wall_s": round(run_s, 1), "workers": workers})
    total_images, total_s = sum(r["images_generated"] for r in runs), sum(r["wall_s"] for r in runs)
    return {"images_generated": total_images, "wall_s": round(total_s, 1),
            "images_per_minute": total_images / total_s * 60 if total_images and total_s > 0 else None,
            "workers": workers, "runs": runs}


def summarise(out: Path, images: int, seed: int, args: dict, run_s: float, generated: int) -> dict:
    metas = [json.loads(Path(f"{image_stem(out, i)}meta.json").read_text()) for i in range(images)]
    pos_retest = [r for m in metas for r in m["retest"]["positive"]]
    neg_retest = [r for m in metas for r in m["retest"]["negative"]]
    per_image = {k: float(np.mean([m["timing_s"][k] for m in metas])) for k in metas[0]["timing_s"]}
    return {
        "generator_version": GENERATOR_VERSION,
        "seed": seed,
        "args": args,
        "images": images,
        "positives": int(sum(m["n_pos"] for m in metas)),
        "negatives": int(sum(m["n_neg"] for m in metas)),
        "images_with_3_positives": int(sum(m["n_pos"] >= 3 for m in metas)),
        "label_quality": {
            "perturbation": {"shift_m": 0.002, "turn_deg": 5.0},
            "positive_retests": len(pos_retest),
            "positive_hold_rate": float(np.mean(pos_retest)) if pos_retest else None,
            "negative_retests": len(neg_retest),
            "negative_hold_rate": float(np.mean(neg_retest)) if neg_retest else None,
        },
        "run": generation_runs(out, run_s, generated, args.get("workers")),
        "timing_s_per_image": per_image,
        "height_m": {"min": float(min(m["height_m"] for m in metas)), "max": float(max(m["height_m"] for m in metas))},
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="output folder (created; reruns resume in it)")
    parser.add_argument("--images", type=int, default=100, help="number of images (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="dataset seed: same seed, same dataset (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--objects", default="train",
                        help="object set: train (default: random_urdfs train ids + shapes + toys), test, "
                             "random_urdfs_train, random_urdfs_test, shapes, toys, or a folder of URDF/OBJ files")
    parser.add_argument("--heights", nargs=2, type=float, default=(0.30, 0.60), metavar=("MIN", "MAX"),
                        help="camera heights above the table in metres (default 0.30 0.60)")
    parser.add_argument("--clutter", nargs=2, type=int, default=(1, 1), metavar=("MIN", "MAX"),
                        help="objects per image, e.g. 2 5 for clutter (default 1 1)")
    parser.add_argument("--antipodal", type=int, default=24, help="antipodal candidates tried per image (24)")
    parser.add_argument("--random", type=int, default=8, help="random candidates tried per image (8)")
    parser.add_argument("--retests", type=int, default=3,
                        help="perturbed re-tests of positives and of negatives per image, for the quality report (3)")
    parser.add_argument("--tilt-deg", type=float, default=5.0, help="largest camera tilt from vertical (5)")
    parser.add_argument("--samples", type=int, default=4, help="sample PNGs written to OUT/samples (4)")


def config_from_args(args: argparse.Namespace) -> GeneratorConfig:
    return GeneratorConfig(
        objects=args.objects, heights_m=tuple(args.heights), tilt_max_deg=args.tilt_deg, retests=args.retests,
        scene=SceneConfig(objects_per_scene=tuple(args.clutter)),
        sampling=SamplingConfig(antipodal=args.antipodal, random=args.random),
    )


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    object_set(cfg.objects)  # fail before starting workers if the set does not exist
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    curve = noise_curve(np.linspace(0.25, 0.70, 10), cfg.camera.intrinsics, seed=args.seed, cfg=cfg.noise)
    (out / "noise_vs_height.json").write_text(json.dumps(curve, indent=1))
    plot_noise_curve(curve, str(out / "noise_vs_height.png"))

    todo = [i for i in range(args.images) if not is_complete(out, i)]
    jobs = [(args.seed, i, out) for i in todo]
    t0 = time.perf_counter()
    progress = tqdm(total=len(todo), desc="images", unit="img", initial=0)
    if args.workers <= 1:
        _init_worker(cfg)
        for job in jobs:
            _generate(job)
            progress.update()
        _WORKER.close()
    else:
        with multiprocessing.get_context("spawn").Pool(args.workers, _init_worker, (cfg,)) as pool:
            for _ in pool.imap_unordered(_generate, jobs):
                progress.update()
    progress.close()
    run_s = time.perf_counter() - t0

    arg_dict = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "func"}
    summary = summarise(out, args.images, args.seed, arg_dict, run_s, len(todo))
    summary["config"] = json.loads(json.dumps(asdict(cfg), default=str))
    summary["samples"] = write_samples(out, list(range(min(args.samples, args.images))))
    summary["noise_plot"] = "noise_vs_height.png"
    (out / "dataset.json").write_text(json.dumps(summary, indent=1))
    q = summary["label_quality"]
    print(f"{args.images} images ({len(todo)} generated in {run_s:.0f} s), {summary['positives']} positives, "
          f"{summary['negatives']} negatives; re-test hold rate: positives {q['positive_hold_rate']}, "
          f"negatives {q['negative_hold_rate']}; {out / 'dataset.json'}")
    return 0
