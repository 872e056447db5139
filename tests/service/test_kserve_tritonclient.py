"""NVIDIA's own client, tritonclient.http, against `python -m service`: the calls a Triton user makes work unchanged
(metadata, JSON and binary inference, its errors), and the maps equal onnxruntime's run directly."""

from __future__ import annotations

import asyncio

import numpy as np
import onnxruntime as ort
import pytest
import tritonclient.http as httpclient
import tritonclient.http.aio as aioclient
from tritonclient.utils import InferenceServerException

from bench.server import CHECK_ENV, ServiceProcess

MAX_BODY_BYTES = 16 * 1024 * 1024  # a JSON rgbd frame is about 7 MB, three of them are past it
OUTPUTS = ["q", "cos2", "sin2", "width"]


@pytest.fixture(scope="module")
def server(model_dir):
    with ServiceProcess(model_dir, env={**CHECK_ENV, "GRASP_MAX_BODY_BYTES": str(MAX_BODY_BYTES)}) as live:
        yield live


@pytest.fixture
def triton(server):
    client = httpclient.InferenceServerClient(server.url.removeprefix("http://"), network_timeout=60.0)
    yield client
    client.close()


def frames(batch: int, channels: int = 4, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((batch, channels, 304, 304), dtype=np.float32)


def inputs(x: np.ndarray, binary: bool, datatype: str = "FP32") -> list[httpclient.InferInput]:
    tensor = httpclient.InferInput("input", list(x.shape), datatype)
    tensor.set_data_from_numpy(x, binary_data=binary)
    return [tensor]


def onnxruntime_maps(model_dir, name: str, x: np.ndarray) -> dict[str, np.ndarray]:
    session = ort.InferenceSession(str(model_dir / f"{name}.onnx"), providers=["CPUExecutionProvider"])
    return dict(zip(OUTPUTS, session.run(OUTPUTS, {"input": x}), strict=True))


def refusal(call, *args, **kwargs) -> InferenceServerException:
    with pytest.raises(InferenceServerException) as caught:
        call(*args, **kwargs)
    return caught.value


def test_server_and_model_metadata_and_readiness(triton):
    assert triton.is_server_live() and triton.is_server_ready()
    server = triton.get_server_metadata()
    assert server["name"] == "ugnet-grasp" and "binary_tensor_data" in server["extensions"] and server["version"]
    meta = triton.get_model_metadata("tiny_rgbd")
    assert meta["inputs"] == [{"name": "input", "datatype": "FP32", "shape": [-1, 4, 304, 304]}]
    assert [o["name"] for o in meta["outputs"]] == OUTPUTS
    (version,) = meta["versions"]
    assert triton.get_model_metadata("tiny_rgbd", version) == meta
    assert triton.is_model_ready("tiny_rgbd") and triton.is_model_ready("tiny_rgbd", version)
    assert not triton.is_model_ready("tiny_rgbd", "999") and not triton.is_model_ready("nope")
    missing = refusal(triton.get_model_metadata, "nope")
    assert missing.status() == "404" and "nope" in missing.message()


@pytest.mark.parametrize("binary", [False, True], ids=["json", "binary"])
def test_infer_equals_onnxruntime(triton, model_dir, binary):
    x = frames(2, seed=int(binary))
    wanted = [httpclient.InferRequestedOutput(n, binary_data=binary) for n in ("q", "width")]
    result = triton.infer("tiny_rgbd", inputs(x, binary), outputs=wanted, request_id="r1")
    expected = onnxruntime_maps(model_dir, "tiny_rgbd", x)
    for name in ("q", "width"):
        np.testing.assert_allclose(result.as_numpy(name), expected[name], rtol=0, atol=1e-6)
    response = result.get_response()
    assert response["id"] == "r1" and response["model_name"] == "tiny_rgbd"
    assert [o["name"] for o in response["outputs"]] == ["q", "width"]
    assert all(("parameters" in o) is binary and ("data" in o) is not binary for o in response["outputs"])


def test_binary_infer_without_outputs_returns_every_map_through_the_version_route(triton, model_dir):
    """No outputs named: tritonclient asks for all of them in binary (binary_data_output)."""
    x = frames(1, channels=1, seed=2)
    version = triton.get_model_metadata("tiny_depth")["versions"][0]
    result = triton.infer("tiny_depth", inputs(x, binary=True), model_version=version)
    expected = onnxruntime_maps(model_dir, "tiny_depth", x)
    for name in OUTPUTS:
        np.testing.assert_allclose(result.as_numpy(name), expected[name], rtol=0, atol=1e-6)
    assert result.get_response()["model_version"] == version


def test_the_asyncio_client_too(server, model_dir):
    """tritonclient.http.aio posts through aiohttp, which labels the body application/octet-stream."""
    x = frames(1, seed=3)

    async def call() -> dict[str, np.ndarray]:
        client = aioclient.InferenceServerClient(server.url.removeprefix("http://"))
        try:
            assert (await client.get_server_metadata())["extensions"] == ["binary_tensor_data"]
            result = await client.infer("tiny_rgbd", inputs(x, binary=True))
            return {n: result.as_numpy(n) for n in OUTPUTS}
        finally:
            await client.close()

    maps, expected = asyncio.run(call()), onnxruntime_maps(model_dir, "tiny_rgbd", x)
    for name in OUTPUTS:
        np.testing.assert_allclose(maps[name], expected[name], rtol=0, atol=1e-6)


@pytest.mark.parametrize("binary", [False, True], ids=["json", "binary"])
def test_wrong_shape_and_datatype_are_422_with_the_protocols_error(triton, binary):
    shape = refusal(triton.infer, "tiny_rgbd", inputs(frames(1, channels=3), binary))
    assert shape.status() == "422" and shape.message().startswith("inputs.0.shape: shape must be [1..8, 4, 304, 304]")
    dtype = refusal(triton.infer, "tiny_rgbd", inputs(frames(1).astype(np.float64), binary, "FP64"))
    assert dtype.status() == "422" and dtype.message() == "inputs.0.datatype: datatype must be FP32, not 'FP64'"
    unknown = refusal(triton.infer, "nope", inputs(frames(1), binary))
    assert unknown.status() == "404" and "nope" in unknown.message()


def test_body_over_the_limit_is_413_with_the_protocols_error(triton):
    big = refusal(triton.infer, "tiny_rgbd", inputs(frames(3), binary=False))
    assert big.status() == "413" and big.message() == f"body: body exceeds {MAX_BODY_BYTES} bytes"
    assert triton.is_server_live()
