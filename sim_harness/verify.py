"""`verify`: the sim-verified offline metric: each test image's top grasps, executed in that image's own scene.

The rectangle metric counts a good grasp nobody labelled as a miss; the simulator does not. For every image of a
generated dataset (or the first --images), the served model's top 5 grasps for that exact frame are executed with
the floating gripper in the image's settled scene, rebuilt from its seed (scene generation is deterministic) once
for all the views of a scene, and restored before each trial. Top-1 success: the best grasp holds; top-5: any of
the five does. Grasps are chosen and executed as the trials choose and execute them (Algorithm 1): the request
carries the table (z = 0 of the scene's base frame) and the widest opening the gripper leaves after the margin, the
grasps the service marks invalid (too wide, under the table, no depth) are skipped, and the best valid one is
"top-1"; approach along the returned approach axis, fingertips `grasp_depth_m` beyond the surface point (never
closer to the table than the labelling allows), opened to width_m + --opening-margin. Writes verify.json (per image
and overall) and prints the rates, with the top-1 success by what the scene's labels say near the executed grasp:
every grasp tested within `NEIGHBOURHOOD_M` and `NEIGHBOURHOOD_DEG` of it held, some did, none did, or none was
tested there (a model that fails mostly beside labelled successes is bounded by the labels' own robustness; one
that fails where nothing was tested is guessing).
"""
from __future__ import annotations

import argparse
import json
import math
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from client import Grasp, GraspClient
from service.gripper import PANDA
from service.postprocess import wrap_angle
from sim_harness.dataset import GeneratorConfig, generator_pool, image_index, image_stem, settle_scene
from sim_harness.gripper import Gripper, GripperConfig, tcp_pose
from sim_harness.labelling import FAILURES, ExecutionConfig, TrialResult, execute_grasp
from sim_harness.objects import ObjectLoader, TextureBank
from sim_harness.physics import Physics, Pose
from sim_harness.planner import add_planner_arguments, open_planner, planner_name
from sim_harness.scene import SceneConfig

TOP_K = 5
NEIGHBOURHOOD_M = 0.007  # a labelled grasp is "near" an executed one within this distance across the table ...
NEIGHBOURHOOD_DEG = 20.0  # ... and this difference of closing direction
NEIGHBOURHOODS = ("held", "mixed", "failed", "untested")
TABLE_Z_M = 0.0  # the table top in the scene's world (= base) frame, sim_harness.scene


def offset(g: Grasp, t: dict) -> tuple[float, float]:
    """How far a tested grasp (scene file, base frame) lies from a returned one: millimetres across the table and
    degrees of closing direction (mod 180)."""
    robot = g.robot
    return (math.hypot(t["top_m"][0] - robot.x, t["top_m"][1] - robot.y) * 1000,
            abs(math.degrees(wrap_angle(math.atan2(t["axis"][1], t["axis"][0]) - robot.yaw))))


def labelled_neighbourhood(g: Grasp, tested: list[dict]) -> str:
    """What a scene's tested grasps (`scenes/sceneNNNNN.json`, base frame) say near a grasp: one of NEIGHBOURHOODS."""
    outcomes = [t["success"] for t in tested
                if (o := offset(g, t))[0] < NEIGHBOURHOOD_M * 1000 and o[1] < NEIGHBOURHOOD_DEG]
    if not outcomes:
        return "untested"
    return "held" if all(outcomes) else "failed" if not any(outcomes) else "mixed"


def nearest_held(g: Grasp, tested: list[dict]) -> dict | None:
    """The offset of a grasp from the nearest tested grasp that held (nearest by both parts of `offset`, each in
    units of the neighbourhood's size): how far the network's miss was."""
    offsets = [offset(g, t) for t in tested if t["success"]]
    if not offsets:
        return None
    mm, deg = min(offsets, key=lambda o: (o[0] / (NEIGHBOURHOOD_M * 1000)) ** 2 + (o[1] / NEIGHBOURHOOD_DEG) ** 2)
    return {"mm": round(mm, 2), "deg": round(deg, 2)}


def grasp_pose(g: Grasp, trial: ExecutionConfig) -> Pose:
    """The TCP pose for a returned grasp: fingertips beyond the surface along the approach, above the table."""
    robot = g.robot
    approach = np.asarray(robot.approach, float)
    surface = np.array([robot.x, robot.y, robot.z])
    depth = trial.grasp_depth_m
    if approach[2] < 0:  # never push the fingertips into the table
        depth = min(depth, (surface[2] - trial.table_clearance_m) / -approach[2])
    closing = np.array([math.cos(robot.yaw), math.sin(robot.yaw), 0.0])
    return tcp_pose(surface + max(depth, 0.0) * approach, approach, closing)


