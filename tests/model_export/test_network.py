import subprocess
import sys

import pytest
import torch

from model_export.network import build_network, count_parameters
from model_export.params import count_macs

PAPER_PARAMETERS = 2_327_876


def test_rgbd_parameter_count_within_one_percent_of_paper():
    n = count_parameters(build_network("ugnet_v2", 4))
    assert abs(n / PAPER_PARAMETERS - 1) <= 0.01
    assert n == 2_324_036  # the channel plan in the module docstring


@pytest.mark.parametrize("channels", [1, 2, 4])
def test_four_single_channel_maps_at_input_resolution(channels):
    model = build_network("ugnet_v2", channels).eval()
    with torch.no_grad():
        outputs = model(torch.rand(2, channels, 64, 64))
    assert [tuple(o.shape) for o in outputs] == [(2, 1, 64, 64)] * 4


def test_heads_are_linear_so_maps_can_go_negative():
    model = build_network("ugnet_v2", 1).eval()
    with torch.no_grad():
        for head in model.heads:
            head.bias.fill_(-5.0)
        outputs = model(torch.rand(1, 1, 32, 32))
    assert all(float(o.max()) < 0 for o in outputs)


def test_unknown_architecture_is_rejected_with_the_known_names():
    with pytest.raises(ValueError, match="ugnet_v2"):
        build_network("resnet", 4)


def test_macs_of_a_single_conv_match_the_formula():
    conv = torch.nn.Conv2d(3, 8, 3, padding=1)
    assert count_macs(conv, 3, 10) == 10 * 10 * 8 * 3 * 3 * 3


def test_params_command_prints_the_parameter_count_first():
    result = subprocess.run([sys.executable, "-m", "model_export", "params", "--mode", "rgbd"],
                            capture_output=True, text=True, check=True)
    first = result.stdout.splitlines()[0]
    assert "2,324,036" in first
    assert "GMAC" in result.stdout
