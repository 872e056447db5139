"""Tiny ONNX models with the real I/O contract and their NAME.json manifests, for every test that needs a model.

Input "input" [batch, C, S, S] (C from the mode), outputs q, cos2, sin2, width [batch, 1, S, S], the batch axis
named as the exporter names it; built with onnx.helper into the test's tmp folder, never into service/models.
Three kinds, for three needs:
- `build_model`: Q = 1 - normalised depth (nearest surface best, so a box on a table attracts the grasp like a
  trained network would), or a fixed Q map for exact geometry checks; constant angle and width;
- `build_slow_model`: a chain of 3x3 convolutions, to hold a request in flight for a known while;
- `build_small_unet`: conv / pool / transposed conv / concat (the operators of UG-Net V2) with random weights and
  convolution heads, for benchmarks and quantisation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from service.manifest import MODES, OUTPUT_NAMES, Manifest, sha256_file

SIZE = 304


def save_model(directory: Path, name: str, mode: str, nodes: list[onnx.NodeProto],
               initializers: list[onnx.TensorProto], size: int = SIZE, **manifest_fields: object) -> Path:
    """Check the graph, write NAME.onnx and its manifest (marked as trained on nothing); returns the .onnx path."""
    inputs = [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["batch", MODES[mode], size, size])]
    outputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["batch", 1, size, size]) for n in OUTPUT_NAMES]
    graph = helper.make_graph(nodes, name, inputs, outputs, initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], ir_version=8)
    onnx.checker.check_model(model)
    onnx_path = directory / f"{name}.onnx"
    onnx.save(model, onnx_path)
    Manifest(name=name, mode=mode, onnx_file=onnx_path.name, sha256=sha256_file(onnx_path),
             training={"data": "none (test model)"}, **manifest_fields).save(directory / f"{name}.json")
    return onnx_path


def _const(name: str, array: np.ndarray | float) -> onnx.TensorProto:
    return numpy_helper.from_array(np.asarray(array, np.float32), name)


def build_model(directory: Path, name: str, mode: str, q: np.ndarray | None = None, angle: float = 0.0,
                width_px: float = 60.0, size: int = SIZE) -> Path:
    """NAME.onnx + NAME.json in directory. q: fixed [size, size] Q map, or None for Q = 1 - depth channel."""
    channels = MODES[mode]
    nodes = [
        helper.make_node("Slice", ["input", "c0", "c1", "axis1"], ["depth"]),
        helper.make_node("Mul", ["depth", "zero"], ["blank"]),
        helper.make_node("Add", ["blank", "cos_val"], ["cos2"]),
        helper.make_node("Add", ["blank", "sin_val"], ["sin2"]),
        helper.make_node("Add", ["blank", "width_val"], ["width"]),
    ]
    inits = [
        numpy_helper.from_array(np.array([channels - 1], np.int64), "c0"),
        numpy_helper.from_array(np.array([channels], np.int64), "c1"),
        numpy_helper.from_array(np.array([1], np.int64), "axis1"),
        _const("zero", 0.0),
        _const("cos_val", np.cos(2 * angle)),
        _const("sin_val", np.sin(2 * angle)),
        _const("width_val", width_px / 150.0),
    ]
    if q is None:
        nodes.append(helper.make_node("Sub", ["one", "depth"], ["q"]))
        inits.append(_const("one", 1.0))
    else:
        nodes.append(helper.make_node("Add", ["blank", "q_val"], ["q"]))
        inits.append(_const("q_val", np.asarray(q, np.float32)[None, None]))
    return save_model(directory, name, mode, nodes, inits, size, version="test-1",
                      arch="test_constant" if q is not None else "test_nearest",
                      evaluation={"image_wise_accuracy": None})


def peak_map(row: int, col: int, sigma: float = 3.0) -> np.ndarray:
    """A Gaussian Q peak at (row, col) of the 304 x 304 model input: a grasp at a known model pixel."""
    rr, cc = np.mgrid[0:SIZE, 0:SIZE]
    return np.exp(-((rr - row) ** 2 + (cc - col) ** 2) / (2 * sigma**2)).astype(np.float32)


def build_slow_model(directory: Path, name: str, convs: int, channels: int = 16) -> Path:
    """A depth model whose inference costs `convs` 3x3 convolutions at 304 x 304 (about 10-20 ms each on one
    thread), so tests can hold a request in flight for a known while without patching the server."""
    rng = np.random.default_rng(0)
    inits = [numpy_helper.from_array(rng.normal(0, 0.1, (channels, 1, 3, 3)).astype(np.float32), "w_in")]
    nodes = [helper.make_node("Conv", ["input", "w_in"], ["h0"], pads=[1, 1, 1, 1])]
    for k in range(convs):
        inits.append(numpy_helper.from_array(rng.normal(0, 0.1, (channels, channels, 3, 3)).astype(np.float32),
                                             f"w{k}"))
        nodes.append(helper.make_node("Conv", [f"h{k}", f"w{k}"], [f"h{k + 1}"], pads=[1, 1, 1, 1]))
    inits += [
        numpy_helper.from_array(np.array([1], np.int64), "axes"),
        _const("zero", 0.0),
        _const("width_val", 0.4),
        _const("one", 1.0),
    ]
    nodes += [
        helper.make_node("ReduceMean", [f"h{convs}", "axes"], ["mean"], keepdims=1),
        helper.make_node("Sigmoid", ["mean"], ["q"]),
        helper.make_node("Mul", ["q", "zero"], ["blank"]),
        helper.make_node("Add", ["blank", "one"], ["cos2"]),
        helper.make_node("Identity", ["blank"], ["sin2"]),
        helper.make_node("Add", ["blank", "width_val"], ["width"]),
    ]
    return save_model(directory, name, "depth", nodes, inits, version="test-slow", arch="test_conv_chain")


def _weight(rng: np.random.Generator, name: str, shape: tuple[int, ...]) -> onnx.TensorProto:
    fan_in = int(np.prod(shape[1:]))
    return numpy_helper.from_array((rng.normal(0, np.sqrt(2 / fan_in), shape)).astype(np.float32), name)


def build_small_unet(directory: Path, name: str, mode: str = "rgbd", seed: int = 0) -> Path:
    """A shallow U-Net whose heads are convolutions, as in the real network (int8 keeps them in float)."""
    channels = MODES[mode]
    rng = np.random.default_rng(seed)
    inits = [_weight(rng, "w1", (8, channels, 3, 3)), _weight(rng, "w2", (8, 8, 3, 3)),
             _weight(rng, "wt", (8, 8, 2, 2)), _weight(rng, "w3", (8, 16, 3, 3)),
             numpy_helper.from_array(np.full(8, 0.1, np.float32), "b1")]
    nodes = [
        helper.make_node("Conv", ["input", "w1", "b1"], ["c1"], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("MaxPool", ["r1"], ["p1"], kernel_shape=[2, 2], strides=[2, 2]),
        helper.make_node("Conv", ["p1", "w2"], ["c2"], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", ["c2"], ["r2"]),
        helper.make_node("ConvTranspose", ["r2", "wt"], ["u1"], strides=[2, 2]),
        helper.make_node("Concat", ["u1", "r1"], ["cat"], axis=1),
        helper.make_node("Conv", ["cat", "w3"], ["c3"], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", ["c3"], ["r3"]),
    ]
    for output in OUTPUT_NAMES:
        inits.append(_weight(rng, f"head_{output}", (1, 8, 1, 1)))
        nodes.append(helper.make_node("Conv", ["r3", f"head_{output}"], [output], name=f"head_{output}"))
    return save_model(directory, name, mode, nodes, inits, version="test-1")
