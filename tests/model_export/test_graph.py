"""The graph rewrites are exact: same outputs, fewer or int8-friendly operators, manifests kept true."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import helper, numpy_helper

from model_export.evaluate import onnx_predictor
from model_export.graph import (
    any_input_size,
    channels_last_depth_to_space,
    fix_input_size,
    fuse_output_heads,
    optimise_file,
    outputs_agree,
    upconvs_as_depth_to_space,
)
from model_export.quantize import make_variant, output_producers
from service.manifest import OUTPUT_NAMES, Manifest, sha256_file
from tests.tiny_models import build_small_unet


@pytest.fixture()
def unet(tmp_path: Path) -> Path:
    return build_small_unet(tmp_path, "small_rgbd", seed=3)


def ops(model: onnx.ModelProto) -> list[str]:
    return [node.op_type for node in model.graph.node]


def test_fused_heads_give_the_same_maps_from_one_convolution(unet: Path) -> None:
    before = onnx.load(unet)
    after = onnx.load(unet)
    assert fuse_output_heads(after) == 4
    onnx.checker.check_model(after)
    assert ops(before).count("Conv") - ops(after).count("Conv") == 3 and ops(after).count("Split") == 1
    assert [o.name for o in after.graph.output] == list(OUTPUT_NAMES)
    assert outputs_agree(before, after) <= 1e-6
    assert fuse_output_heads(after) == 0  # nothing left to fuse


def test_heads_with_different_inputs_are_not_fused(unet: Path) -> None:
    model = onnx.load(unet)
    width_head = next(n for n in model.graph.node if n.output[0] == "width")
    width_head.input[0] = "c3"  # before the ReLU: another feature map
    assert fuse_output_heads(model) == 3
    assert outputs_agree(onnx.load(unet), model) > 0  # the width head really reads something else now


def test_upconvolutions_become_pointwise_convolutions_and_depth_to_space(unet: Path) -> None:
    before = onnx.load(unet)
    after = onnx.load(unet)
    assert upconvs_as_depth_to_space(after) == 1
    onnx.checker.check_model(after)
    assert "ConvTranspose" not in ops(after) and "DepthToSpace" in ops(after)
    assert outputs_agree(before, after) <= 1e-5


def test_other_transposed_convolutions_are_left_alone(tmp_path: Path) -> None:
    """GR-ConvNet's 4x4 stride-2 padded up-convolutions are not a pixel shuffle."""
    rng = np.random.default_rng(0)
    graph = helper.make_graph(
        [helper.make_node("ConvTranspose", ["x", "w"], ["y"], strides=[2, 2], pads=[1, 1, 1, 1])], "g",
        [helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1, 2, 8, 8])],
        [helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, None)],
        [numpy_helper.from_array(rng.random((2, 3, 4, 4), dtype=np.float32), "w")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    assert upconvs_as_depth_to_space(model) == 0
    assert ops(model) == ["ConvTranspose"]


def test_optimise_file_rewrites_in_place_and_records_the_new_checksum(unet: Path) -> None:
    x = np.random.default_rng(1).random((1, 4, 304, 304), dtype=np.float32)
    expected = onnx_predictor(unet)(x)
    old = Manifest.load(unet.with_suffix(".json"))
    result = optimise_file(unet)
    assert result["fused_heads"] == 4
    new = Manifest.load(unet.with_suffix(".json"))
    assert new.sha256 == sha256_file(unet) != old.sha256
    assert new.verify(unet.with_suffix(".json")) == unet
    for want, got in zip(expected, onnx_predictor(unet)(x), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-6)
    manifest_text = unet.with_suffix(".json").read_text()
    assert optimise_file(unet) == {"model": "small_rgbd", "fused_heads": 0, "channels_last_shuffles": 0,
                                   "any_input_size": 0}
    assert unet.with_suffix(".json").read_text() == manifest_text  # a second run changes nothing
    assert json.loads(manifest_text)["evaluation"] == json.loads(json.dumps(old.evaluation))


def test_int8_of_a_fused_model_runs_the_upsampling_in_int8_and_the_heads_in_float(unet: Path) -> None:
    optimise_file(unet)
    rng = np.random.default_rng(2)
    out, manifest = make_variant(unet, "int8", [rng.random((4, 304, 304), dtype=np.float32) for _ in range(2)])
    model = onnx.load(out)
    assert "ConvTranspose" not in ops(model) and "DepthToSpace" not in ops(model)
    assert manifest.training["int8"]["upconvs_as_depth_to_space"] == 1
    assert manifest.training["int8"]["channels_last_shuffles"] == 1
    producers = {o: n for n in model.graph.node for o in n.output}
    split = producers["q"]
    assert split.op_type == "Split" and producers[split.input[0]].op_type == "Conv"  # float: no QDQ between
    assert {producers[name].name for name in OUTPUT_NAMES} | {producers[split.input[0]].name} <= set(
        manifest.training["int8"]["float_nodes"])
    assert set(output_producers(onnx.load(unet))) == set(manifest.training["int8"]["float_nodes"])


def test_fp16_of_a_fused_model_keeps_its_outputs(unet: Path) -> None:
    optimise_file(unet)
    rng = np.random.default_rng(4)
    out, _ = make_variant(unet, "fp16", [rng.random((4, 304, 304), dtype=np.float32)])
    x = rng.random((1, 4, 304, 304), dtype=np.float32)
    for ref, got in zip(onnx_predictor(unet)(x), onnx_predictor(out)(x), strict=True):
        assert float(np.abs(got - ref).max()) <= 0.01 * float(ref.max() - ref.min())


def ort_graph(model: onnx.ModelProto, tmp_path: Path) -> list[str]:
    """The operators ONNX Runtime runs for a graph, after its own optimisations (layout included)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.optimized_model_filepath = str(tmp_path / "ort_optimised.onnx")
    ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    return ops(onnx.load(options.optimized_model_filepath))


@pytest.fixture()
def int8_with_depth_to_space(unet: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An int8 variant as quantising made it before its shuffles were spelt channels-last."""
    optimise_file(unet)
    monkeypatch.setattr("model_export.quantize.channels_last_depth_to_space", lambda model: 0)
    monkeypatch.setattr("model_export.quantize.any_input_size", lambda model: 0)  # as made before that, too
    rng = np.random.default_rng(5)
    out, _ = make_variant(unet, "int8", [rng.random((4, 304, 304), dtype=np.float32) for _ in range(2)])
    assert "DepthToSpace" in ops(onnx.load(out))
    return out


def test_channels_last_shuffles_give_the_same_int8_maps_with_fewer_transposes(int8_with_depth_to_space: Path,
                                                                            tmp_path: Path) -> None:
    before = onnx.load(int8_with_depth_to_space)
    after = onnx.load(int8_with_depth_to_space)
    assert channels_last_depth_to_space(after) == 1
    onnx.checker.check_model(after)
    assert "DepthToSpace" not in ops(after)
    assert outputs_agree(before, after) == 0.0  # the same bytes, moved differently
    assert channels_last_depth_to_space(after) == 0
    ran_before, ran_after = ort_graph(before, tmp_path), ort_graph(after, tmp_path)
    assert "DepthToSpace" in ran_before and "DepthToSpace" not in ran_after
    assert ran_after.count("Transpose") < ran_before.count("Transpose")


def test_float_depth_to_space_after_a_convolution_is_rewritten_exactly_too(unet: Path) -> None:
    before = onnx.load(unet)
    upconvs_as_depth_to_space(before)
    after = onnx.ModelProto()
    after.CopyFrom(before)
    assert channels_last_depth_to_space(after) == 1
    assert outputs_agree(before, after) <= 1e-6


def test_a_shuffle_whose_convolution_is_read_elsewhere_is_left_alone(unet: Path) -> None:
    model = onnx.load(unet)
    upconvs_as_depth_to_space(model)
    shuffle = next(n for n in model.graph.node if n.op_type == "DepthToSpace")
    model.graph.output.append(helper.make_tensor_value_info(shuffle.input[0], onnx.TensorProto.FLOAT, None))
    assert channels_last_depth_to_space(model) == 0
    assert "DepthToSpace" in ops(model)


def test_optimise_file_makes_an_int8_variants_shuffles_channels_last_in_place(int8_with_depth_to_space: Path) -> None:
    path = int8_with_depth_to_space
    x = np.random.default_rng(6).random((1, 4, 304, 304), dtype=np.float32)
    expected = onnx_predictor(path)(x)
    old = Manifest.load(path.with_suffix(".json"))
    result = optimise_file(path)
    assert result["channels_last_shuffles"] == 1 and result["fused_heads"] == 0 and result["max_abs_diff"] == 0.0
    new = Manifest.load(path.with_suffix(".json"))
    assert new.verify(path.with_suffix(".json")) == path and new.sha256 != old.sha256
    assert new.evaluation == old.evaluation and new.check == old.check  # exact: every recorded figure stands
    for want, got in zip(expected, onnx_predictor(path)(x), strict=True):
        np.testing.assert_array_equal(got, want)
    assert optimise_file(path) == {"model": new.name, "fused_heads": 0, "channels_last_shuffles": 0,
                                   "any_input_size": 0}


@pytest.mark.parametrize("variant", ["float32", "int8"])
def test_any_input_size_keeps_the_maps_and_takes_a_whole_frame(unet: Path, variant: str) -> None:
    optimise_file(unet)
    path = unet
    if variant == "int8":
        rng = np.random.default_rng(5)
        path, _ = make_variant(unet, "int8", [rng.random((4, 304, 304), dtype=np.float32) for _ in range(2)])
        fix_input_size(model := onnx.load(path), 304, 304)  # the variant as the exporter fixed it, to compare
    else:
        model = onnx.load(path)
    fixed = onnx.ModelProto()
    fixed.CopyFrom(model)
    fix_input_size(fixed, 304, 304)
    free = onnx.load(path)
    any_input_size(free)
    assert outputs_agree(fixed, free) == 0.0
    import onnxruntime as ort

    session = ort.InferenceSession(free.SerializeToString(), providers=["CPUExecutionProvider"])
    x = np.random.default_rng(7).random((1, 4, 160, 224), dtype=np.float32)
    maps = session.run(None, {"input": x})
    assert [m.shape for m in maps] == [(1, 1, 160, 224)] * 4
    # a fully convolutional network: the middle of a bigger frame sees what a frame of its own size sees, up to
    # the receptive field's reach from the border
    inner = session.run(None, {"input": np.ascontiguousarray(x[:, :, 32:128, 64:160])})
    np.testing.assert_allclose(maps[0][0, 0, 80, 112], inner[0][0, 0, 48, 48], atol=0.05)
