"""Fine-tuning across modes: the first convolution is mapped channel by channel, everything else copied."""

import pytest
import torch

from model_export.network import build_network
from model_export.train import transfer_weights


def first_conv(model: torch.nn.Module) -> torch.Tensor:
    return next(p for p in model.state_dict().values() if p.dim() == 4)


@pytest.mark.parametrize("mode,channels", [("grey_depth", 2), ("depth", 1)])
def test_rgbd_weights_map_onto_fewer_channels(mode, channels):
    torch.manual_seed(0)
    source = build_network("ugnet_v2", 4)
    target = build_network("ugnet_v2", channels)
    transfer_weights(target, source.state_dict(), "rgbd", mode)
    w_src, w_dst = first_conv(source), first_conv(target)
    assert torch.equal(w_dst[:, -1], w_src[:, 3])  # depth keeps its own weights
    if mode == "grey_depth":
        assert torch.allclose(w_dst[:, 0], w_src[:, 0] + w_src[:, 1] + w_src[:, 2])
    for key, value in source.state_dict().items():
        if value.dim() != 4 or value.shape[1] != 4:
            assert torch.equal(target.state_dict()[key], value)


def test_grey_image_gives_the_same_response_as_equal_rgb():
    torch.manual_seed(0)
    source = build_network("ugnet_v2", 4).eval()
    target = build_network("ugnet_v2", 2).eval()
    transfer_weights(target, source.state_dict(), "rgbd", "grey_depth")
    grey, depth = torch.rand(1, 1, 32, 32), torch.rand(1, 1, 32, 32)
    with torch.no_grad():
        a = source(torch.cat([grey, grey, grey, depth], 1))
        b = target(torch.cat([grey, depth], 1))
    for x, y in zip(a, b, strict=True):
        assert torch.allclose(x, y, atol=1e-5)
