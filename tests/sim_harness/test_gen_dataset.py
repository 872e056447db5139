"""The `dataset` command writes loadable Cornell-layout images whose labels agree with the geometry."""
import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim_harness import dataset
from sim_harness.__main__ import main

SMALL = ["--images", "4", "--views", "2", "--seed", "7", "--antipodal", "10", "--random", "3", "--retests", "1",
         "--samples", "1"]


def _read_rectangles(path: Path) -> np.ndarray:
    values = [float(x) for x in path.read_text().split()]
    return np.array(values).reshape(-1, 4, 2)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("synthetic")
    assert main(["dataset", "--out", str(out), "--workers", "2", *SMALL]) == 0
    return out


def test_every_image_has_all_cornell_files_and_metadata(generated):
    summary = json.loads((generated / "dataset.json").read_text())
    assert summary["images"] == 4 and summary["run"]["images_generated"] == 4
    assert summary["scenes"] == 2 and summary["views_per_scene"] == 2
    assert {"mean", "p10", "histogram"} <= set(summary["positives_per_image"])
    assert (generated / "noise_vs_height.png").exists() and (generated / summary["samples"][0]).exists()
    for i in range(4):
        stem = dataset.image_stem(generated, i)
        assert stem.parent.name == "01" and stem.name == f"pcd{100 + i:04d}"
        meta = json.loads(Path(f"{stem}meta.json").read_text())
        assert {"intrinsics", "T_base_camera", "height_m", "object_ids", "object_set", "noise", "clean_depth",
                "seed", "n_pos", "n_neg", "scene", "view", "positive_width_m"} <= set(meta)
        assert 0.30 <= meta["height_m"] <= 0.65 and meta["object_ids"]
        assert (meta["scene"], meta["view"]) == (i // 2, i % 2)
        assert (generated / meta["scene_file"]).exists()
        rgb = cv2.imread(f"{stem}r.png")
        depth = cv2.imread(f"{stem}d.tiff", cv2.IMREAD_UNCHANGED)
        clean = cv2.imread(str(stem.parent / meta["clean_depth"]), cv2.IMREAD_UNCHANGED)
        assert rgb.shape == (480, 640, 3) and depth.dtype == np.float32 and clean.dtype == np.float32
        assert (depth == 0).any() and not (clean == 0).any()  # noisy depth has holes, clean has none
        valid = depth > 0
        assert np.median(np.abs(depth[valid] - clean[valid])) < 0.005
        assert len(_read_rectangles(Path(f"{stem}cpos.txt"))) == meta["n_pos"] == len(meta["positive_width_m"])


def test_positive_centres_lie_on_an_object(generated):
    for i in range(4):
        stem = dataset.image_stem(generated, i)
        mask = cv2.imread(f"{stem}mask.png", cv2.IMREAD_UNCHANGED)
        near = cv2.dilate(mask, np.ones((7, 7), np.uint8))  # a random grasp that held may sit on the very edge
        for rect in _read_rectangles(Path(f"{stem}cpos.txt")):
            centre = rect.mean(0)
            assert near[int(round(centre[1])), int(round(centre[0]))] > 0, "a positive's centre is on an object"


def test_scene_files_keep_every_tested_grasp_with_its_width_label(generated):
    for scene in (0, 1):
        content = json.loads(dataset.scene_path(generated, scene).read_text())
        grasps = content["grasps"]
        assert len(grasps) == sum(content["candidates"].values()) and content["positives"] == sum(
            g["success"] for g in grasps)
        for g in grasps:
            assert abs(np.linalg.norm(g["axis"]) - 1) < 1e-5 and abs(np.linalg.norm(g["approach"]) - 1) < 1e-5
            if g["kind"] == "antipodal":  # the width label is the chord; the gripper opened wider than it
                assert g["width_m"] == g["chord_m"] < g["opening_m"] <= 0.08 + 1e-9


def test_the_cornell_loader_reads_the_output(generated):
    from model_export.datasets.cornell import load_cornell

    samples = load_cornell(generated)
    assert len(samples) == 4
    for sample in samples:
        assert sample.object_id and sample.object_id == sample.meta["object_ids"][0]
        assert len(sample.positives) == sample.meta["n_pos"]
        assert len(sample.negatives) == sample.meta["n_neg"]
        assert sample.positive_widths_m == tuple(sample.meta["positive_width_m"]) and sample.mask_path is not None


def test_same_seed_gives_the_same_image_whatever_the_worker(generated, tmp_path):
    parser = argparse.ArgumentParser()
    dataset.add_arguments(parser)
    args = parser.parse_args(["--out", str(tmp_path), *SMALL])
    generator = dataset.SceneGenerator(dataset.config_from_args(args))
    try:
        generator.generate(7, 1, tmp_path, 4)
    finally:
        generator.close()
    for suffix in ("cpos.txt", "cneg.txt", "r.png", "d.tiff", "mask.png"):
        a = Path(f"{dataset.image_stem(generated, 3)}{suffix}").read_bytes()
        b = Path(f"{dataset.image_stem(tmp_path, 3)}{suffix}").read_bytes()
        assert a == b, suffix


def test_rerun_skips_finished_scenes_and_redoes_incomplete_ones(generated):
    first = Path(f"{dataset.image_stem(generated, 0)}cpos.txt")
    before = first.stat().st_mtime_ns
    lost = Path(f"{dataset.image_stem(generated, 3)}cpos.txt")
    expected = lost.read_text()
    Path(f"{dataset.image_stem(generated, 3)}d.tiff").unlink()
    lost.unlink()
    assert main(["dataset", "--out", str(generated), "--workers", "1", *SMALL]) == 0
    summary = json.loads((generated / "dataset.json").read_text())
    assert summary["run"]["runs"][-1]["images_generated"] == 2  # scene 1's two views, made again identically
    assert lost.read_text() == expected
    assert summary["run"]["images_generated"] == sum(r["images_generated"] for r in summary["run"]["runs"])
    assert first.stat().st_mtime_ns == before
    assert main(["dataset", "--out", str(generated), "--workers", "1", *SMALL]) == 0  # nothing left to do
    again = json.loads((generated / "dataset.json").read_text())["run"]
    assert again["runs"] == summary["run"]["runs"] and again["images_per_minute"] == summary["run"]["images_per_minute"]
    assert Path(f"{dataset.image_stem(generated, 3)}d.tiff").exists()


def test_a_generator_killed_mid_run_resumes_without_losing_or_duplicating_scenes(generated, tmp_path):
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "sim_harness", "dataset", "--out", str(out), "--workers", "1", *SMALL]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not dataset.scene_path(out, 0).exists() and process.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)  # somewhere in scene 0's views or scene 1's trials
    process.wait()
    assert main(["dataset", "--out", str(out), "--workers", "1", *SMALL]) == 0
    images = sorted(p.relative_to(out).as_posix() for p in out.rglob("pcd*meta.json"))
    assert images == sorted(p.relative_to(generated).as_posix() for p in generated.rglob("pcd*meta.json"))
    assert sorted(p.name for p in (out / "scenes").iterdir()) == ["scene00000.json", "scene00001.json"]
    for i in range(4):
        for suffix in ("cpos.txt", "cneg.txt", "r.png", "mask.png"):
            a = Path(f"{dataset.image_stem(generated, i)}{suffix}").read_bytes()
            assert a == Path(f"{dataset.image_stem(out, i)}{suffix}").read_bytes(), (i, suffix)
