import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from model_export.checkpoint import load_checkpoint
from model_export.datasets import load_dataset
from model_export.datasets.torch_dataset import GraspDataset
from model_export.network import build_network
from model_export.train import COSINE_FLOOR, TrainConfig, learning_rate, map_losses, train
from service.postprocess import PostprocessConfig
from service.preprocess import PreprocessConfig


def test_overfitting_one_fixed_batch_cuts_the_q_loss_five_fold(tmp_path, writers):
    writers.write_cornell(tmp_path, 2, meta=True)
    dataset = GraspDataset(load_dataset(tmp_path), "rgbd", PreprocessConfig(input_size=64), PostprocessConfig())
    x, y = (torch.stack(t) for t in zip(dataset[0], dataset[1], strict=True))
    torch.manual_seed(0)
    model = build_network("ugnet_v2", 4)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    q_losses = []
    for _ in range(200):
        losses = map_losses(model(x), y)
        optimiser.zero_grad()
        losses.sum().backward()
        optimiser.step()
        q_losses.append(float(losses[0].detach()))
        if q_losses[0] / q_losses[-1] >= 5:
            break
    assert q_losses[0] / min(q_losses) >= 5, q_losses[::20]


def test_one_epoch_writes_checkpoints_metrics_and_curves_then_resumes(trained_run, tmp_path):
    data, run = trained_run
    run = Path(shutil.copytree(run, tmp_path / "run"))
    for name in ("last.pt", "best.pt", "metrics.json", "curves.png", "split.json"):
        assert (run / name).exists(), name
    metrics = json.loads((run / "metrics.json").read_text())
    assert [h["epoch"] for h in metrics["history"]] == [1]
    assert {"train_loss", "val_loss", "val_top1", "val_top5"} <= set(metrics["history"][0])
    cfg = TrainConfig(**{**metrics["config"], "epochs": 2, "resume": True, "out": str(run)})
    train(cfg)
    history = json.loads((run / "metrics.json").read_text())["history"]
    assert [h["epoch"] for h in history] == [1, 2]
    assert load_checkpoint(run / "last.pt")["progress"] == {"epoch": 2, "step_in_epoch": 0, "global_step": 8}


@pytest.mark.parametrize("schedule", ["constant", "cosine"])
def test_a_run_resumed_mid_epoch_matches_the_uninterrupted_run(tmp_path, writers, schedule):
    data = tmp_path / "data"
    writers.write_cornell(data, 8, meta=True)
    common = dict(data=str(data), mode="depth", epochs=1, batch_size=2, input_size=32, seed=4, lr_schedule=schedule)
    train(TrainConfig(out=str(tmp_path / "straight"), **common))
    train(TrainConfig(out=str(tmp_path / "split"), max_steps=1, **common))
    assert load_checkpoint(tmp_path / "split" / "last.pt")["progress"]["step_in_epoch"] == 1
    train(TrainConfig(out=str(tmp_path / "split"), resume=True, **common))
    straight = load_checkpoint(tmp_path / "straight" / "last.pt")["model"]
    resumed = load_checkpoint(tmp_path / "split" / "last.pt")["model"]
    assert all(torch.equal(straight[k], resumed[k]) for k in straight)


def test_cosine_schedule_decays_from_the_rate_to_its_floor():
    cfg = TrainConfig(data="", mode="depth", out="", lr=1e-3, lr_schedule="cosine")
    rates = [learning_rate(cfg, step, 100) for step in range(101)]
    assert rates[0] == pytest.approx(1e-3) and rates[-1] == pytest.approx(COSINE_FLOOR * 1e-3)
    assert rates[50] == pytest.approx((1 + COSINE_FLOOR) / 2 * 1e-3)
    assert all(a >= b for a, b in zip(rates[:-1], rates[1:], strict=True))
    assert learning_rate(TrainConfig(data="", mode="depth", out="", lr=1e-3), 90, 100) == 1e-3


def test_resume_refuses_a_different_mode(trained_run):
    data, run = trained_run
    with pytest.raises(ValueError, match="rgbd"):
        train(TrainConfig(data=str(data), mode="depth", out=str(run), resume=True, input_size=64))


def test_training_targets_follow_the_augmented_image(tmp_path, writers):
    writers.write_cornell(tmp_path, 1, meta=True)
    samples = load_dataset(tmp_path)
    from model_export.augment import AugmentConfig

    dataset = GraspDataset(samples, "depth", PreprocessConfig(input_size=64), PostprocessConfig(), AugmentConfig(),
                           seed=1)
    first = dataset[0]
    assert all(torch.equal(a, b) for a, b in zip(first, dataset[0], strict=True))  # seeded per (epoch, index)
    dataset.set_epoch(1)
    assert not torch.equal(first[1], dataset[0][1])
    assert np.isclose(float(first[1][0].max()), 1.0)


