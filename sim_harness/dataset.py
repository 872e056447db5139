"""`dataset`: writes a Cornell-layout grasp dataset whose labels were executed in simulation.

A scene is labelled once and seen many times (as Jacquard does): after the objects settle, candidates sampled in
a top-down labelling view are executed with the floating gripper, each tested grasp is stored in 3D in
`scenes/sceneNNNNN.json` (format in docs/grasp_format.md), and `views_per_scene` cameras (30-65 cm high, lateral
offsets, tilt up to 10 deg, any roll, focal lengths 440-620 px, fresh noise per view) render the same settled
scene; the 3D grasps are projected into each view as rectangles, and those hidden behind something or outside
the frame are dropped. A grasp is tested once whatever the number of views, and no scene is redrawn for having
few positives (a flat plate has few).

For real cameras (`--layouts`, `--tilt-deg 30`, `--glare`, `--table-textures`, `--objects train_real`) a scene may
stand at a table's edge with the floor below in view or in an open bin whose walls the labelling gripper can hit
(a grasp whose fingers land on a wall or a neighbour fails as it would on a robot), views lean up to 30 degrees,
bright surfaces facing the camera lose depth as a stereo camera's do, and the hard composites and superquadrics
join the objects. The layout is drawn from (seed, s, 0), apart from the scene's own draws, so a table-only
dataset is what it was before layouts existed.

For clutter (`--arrangements pile packed --clutter 3 10`) a scene is built as the clutter benchmark builds its
rounds (`clutter_scene.py`: a heap dropped from a lifted box, or objects packed upright side by side) on the plain
table, and its labels know the neighbours: a candidate whose fingers touch another object, or that lifts two, is a
negative (`labelling.py`). The arrangement is drawn after the layout from the same generator, and only when there
are several to draw from, so a dropped-objects dataset is what it was before arrangements existed.

Image i is view i % K of scene i // K; scene s is drawn from the seed sequence (seed, s) alone and view k from
(seed, s, k + 1), so the dataset is the same whatever the worker count, and a rerun regenerates only scenes with
a missing view, identically. Layout per image n = 100 + i in folder f"{n // 100:02d}": pcd{n}r.png, d.tiff
(noisy, 0 = no reading), d_clean.tiff, mask.png, cpos.txt, cneg.txt, meta.json (written last; its
`positive_width_m` lists each positive's jaw opening at contact, in cpos order); plus dataset.json,
noise_vs_height.{png,json}, scenes/ and samples/ at the root.
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from service.camera import Pinhole
from service.postprocess import wrap_angle
from sim_harness.camera import CameraConfig, Frame, deproject, look_at_pose, project, render
from sim_harness.catalogue import ObjectSpec, object_set
from sim_harness.clutter_scene import SCENE_KINDS, ClutterSceneConfig, build_clutter
from sim_harness.grasp_sampling import ImageGrasp, SamplingConfig, sample_candidates
from sim_harness.gripper import Gripper, GripperConfig
from sim_harness.labelling import ExecutionConfig, Labels, label_grasps
from sim_harness.noise import NoiseConfig, add_depth_noise, noise_curve, plot_noise_curve
from sim_harness.objects import ObjectLoader, TextureBank
from sim_harness.physics import Physics
from sim_harness.scene import PLAIN_TABLE, SIDES, Bin, Layout, Scene, SceneConfig, build_scene, edge_layout

GENERATOR_VERSION = "2.4.0"  # 2.2: supports resist rolling, scenes settle at rest; 2.3: piles, packed, neighbours;
# 2.4: a clutter scene settles again after what left the workspace is removed
LAYOUTS = ("table", "table_edge", "bin")
ARRANGEMENTS = ("drop", *SCENE_KINDS)  # objects dropped onto the layout's support, or a clutter benchmark scene
FIRST_IMAGE = 100  # Cornell numbers its images from pcd0100
SUFFIXES = ("r.png", "d.tiff", "d_clean.tiff", "mask.png", "cpos.txt", "cneg.txt", "meta.json")
TIFF_FLAGS = [cv2.IMWRITE_TIFF_COMPRESSION, cv2.IMWRITE_TIFF_COMPRESSION_ADOBE_DEFLATE,
              cv2.IMWRITE_TIFF_PREDICTOR, cv2.IMWRITE_TIFF_PREDICTOR_FLOATINGPOINT]


@dataclass(frozen=True)
class LayoutConfig:
    """What a scene stands in, drawn per scene: a wide table, a table whose edge runs beside the objects with the
    floor below it in view, or an open bin of drawn size on the table."""

    weights: tuple[tuple[str, float], ...] = (("table", 1.0),)
    edge_distance_m: tuple[float, float] = (0.04, 0.12)  # the drop point to the table's edge
    floor_below_m: tuple[float, float] = (0.4, 0.9)
    bin_inner_half_m: tuple[float, float] = (0.09, 0.17)  # each side's half inside, drawn apart
    bin_wall_height_m: tuple[float, float] = (0.04, 0.12)

    def draw(self, rng: np.random.Generator, table_half_m: float) -> Layout:
        names = [n for n, _ in self.weights]
        weights = np.array([w for _, w in self.weights], float)
        name = names[int(rng.choice(len(names), p=weights / weights.sum()))]
        colour = (*(rng.uniform(0.15, 0.85, 3)), 1.0)
        if name == "table_edge":
            side = list(SIDES)[int(rng.integers(len(SIDES)))]
            return edge_layout(side, float(rng.uniform(*self.edge_distance_m)),
                               float(rng.uniform(*self.floor_below_m)), table_half_m, colour)
        if name == "bin":
            inner = tuple(float(v) for v in rng.uniform(*self.bin_inner_half_m, 2))
            return Layout(bin=Bin(inner_half_m=inner, wall_height_m=float(rng.uniform(*self.bin_wall_height_m)),
                                  rgba=colour))
        return PLAIN_TABLE


def parse_layouts(text: str) -> tuple[tuple[str, float], ...]:
    """`table=0.4,table_edge=0.3,bin=0.3` -> the layouts' weights (a bare name weighs 1)."""
    weights = []
    for item in text.split(","):
        name, _, weight = item.strip().partition("=")
        if name not in LAYOUTS:
            raise argparse.ArgumentTypeError(f"layout must be one of {LAYOUTS}, got {name!r}")
        try:
            value = float(weight) if weight else 1.0
        except ValueError:
            raise argparse.ArgumentTypeError(f"layout weight must be a number, got {weight!r}") from None
        if value < 0:
            raise argparse.ArgumentTypeError(f"layout weight must be >= 0, got {value}")
        weights.append((name, value))
    if not sum(w for _, w in weights) > 0:
        raise argparse.ArgumentTypeError("at least one layout needs a weight > 0")
    return tuple(weights)


