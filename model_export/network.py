"""Grasp networks: UG-Net V2 and the registry that `--arch` picks from.

UG-Net V2 (Song et al., "2.5D Image based Robotic Grasping") is a U-Net encoder-decoder FCN with
ReLU everywhere except the linear output layer and four 1-channel heads at the input resolution:
Q (grasp quality), cos 2phi, sin 2phi and width / 150.

The paper gives the parameter count (2,327,876 for RGB-D) but not the channel plan. This plan
lands within 0.2 % of it:

    encoder  double-conv (3x3 conv + BatchNorm + ReLU, twice) at widths 16, 32, 64, 128, 312,
             2x2 max-pool between levels (304 -> 152 -> 76 -> 38 -> 19)
    decoder  2x2 stride-2 ConvTranspose up-sampling, concatenation with the encoder skip,
             double-conv back down to 128, 64, 32, 16
    heads    four 1x1 convs (linear), one per output map

    in_channels 4 (rgbd): 2,324,036 parameters (0.9984 of the paper's); 1 (depth): 2,323,604.

Up-sampling uses 2x2 stride-2 transposed convs on purpose: onnxruntime's CPU provider runs them
fast, while large or stride-1 transposed kernels dominate its run time. The input side must be
divisible by 16 (four pooling levels); 304 is.
"""
from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from model_export.ggcnn import GGCNN2
from model_export.grconvnet import GRConvNet

OUTPUT_NAMES = ("q", "cos2", "sin2", "width")
UGNET_ENCODER_WIDTHS = (16, 32, 64, 128, 312)


class DoubleConv(nn.Sequential):
    """Two 3x3 conv + BatchNorm + ReLU layers, the U-Net building block."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, 3, padding=1),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(out_channels, out_channels, 3, padding=1),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )


class UGNetV2(nn.Module):
    """U-Net with four linear 1x1 heads; forward returns (q, cos2, sin2, width), each [N, 1, H, W]."""

    def __init__(self, in_channels: int, widths: tuple[int, ...] = UGNET_ENCODER_WIDTHS) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.encoders = nn.ModuleList()
        previous = in_channels
        for width in widths:
            self.encoders.append(DoubleConv(previous, width))
            previous = width
        self.pool = nn.MaxPool2d(2)
        self.upsamplers = nn.ModuleList()
        self.decoders = nn.ModuleList()
        for width in reversed(widths[:-1]):
            self.upsamplers.append(nn.ConvTranspose2d(previous, width, kernel_size=2, stride=2))
            self.decoders.append(DoubleConv(2 * width, width))
            previous = width
        self.heads = nn.ModuleList(nn.Conv2d(previous, 1, kernel_size=1) for _ in OUTPUT_NAMES)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        skips = []
        for level, encoder in enumerate(self.encoders):
            if level > 0:
                x = self.pool(x)
            x = encoder(x)
            skips.append(x)
        skips.pop()
        for upsample, decoder in zip(self.upsamplers, self.decoders, strict=True):
            x = decoder(torch.cat([upsample(x), skips.pop()], dim=1))
        q, cos2, sin2, width = (head(x) for head in self.heads)
        return q, cos2, sin2, width


ARCHITECTURES: dict[str, Callable[[int], nn.Module]] = {
    "ugnet_v2": UGNetV2,
    "ggcnn2": GGCNN2,
    "grconvnet": GRConvNet,
}


def build_network(arch: str, in_channels: int) -> nn.Module:
    """Instantiate a registered architecture; new baselines (GG-CNN, GR-ConvNet) register here."""
    if arch not in ARCHITECTURES:
        raise ValueError(f"unknown architecture {arch!r}; known: {', '.join(sorted(ARCHITECTURES))}")
    return ARCHITECTURES[arch](in_channels)


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters, the figure the paper quotes."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
