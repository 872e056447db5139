"""Training loop: MSE on the four maps (lambda = 1 each, paper Eq. 6; `width_weight` for the width), Adam, seeded and
resumable.

Q's MSE is weighted per pixel (`labels.py`: untested pixels near objects weigh `unlabelled_weight`); the
cos 2phi, sin 2phi and width errors are taken on positive pixels only, so only tested grasps teach angle and width.

Writes into the run folder: `split.json` (the images used), `last.pt` (every epoch and every
`checkpoint_every` steps, so long CPU epochs can be resumed mid-way), `best.pt` (best validation
top-1 accuracy, ties broken by validation loss), `metrics.json` (one record per validation: every epoch, or every
`val_every` steps when that is set, and at the stop)
and `curves.png`. Batch order is a seeded permutation per epoch and augmentation is seeded per
(epoch, image), so a resumed run sees the batches the uninterrupted run would have seen.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from model_export.augment import METRIC, AugmentConfig
from model_export.checkpoint import load_checkpoint, save_checkpoint
from model_export.datasets import load_dataset
from model_export.datasets.sample import GraspSample
from model_export.datasets.splits import Split, extend_split, make_split, training_only
from model_export.datasets.torch_dataset import GraspDataset
from model_export.evaluate import score_maps
from model_export.example import make_example, target_maps
from model_export.network import build_network, count_parameters
from model_export.plots import plot_curves
from service.manifest import CHANNELS, MODES, OUTPUT_NAMES
from service.postprocess import PostprocessConfig
from service.preprocess import PreprocessConfig


@dataclass(frozen=True)
class TrainConfig:
    data: str
    mode: str
    out: str
    epochs: int = 10
    batch_size: int = 4
    lr: float = 1e-3
    arch: str = "ugnet_v2"
    seed: int = 0
    split: str | None = None
    split_within_data: bool = False  # use the split's images that `data` holds (Split.within), not all of them
    extend_split: str | None = None  # an object-wise split of an earlier, smaller generation of the data
    extra_data: tuple[str, ...] = ()  # more datasets for training only (splits.training_only: no held-out object)
    split_kind: str = "image"
    layout: str = "auto"
    resume: bool = False
    max_steps: int | None = None
    val_every: int = 0
    checkpoint_every: int = 250
    threads: int = 2
    workers: int = 0
    augment: bool = True
    mirror: bool = False  # augmentation also reflects half the frames (model_export.augment)
    input_size: int = 304
    preprocess: str = "metric"  # "metric" (scale-true view, width in metres) or "paper"
    crop_fraction: float = 1.0  # paper view only
    field_of_view_m: float = 0.25  # metric view only
    width_max_m: float = 0.10  # metric view only: the width map is the chord over this
    unlabelled_weight: float = 0.1
    q_target: str = "any"  # labels.grasp_maps: Q where several tested grasps cover a pixel
    train_crop: int = 0  # train on windows of this side (multiple of 16) of the prepared input; 0: whole input
    width_weight: float = 1.0  # lambda of the width map (the others: 1)
    bf16: bool = False
    init_from: str | None = None
    lr_schedule: str = "constant"  # or "cosine": decays to COSINE_FLOOR x lr over the run's steps


COSINE_FLOOR = 0.02


def learning_rate(cfg: TrainConfig, step: int, total_steps: int) -> float:
    """The rate for optimiser step `step` (0-based); a function of the step alone, so resumed runs match."""
    if cfg.lr_schedule == "constant":
        return cfg.lr
    progress = min(step / max(total_steps, 1), 1.0)
    return cfg.lr * (COSINE_FLOOR + (1 - COSINE_FLOOR) * 0.5 * (1 + math.cos(math.pi * progress)))


def map_losses(outputs: tuple[torch.Tensor, ...], targets: torch.Tensor) -> torch.Tensor:
    """Per-map errors in the order q, cos2, sin2, width; the training loss is their plain sum.

    `targets` is [N, 5, S, S]: the four maps, then the Q weight. Q: weighted MSE over all pixels; the others: MSE
    over positive pixels (Q target 1), 0 for a batch without any.
    """
    q, weight = targets[:, 0:1], targets[:, 4:5]
    positive = (q > 0.5).to(q.dtype)
    count = positive.sum().clamp(min=1.0)
    losses = [(weight * (outputs[0] - q) ** 2).sum() / weight.sum().clamp(min=1e-6)]
    losses += [(positive * (o - targets[:, i:i + 1]) ** 2).sum() / count for i, o in enumerate(outputs[1:], 1)]
    return torch.stack(losses)


def validate(model: torch.nn.Module, samples: list[GraspSample], mode: str, pre: PreprocessConfig,
             post: PostprocessConfig, batch_size: int, unlabelled_weight: float = 1.0,
             q_target: str = "any") -> dict[str, Any]:
    """Loss and rectangle-metric accuracy on un-augmented images."""
    model.eval()
    losses, top1, top5 = [], 0, 0
    with torch.no_grad():
        for start in range(0, len(samples), batch_size):
            examples = [make_example(s, mode, pre, with_objects=unlabelled_weight != 1.0)
                        for s in samples[start:start + batch_size]]
            x = torch.from_numpy(np.stack([e.input for e in examples]))
            y = torch.from_numpy(np.stack([target_maps(e, post, unlabelled_weight, q_target) for e in examples]))
            outputs = model(x)
            losses.append(map_losses(outputs, y).numpy() * len(examples))
            for i, example in enumerate(examples):
                score = score_maps(tuple(o[i].numpy() for o in outputs), example, post, pre)
                top1 += score.top1
                top5 += score.top5
    model.train()
    n = len(samples)
    per_map = np.sum(losses, axis=0) / n
    return {"val_loss": float(per_map.sum()), "val_losses": dict(zip(OUTPUT_NAMES, per_map.tolist(), strict=True)),
            "val_top1": top1 / n, "val_top5": top5 / n}


def view_configs(cfg: TrainConfig) -> tuple[PreprocessConfig, PostprocessConfig]:
    """The pre/postprocessing a run trains for; recorded in its checkpoints and, on export, its manifest."""
    if cfg.preprocess == "metric":
        return (PreprocessConfig(input_size=cfg.input_size, kind="metric", field_of_view_m=cfg.field_of_view_m),
                PostprocessConfig(width_max_m=cfg.width_max_m, measure_width=True))
    return PreprocessConfig(input_size=cfg.input_size, crop_fraction=cfg.crop_fraction), PostprocessConfig()


def dataset_info(data: Path) -> dict[str, Any]:
    """The flat parts of the generator's `dataset.json` (version, seed, arguments...), when the data has one.

    Only scalars and one level of scalar-valued dicts are kept, so the manifest stays small.
    """
    meta = data / "dataset.json"
    if not meta.exists():
        return {}
    content = json.loads(meta.read_text())
    if not isinstance(content, dict):
        return {}
    return {k: v for k, v in content.items() if _is_flat(v) or (isinstance(v, dict) and all(map(_is_flat, v.values())))}


def extra_counts(extra_info: list[dict[str, Any]]) -> list[tuple[str, int, int]]:
    """What must match when a run with extra data resumes: each folder and how many of its images train."""
    return [(e["data"], e["images"], e["training"]) for e in extra_info]


def _is_flat(value: Any) -> bool:
    scalar = (str, int, float, bool, type(None))
    return isinstance(value, scalar) or (isinstance(value, list) and all(isinstance(v, scalar) for v in value))


def transfer_weights(model: torch.nn.Module, source: dict[str, torch.Tensor], source_mode: str, mode: str) -> None:
    """Start from a network trained on another mode: same weights, first convolution mapped channel by channel.

    A grey channel is R, G and B at once, so its weights are the sum of the colour weights; depth keeps its own.
    Fine-tuning from the RGB-D network reaches a given accuracy in a fraction of the steps of a cold start.
    """
    src_channels, dst_channels = CHANNELS[source_mode], CHANNELS[mode]
    target = model.state_dict()
    for key, weight in source.items():
        if key in target and weight.shape != target[key].shape:
            if weight.dim() != 4 or weight.shape[1] != len(src_channels):
                raise ValueError(f"cannot map {key} {tuple(weight.shape)} onto {tuple(target[key].shape)}")
            columns = []
            for name in dst_channels:
                picks = ["r", "g", "b"] if name == "grey" and "grey" not in src_channels else [name]
                columns.append(sum(weight[:, src_channels.index(c)] for c in picks))
            source = {**source, key: torch.stack(columns, dim=1)}
    model.load_state_dict(source)


def is_better(record: dict[str, Any], best: dict[str, Any] | None) -> bool:
    if best is None:
        return True
    return (record["val_top1"], -record["val_loss"]) > (best["val_top1"], -best["val_loss"])


def train(cfg: TrainConfig) -> dict[str, Any]:
    """Run (or resume) training; returns the best validation record."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    last_path = out / "last.pt"
    state = load_checkpoint(last_path) if cfg.resume and last_path.exists() else None
    if state is not None and (state["mode"], state["arch"]) != (cfg.mode, cfg.arch):
        raise ValueError(f"{last_path} was trained as {state['arch']}/{state['mode']}, not {cfg.arch}/{cfg.mode}")

    samples = load_dataset(cfg.data, cfg.layout)
    if state is not None:
        split = Split(**state["split"])
    elif cfg.split:
        split = Split.load(cfg.split)
        split = split.within(samples) if cfg.split_within_data else split
    elif cfg.extend_split:
        split = extend_split(Split.load(cfg.extend_split), samples, cfg.seed)
    else:
        split = make_split(samples, cfg.split_kind, cfg.seed)
    split.save(out / "split.json")
    train_samples, val_samples = split.select(samples, "train"), split.select(samples, "val")
    extra_info = []
    for folder in cfg.extra_data:  # ids keep the folder, so images of two datasets never share one
        extra = [replace(s, image_id=f"{Path(folder).as_posix()}/{s.image_id}")
                 for s in load_dataset(folder, cfg.layout)]
        kept, left_out = training_only(split, samples, extra)
        train_samples += kept
        extra_info.append({"data": str(folder), "dataset": dataset_info(Path(folder)), "images": len(extra),
                           "training": len(kept), "left_out_held_out_objects": len(left_out)})
    if state is not None and extra_counts(extra_info) != extra_counts(state["training"].get("extra_data", [])):
        raise ValueError(f"the extra data changed since {last_path} was saved: a resumed run must train on the same "
                         f"images ({extra_counts(state['training'].get('extra_data', []))} then, "
                         f"{extra_counts(extra_info)} now)")
    if not train_samples or not val_samples:
        raise ValueError(f"split leaves {len(train_samples)} training and {len(val_samples)} validation images")

    pre, post = view_configs(cfg)
    torch.manual_seed(cfg.seed)
    model = build_network(cfg.arch, MODES[cfg.mode])
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    progress = {"epoch": 0, "step_in_epoch": 0, "global_step": 0}
    history: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    if state is not None:
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        progress, history, best = state["progress"], state["history"], state["best"]
    elif cfg.init_from:
        source = load_checkpoint(cfg.init_from)
        if source["arch"] != cfg.arch:
            raise ValueError(f"{cfg.init_from} is a {source['arch']} network, not {cfg.arch}")
        transfer_weights(model, source["model"], source["mode"], cfg.mode)

    augment = replace(METRIC if pre.kind == "metric" else AugmentConfig(), mirror=cfg.mirror) if cfg.augment else None
    training_info = {
        "data": str(cfg.data), "dataset": dataset_info(Path(cfg.data)), "images": len(samples),
        "split": {**split.summary(), "file": str(out / "split.json")},
        **({"extra_data": extra_info} if extra_info else {}),
        "augment": augment.to_dict() if augment else None,
        "loss": f"sum of per-map MSE, lambda = 1 (width {cfg.width_weight}); Q weighted (untested pixels near "
                f"objects {cfg.unlabelled_weight}), angle and width on positive pixels; Q target: {cfg.q_target}",
        "preprocess": pre.kind, "optimiser": f"Adam lr={cfg.lr} ({cfg.lr_schedule})",
        "batch_size": cfg.batch_size, "train_crop": cfg.train_crop or None,
        "precision": "bf16 autocast" if cfg.bf16 else "fp32", "init_from": cfg.init_from,
    }

    def checkpoint(path: Path) -> None:
        save_checkpoint(path, {
            "arch": cfg.arch, "mode": cfg.mode, "parameters": count_parameters(model),
            "preprocess": pre.to_dict(), "postprocess": post.to_dict(),
            "model": model.state_dict(), "optimiser": optimiser.state_dict(),
            "progress": dict(progress), "history": history, "best": best,
            "split": {"kind": split.kind, "seed": split.seed, "train": split.train, "val": split.val,
                      "test": split.test},
            "training": {**training_info, "epochs": progress["epoch"], "steps": progress["global_step"]},
            "config": asdict(cfg),
        })

    def record(epoch_losses: list[np.ndarray], started: float, n_batches: int) -> None:
        """Validate, append to the history, keep best.pt, rewrite metrics.json and the plot."""
        nonlocal best
        mean = np.mean(epoch_losses, axis=0) if epoch_losses else np.full(len(OUTPUT_NAMES), np.nan)
        entry = {"epoch": round(progress["epoch"] + progress["step_in_epoch"] / n_batches, 4),
                 "complete": progress["step_in_epoch"] in (0, n_batches), "global_step": progress["global_step"],
                 "train_loss": float(mean.sum()),
                 "train_losses": dict(zip(OUTPUT_NAMES, mean.tolist(), strict=True)),
                 **validate(model, val_samples, cfg.mode, pre, post, cfg.batch_size, cfg.unlabelled_weight,
                          cfg.q_target),
                 "seconds": round(time.time() - started, 1)}
        history.append(entry)
        if is_better(entry, best):
            best = entry
            checkpoint(out / "best.pt")
        (out / "metrics.json").write_text(json.dumps({"config": asdict(cfg), "best": best, "history": history},
                                                     indent=1) + "\n")
        plot_curves(history, out / "curves.png")

    model = model.to(memory_format=torch.channels_last)  # oneDNN's fast layout on CPU: ~1.5x per step with bf16
    dataset = GraspDataset(train_samples, cfg.mode, pre, post, augment, cfg.seed, cfg.unlabelled_weight,
                           cfg.train_crop, cfg.q_target)
    model.train()
    loss_weights = torch.tensor([1.0, 1.0, 1.0, cfg.width_weight])
    total_steps = cfg.max_steps or cfg.epochs * math.ceil(len(dataset) / cfg.batch_size)
    stopped = cfg.max_steps is not None and progress["global_step"] >= cfg.max_steps  # a finished run stays finished
    while progress["epoch"] < cfg.epochs and not stopped:
        epoch = progress["epoch"]
        dataset.set_epoch(epoch)
        order = np.random.default_rng([cfg.seed, epoch]).permutation(len(dataset))
        batches = [order[i:i + cfg.batch_size].tolist() for i in range(0, len(order), cfg.batch_size)]
        remaining = batches[progress["step_in_epoch"]:]
        loader = DataLoader(dataset, batch_sampler=remaining, num_workers=cfg.workers)
        started, epoch_losses = time.time(), []
        bar = tqdm(loader, total=len(batches), initial=progress["step_in_epoch"],
                   desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch")
        for x, y in bar:
            x = x.contiguous(memory_format=torch.channels_last)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
                outputs = model(x)
            losses = map_losses(tuple(o.float() for o in outputs), y)
            optimiser.zero_grad(set_to_none=True)
            for group in optimiser.param_groups:
                group["lr"] = learning_rate(cfg, progress["global_step"], total_steps)
            (losses * loss_weights).sum().backward()
            optimiser.step()
            losses = losses.detach()
            epoch_losses.append(losses.numpy())
            progress["step_in_epoch"] += 1
            progress["global_step"] += 1
            bar.set_postfix(loss=f"{float(losses.sum()):.4f}", q=f"{float(losses[0]):.4f}")
            if cfg.val_every and progress["global_step"] % cfg.val_every == 0:
                record(epoch_losses, started, len(batches))
            if progress["global_step"] % cfg.checkpoint_every == 0:
                checkpoint(last_path)
            if cfg.max_steps is not None and progress["global_step"] >= cfg.max_steps:
                stopped = progress["step_in_epoch"] < len(batches)
                break
        bar.close()
        if not stopped:
            progress.update(epoch=epoch + 1, step_in_epoch=0)
        finished = cfg.max_steps is not None and progress["global_step"] >= cfg.max_steps
        due = not cfg.val_every or finished or progress["epoch"] >= cfg.epochs  # with --val-every: by steps only
        if due and (not history or history[-1]["global_step"] != progress["global_step"]):  # not validated yet
            record(epoch_losses, started, len(batches))
        checkpoint(last_path)
        if cfg.max_steps is not None and progress["global_step"] >= cfg.max_steps:
            break
    return best or {}
