"""Open Inference Protocol v2 over the bare network: metadata, JSON and binary tensor inference, its 4xx errors
in the protocol's {"error": "<message>"} shape. tritonclient itself: test_kserve_tritonclient.py."""

from __future__ import annotations

import asyncio
import json
import threading

import hypothesis
import numpy as np
from hypothesis import HealthCheck, given
from hypothesis import strategies as st

INFER = "/v2/models/tiny_depth/infer"
SIDE = 304


def tensor(**fields) -> dict:
    return {"name": "input", "shape": [1, 1, SIDE, SIDE], "datatype": "FP32", **fields}


def binary_body(x: np.ndarray, **request) -> tuple[bytes, dict]:
    """The binary tensor data extension as tritonclient writes it: JSON header, raw bytes, no Content-Type."""
    raw = x.astype("<f4").tobytes()
    head = json.dumps({"inputs": [tensor(shape=list(x.shape), parameters={"binary_data_size": len(raw)})],
                       **request}).encode()
    return head + raw, {"inference-header-content-length": str(len(head))}


def split_response(r) -> tuple[dict, bytes]:
    n = int(r.headers["inference-header-content-length"])
    return json.loads(r.content[:n]), r.content[n:]


def test_server_and_model_metadata_and_readiness(client):
    assert client.get("/v2").json() == {"name": "ugnet-grasp", "version": "1.0.0", "extensions": ["binary_tensor_data"]}
    assert client.get("/v2/health/live").json() == {"live": True}
    assert client.get("/v2/health/ready").json() == {"ready": True}
    meta = client.get("/v2/models/tiny_rgbd").json()
    assert meta["platform"] == "onnxruntime_onnx" and meta["versions"] == ["test-1"]
    assert meta["inputs"] == [{"name": "input", "datatype": "FP32", "shape": [-1, 4, SIDE, SIDE]}]
    assert [o["name"] for o in meta["outputs"]] == ["q", "cos2", "sin2", "width"]
    assert client.get("/v2/models/tiny_rgbd/versions/test-1").json() == meta
    assert client.get("/v2/models/tiny_rgbd/ready").json() == {"name": "tiny_rgbd", "ready": True}
    assert client.get("/v2/models/tiny_rgbd/versions/test-1/ready").json() == {"name": "tiny_rgbd", "ready": True}
    for path in ("/v2/models/nope", "/v2/models/tiny_rgbd/versions/2", "/v2/models/tiny_rgbd/versions/2/ready"):
        r = client.get(path)
        assert r.status_code == 404 and isinstance(r.json()["error"], str), path


def test_json_infer_returns_the_networks_maps_with_or_without_content_type(client):
    x = np.random.default_rng(1).random((1, 1, SIDE, SIDE), dtype=np.float32)
    body = {"id": "r1", "inputs": [tensor(data=x.ravel().tolist())], "outputs": [{"name": "q"}]}
    typed = client.post(INFER, json=body)
    bare = client.post("/v2/models/tiny_depth/versions/test-1/infer", content=json.dumps(body))
    for r in (typed, bare):
        assert r.status_code == 200, r.text
        assert r.headers["content-type"] == "application/json" and "inference-header-content-length" not in r.headers
        out = r.json()
        assert out["model_name"] == "tiny_depth" and out["model_version"] == "test-1" and out["id"] == "r1"
        (q,) = out["outputs"]
        assert q["name"] == "q" and q["shape"] == [1, 1, SIDE, SIDE]
        assert np.allclose(np.array(q["data"], np.float32).reshape(q["shape"]), 1 - x, atol=1e-6)  # tiny: 1 - depth


def test_binary_infer_reads_raw_tensors_and_answers_binary_where_asked(client):
    x = np.random.default_rng(2).random((2, 1, SIDE, SIDE), dtype=np.float32)
    outputs = [{"name": "q", "parameters": {"binary_data": True}}, {"name": "width"}]
    body, headers = binary_body(x, outputs=outputs)
    r = client.post(INFER, content=body, headers=headers)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/octet-stream"
    head, raw = split_response(r)
    q, width = head["outputs"]
    assert q["parameters"] == {"binary_data_size": len(raw)} and "data" not in q
    assert np.array_equal(np.frombuffer(raw, "<f4").reshape(q["shape"]), 1 - x)
    assert width["shape"] == [2, 1, SIDE, SIDE] and len(width["data"]) == 2 * SIDE * SIDE