def test_rerunning_a_run_that_reached_max_steps_changes_nothing(tmp_path, writers):
    data = tmp_path / "data"
    writers.write_cornell(data, 8, meta=True)
    cfg = TrainConfig(data=str(data), mode="depth", out=str(tmp_path / "run"), epochs=3, batch_size=2,
                      input_size=32, seed=4, max_steps=2)
    train(cfg)
    before = load_checkpoint(tmp_path / "run" / "last.pt")
    train(TrainConfig(**{**cfg.__dict__, "resume": True}))
    after = load_checkpoint(tmp_path / "run" / "last.pt")
    assert after["progress"] == before["progress"] == {"epoch": 0, "step_in_epoch": 2, "global_step": 2}
    assert all(torch.equal(before["model"][k], after["model"][k]) for k in before["model"])


@pytest.mark.parametrize(("max_steps", "complete"), [(2, False), (None, True)])
def test_a_validation_step_at_the_stop_or_epoch_end_is_recorded_once(tmp_path, writers, max_steps, complete):
    data = tmp_path / "data"
    writers.write_cornell(data, 8, meta=True)  # 6 training images at batch 2: 3 steps an epoch
    steps = max_steps or 3
    train(TrainConfig(data=str(data), mode="depth", out=str(tmp_path / "run"), epochs=1, batch_size=2,
                      input_size=32, seed=4, max_steps=max_steps, val_every=steps))
    history = json.loads((tmp_path / "run" / "metrics.json").read_text())["history"]
    assert [(h["global_step"], h["complete"]) for h in history] == [(steps, complete)]


def test_training_windows_are_cut_from_the_prepared_input_and_mostly_hold_a_positive(tmp_path, writers):
    writers.write_cornell(tmp_path, 4, meta=True)
    samples = load_dataset(tmp_path)
    full = GraspDataset(samples, "rgbd", PreprocessConfig(input_size=64), PostprocessConfig())
    windows = GraspDataset(samples, "rgbd", PreprocessConfig(input_size=64), PostprocessConfig(), train_crop=32)
    held = 0
    for i in range(len(samples)):
        x, y = windows[i]
        assert x.shape == (4, 32, 32) and y.shape == (5, 32, 32)
        fx, fy = full[i]
        matches = [torch.equal(fx[:, r:r + 32, c:c + 32], x) for r in range(33) for c in range(33)]
        assert any(matches)  # a window of the very input the whole-image dataset gives
        held += bool((y[0] > 0.5).any())
    assert held >= 3


def test_training_on_grown_data_extends_the_earlier_split(tmp_path, writers):
    from model_export.datasets.splits import Split, make_split

    data = tmp_path / "data"
    writers.write_cornell(data, 9, meta=True)
    base = make_split(load_dataset(data), "object", seed=0)
    base.save(tmp_path / "base.json")
    writers.write_cornell(data, 15, meta=True)  # the same 9 images and 6 more
    train(TrainConfig(data=str(data), mode="depth", out=str(tmp_path / "run"), batch_size=2, input_size=32,
                      max_steps=1, extend_split=str(tmp_path / "base.json")))
    split = Split.load(tmp_path / "run" / "split.json")
    assert len(split.train + split.val + split.test) == 15
    assert all(set(base.ids(s)) <= set(split.ids(s)) for s in ("train", "val", "test"))


def test_extra_data_trains_beside_the_split_and_a_resume_needs_the_same(tmp_path, writers):
    from dataclasses import replace

    data, more = tmp_path / "data", tmp_path / "more"
    writers.write_cornell(data, 9, meta=True)
    writers.write_cornell(more, 6, seed=1, meta=True)
    for meta_path in sorted(more.rglob("*meta.json"))[:4]:  # four show new objects only, two a held-out one too
        meta = json.loads(meta_path.read_text())
        meta_path.write_text(json.dumps({**meta, "object_ids": [f"new_{meta_path.name}"]}))
    cfg = TrainConfig(data=str(data), mode="depth", out=str(tmp_path / "run"), batch_size=2, input_size=32,
                      max_steps=1, split_kind="object", extra_data=(str(more),))
    train(cfg)
    info = load_checkpoint(tmp_path / "run" / "last.pt")["training"]["extra_data"][0]
    assert (info["images"], info["training"], info["left_out_held_out_objects"]) == (6, 4, 2)
    split = json.loads((tmp_path / "run" / "split.json").read_text())
    assert not any(i.startswith(str(more)) for i in split["train"] + split["val"] + split["test"])
    writers.write_cornell(more, 8, seed=1, meta=True)  # the extra folder grew: resuming would train on others
    with pytest.raises(ValueError, match="extra data changed"):
        train(replace(cfg, resume=True, max_steps=2))
