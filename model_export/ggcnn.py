"""GG-CNN2 baseline (Morrison, Corke and Leitner, "Closing the loop for robotic grasping", 2018 / IJRR 2019).

The small, fast fully convolutional grasp network that UG-Net V2 is compared against, rebuilt from
the paper's layer table so that it trains on the same data and serves through the same pipeline.
It keeps the paper's layers and only changes what the pipeline requires: any number of input
channels and the four 1-channel maps (q, cos2, sin2, width) returned as a tuple in that order.

    encoder   11x11 conv 16, 5x5 conv 16, 2x2 max-pool, 5x5 conv 16, 5x5 conv 16, 2x2 max-pool
    context   5x5 conv 32 dilation 2, 5x5 conv 32 dilation 4 (wide receptive field at 1/4 resolution)
    decoder   bilinear x2 up-sampling + 3x3 conv 16, twice, back to the input resolution
    heads     four 1x1 convs (linear)

ReLU after every convolution except the heads; no BatchNorm, as in the paper. Every convolution
is "same"-padded, so any input side divisible by 4 (304 here, 300 in the paper) comes back at full
resolution. Its bilinear up-sampling (GG-CNN1 used transposed convolutions) also keeps
onnxruntime's CPU provider on its fast kernels. The paper reports 66 k parameters; this module has
66,676 for depth input (1 channel).
"""
from __future__ import annotations

import torch
from torch import nn

from service.manifest import OUTPUT_NAMES


def conv_relu(in_channels: int, out_channels: int, kernel_size: int, dilation: int = 1) -> list[nn.Module]:
    """A "same"-padded convolution and its ReLU."""
    padding = dilation * (kernel_size - 1) // 2
    return [nn.Conv2d(in_channels, out_channels, kernel_size, padding=padding, dilation=dilation),
            nn.ReLU(inplace=True)]


class GGCNN2(nn.Module):
    """GG-CNN2; forward returns (q, cos2, sin2, width), each [N, 1, H, W] with H, W divisible by 4."""

    def __init__(self, in_channels: int, filters: tuple[int, int, int, int] = (16, 16, 32, 16)) -> None:
        super().__init__()
        self.in_channels = in_channels
        first, second, context, decoder = filters
        self.features = nn.Sequential(
            *conv_relu(in_channels, first, 11),
            *conv_relu(first, first, 5),
            nn.MaxPool2d(2),
            *conv_relu(first, second, 5),
            *conv_relu(second, second, 5),
            nn.MaxPool2d(2),
            *conv_relu(second, context, 5, dilation=2),
            *conv_relu(context, context, 5, dilation=4),
            nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
            *conv_relu(context, decoder, 3),
            nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
            *conv_relu(decoder, decoder, 3),
        )
        self.heads = nn.ModuleList(nn.Conv2d(decoder, 1, kernel_size=1) for _ in OUTPUT_NAMES)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.features(x)
        q, cos2, sin2, width = (head(x) for head in self.heads)
        return q, cos2, sin2, width
