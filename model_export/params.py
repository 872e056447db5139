"""Model size figures: parameters and multiply-accumulates per frame, counted on the real module.

MACs are counted with forward hooks on the convolution layers only (BatchNorm, ReLU and pooling
are a rounding error next to them), so the figure follows the network definition automatically.
"""
from __future__ import annotations

import torch
from torch import nn

from model_export.network import build_network, count_parameters


def count_macs(model: nn.Module, in_channels: int, input_size: int) -> int:
    """Multiply-accumulates of one forward pass on a single [in_channels, input_size, input_size] frame."""
    total = 0

    def conv_hook(module: nn.Conv2d, inputs: tuple[torch.Tensor], output: torch.Tensor) -> None:
        nonlocal total
        kh, kw = module.kernel_size
        total += output.numel() * (module.in_channels // module.groups) * kh * kw

    def transposed_hook(module: nn.ConvTranspose2d, inputs: tuple[torch.Tensor], output: torch.Tensor) -> None:
        nonlocal total
        kh, kw = module.kernel_size
        total += inputs[0].numel() * (module.out_channels // module.groups) * kh * kw

    handles = []
    for layer in model.modules():
        if isinstance(layer, nn.Conv2d):
            handles.append(layer.register_forward_hook(conv_hook))
        elif isinstance(layer, nn.ConvTranspose2d):
            handles.append(layer.register_forward_hook(transposed_hook))
    was_training = model.training
    model.eval()
    with torch.no_grad():
        model(torch.zeros(1, in_channels, input_size, input_size))
    model.train(was_training)
    for handle in handles:
        handle.remove()
    return total


def describe(arch: str, in_channels: int, input_size: int) -> dict[str, int]:
    """Parameter and MAC counts of a freshly built network."""
    model = build_network(arch, in_channels)
    return {"parameters": count_parameters(model), "macs": count_macs(model, in_channels, input_size)}
