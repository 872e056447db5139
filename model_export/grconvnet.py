"""GR-ConvNet baseline (Kumra, Joshi and Sahin, "Antipodal robotic grasping using GR-ConvNet", IROS 2020).

The generative residual convolutional network that UG-Net V2 is compared against, rebuilt from the
paper's description so that it trains on the same data and serves through the same pipeline:

    down      9x9 conv 32 (stride 1), 4x4 conv 64 (stride 2), 4x4 conv 128 (stride 2)
    middle    5 residual blocks of two 3x3 convs at 128 channels, 1/4 resolution
    up        4x4 transposed conv 64 (stride 2), 4x4 transposed conv 32 (stride 2),
              9x9 transposed conv 32 (stride 1)
    heads     four 2x2 convs (linear): q, cos 2phi, sin 2phi, width

BatchNorm + ReLU after every layer but the last transposed conv (ReLU only) and the heads. The
up-sampling paddings overshoot the input by one pixel and the unpadded 2x2 heads take it back, so
an input side divisible by 4 (304 here, 224 in the paper) returns maps at full resolution. With the
paper's channel width of 32 the network has 1,900,900 parameters for RGB-D input (4 channels); the
paper reports 1.9 M.

Speed: the stride-1 9x9 transposed conv is 38 % of the 20.3 G multiply-accumulates of a 304x304
frame but over half of onnxruntime's CPU kernel time, because that provider runs large or stride-1
transposed kernels far below its convolution speed. It is kept as the paper describes it: the point
of a baseline is to be the published network.
"""
from __future__ import annotations

import torch
from torch import nn

from service.manifest import OUTPUT_NAMES


def conv_bn_relu(layer: nn.Module, channels: int) -> nn.Sequential:
    return nn.Sequential(layer, nn.BatchNorm2d(channels), nn.ReLU(inplace=True))


class ResidualBlock(nn.Module):
    """Two 3x3 conv + BatchNorm layers with an identity shortcut, ReLU between the convs."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=1),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, padding=1),
            nn.BatchNorm2d(channels),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class GRConvNet(nn.Module):
    """GR-ConvNet; forward returns (q, cos2, sin2, width), each [N, 1, H, W] with H, W divisible by 4."""

    def __init__(self, in_channels: int, channels: int = 32, residual_blocks: int = 5) -> None:
        super().__init__()
        self.in_channels = in_channels
        wide, widest = 2 * channels, 4 * channels
        self.down = nn.Sequential(
            conv_bn_relu(nn.Conv2d(in_channels, channels, 9, stride=1, padding=4), channels),
            conv_bn_relu(nn.Conv2d(channels, wide, 4, stride=2, padding=1), wide),
            conv_bn_relu(nn.Conv2d(wide, widest, 4, stride=2, padding=1), widest),
        )
        self.middle = nn.Sequential(*(ResidualBlock(widest) for _ in range(residual_blocks)))
        # Sizes for a side S: S/4 -> S/2 + 1 -> S + 1 -> S + 1; the 2x2 heads bring it back to S.
        self.up = nn.Sequential(
            conv_bn_relu(nn.ConvTranspose2d(widest, wide, 4, stride=2, padding=1, output_padding=1), wide),
            conv_bn_relu(nn.ConvTranspose2d(wide, channels, 4, stride=2, padding=2, output_padding=1), channels),
            nn.ConvTranspose2d(channels, channels, 9, stride=1, padding=4),
            nn.ReLU(inplace=True),
        )
        self.heads = nn.ModuleList(nn.Conv2d(channels, 1, kernel_size=2) for _ in OUTPUT_NAMES)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.up(self.middle(self.down(x)))
        q, cos2, sin2, width = (head(x) for head in self.heads)
        return q, cos2, sin2, width
