"""GG-CNN2 and GR-ConvNet as `--arch` choices: same I/O as UG-Net V2, paper-sized, exportable."""
import subprocess
import sys

import numpy as np
import onnx
import pytest
import torch

from model_export.checkpoint import load_checkpoint, model_from_checkpoint
from model_export.export import PARITY_TOLERANCE, export, export_onnx, parity
from model_export.network import ARCHITECTURES, build_network, count_parameters
from model_export.train import TrainConfig, train
from service.manifest import MODES, OUTPUT_NAMES, Manifest

BASELINES = ["ggcnn2", "grconvnet"]
GGCNN2_PAPER_PARAMETERS = 66_000  # Morrison et al., GG-CNN2, depth input
GRCONVNET_PAPER_PARAMETERS = 1_900_000  # Kumra et al., GR-ConvNet with 32 channels, RGB-D input


def randomise_batchnorm(model: torch.nn.Module, seed: int) -> torch.nn.Module:
    """Non-trivial running statistics, so export parity also covers BatchNorm folding."""
    generator = torch.Generator().manual_seed(seed)
    for layer in model.modules():
        if isinstance(layer, torch.nn.BatchNorm2d):
            layer.running_mean.copy_(torch.randn(layer.num_features, generator=generator) * 0.1)
            layer.running_var.copy_(torch.rand(layer.num_features, generator=generator) + 0.5)
    return model.eval()


def test_baselines_are_registered_beside_ugnet():
    assert {"ugnet_v2", *BASELINES} <= set(ARCHITECTURES)


@pytest.mark.parametrize("arch", BASELINES)
@pytest.mark.parametrize("mode", sorted(MODES))
def test_four_single_channel_maps_at_input_resolution_for_every_mode(arch, mode):
    model = build_network(arch, MODES[mode]).eval()
    with torch.no_grad():
        outputs = model(torch.rand(2, MODES[mode], 64, 64))
    assert isinstance(outputs, tuple) and len(outputs) == len(OUTPUT_NAMES)
    assert [tuple(o.shape) for o in outputs] == [(2, 1, 64, 64)] * 4


@pytest.mark.parametrize("arch", BASELINES)
def test_full_resolution_at_the_pipeline_and_paper_input_sides(arch):
    model = build_network(arch, 1).eval()
    with torch.no_grad():
        for side in (304, 300):
            assert [tuple(o.shape) for o in model(torch.rand(1, 1, side, side))] == [(1, 1, side, side)] * 4


def test_ggcnn2_parameters_match_the_papers_66k_for_depth_input():
    """Morrison et al. 2018/2019: GG-CNN2 has 66 k parameters (depth input)."""
    n = count_parameters(build_network("ggcnn2", 1))
    assert abs(n / GGCNN2_PAPER_PARAMETERS - 1) <= 0.02
    assert n == 66_676  # the layer table in the module docstring


def test_grconvnet_parameters_match_the_papers_1_9m_for_rgbd_input():
    """Kumra et al. 2020: GR-ConvNet with 32 channels has 1.9 M parameters (RGB-D input)."""
    n = count_parameters(build_network("grconvnet", 4))
    assert abs(n / GRCONVNET_PAPER_PARAMETERS - 1) <= 0.01
    assert n == 1_900_900  # the layer plan in the module docstring


def test_grconvnet_middle_is_five_residual_blocks_with_identity_shortcuts():
    model = build_network("grconvnet", 4).eval()
    assert len(model.middle) == 5
    block = model.middle[0]
    for layer in block.body:
        if isinstance(layer, torch.nn.Conv2d):
            torch.nn.init.zeros_(layer.weight)
            torch.nn.init.zeros_(layer.bias)
    x = torch.rand(1, 128, 8, 8)
    with torch.no_grad():
        assert torch.equal(block(x), x)


@pytest.mark.parametrize("arch", BASELINES)
def test_onnx_export_has_the_pipeline_io_and_matches_torch(arch, tmp_path):
    channels = MODES["grey_depth"]
    model = randomise_batchnorm(build_network(arch, channels), seed=1)
    path = tmp_path / f"{arch}.onnx"
    export_onnx(model, channels, 64, path)
    graph = onnx.load(str(path)).graph
    assert [i.name for i in graph.input] == ["input"]
    assert [o.name for o in graph.output] == list(OUTPUT_NAMES)
    for batch in (1, 3):
        x = np.random.default_rng(batch).random((batch, channels, 64, 64), dtype=np.float32)
        assert parity(model, path, x) <= PARITY_TOLERANCE


@pytest.mark.parametrize("arch", BASELINES)
def test_a_trained_baseline_exports_with_its_arch_in_the_manifest(arch, writers, tmp_path):
    data, run = tmp_path / "data", tmp_path / "run"
    writers.write_cornell(data, 4, meta=True)
    train(TrainConfig(data=str(data), mode="depth", out=str(run), epochs=1, batch_size=2, input_size=64, arch=arch))
    manifest = export(run / "best.pt", tmp_path / f"{arch}.onnx")
    assert Manifest.load(tmp_path / f"{arch}.json").arch == manifest.arch == arch
    assert manifest.parameters == count_parameters(model_from_checkpoint(load_checkpoint(run / "best.pt")))
    assert manifest.evaluation["onnx_parity_max_abs_diff"] <= PARITY_TOLERANCE


def test_params_command_prints_the_ggcnn2_parameter_count_first():
    result = subprocess.run([sys.executable, "-m", "model_export", "params", "--arch", "ggcnn2", "--mode", "depth"],
                            capture_output=True, text=True, check=True)
    assert "66,676" in result.stdout.splitlines()[0]
    assert "GMAC" in result.stdout
