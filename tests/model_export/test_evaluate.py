import json
import subprocess
import sys

import numpy as np
import pytest

from model_export.datasets import load_dataset
from model_export.evaluate import evaluate
from model_export.example import make_example, target_maps
from service.postprocess import PostprocessConfig
from service.preprocess import PreprocessConfig

PRE = PreprocessConfig(input_size=64)
POST = PostprocessConfig()


@pytest.fixture
def samples(tmp_path, writers):
    writers.write_cornell(tmp_path, 4)
    return load_dataset(tmp_path)


def oracle(samples, transform=None):
    """A predictor that returns each image's own target maps (optionally spoiled)."""
    maps = iter([target_maps(make_example(s, "rgbd", PRE), POST) for s in samples])

    def predict(x):
        batch = np.stack([next(maps) for _ in range(len(x))])
        if transform is not None:
            batch = transform(batch)
        return tuple(batch[:, i:i + 1] for i in range(4))

    return predict


def test_perfect_maps_score_full_marks(samples):
    report = evaluate(oracle(samples), samples, "rgbd", PRE, POST, batch_size=3, progress=False)
    assert report["images"] == 4 and report["top1_accuracy"] == 1.0 and report["top5_accuracy"] == 1.0


def test_a_grasp_turned_by_ninety_degrees_scores_zero(samples):
    def turn(batch):
        batch[:, 1:3] *= -1  # cos, sin of 2 (phi + 90 deg)
        return batch

    report = evaluate(oracle(samples, turn), samples, "rgbd", PRE, POST, progress=False)
    assert report["top1_accuracy"] == 0.0 and report["top5_accuracy"] == 0.0


def test_a_grasp_in_the_wrong_place_scores_zero(samples):
    def shift(batch):
        return np.roll(batch, 30, axis=-1)

    assert evaluate(oracle(samples, shift), samples, "rgbd", PRE, POST, progress=False)["top1_accuracy"] == 0.0


def test_evaluate_command_writes_a_json_report(trained_run, tmp_path):
    data, run = trained_run
    out = tmp_path / "report.json"
    result = subprocess.run([sys.executable, "-m", "model_export", "evaluate", "--checkpoint", str(run / "best.pt"),
                             "--data", str(data), "--split", str(run / "split.json"), "--subset", "test",
                             "--out", str(out)], check=True, capture_output=True, text=True)
    report = json.loads(out.read_text())
    assert report["subset"] == "test" and report["images"] == 2 and len(report["per_image"]) == 2
    assert 0.0 <= report["top1_accuracy"] <= report["top5_accuracy"] <= 1.0
    assert "top-1" in result.stdout
