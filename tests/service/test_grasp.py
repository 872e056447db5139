"""POST /grasp end to end through the app with the tiny nearest-surface model: encodings, options, operations."""

from __future__ import annotations

import base64
import io

import cv2
import numpy as np
import pytest


def _grasps(response) -> list[dict]:
    assert response.status_code == 200, response.text
    return response.json()["grasps"]


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def test_grasp_lands_on_the_box(client, kit, scene):
    depth, rgb, K, T = scene
    r = client.post("/grasp", json=kit.json_body(depth, rgb, K, T))
    g = _grasps(r)[0]
    body = r.json()
    assert body["frame"] == "base" and body["model"]["mode"] == "rgbd" and body["model"]["name"] == "tiny_rgbd"
    assert abs(g["robot"]["x"] - 0.5) < 0.03 and abs(g["robot"]["y"]) < 0.06 and 0 < g["robot"]["z"] < 0.05
    assert g["valid"] and g["reason"] is None
    assert set(body["timing_ms"]) == {"decode", "preprocess", "inference", "postprocess", "total"}
    assert body["timing_ms"]["total"] >= body["timing_ms"]["inference"] > 0
    assert "maps" not in body and "overlay" not in body


def test_multipart_equals_json(client, kit, scene):
    depth, rgb, K, T = scene
    options = {"top_k": 3, "table_z": 0.0}
    via_json = client.post("/v1/grasp", json=kit.json_body(depth, rgb, K, T, **options)).json()
    meta = {"depth_scale": 0.001, "intrinsics": K, "extrinsics": T, "options": options}
    via_multipart = client.post("/grasp", **kit.multipart(kit.png16(depth), kit.png8(rgb), meta)).json()
    assert via_multipart["grasps"] == via_json["grasps"]
    assert via_multipart["model"] == via_json["model"]


@pytest.mark.parametrize("form", ["png", "tiff", "npy_f32", "npy_u16", "16UC1", "32FC1"])
def test_depth_encodings_agree(client, kit, scene, form):
    depth, _, K, T = scene
    mm = np.clip(depth * 1000, 0, 65535).astype(np.uint16)
    metres = mm.astype(np.float32) / 1000  # same quantisation as the PNG, so the answers must match
    h, w = depth.shape
    encoded = {
        "png": (kit.png16(depth), {"encoding": "png", "depth_scale": 0.001}),
        "tiff": (cv2.imencode(".tiff", metres)[1].tobytes(), {"encoding": "tiff"}),
        "npy_f32": (_npy(metres), {"encoding": "npy", "depth_scale": 1.0}),
        "npy_u16": (_npy(mm), {}),
        "16UC1": (mm.tobytes(), {"encoding": "16UC1", "depth_scale": 0.001, "width": w, "height": h}),
        "32FC1": (metres.tobytes(), {"encoding": "32FC1", "width": w, "height": h}),
    }
    data, fields = encoded[form]
    reference = _grasps(client.post("/grasp", json=kit.json_body(depth, None, K, T)))[0]
    body = {"depth": {"data": kit.b64(data), **fields}, "intrinsics": K, "extrinsics": T}
    g = _grasps(client.post("/grasp", json=body))[0]
    keys = ("x", "y", "z", "yaw", "width_m")
    assert [g["robot"][k] for k in keys] == pytest.approx([reference["robot"][k] for k in keys], abs=1e-5)
    assert g["pixel"] == reference["pixel"]


@pytest.mark.parametrize("form", ["png", "jpeg", "rgb8", "npy"])
def test_rgb_encodings_are_accepted(client, kit, scene, form):
    depth, rgb, K, T = scene
    h, w = depth.shape
    encoded = {
        "png": (kit.png8(rgb), {}),
        "jpeg": (cv2.imencode(".jpg", rgb[:, :, ::-1])[1].tobytes(), {"encoding": "jpeg"}),
        "rgb8": (rgb.tobytes(), {"encoding": "rgb8", "width": w, "height": h}),
        "npy": (_npy(rgb), {"encoding": "npy"}),
    }
    data, fields = encoded[form]
    body = {**kit.json_body(depth, None, K, T), "rgb": {"data": kit.b64(data), **fields}}
    r = client.post("/grasp", json=body)
    assert r.json()["model"]["mode"] == "rgbd"
    assert len(_grasps(r)) == 1