def parse_object_ids(path: str) -> tuple[str, ...]:
    """A JSON file holding a list of object ids -> the ids."""
    try:
        ids = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise argparse.ArgumentTypeError(f"cannot read a JSON list of object ids from {path}: {e}") from None
    if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
        raise argparse.ArgumentTypeError(f"{path} must hold a JSON list of object ids (strings)")
    return tuple(ids)


@dataclass(frozen=True)
class GeneratorConfig:
    objects: str = "train"
    exclude_objects: tuple[str, ...] = ()  # ids left out of the set
    views_per_scene: int = 8
    heights_m: tuple[float, float] = (0.30, 0.65)
    tilt_max_deg: float = 10.0
    aim_jitter_m: float = 0.04  # each view aims this far from the objects' centre at most
    focal_px: tuple[float, float] = (440.0, 620.0)  # each view's fx is drawn from this range (fy = fx * 471/474)
    label_height_m: float = 0.45  # the top-down view candidates are sampled in
    occlusion_m: float = 0.01  # a grasp whose top is this far behind the rendered surface is hidden in a view
    retests: int = 3  # perturbed re-tests of positives and of negatives per scene
    scene: SceneConfig = field(default_factory=SceneConfig)
    layouts: LayoutConfig = field(default_factory=LayoutConfig)
    arrangements: tuple[str, ...] = ("drop",)  # drawn per scene, equally likely; pile and packed stand on the table
    texture_kinds: int = 4
    sampling: SamplingConfig = field(default_factory=lambda: SamplingConfig(antipodal=128, random=32))
    trial: ExecutionConfig = field(default_factory=ExecutionConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)


