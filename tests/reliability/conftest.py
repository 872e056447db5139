"""Fixtures for the reliability tests: the service tests' tiny models and scene (imported, not copied), a model
slow enough to hold requests in flight, and live `python -m service` processes on loopback.

The tiny test models come from tests/service/conftest.py, loaded by path because importlib mode gives conftest
files no import name; its `model_dir`, `scene` and `kit` fixtures are re-exported here unchanged.
"""

from __future__ import annotations

import importlib.util
import socket
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from bench.reliability.server import LiveServer
from service.manifest import Manifest, sha256_file

_spec = importlib.util.spec_from_file_location(
    "service_test_fixtures", Path(__file__).resolve().parents[1] / "service" / "conftest.py"
)
service_fixtures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(service_fixtures)

model_dir = service_fixtures.model_dir
scene = service_fixtures.scene
kit = service_fixtures.kit

SIZE = 304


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
        numpy_helper.from_array(np.zeros((), np.float32), "zero"),
        numpy_helper.from_array(np.full((), 0.4, np.float32), "width_val"),
        numpy_helper.from_array(np.ones((), np.float32), "one"),
    ]
    nodes += [
        helper.make_node("ReduceMean", [f"h{convs}", "axes"], ["mean"], keepdims=1),
        helper.make_node("Sigmoid", ["mean"], ["q"]),
        helper.make_node("Mul", ["q", "zero"], ["blank"]),
        helper.make_node("Add", ["blank", "one"], ["cos2"]),
        helper.make_node("Identity", ["blank"], ["sin2"]),
        helper.make_node("Add", ["blank", "width_val"], ["width"]),
    ]
    inputs = [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["N", 1, SIZE, SIZE])]
    outputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["N", 1, SIZE, SIZE])
               for n in ("q", "cos2", "sin2", "width")]
    model = helper.make_model(helper.make_graph(nodes, name, inputs, outputs, inits),
                              opset_imports=[helper.make_opsetid("", 18)], ir_version=8)
    onnx.checker.check_model(model)
    onnx_path = directory / f"{name}.onnx"
    onnx.save(model, onnx_path)
    Manifest(name=name, mode="depth", onnx_file=onnx_path.name, sha256=sha256_file(onnx_path), version="test-slow",
             arch="test_conv_chain", training={"data": "none (test model)"}).save(directory / f"{name}.json")
    return onnx_path


@pytest.fixture(scope="session")
def slow_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("slow_models")
    build_slow_model(directory, "slow_depth", convs=8)
    return directory


@pytest.fixture(scope="session")
def drain_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """About a second per inference: long enough to SIGTERM a server with requests in flight."""
    directory = tmp_path_factory.mktemp("drain_models")
    build_slow_model(directory, "drain_depth", convs=96)
    return directory


@pytest.fixture(scope="module")
def live(model_dir: Path) -> Iterator[LiveServer]:
    """One `python -m service` per test module, serving the tiny models."""
    with LiveServer(model_dir) as server:
        yield server


def raw_exchange(port: int, chunks: list[bytes], timeout_s: float = 30.0) -> bytes:
    """Send bytes as they are (no client-side framing or validation) and return the server's first response,
    stopping once it is complete (the server may keep the connection open afterwards)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as sock:
        try:
            for chunk in chunks:
                sock.sendall(chunk)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server answered and closed early; its answer is still in the receive buffer
        answer = b""
        try:
            while not response_complete(answer) and (data := sock.recv(65536)):
                answer += data
        except (ConnectionResetError, TimeoutError):
            pass
    return answer


def response_complete(answer: bytes) -> bool:
    head, sep, body = answer.partition(b"\r\n\r\n")
    if not sep:
        return False
    for line in head.split(b"\r\n")[1:]:
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            return len(body) >= int(value)
    return False


def status_of(answer: bytes) -> int | None:
    """HTTP status code of the first response in a raw answer, None when the server sent nothing."""
    if not answer.startswith(b"HTTP/1.1 "):
        return None
    return int(answer[9:12])


@pytest.fixture(scope="session")
def wire() -> SimpleNamespace:
    """Raw-socket helpers for test modules (importlib mode gives them no import path to this file)."""
    return SimpleNamespace(exchange=raw_exchange, status_of=status_of)
