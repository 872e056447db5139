"""`calibrate`: a monotone, never-certain map from Q to the observed success, written where the service reads it."""
import argparse
import json

import numpy as np
import pytest

from service.manifest import Manifest
from service.postprocess import calibrated_quality
from sim_harness import calibrate
from sim_harness.__main__ import main
from tests.tiny_models import build_model

SMALL = ["--images", "4", "--views", "2", "--seed", "7", "--antipodal", "10", "--random", "3", "--retests", "1",
         "--samples", "1"]


def test_isotonic_pools_violators_and_keeps_order():
    x = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    y = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 1.0])
    blocks = calibrate.isotonic(x, y)
    means = [b[1] for b in blocks]
    assert means == sorted(means)
    assert blocks[0] == pytest.approx((0.1, 0.0, 1))
    assert blocks[1] == pytest.approx((0.3, 1 / 3, 3))  # 1, 0, 0 pooled
    assert sum(b[2] for b in blocks) == len(x)


def test_fitted_knots_increase_and_never_claim_certainty():
    rng = np.random.default_rng(0)
    q = rng.random(400)
    held = rng.random(400) < 0.5 + 0.45 * q  # success more likely with Q
    knots = calibrate.fit_knots(q, held)
    raw, p = zip(*knots, strict=True)
    assert list(raw) == sorted(raw) and list(p) == sorted(p)
    assert 0 < p[0] and p[-1] < 1
    assert p[0] < 0.65 and p[-1] > 0.85  # follows the trend it was given


def test_reliability_after_calibration_is_closer_to_the_diagonal():
    rng = np.random.default_rng(1)
    q = rng.random(2000) * 0.6  # the network's Q runs low ...
    held = rng.random(2000) < 0.6 + 0.6 * q  # ... while most grasps hold
    knots = calibrate.fit_knots(q, held)

    def gap(rows):
        return np.mean([abs(r["mean_quality"] - r["success_rate"]) for r in rows])

    before = calibrate.reliability(q, held.astype(float))
    after = calibrate.reliability(calibrated_quality(q, knots), held.astype(float))
    assert gap(after) < 0.05 < gap(before)


def test_knots_go_to_the_served_model_and_its_family_only_and_are_stripped_from_the_copy(tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    build_model(models, "tiny_rgbd", "rgbd")
    build_model(models, "other_rgbd", "rgbd")  # another architecture of the same mode
    build_model(models, "tiny_depth", "depth")
    variant = json.loads((models / "tiny_rgbd.json").read_text())
    variant.update(name="tiny_rgbd_int8", training={"variant": "int8", "source_model": "tiny_rgbd"})
    (models / "tiny_rgbd_int8.json").write_text(json.dumps(variant))
    assert calibrate.family(models, "tiny_rgbd_int8") == calibrate.family(models, "tiny_rgbd") == {
        "tiny_rgbd", "tiny_rgbd_int8"}
    written = calibrate.write_knots(models, {"tiny_rgbd", "tiny_rgbd_int8"}, [(0.1, 0.4), (0.5, 0.9)],
                                    {"method": "test"})
    assert written == ["tiny_rgbd", "tiny_rgbd_int8"]
    assert Manifest.load(models / "tiny_rgbd.json").postprocess.quality_knots == ((0.1, 0.4), (0.5, 0.9))
    for name in ("other_rgbd", "tiny_depth"):
        assert Manifest.load(models / f"{name}.json").postprocess.quality_knots is None
    copy = tmp_path / "copy"
    calibrate.uncalibrated_copy(models, copy)
    stripped = Manifest.load(copy / "tiny_rgbd.json")
    assert stripped.postprocess.quality_knots is None
    assert stripped.verify(copy / "tiny_rgbd.json").resolve() == (models / "tiny_rgbd.onnx").resolve()


def test_calibrate_fits_on_executed_grasps_and_the_service_reports_calibrated_quality(tmp_path, capsys):
    data = tmp_path / "data"
    assert main(["dataset", "--out", str(data), "--workers", "1", *SMALL]) == 0
    ids = sorted(p.parent.name + "/" + p.name[: -len("meta.json")] for p in data.glob("*/pcd*meta.json"))
    split = tmp_path / "split.json"
    split.write_text(json.dumps({"kind": "object", "seed": 0, "train": [], "val": ids[:2], "test": ids[2:]}))
    models = tmp_path / "models"
    models.mkdir()
    build_model(models, "tiny_rgbd", "rgbd", width_px=45.0)
    out = tmp_path / "out"
    parser = argparse.ArgumentParser()
    calibrate.add_arguments(parser)
    args = parser.parse_args(["--models", str(models), "--mode", "rgbd", "--data", str(data), "--split", str(split),
                              "--out", str(out)])
    assert calibrate.run(args) == 0
    report = json.loads((out / "calibration.json").read_text())
    assert report["images"] >= 1 and report["images"] + report["images_without_a_valid_grasp"] == 4
    assert report["written_to"] == ["tiny_rgbd"]
    assert (out / "calibration.png").stat().st_size > 0
    knots = Manifest.load(models / "tiny_rgbd.json").postprocess.quality_knots
    assert knots == tuple(tuple(k) for k in report["knots"])
    quality = np.array([r["quality"] for r in report["per_image"]])
    held = np.array([r["top1"] for r in report["per_image"]], float)
    robust_after = float((held * (calibrated_quality(quality, knots) > 0.5)).mean())
    assert report["robust_rate_after"] == pytest.approx(robust_after, abs=1e-4)
    assert all(0 < p < 1 for _, p in knots)
    # A second fit starts again from the network's own Q (the calibrated manifest is not served to it).
    assert calibrate.run(args) == 0
    assert json.loads((out / "calibration.json").read_text())["knots"] == report["knots"]