def test_binary_data_output_sends_every_map_in_binary(client):
    x = np.random.default_rng(3).random((1, 1, SIDE, SIDE), dtype=np.float32)
    body, headers = binary_body(x, parameters={"binary_data_output": True})
    head, raw = split_response(client.post(INFER, content=body, headers=headers))
    sizes = [o["parameters"]["binary_data_size"] for o in head["outputs"]]
    assert [o["name"] for o in head["outputs"]] == ["q", "cos2", "sin2", "width"] and sizes == [4 * SIDE * SIDE] * 4
    assert np.array_equal(np.frombuffer(raw[: sizes[0]], "<f4").reshape(x.shape), 1 - x)


def test_infer_errors_are_4xx_naming_the_field(client):
    good = tensor(data=[0.0] * (SIDE * SIDE))
    cases = [
        ({"inputs": [{**good, "datatype": "INT8"}]}, 422, "inputs.0.datatype"),
        ({"inputs": [{**good, "shape": [1, 4, SIDE, SIDE]}]}, 422, "inputs.0.shape"),
        ({"inputs": [{**good, "data": [0.0]}]}, 422, "inputs.0.data"),
        ({"inputs": [{**good, "name": "x"}]}, 422, "inputs.0.name"),
        ({"inputs": [tensor()]}, 422, "inputs.0.data"),
        ({"inputs": [good], "outputs": [{"name": "depth"}]}, 422, "outputs"),
        ({"inputs": []}, 422, "inputs"),
    ]
    for body, status, field in cases:
        r = client.post(INFER, json=body)
        assert r.status_code == status, r.text
        assert r.json()["error"].startswith(f"{field}: "), r.text
    refusals = [
        (b"[[[", {"content-type": "application/json"}, 400),
        (b"x", {"content-type": "text/plain"}, 415),
        (json.dumps({"inputs": [good]}).encode(), {"content-encoding": "gzip"}, 415),
    ]
    for content, headers, status in refusals:
        r = client.post(INFER, content=content, headers=headers)
        assert r.status_code == status and isinstance(r.json()["error"], str), r.text


def test_binary_framing_errors_are_4xx_naming_the_field(client):
    x = np.zeros((1, 1, SIDE, SIDE), np.float32)
    body, headers = binary_body(x)
    n = int(headers["inference-header-content-length"])
    head = json.loads(body[:n])
    nan = np.full(x.shape, np.nan, np.float32)

    def with_head(**changes) -> bytes:
        return json.dumps({"inputs": [{**head["inputs"][0], **changes}]}).encode()

    cases = [
        (body, str(len(body) + 1), 400, "inference-header-content-length"),
        (body, "-1", 400, "inference-header-content-length"),
        (body, b"\xb2", 422, "inference-header-content-length"),
        (body + b"\0\0\0\0", str(n), 400, "body"),
        (body[:-4], str(n), 400, "inputs.0.parameters.binary_data_size"),
        (with_head(data=[0.0]) + body[n:], None, 400, "inputs.0"),
        (with_head(shape=[1, 1, SIDE, SIDE - 1]) + body[n:], None, 422, "inputs.0.shape"),
        (body[:n] + nan.tobytes(), str(n), 422, "inputs.0.parameters.binary_data_size"),
    ]
    for i, (content, length, status, field) in enumerate(cases):
        if length is None:  # a changed head: its own length
            length = str(len(content) - len(body) + n)
        r = client.post(INFER, content=content, headers={"inference-header-content-length": length})
        assert r.status_code == status, (i, r.text)
        assert r.json()["error"].startswith(f"{field}: "), (i, r.text)
    short = with_head(parameters={"binary_data_size": 4})
    r = client.post(INFER, content=short + b"\0" * 4, headers={"inference-header-content-length": str(len(short))})
    assert r.status_code == 422 and r.json()["error"].startswith("inputs.0.parameters.binary_data_size: "), r.text


def sometimes(strategy: st.SearchStrategy) -> st.SearchStrategy:
    """None three times in four: corruptions drawn independently still leave many requests valid."""
    return st.one_of(st.none(), st.none(), st.none(), strategy)


@hypothesis.settings(max_examples=150, deadline=None, derandomize=True, database=None,
                     suppress_health_check=list(HealthCheck))
