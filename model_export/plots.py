"""Training curves as a PNG: loss (train and validation) and validation accuracy against epochs."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen before pyplot loads)


def plot_curves(history: list[dict[str, Any]], path: str | Path) -> None:
    epochs = [h["epoch"] for h in history]
    fig, (loss_ax, acc_ax) = plt.subplots(1, 2, figsize=(10, 4))
    loss_ax.plot(epochs, [h["train_loss"] for h in history], "o-", label="train")
    loss_ax.plot(epochs, [h["val_loss"] for h in history], "s-", label="validation")
    loss_ax.set(xlabel="epoch", ylabel="loss (sum of map MSEs)", yscale="log", title="Loss")
    loss_ax.legend()
    acc_ax.plot(epochs, [h["val_top1"] for h in history], "o-", label="top-1")
    acc_ax.plot(epochs, [h["val_top5"] for h in history], "s-", label="top-5")
    acc_ax.set(xlabel="epoch", ylabel="rectangle-metric accuracy", ylim=(0, 1), title="Validation accuracy")
    acc_ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