def generator_pool(cfg: GeneratorConfig) -> list[ObjectSpec]:
    """The object set the scenes draw from, without the excluded ids."""
    excluded = set(cfg.exclude_objects)
    pool = [spec for spec in object_set(cfg.objects) if spec.object_id not in excluded]
    if not pool:
        raise ValueError(f"--exclude-objects leaves no object of the set {cfg.objects!r}")
    return pool


def image_stem(out: Path, index: int) -> Path:
    n = FIRST_IMAGE + index
    return out / f"{n // 100:02d}" / f"pcd{n:04d}"


def image_index(image_id: str) -> int:
    """The dataset index of an image id `NN/pcdNNNN` (a stem relative to the dataset, as splits name images)."""
    return int(Path(image_id).name[len("pcd"):]) - FIRST_IMAGE


def scene_path(out: Path, scene: int) -> Path:
    return out / "scenes" / f"scene{scene:05d}.json"


def is_complete(out: Path, index: int) -> bool:
    stem = image_stem(out, index)
    return all(Path(f"{stem}{s}").exists() for s in SUFFIXES)


def scene_views(scene: int, views_per_scene: int, images: int) -> list[int]:
    """Image indices of one scene's views (the last scene may have fewer)."""
    return [i for i in range(scene * views_per_scene, (scene + 1) * views_per_scene) if i < images]


