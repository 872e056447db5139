"""A small model with the real interface (input [N, 4, 304, 304], outputs q, cos2, sin2, width) and a tiny
Cornell-layout dataset, both written to pytest's tmp dirs, so the benchmarks and the variants can be exercised
in seconds. The model is a shallow conv / pool / transposed-conv / concat U-Net: the operators of UG-Net V2.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from service.manifest import Manifest, sha256_file

SIZE = 304
OUTPUTS = ("q", "cos2", "sin2", "width")


def _weight(rng: np.random.Generator, name: str, shape: tuple[int, ...]) -> onnx.TensorProto:
    fan_in = int(np.prod(shape[1:]))
    return numpy_helper.from_array((rng.normal(0, np.sqrt(2 / fan_in), shape)).astype(np.float32), name)


def small_unet(path: Path, channels: int = 4, seed: int = 0) -> None:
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
    for name in OUTPUTS:
        inits.append(_weight(rng, f"head_{name}", (1, 8, 1, 1)))
        nodes.append(helper.make_node("Conv", ["r3", f"head_{name}"], [name], name=f"head_{name}"))
    inputs = [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["batch", channels, SIZE, SIZE])]
    outputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["batch", 1, SIZE, SIZE]) for n in OUTPUTS]
    graph = helper.make_graph(nodes, "small_unet", inputs, outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], ir_version=8)
    onnx.checker.check_model(model)
    onnx.save(model, path)


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder as the service reads it: small_rgbd.onnx + small_rgbd.json (arch named for the torch rungs)."""
    folder = tmp_path_factory.mktemp("models")
    onnx_path = folder / "small_rgbd.onnx"
    small_unet(onnx_path)
    Manifest(name="small_rgbd", mode="rgbd", onnx_file=onnx_path.name, sha256=sha256_file(onnx_path),
             version="test-1", training={"data": "none (test model)"}).save(folder / "small_rgbd.json")
    return folder


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four 160 x 120 Cornell-layout frames: a box on a table, one positive rectangle across it."""
    root = tmp_path_factory.mktemp("dataset")
    folder = root / "01"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(4):
        stem = folder / f"pcd{100 + i:04d}"
        depth = np.full((120, 160), 0.5, np.float32)
        u, v = int(rng.integers(60, 100)), int(rng.integers(40, 80))
        depth[v - 15:v + 15, u - 6:u + 6] = 0.47
        rgb = np.full((120, 160, 3), 170, np.uint8)
        rgb[v - 15:v + 15, u - 6:u + 6] = (200, 40, 40)
        cv2.imwrite(f"{stem}r.png", rgb[:, :, ::-1])
        cv2.imwrite(f"{stem}d.tiff", depth)
        corners = [(u - 12, v - 4), (u + 12, v - 4), (u + 12, v + 4), (u - 12, v + 4)]
        Path(f"{stem}cpos.txt").write_text("".join(f"{x} {y}\n" for x, y in corners))
    return root