def test_ros_K_equals_fx_fy_cx_cy(client, kit, scene):
    depth, rgb, K, T = scene
    ros = {"K": [K["fx"], 0, K["cx"], 0, K["fy"], K["cy"], 0, 0, 1]}
    a = _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, K, T)))
    b = _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, ros, T)))
    assert a == b


def test_depth_only_picks_depth_model_and_mode_overrides(client, kit, scene):
    depth, rgb, K, T = scene
    assert client.post("/grasp", json=kit.json_body(depth, None, K, T)).json()["model"]["mode"] == "depth"
    forced = client.post("/grasp", json=kit.json_body(depth, rgb, K, T, mode="depth")).json()
    assert forced["model"]["name"] == "tiny_depth"


def test_without_extrinsics_answer_is_in_camera_frame(client, kit, scene):
    depth, rgb, K, _ = scene
    body = kit.json_body(depth, rgb, K, None)
    del body["extrinsics"]
    r = client.post("/grasp", json=body)
    g = _grasps(r)[0]
    assert r.json()["frame"] == "camera"
    assert g["robot"]["approach"] == [0.0, 0.0, 1.0]
    assert [g["robot"][k] for k in "xyz"] == pytest.approx([g["camera"][k] for k in "xyz"])


def test_top_k_returns_distinct_grasps_best_first(client, kit, scene):
    depth, rgb, K, T = scene
    grasps = _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, K, T, top_k=5)))
    assert 1 < len(grasps) <= 5
    qualities = [g["quality"] for g in grasps]
    assert qualities == sorted(qualities, reverse=True)
    assert len({(g["pixel"]["u"], g["pixel"]["v"]) for g in grasps}) == len(grasps)


def test_min_quality_filters(client, kit, scene):
    depth, rgb, K, T = scene
    assert _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, K, T, top_k=5, min_quality=1.0))) == []


def test_workspace_and_table_flag_or_drop(client, kit, scene):
    depth, rgb, K, T = scene
    far = {"min": [1.0, -0.1, -0.1], "max": [1.2, 0.1, 0.2]}
    flagged = _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, K, T, workspace=far)))[0]
    assert not flagged["valid"] and flagged["reason"] == "outside_workspace"
    high_table = _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, K, T, table_z=0.1)))[0]
    assert high_table["reason"] == "below_table"
    dropped = _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, K, T, table_z=0.1, drop_invalid=True)))
    assert dropped == []


def test_max_width_flags_grasps_the_gripper_cannot_open_to(client, kit, scene):
    depth, rgb, K, T = scene
    grasps = _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, K, T, top_k=5)))
    widest = max(g["robot"]["width_m"] for g in grasps)
    capped = _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, K, T, top_k=5, max_width_m=widest * 0.99)))
    assert [g["reason"] == "too_wide" for g in capped] == [g["robot"]["width_m"] > widest * 0.99 for g in grasps]
    assert client.post("/grasp", json=kit.json_body(depth, rgb, K, T, max_width_m=-1.0)).status_code == 422


def test_roi_moves_the_crop(client, kit, scene):
    depth, rgb, K, T = scene
    g = _grasps(client.post("/grasp", json=kit.json_body(depth, rgb, K, T, roi=[0, 0, 200, 200])))[0]
    assert g["pixel"]["u"] < 200 and g["pixel"]["v"] < 200


