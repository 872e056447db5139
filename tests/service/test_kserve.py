"""Open Inference Protocol v2 over the bare network: metadata, JSON tensor inference, and its 4xx errors."""

from __future__ import annotations

import numpy as np


def test_health_and_metadata(client):
    assert client.get("/v2/health/live").json() == {"live": True}
    assert client.get("/v2/health/ready").json() == {"ready": True}
    meta = client.get("/v2/models/tiny_rgbd").json()
    assert meta["platform"] == "onnxruntime_onnx"
    assert meta["inputs"] == [{"name": "input", "datatype": "FP32", "shape": [-1, 4, 304, 304]}]
    assert [o["name"] for o in meta["outputs"]] == ["q", "cos2", "sin2", "width"]
    assert client.get("/v2/models/tiny_rgbd/ready").json() == {"ready": True}
    assert client.get("/v2/models/nope").status_code == 404


def test_infer_returns_the_networks_maps(client):
    x = np.random.default_rng(1).random((1, 1, 304, 304), dtype=np.float32)
    body = {"id": "r1", "inputs": [{"name": "input", "shape": [1, 1, 304, 304], "datatype": "FP32",
                                    "data": x.ravel().tolist()}], "outputs": [{"name": "q"}]}
    r = client.post("/v2/models/tiny_depth/infer", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["model_name"] == "tiny_depth" and out["id"] == "r1"
    (q,) = out["outputs"]
    assert q["name"] == "q" and q["shape"] == [1, 1, 304, 304]
    assert np.allclose(np.array(q["data"], np.float32).reshape(q["shape"]), 1 - x, atol=1e-6)  # tiny model: 1 - depth


def test_infer_errors_are_4xx(client):
    good = {"name": "input", "shape": [1, 1, 304, 304], "datatype": "FP32", "data": [0.0] * (304 * 304)}
    cases = [
        ({"inputs": [{**good, "datatype": "INT8"}]}, 422, "inputs.0.datatype"),
        ({"inputs": [{**good, "shape": [1, 4, 304, 304]}]}, 422, "inputs.0.shape"),
        ({"inputs": [{**good, "data": [0.0]}]}, 422, "inputs.0.data"),
        ({"inputs": [{**good, "name": "x"}]}, 422, "inputs.0.name"),
        ({"inputs": [good], "outputs": [{"name": "depth"}]}, 422, "outputs"),
        ({"inputs": []}, 422, "inputs"),
    ]
    for body, status, field in cases:
        r = client.post("/v2/models/tiny_depth/infer", json=body)
        assert r.status_code == status, r.text
        assert r.json()["error"]["field"] == field
    assert client.post("/v2/models/tiny_depth/infer", content=b"[[[", headers={"content-type": "application/json"}
                       ).status_code == 400
    assert client.post("/v2/models/tiny_depth/infer", content=b"x", headers={"content-type": "text/plain"}
                       ).status_code == 415