class SceneCache:
    """One world holding the settled scene of the images being verified, rebuilt only when the scene changes."""

    def __init__(self, cfg: GeneratorConfig, seed: int) -> None:
        self.cfg, self.seed = cfg, seed
        self.physics, self.loader, self.textures = Physics(), ObjectLoader(), TextureBank(kinds=cfg.texture_kinds)
        self.pool = generator_pool(cfg)
        self.scene_index: int | None = None

    def close(self) -> None:
        self.loader.close()
        self.physics.close()

    def load(self, scene_index: int) -> None:
        if scene_index == self.scene_index:
            return
        self.scene = settle_scene(self.physics, self.loader, self.pool, self.textures, self.cfg, self.seed,
                                  scene_index)[0]
        self.gripper = Gripper(self.physics, self.cfg.gripper)
        self.state = self.physics.save_state()
        self.bodies = [o.body for o in self.scene.objects]
        self.masses = [np.array(self.physics.pose(b).position[:2]) for b in self.bodies]  # settled; base pose = CoM
        self.scene_index = scene_index

    def lever_mm(self, g: Grasp) -> float:
        """How far the closing line of a grasp passes from the centre of mass of the object nearest its centre, in
        millimetres across the table: gravity's torque about the jaws' axis, which a pad's friction must hold."""
        centre = np.array([g.robot.x, g.robot.y])
        closing = np.array([math.cos(g.robot.yaw), math.sin(g.robot.yaw)])
        arm = min(self.masses, key=lambda m: float(np.linalg.norm(m - centre))) - centre
        return float(abs(arm[0] * closing[1] - arm[1] * closing[0]) * 1000)

    def execute(self, g: Grasp, margin_m: float) -> TrialResult:
        self.physics.restore_state(self.state)
        opening = float(np.clip(g.robot.width_m + margin_m, 0.0, self.cfg.gripper.max_opening_m))
        return execute_grasp(self.physics, self.gripper, grasp_pose(g, self.cfg.trial), opening, self.bodies,
                             self.cfg.trial)


def generator_config(data: Path) -> tuple[GeneratorConfig, int]:
    """The generator's own configuration of a dataset (object set, clutter, layouts, arrangements, textures) and its
    seed, from dataset.json; a dataset written before layouts (arrangements) existed stood on the plain table
    (had its objects dropped)."""
    summary = json.loads((data / "dataset.json").read_text())
    cfg = summary["config"]
    default = GeneratorConfig()
    scene = SceneConfig(objects_per_scene=tuple(cfg["scene"]["objects_per_scene"]),
                        table_texture_probability=cfg["scene"].get("table_texture_probability",
                                                                   default.scene.table_texture_probability))
    layouts = cfg.get("layouts", {})
    layouts = replace(default.layouts, **{k: tuple(tuple(w) if isinstance(w, list) else w for w in v)
                                          for k, v in layouts.items()})
    gripper = GripperConfig(max_opening_m=cfg["gripper"]["max_opening_m"])
    return replace(default, objects=cfg["objects"], scene=scene, gripper=gripper, layouts=layouts,
                   arrangements=tuple(cfg.get("arrangements", default.arrangements)),
                   exclude_objects=tuple(cfg.get("exclude_objects", ())),
                   texture_kinds=cfg.get("texture_kinds", default.texture_kinds)), int(summary["seed"])


def split_indices(split: Path, subset: str) -> list[int]:
    """The dataset indices of a training split's subset."""
    return sorted(image_index(image_id) for image_id in json.loads(split.read_text())[subset])


def verify(client: GraspClient, data: Path, indices: list[int], mode: str, margin_m: float) -> list[dict]:
    cfg, seed = generator_config(data)
    cache = SceneCache(cfg, seed)
    records = []
    tested: dict[int, list[dict]] = {}  # each scene's labelled grasps, read once
    try:
        for i in tqdm(indices, desc="verify", unit="img"):
            stem = image_stem(data, i)
            meta = json.loads(Path(f"{stem}meta.json").read_text())
            if meta["scene"] not in tested:
                tested[meta["scene"]] = json.loads((data / meta["scene_file"]).read_text())["grasps"]
            depth = cv2.imread(f"{stem}d.tiff", cv2.IMREAD_UNCHANGED)
            rgb = None if mode == "depth" else cv2.cvtColor(cv2.imread(f"{stem}r.png"), cv2.COLOR_BGR2RGB)
            result = client.predict(depth, meta["intrinsics"], meta["T_base_camera"], rgb, mode=mode, top_k=TOP_K,
                                    table_z=TABLE_Z_M, max_width_m=cfg.gripper.max_opening_m - margin_m)
            grasps = [g for g in result.grasps if g.valid]  # as the trials: the best valid grasp is executed
            near = labelled_neighbourhood(grasps[0], tested[meta["scene"]]) if grasps else None
            offset = nearest_held(grasps[0], tested[meta["scene"]]) if grasps else None
            cache.load(meta["scene"])
            lever = cache.lever_mm(grasps[0]) if grasps else None
            results = []
            for g in grasps:
                results.append(cache.execute(g, margin_m))
                if results[-1].success:
                    break  # top-5 needs one success; the rest would not change it
            outcomes = [r.success for r in results]
            records.append({"image": i, "scene": meta["scene"], "height_m": meta["height_m"],
                            "object_ids": meta["object_ids"], "grasps": len(result.grasps),
                            "invalid": [g.reason for g in result.grasps if not g.valid],
                            "top1": bool(outcomes[:1] and outcomes[0]), "top5": any(outcomes),
                            "top1_failure": results[0].failure if results else "no_valid_grasp",
                            "width_m": grasps[0].robot.width_m if grasps else None,
                            "quality": grasps[0].quality if grasps else None,
                            "neighbourhood": near, "nearest_held": offset,
                            "lever_mm": None if lever is None else round(lever, 2),
                            "model": result.model.name})
    finally:
        cache.close()
    return records


