"""Training checkpoints: weights plus everything needed to resume, evaluate or export them.

A checkpoint carries its own mode, architecture and pre/postprocessing constants, so evaluation and
export never have to be told again (and cannot be told something different) how it was trained.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from model_export.network import build_network
from service.manifest import MODES
from service.postprocess import PostprocessConfig
from service.preprocess import PreprocessConfig


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write atomically: an interrupted save must not destroy the checkpoint a resume relies on."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Tensors and plain containers only (weights_only), so loading never runs pickled code."""
    return torch.load(Path(path), map_location="cpu", weights_only=True)


WEIGHT_KEYS = ("arch", "mode", "parameters", "preprocess", "postprocess", "model", "training")


def save_weights(state: dict[str, Any], path: str | Path) -> None:
    """A checkpoint without its optimiser, history or split: what users fine-tune from (`--init-from`), shipped
    beside the ONNX file. Loads like any checkpoint for evaluation, export and `--init-from`."""
    save_checkpoint(path, {k: state[k] for k in WEIGHT_KEYS if k in state})


def model_from_checkpoint(state: dict[str, Any]) -> nn.Module:
    model = build_network(state["arch"], MODES[state["mode"]])
    model.load_state_dict(state["model"])
    model.eval()
    return model


def configs_from_checkpoint(state: dict[str, Any]) -> tuple[PreprocessConfig, PostprocessConfig]:
    return PreprocessConfig.from_dict(state["preprocess"]), PostprocessConfig.from_dict(state["postprocess"])