def write_json_atomic(path: Path, content: dict) -> None:
    """Atomic: a reader (or a resumed run) never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(content, indent=1))
    os.replace(tmp, path)


def tested_grasps(labels: Labels, frame: Frame) -> list[dict]:
    """Every executed candidate in the base frame (the scene file's `grasps`, docs/grasp_format.md).

    `width_m`, the width label, is the silhouette chord for antipodal candidates (what an opening must clear) and
    the jaw opening after closing for random ones that held (they have no chord).
    """
    records = []
    for g, success, contact, pose in zip(labels.grasps, labels.success, labels.contact_opening_m, labels.poses,
                                         strict=True):
        top = deproject(g.u, g.v, g.surface_depth_m, frame.intrinsics, frame.T_base_camera)[0]
        axes = Rotation.from_quat(pose.orientation).as_matrix()
        width = g.chord_m if g.chord_m is not None else (contact if success else g.opening_m)
        records.append({
            "kind": g.kind, "success": bool(success), "top_m": [round(float(c), 6) for c in top],
            "tcp_m": [round(float(c), 6) for c in pose.position],
            "axis": [round(float(c), 6) for c in axes[:, 0]], "approach": [round(float(c), 6) for c in axes[:, 2]],
            "opening_m": round(float(g.opening_m), 6), "chord_m": None if g.chord_m is None else round(g.chord_m, 6),
            "contact_opening_m": round(float(contact), 6), "width_m": round(float(width), 6),
        })
    return records


def project_grasps(grasps: list[dict], frame: Frame, occlusion_m: float) -> list[tuple[ImageGrasp, bool]]:
    """The scene's 3D grasps as seen by one view: centre, angle and width from the projected jaw line; a grasp
    outside the frame or behind a nearer surface is dropped."""
    if not grasps:
        return []
    intr = frame.intrinsics
    top = np.array([g["top_m"] for g in grasps])
    half = np.array([g["axis"] for g in grasps]) * np.array([g["width_m"] for g in grasps])[:, None] / 2
    centre, end_a, end_b = (project(p, intr, frame.T_base_camera) for p in (top, top - half, top + half))
    seen = []
    height, width = frame.depth_m.shape
    for g, (u, v, z), a, b in zip(grasps, centre, end_a, end_b, strict=True):
        col, row = int(round(u)), int(round(v))
        if not (0 <= col < width and 0 <= row < height) or z <= 0:
            continue
        window = frame.depth_m[max(0, row - 1): row + 2, max(0, col - 1): col + 2]
        if float(np.median(window)) < z - occlusion_m:
            continue
        angle = float(wrap_angle(math.atan2(-(b[1] - a[1]), b[0] - a[0])))
        seen.append((ImageGrasp(float(u), float(v), angle, g["width_m"], float(z), g["kind"], g["chord_m"]),
                     g["success"]))
    return seen


def settle_scene(physics: Physics, loader: ObjectLoader, pool: Sequence[ObjectSpec], textures: TextureBank,
                 cfg: GeneratorConfig, seed: int, scene_index: int) -> tuple[Scene, np.random.Generator]:
    """Scene `scene_index` of a dataset, settled, and the generator its labels go on drawing from: what `verify`
    rebuilds to execute grasps in the scene an image shows."""
    rng = np.random.default_rng([seed, scene_index])
    layout_rng = np.random.default_rng([seed, scene_index, 0])
    layout = cfg.layouts.draw(layout_rng, cfg.scene.table_half_size_m)
    arrangement = cfg.arrangements[int(layout_rng.integers(len(cfg.arrangements)))] \
        if len(cfg.arrangements) > 1 else cfg.arrangements[0]
    if arrangement == "drop":
        return build_scene(physics, loader, pool, rng, textures, cfg.scene, layout), rng
    low, high = cfg.scene.objects_per_scene
    count = int(rng.integers(low, high + 1))
    return build_clutter(physics, loader, pool, arrangement, count, rng, textures,
                         ClutterSceneConfig(scene=cfg.scene)), rng


class SceneGenerator:
    """One simulation world that labels scenes and renders their views; one per worker process."""

    def __init__(self, cfg: GeneratorConfig) -> None:
        self.cfg = cfg
        self.physics = Physics()
        self.loader = ObjectLoader()
        self.textures = TextureBank(kinds=cfg.texture_kinds)
        self.pool = generator_pool(cfg)

    def close(self) -> None:
        self.loader.close()
        self.physics.close()

    def label(self, scene: Scene, rng: np.random.Generator) -> tuple[Labels, Frame]:
        """Samples candidates in a top-down view of the settled scene and executes each once."""
        cfg = self.cfg
        T = look_at_pose(np.r_[scene.centre, 0.0], cfg.label_height_m)
        frame = render(self.physics, T, replace(cfg.camera, shadow=False))
        gripper = Gripper(self.physics, cfg.gripper)
        state = self.physics.save_state()
        grasps = sample_candidates(scene.mask(frame.segmentation), frame.depth_m, frame.intrinsics, rng, cfg.sampling)
        labels = label_grasps(self.physics, gripper, state, grasps, frame.intrinsics, T,
                              [o.body for o in scene.objects], rng, cfg.retests, cfg.trial)
        self.physics.remove_state(state)
        return labels, frame

    def view(self, scene: Scene, rng: np.random.Generator) -> tuple[Frame, float]:
        cfg = self.cfg
        height = float(rng.uniform(*cfg.heights_m))
        aim = np.r_[scene.centre + rng.uniform(-cfg.aim_jitter_m, cfg.aim_jitter_m, 2), 0.0]
        T = look_at_pose(aim, height, np.deg2rad(rng.uniform(0.0, cfg.tilt_max_deg)), rng.uniform(-np.pi, np.pi),
                         rng.uniform(-np.pi, np.pi))
        base = cfg.camera.intrinsics
        fx = float(rng.uniform(*cfg.focal_px))
        camera = replace(cfg.camera, intrinsics=replace(base, fx=fx, fy=fx * base.fy / base.fx))
        light = np.r_[rng.normal(0.0, 1.0, 2), rng.uniform(2.0, 4.0)]
        return render(self.physics, T, camera, light_direction=light), height

    def generate(self, seed: int, scene_index: int, out: Path, images: int) -> list[dict]:
        """Settles scene `scene_index`, renders its views (before any gripper enters the world), labels it,
        writes its scene file, then its views; returns the views' meta.json."""
        cfg = self.cfg
        t0 = time.perf_counter()
        scene, rng = settle_scene(self.physics, self.loader, self.pool, self.textures, cfg, seed, scene_index)
        t1 = time.perf_counter()
        indices = scene_views(scene_index, cfg.views_per_scene, images)
        views = []
        for k in range(len(indices)):
            view_rng = np.random.default_rng([seed, scene_index, k + 1])
            frame, height = self.view(scene, view_rng)
            views.append((frame, height, add_depth_noise(frame.depth_m, frame.rgb, frame.intrinsics, view_rng,
                                                         cfg.noise)))
        t2 = time.perf_counter()
        labels, label_frame = self.label(scene, rng)
        t3 = time.perf_counter()
        grasps = tested_grasps(labels, label_frame)
        write_json_atomic(scene_path(out, scene_index), {
            "scene": scene_index, "seed": seed, "object_ids": scene.object_ids, "object_set": cfg.objects,
            "layout": {"kind": scene.layout.kind, **json.loads(json.dumps(asdict(scene.layout)))},
            "arrangement": scene.arrangement,
            "label_view": {"intrinsics": asdict(label_frame.intrinsics),
                           "T_base_camera": label_frame.T_base_camera.tolist()},
            "candidates": {k: sum(g.kind == k for g in labels.grasps) for k in ("antipodal", "random")},
            "positives": int(sum(labels.success)),
            "retest": {"positive": labels.retest_positive, "negative": labels.retest_negative},
            "grasps": grasps, "generator_version": GENERATOR_VERSION,
        })
        share = {"settle": (t1 - t0) / len(indices), "render": (t2 - t1) / len(indices),
                 "trials": (t3 - t2) / len(indices)}
        metas = []
        for k, (index, (frame, height, noisy)) in enumerate(zip(indices, views, strict=True)):
            t4 = time.perf_counter()
            seen = project_grasps(grasps, frame, cfg.occlusion_m)
            metas.append(self._write(out, index, seed, scene, scene_index, k, frame, height, noisy, seen,
                                     {**share, "write": time.perf_counter() - t4}))
        return metas

    def _write(self, out: Path, index: int, seed: int, scene: Scene, scene_index: int, view: int, frame: Frame,
               height: float, noisy: np.ndarray, seen: list[tuple[ImageGrasp, bool]], timing: dict) -> dict:
        t0 = time.perf_counter()
        stem = image_stem(out, index)
        stem.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(f"{stem}r.png", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(f"{stem}d.tiff", noisy.astype(np.float32), TIFF_FLAGS)
        cv2.imwrite(f"{stem}d_clean.tiff", frame.depth_m.astype(np.float32), TIFF_FLAGS)
        cv2.imwrite(f"{stem}mask.png", scene.mask(frame.segmentation))
        positives = [g for g, ok in seen if ok]
        negatives = [g for g, ok in seen if not ok]
        finger = self.cfg.gripper.finger_width_m
        _write_rectangles(Path(f"{stem}cpos.txt"), positives, frame.intrinsics, finger)
        _write_rectangles(Path(f"{stem}cneg.txt"), negatives, frame.intrinsics, finger)
        meta = {
            "intrinsics": asdict(frame.intrinsics),
            "T_base_camera": frame.T_base_camera.tolist(),
            "height_m": height,
            "object_ids": scene.object_ids,
            "object_set": self.cfg.objects,
            "layout": scene.layout.kind,
            "noise": self.cfg.noise.to_dict(),
            "clean_depth": f"{stem.name}d_clean.tiff",
            "seed": seed,
            "index": index,
            "scene": scene_index,
            "view": view,
            "scene_file": scene_path(Path("."), scene_index).as_posix(),
            "n_pos": len(positives),
            "n_neg": len(negatives),
            "positive_width_m": [round(g.opening_m, 6) for g in positives],
            "timing_s": {**timing, "write": timing["write"] + time.perf_counter() - t0},
            "generator_version": GENERATOR_VERSION,
        }
        write_json_atomic(Path(f"{stem}meta.json"), meta)  # written last: its presence marks a finished image
        return meta


def _write_rectangles(path: Path, grasps: list[ImageGrasp], intr: Pinhole, finger_width_m: float) -> None:
    lines = []
    for g in grasps:
        corners = g.corners(intr, finger_width_m)
        corners[:, 0] = np.clip(corners[:, 0], 0.0, intr.width - 1.0)
        corners[:, 1] = np.clip(corners[:, 1], 0.0, intr.height - 1.0)
        lines += [f"{x:.2f} {y:.2f}" for x, y in corners]
    path.write_text("".join(line + "\n" for line in lines))


_WORKER: SceneGenerator | None = None  # one world per worker process, created by the pool initializer


def _init_worker(cfg: GeneratorConfig) -> None:
    global _WORKER
    cv2.setNumThreads(1)
    _WORKER = SceneGenerator(cfg)


def _generate(job: tuple[int, int, Path, int]) -> list[dict]:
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


def summarise(out: Path, images: int, views_per_scene: int, seed: int, args: dict, run_s: float,
              generated: int) -> dict:
    metas = [json.loads(Path(f"{image_stem(out, i)}meta.json").read_text()) for i in range(images)]
    scenes = [json.loads(scene_path(out, s).read_text()) for s in range(math.ceil(images / views_per_scene))]
    pos_retest = [r for s in scenes for r in s["retest"]["positive"]]
    neg_retest = [r for s in scenes for r in s["retest"]["negative"]]
    per_image = {k: float(np.mean([m["timing_s"][k] for m in metas])) for k in metas[0]["timing_s"]}
    counts = np.array([m["n_pos"] for m in metas])
    return {
        "generator_version": GENERATOR_VERSION,
        "seed": seed,
        "args": args,
        "images": images,
        "scenes": len(scenes),
        "views_per_scene": views_per_scene,
        "candidates_per_scene": float(np.mean([sum(s["candidates"].values()) for s in scenes])),
        "positives_per_scene": float(np.mean([s["positives"] for s in scenes])),
        "positives": int(counts.sum()),
        "negatives": int(sum(m["n_neg"] for m in metas)),
        "positives_per_image": {"mean": float(counts.mean()), "p10": float(np.percentile(counts, 10)),
                                "median": float(np.median(counts)), "p90": float(np.percentile(counts, 90)),
                                "zero": int((counts == 0).sum()),
                                "histogram": np.histogram(counts, bins=[0, 1, 10, 20, 40, 80, 160, 10_000])[0].tolist(),
                                "bins": [0, 1, 10, 20, 40, 80, 160]},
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
    parser.add_argument("--views", type=int, default=8, help="views rendered of each labelled scene (default 8)")
    parser.add_argument("--heights", nargs=2, type=float, default=(0.30, 0.65), metavar=("MIN", "MAX"),
                        help="camera heights above the table in metres (default 0.30 0.65)")
    parser.add_argument("--clutter", nargs=2, type=int, default=(1, 1), metavar=("MIN", "MAX"),
                        help="objects per scene, e.g. 2 5 for clutter (default 1 1)")
    parser.add_argument("--antipodal", type=int, default=128, help="antipodal candidates tried per scene (128)")
    parser.add_argument("--random", type=int, default=32, help="random candidates tried per scene (32)")
    parser.add_argument("--retests", type=int, default=3,
                        help="perturbed re-tests of positives and of negatives per scene, for the quality report (3)")
    parser.add_argument("--tilt-deg", type=float, default=10.0, help="largest camera tilt from vertical (10)")
    parser.add_argument("--samples", type=int, default=4, help="sample PNGs written to OUT/samples (4)")
    parser.add_argument("--layouts", type=parse_layouts, default=LayoutConfig().weights,
                        help="what scenes stand in, with weights: table, table_edge (the edge 4-12 cm from the "
                             "objects, the floor 40-90 cm below in view), bin (an open bin, 18-34 cm inside, walls "
                             "4-12 cm), e.g. table=0.4,table_edge=0.3,bin=0.3 (default: table)")
    parser.add_argument("--exclude-objects", type=parse_object_ids, default=(),
                        help="JSON list of object ids left out of the object set (e.g. a training split's held-out "
                             "objects, `python -m model_export held-out`)")
    parser.add_argument("--arrangements", nargs="+", choices=ARRANGEMENTS, default=("drop",),
                        help="how a scene's objects are placed, drawn per scene: drop (onto the layout, default), "
                             "pile (a heap dropped from a box lifted away) or packed (upright side by side), as the "
                             "clutter benchmark builds them, on the plain table; --clutter gives the count")
    parser.add_argument("--glare", type=float, default=NoiseConfig().glare_at_ref,
                        help="glare holes in the depth of bright surfaces facing the camera, seeds per pixel at "
                             "50 cm (e.g. 0.002; default 0: none)")
    parser.add_argument("--table-textures", type=float, default=SceneConfig().table_texture_probability,
                        help="share of tables drawn textured (default 0.3)")
    parser.add_argument("--texture-kinds", type=int, choices=range(1, 7), default=4, metavar="1-6",
                        help="texture patterns: stripes, checkers, blotches, speckle, then wood grain, tiles "
                             "(default 4)")


def config_from_args(args: argparse.Namespace) -> GeneratorConfig:
    return GeneratorConfig(
        objects=args.objects,
        exclude_objects=args.exclude_objects,
        views_per_scene=args.views, heights_m=tuple(args.heights), tilt_max_deg=args.tilt_deg,
        retests=args.retests,
        scene=SceneConfig(objects_per_scene=tuple(args.clutter), table_texture_probability=args.table_textures),
        layouts=LayoutConfig(weights=tuple(args.layouts)), arrangements=tuple(args.arrangements),
        texture_kinds=args.texture_kinds,
        noise=NoiseConfig(glare_at_ref=args.glare),
        sampling=SamplingConfig(antipodal=args.antipodal, random=args.random),
    )


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    generator_pool(cfg)  # fail before starting workers if the set does not exist or nothing is left of it
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    curve = noise_curve(np.linspace(0.25, 0.70, 10), cfg.camera.intrinsics, seed=args.seed, cfg=cfg.noise)
    (out / "noise_vs_height.json").write_text(json.dumps(curve, indent=1))
    plot_noise_curve(curve, str(out / "noise_vs_height.png"))

    k = cfg.views_per_scene
    scenes = [s for s in range(math.ceil(args.images / k))
              if not all(is_complete(out, i) for i in scene_views(s, k, args.images))]
    todo = sum(len(scene_views(s, k, args.images)) for s in scenes)
    jobs = [(args.seed, s, out, args.images) for s in scenes]
    t0 = time.perf_counter()
    progress = tqdm(total=todo, desc="images", unit="img", initial=0)
    if args.workers <= 1:
        _init_worker(cfg)
        for job in jobs:
            progress.update(len(_generate(job)))
        _WORKER.close()
    else:
        with multiprocessing.get_context("spawn").Pool(args.workers, _init_worker, (cfg,)) as pool:
            for metas in pool.imap_unordered(_generate, jobs):
                progress.update(len(metas))
    progress.close()
    run_s = time.perf_counter() - t0

    arg_dict = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "func"}
    summary = summarise(out, args.images, cfg.views_per_scene, args.seed, arg_dict, run_s, todo)
    summary["config"] = json.loads(json.dumps(asdict(cfg), default=str))
    summary["samples"] = write_samples(out, list(range(min(args.samples, args.images))))
    summary["noise_plot"] = "noise_vs_height.png"
    (out / "dataset.json").write_text(json.dumps(summary, indent=1))
    q, per = summary["label_quality"], summary["positives_per_image"]
    print(f"{args.images} images of {summary['scenes']} scenes ({todo} generated in {run_s:.0f} s), "
          f"{summary['positives']} positives (per image mean {per['mean']:.1f}, p10 {per['p10']:.0f}), "
          f"{summary['negatives']} negatives; re-test hold rate: positives {q['positive_hold_rate']}, "
          f"negatives {q['negative_hold_rate']}; {out / 'dataset.json'}")
    return 0