def by_neighbourhood(records: list[dict]) -> dict[str, dict]:
    """Top-1 success per labelled neighbourhood of the executed grasp (images without a valid grasp left out)."""
    groups = {name: [r["top1"] for r in records if r["neighbourhood"] == name] for name in NEIGHBOURHOODS}
    return {name: {"images": len(g), "top1_success": sum(g) / len(g)} for name, g in groups.items() if g}


def failures(records: list[dict]) -> dict[str, int]:
    """How the top-1 grasps that did not hold were lost (labelling.FAILURES), or that an image had no valid grasp."""
    lost = [r["top1_failure"] for r in records if not r["top1"]]
    return {name: lost.count(name) for name in (*FAILURES, "no_valid_grasp") if name in lost}


def offsets(records: list[dict]) -> dict[str, dict]:
    """Median offset of the executed top grasp from the nearest labelled success, for top grasps that held and
    for those that failed (images with a labelled success)."""
    out = {}
    for name, outcome in (("held", True), ("failed", False)):
        found = [r["nearest_held"] for r in records if r["top1"] == outcome and r["nearest_held"]]
        if found:
            out[name] = {"images": len(found), "median_mm": float(np.median([o["mm"] for o in found])),
                         "median_deg": float(np.median([o["deg"] for o in found]))}
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_planner_arguments(parser)
    parser.add_argument("--data", type=Path, required=True, help="a dataset written by `python -m sim_harness dataset`")
    parser.add_argument("--images", type=int, default=None, help="verify the first N images (default: all)")
    parser.add_argument("--split", type=Path, help="a training run's split.json: verify one of its subsets instead "
                                                   "(e.g. the validation images, to choose settings on)")
    parser.add_argument("--subset", choices=("train", "val", "test"), default="val", help="with --split (default val)")
    parser.add_argument("--mode", choices=("depth", "grey_depth", "rgbd"), default="rgbd")
    parser.add_argument("--opening-margin", type=float, default=PANDA.opening_margin_m,
                        help=f"clearance added to width_m when the gripper opens (default {PANDA.opening_margin_m} m, "
                             "as the trials)")
    parser.add_argument("--out", type=Path, required=True, help="folder for verify.json (and service.log)")


def run(args: argparse.Namespace) -> int:
    if args.split is not None:
        indices = split_indices(args.split, args.subset)[:args.images]
    else:
        indices = list(range(args.images or json.loads((args.data / "dataset.json").read_text())["images"]))
    args.out.mkdir(parents=True, exist_ok=True)
    with ExitStack() as stack:
        url, _ = open_planner(args, stack)
        client = stack.enter_context(GraspClient(url, timeout=120.0))
        records = verify(client, args.data, indices, args.mode, args.opening_margin)
    n = len(records)
    summary = {"images": n, "scenes": len({r["scene"] for r in records}),
               "top1_success": sum(r["top1"] for r in records) / n, "top5_success": sum(r["top5"] for r in records) / n,
               "data": str(args.data), "split": None if args.split is None else f"{args.split}:{args.subset}",
               "mode": args.mode, "planner": planner_name(args)}
    summary["by_neighbourhood"] = by_neighbourhood(records)
    summary["nearest_held"] = offsets(records)
    summary["top1_failures"] = failures(records)
    (args.out / "verify.json").write_text(json.dumps({"summary": summary, "per_image": records}, indent=1))
    print(f"sim-verified on {n} images of {summary['scenes']} scenes ({args.mode}): top-1 success "
          f"{summary['top1_success']:.1%}, top-5 {summary['top5_success']:.1%}")
    groups = summary["by_neighbourhood"].items()
    print("top-1 by labelled neighbourhood: " + ", ".join(
        f"{name} {v['images']} images, {v['top1_success']:.1%} held" for name, v in groups))
    print("top-1 grasps lost: " + (", ".join(f"{name} {n}" for name, n in summary["top1_failures"].items())
                                   or "none"))
    print("offset from the nearest labelled success: " + ", ".join(
        f"top grasps that {name} {v['median_mm']:.1f} mm / {v['median_deg']:.1f} deg (median of {v['images']})"
        for name, v in summary["nearest_held"].items()))
    return 0