def test_overlay_is_a_png_of_the_frame(client, kit, scene):
    depth, rgb, K, T = scene
    r = client.post("/grasp", json=kit.json_body(depth, rgb, K, T, return_overlay=True))
    image = cv2.imdecode(np.frombuffer(base64.b64decode(r.json()["overlay"]), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == rgb.shape
    assert (np.abs(image.astype(int) - rgb[:, :, ::-1]).sum(axis=2) > 60).sum() > 50  # something was drawn


@pytest.mark.parametrize("fmt", ["png", "npy"])
def test_maps_decode_back_to_the_peak(client, kit, scene, fmt):
    depth, rgb, K, T = scene
    body = client.post("/grasp", json=kit.json_body(depth, rgb, K, T, return_maps=True, maps_format=fmt)).json()
    maps, g = body["maps"], body["grasps"][0]
    q_map = maps["q"]
    raw = base64.b64decode(q_map["data"])
    stored = np.load(io.BytesIO(raw)) if fmt == "npy" else cv2.imdecode(np.frombuffer(raw, np.uint8), -1)
    q = q_map["offset"] + q_map["scale"] * stored.astype(np.float64)
    assert q.shape == (304, 304)
    assert q.max() == pytest.approx(g["quality"], abs=1e-3)
    row, col = np.unravel_index(np.argmax(q), q.shape)
    c = maps["crop"]
    s = c["size"] / c["out_size"]
    assert (col + 0.5) * s - 0.5 + c["x0"] == pytest.approx(g["pixel"]["u"])
    assert (row + 0.5) * s - 0.5 + c["y0"] == pytest.approx(g["pixel"]["v"])


def test_models_endpoint_lists_manifests(client):
    models = {m["name"]: m for m in client.get("/v1/models").json()["models"]}
    assert set(models) == {"tiny_depth", "tiny_rgbd"}
    assert models["tiny_rgbd"]["default_for"] == ["rgb+depth"] and models["tiny_depth"]["default_for"] == ["depth"]
    assert models["tiny_rgbd"]["manifest"]["training"] == {"data": "none (test model)"}
    assert models["tiny_rgbd"]["input_size"] == 304


def test_health_ready_and_metrics(client, kit, scene):
    depth, rgb, K, T = scene
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json()["ready"] is True
    client.post("/grasp", json=kit.json_body(depth, rgb, K, T))
    client.post("/grasp", content=b"{", headers={"content-type": "application/json"})
    text = client.get("/metrics").text
    assert 'grasp_http_requests_total{method="POST",route="/grasp",status="200"}' in text
    assert 'grasp_http_request_duration_seconds_bucket{le="0.005",method="POST",route="/grasp"' in text
    assert 'grasp_pipeline_stage_duration_seconds_count{model="tiny_rgbd",stage="inference"}' in text
    assert 'grasp_rejections_total{reason="malformed"}' in text
    assert 'grasp_model_info{mode="rgbd",name="tiny_rgbd"' in text
    assert "grasp_http_requests_in_flight" in text and "grasp_ready 1.0" in text


def test_request_id_is_echoed_or_made(client):
    assert client.get("/healthz", headers={"x-request-id": "robot-42"}).headers["x-request-id"] == "robot-42"
    made = client.get("/healthz", headers={"x-request-id": "bad id\nforged"}).headers["x-request-id"]
    assert made != "bad id\nforged" and len(made) == 32


def test_a_model_can_be_chosen_by_name(client, kit, scene):
    depth, rgb, K, T = scene
    named = client.post("/grasp", json=kit.json_body(depth, rgb, K, T, model="tiny_depth", mode="rgbd")).json()
    assert named["model"]["name"] == "tiny_depth"  # the name wins over the mode
    r = client.post("/grasp", json=kit.json_body(depth, rgb, K, T, model="no_such_model"))
    assert r.status_code == 422 and r.json()["error"]["field"] == "options.model"
    r = client.post("/grasp", json=kit.json_body(depth, None, K, T, model="tiny_rgbd"))
    assert r.status_code == 422 and r.json()["error"]["field"] == "rgb"
