"""Plausibility at the door: values that are each well-formed but describe no real request get a 4xx naming the
field (unknown options, depth scaled out of range, principal point far outside the frame, a camera kilometres from
the base, a body in an encoding the service does not decode)."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest


def error_of(response) -> tuple[int, str | None]:
    return response.status_code, response.json()["error"]["field"]


def test_an_unknown_option_is_422_naming_it(client, kit, scene):
    body = kit.json_body(*scene, top_k=1, unknown=1)
    assert error_of(client.post("/grasp", json=body)) == (422, "options.unknown")


def test_an_unknown_option_in_multipart_is_422_naming_it(client, kit, scene):
    depth, rgb, K, T = scene
    meta = {"depth_scale": 0.001, "intrinsics": K, "extrinsics": T, "options": {"topk": 3}}
    r = client.post("/grasp", **kit.multipart(kit.png16(depth), kit.png8(rgb), meta))
    assert error_of(r) == (422, "request.options.topk")


def test_a_depth_scale_that_puts_every_reading_beyond_range_is_422(client, kit, scene):
    body = kit.json_body(*scene)
    body["depth"]["depth_scale"] = 1e6
    status, field = error_of(client.post("/grasp", json=body))
    assert (status, field) == (422, "depth.depth_scale")


def test_depth_beyond_the_configured_range_is_422_naming_depth(model_dir, kit, scene):
    depth, rgb, K, T = scene
    with kit.make_client(model_dir, max_depth_m=0.3) as client:  # the scene's table is 0.45 m away
        body = kit.json_body(depth, rgb, K, T)
        del body["depth"]["depth_scale"]
        assert error_of(client.post("/grasp", json=body)) == (422, "depth")


@pytest.mark.parametrize(("intrinsics", "field"), [
    ({"fx": 474.0, "fy": 471.0, "cx": 5000.0, "cy": 240.0}, "intrinsics.cx"),
    ({"fx": 474.0, "fy": 471.0, "cx": 320.0, "cy": -400.0}, "intrinsics.cy"),
    ({"K": [474.0, 0, 320.0, 0, 471.0, 2000.0, 0, 0, 1]}, "intrinsics.K[5]"),
])
def test_a_principal_point_far_outside_the_frame_is_422(client, kit, scene, intrinsics, field):
    body = {**kit.json_body(*scene), "intrinsics": intrinsics}
    assert error_of(client.post("/grasp", json=body)) == (422, field)


def test_a_principal_point_off_centre_but_near_the_frame_is_served(client, kit, scene):
    body = {**kit.json_body(*scene), "intrinsics": {"fx": 474.0, "fy": 471.0, "cx": 700.0, "cy": -100.0}}
    assert client.post("/grasp", json=body).status_code == 200


def test_a_camera_beyond_the_translation_bound_is_422(model_dir, kit, scene):
    depth, rgb, K, T = scene
    far = np.array(T, float)
    far[:3, 3] = [3.0, 0.0, 2.0]
    with kit.make_client(model_dir, max_translation_m=2.5) as client:
        assert client.post("/grasp", json=kit.json_body(depth, rgb, K, T)).status_code == 200
        assert error_of(client.post("/grasp", json=kit.json_body(depth, rgb, K, far.tolist()))) == (422, "extrinsics")


@pytest.mark.parametrize("encoding", ["gzip", "br", "deflate, gzip"])
def test_a_content_encoding_the_service_does_not_decode_is_415(client, kit, scene, encoding):
    raw = gzip.compress(json.dumps(kit.json_body(*scene)).encode())
    r = client.post("/grasp", content=raw, headers={"content-type": "application/json", "content-encoding": encoding})
    assert error_of(r) == (415, "content-encoding")


def test_identity_content_encoding_is_served(client, kit, scene):
    raw = json.dumps(kit.json_body(*scene)).encode()
    r = client.post("/grasp", content=raw, headers={"content-type": "application/json", "content-encoding": "identity"})
    assert r.status_code == 200