@given(
    batch=st.integers(1, 2), value=st.floats(0, 1, width=32) | st.floats(width=32), default=st.booleans(),
    outputs=st.none() | st.lists(st.fixed_dictionaries({"name": st.sampled_from(["q", "width", "x"]),
                                                         "parameters": st.fixed_dictionaries({
                                                             "binary_data": st.booleans()})})),
    shape=sometimes(st.lists(st.integers(0, 2**40), min_size=1, max_size=8)),
    datatype=sometimes(st.sampled_from(["FP16", "BYTES", "fp32"])),
    size=sometimes(st.integers(0, 2**31)), cut=sometimes(st.integers(-5, 5)),
    shift=sometimes(st.sampled_from([-1, 1, -10**6, 10**13])),
)
def test_binary_framing_fuzz_finds_no_5xx(client, batch, value, default, outputs, shape, datatype, size, cut, shift):
    """A valid binary request with drawn corruptions of its shape, datatype, sizes and framing: 200 or a 4xx."""
    raw = np.full(batch * SIDE * SIDE, value, np.float32).tobytes()
    if cut is not None:
        raw = raw[:cut] if cut < 0 else raw + b"\x7f" * cut
    head = {"inputs": [tensor(shape=shape or [batch, 1, SIDE, SIDE], datatype=datatype or "FP32",
                              parameters={"binary_data_size": len(raw) if size is None else size})],
            "parameters": {"binary_data_output": default}, "outputs": outputs}
    encoded = json.dumps(head).encode()
    length = len(encoded) + (shift or 0)
    r = client.post(INFER, content=encoded + raw, headers={"inference-header-content-length": str(length)})
    assert r.status_code in (200, 400, 413, 422), r.text
    if r.status_code != 200:
        assert isinstance(r.json()["error"], str)
    elif "inference-header-content-length" in r.headers:
        assert split_response(r)[0]["outputs"]
    else:
        assert r.json()["outputs"]


def test_the_limits_of_grasp_hold_and_answer_in_the_protocols_shape(model_dir, kit):
    x = np.zeros((1, 1, SIDE, SIDE), np.float32)
    frame, frame_headers = binary_body(x)
    two_frames = json.dumps({"inputs": [tensor(shape=[2, 1, SIDE, SIDE])]})
    key = {"x-api-key": "k"}
    with kit.make_client(model_dir, max_body_bytes=10_000, max_pixels=100_000, api_key="k") as client:
        refusals = [
            (client.post(INFER, content=two_frames), 401, "missing or wrong API key"),
            (client.get("/v2"), 401, "missing or wrong API key"),
            (client.post(INFER, content=frame, headers={**frame_headers, **key}), 413, "body: body exceeds 10000"),
            (client.post(INFER, content=two_frames, headers=key), 413, "inputs.0.shape: 2 frames of 304 x 304 exceed"),
        ]
        for r, status, message in refusals:
            assert r.status_code == status and r.json()["error"].startswith(message), r.text


def test_past_the_concurrency_limit_v2_is_503_with_retry_after(model_dir, kit):
    body, headers = binary_body(np.zeros((1, 1, SIDE, SIDE), np.float32))
    entered, release = threading.Event(), threading.Event()
    with kit.make_client(model_dir, max_in_flight=1, retry_after_s=3) as client:
        run = client.app.state.run_in_worker

        async def held(*args):
            entered.set()
            await asyncio.to_thread(release.wait, 10)
            return await run(*args)

        client.app.state.run_in_worker = held
        first: dict = {}
        worker = threading.Thread(target=lambda: first.setdefault("r", client.post(INFER, content=body,
                                                                                    headers=headers)))
        worker.start()
        assert entered.wait(10)
        shed = client.post(INFER, content=body, headers=headers)
        release.set()
        worker.join(10)
        assert shed.status_code == 503 and shed.headers["retry-after"] == "3"
        error = shed.json()["error"]  # the protocol's shape: one string
        assert isinstance(error, str) and error.endswith("retry later")
        assert first["r"].status_code == 200


def test_only_the_v2_routes_use_the_protocols_error_shape(client):
    assert isinstance(client.get("/v2/nope").json()["error"], str)
    assert client.post("/grasp", content=b"x", headers={"content-type": "text/plain"}).json()["error"]["code"] == (
        "unsupported_media")
