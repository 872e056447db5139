"""Limits and readiness: body size (413, also without Content-Length), concurrency (503 + Retry-After),
API key (401), and no usable model (/readyz false, /grasp 503)."""

from __future__ import annotations

import json
import shutil
import threading
import time

import pytest

from service.limits import ConcurrencyLimit


def test_declared_oversized_body_is_413_before_reading(model_dir, kit):
    with kit.make_client(model_dir, max_body_bytes=10_000) as client:
        r = client.post("/grasp", content=b"{" + b" " * 20_000 + b"}", headers={"content-type": "application/json"})
        assert r.status_code == 413 and r.json()["error"]["field"] == "body"


def test_streamed_body_is_counted_not_trusted(model_dir, kit):
    chunks = (b" " * 4096 for _ in range(10))
    with kit.make_client(model_dir, max_body_bytes=10_000) as client:
        r = client.post("/grasp", content=chunks, headers={"content-type": "application/json"})
        assert r.status_code == 413
        assert 'grasp_rejections_total{reason="body_too_large"}' in client.get("/metrics").text


def test_pixel_limit_is_413(model_dir, kit, scene):
    depth, rgb, K, T = scene
    with kit.make_client(model_dir, max_pixels=100_000) as client:
        r = client.post("/grasp", json=kit.json_body(depth, rgb, K, T))
        assert r.status_code == 413 and r.json()["error"]["field"] == "depth"


def test_past_the_concurrency_limit_is_503_with_retry_after(model_dir, kit, scene):
    depth, rgb, K, T = scene
    body = kit.json_body(depth, rgb, K, T)
    with kit.make_client(model_dir, max_in_flight=1, max_queue=0, retry_after_s=3) as client:
        entered, release = held_pipeline(client)
        first: dict = {}
        worker = threading.Thread(target=lambda: first.setdefault("r", client.post("/grasp", json=body)))
        worker.start()
        assert entered.wait(10)
        shed = client.post("/grasp", json=body)
        healthy = client.get("/healthz")
        release.set()
        worker.join(10)
        assert shed.status_code == 503 and shed.headers["retry-after"] == "3"
        assert shed.json()["error"]["code"] == "overloaded"
        assert healthy.status_code == 200  # operations routes are never shed
        assert first["r"].status_code == 200
        assert client.post("/grasp", json=body).status_code == 200  # the slot is free again


def held_pipeline(client) -> tuple[threading.Event, threading.Event]:
    """Make every request wait in the pipeline until released; returns (a request entered, release)."""
    entered, release = threading.Event(), threading.Event()
    run = client.app.state.pipeline.run

    def slow_run(*args):
        entered.set()
        release.wait(10)
        return run(*args)

    client.app.state.pipeline.run = slow_run
    return entered, release


def wait_until_queued(client, count: int) -> None:
    """Block until `count` requests wait in the app's admission queue (found down the middleware chain)."""
    layer = client.app.middleware_stack
    while not isinstance(layer, ConcurrencyLimit):
        layer = layer.app
    deadline = time.monotonic() + 10
    while len(layer.waiting) < count and time.monotonic() < deadline:
        time.sleep(0.005)


def test_a_request_past_the_limit_waits_in_the_queue_and_is_served(model_dir, kit, scene):
    body = kit.json_body(*scene)
    with kit.make_client(model_dir, max_in_flight=1, max_queue=1, max_queue_delay_ms=10_000) as client:
        entered, release = held_pipeline(client)
        answers: list = []
        posts = [threading.Thread(target=lambda: answers.append(client.post("/grasp", json=body))) for _ in range(2)]
        posts[0].start()
        assert entered.wait(10)
        posts[1].start()
        wait_until_queued(client, 1)
        full = client.post("/grasp", json=body)  # one in flight, one queued: the queue is full
        release.set()
        for p in posts:
            p.join(10)
        assert full.status_code == 503 and "queued" in full.json()["error"]["message"]
        assert [a.status_code for a in answers] == [200, 200]


def test_a_request_still_queued_after_the_queue_delay_is_503(model_dir, kit, scene):
    body = kit.json_body(*scene)
    with kit.make_client(model_dir, max_in_flight=1, max_queue=4, max_queue_delay_ms=50, retry_after_s=2) as client:
        entered, release = held_pipeline(client)
        first = threading.Thread(target=lambda: client.post("/grasp", json=body))
        first.start()
        assert entered.wait(10)
        late = client.post("/grasp", json=body)
        release.set()
        first.join(10)
        assert late.status_code == 503 and late.headers["retry-after"] == "2"
        assert "queue delay" in late.json()["error"]["message"]
        assert client.post("/grasp", json=body).status_code == 200  # nothing stayed queued or held


def test_api_key_is_required_when_configured(model_dir, kit, scene):
    depth, rgb, K, T = scene
    body = kit.json_body(depth, rgb, K, T)
    with kit.make_client(model_dir, api_key="s3cret") as client:
        assert client.post("/grasp", json=body).status_code == 401
        assert client.post("/grasp", json=body, headers={"x-api-key": "wrong"}).status_code == 401
        assert client.get("/v1/models").status_code == 401
        assert client.post("/grasp", json=body, headers={"x-api-key": "s3cret"}).status_code == 200
        assert client.post("/grasp", json=body, headers={"authorization": "Bearer s3cret"}).status_code == 200
        assert client.get("/healthz").status_code == 200 and client.get("/readyz").status_code == 200


def test_no_model_means_not_ready_and_503(tmp_path, kit, scene, caplog):
    depth, rgb, K, T = scene
    with caplog.at_level("ERROR", logger="service.registry"), kit.make_client(tmp_path) as client:
        ready = client.get("/readyz")
        assert ready.status_code == 503 and ready.json()["ready"] is False
        assert "no model manifests" in ready.json()["reason"]
        r = client.post("/grasp", json=kit.json_body(depth, rgb, K, T))
        assert r.status_code == 503 and "retry-after" in r.headers
        assert client.get("/v2/health/ready").status_code == 503
        assert client.get("/healthz").status_code == 200
    assert [rec.message for rec in caplog.records if "model not loaded" in rec.message]


@pytest.mark.parametrize("damage", ["bytes", "manifest", "signature"])
def test_corrupt_model_keeps_readyz_false(tmp_path, model_dir, kit, damage, caplog):
    shutil.copy(model_dir / "tiny_depth.onnx", tmp_path)
    shutil.copy(model_dir / "tiny_depth.json", tmp_path)
    if damage == "bytes":
        with open(tmp_path / "tiny_depth.onnx", "ab") as f:
            f.write(b"tampered")
    elif damage == "manifest":
        (tmp_path / "tiny_depth.json").write_text("{not json")
    else:
        manifest = json.loads((tmp_path / "tiny_depth.json").read_text())
        manifest["input_name"] = "image"
        (tmp_path / "tiny_depth.json").write_text(json.dumps(manifest))
    with caplog.at_level("ERROR", logger="service.registry"), kit.make_client(tmp_path) as client:
        assert client.get("/readyz").status_code == 503
    lines = [rec.message for rec in caplog.records if rec.name == "service.registry"]
    assert len(lines) == 1 and "tiny_depth.json" in lines[0]
