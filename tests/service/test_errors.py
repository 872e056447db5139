"""Every class of bad input gets its documented 4xx JSON error naming the field; never a 500."""

from __future__ import annotations

import io
import json
import struct
import zlib

import cv2
import numpy as np
import pytest


def _png_header_only(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return b"\x89PNG\r\n\x1a\n" + chunk


def _npy(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=allow_pickle)
    return buf.getvalue()


def _cases(kit, scene):
    depth, rgb, K, T = scene
    good = kit.json_body(depth, rgb, K, T)
    png = kit.png16(depth)

    def with_depth(data: bytes, **extra):
        return {**good, "depth": {**good["depth"], "data": kit.b64(data), **extra}}

    return [
        ("truncated png", with_depth(png[:300]), 400, "depth"),
        ("not base64", {**good, "depth": {**good["depth"], "data": "%%%"}}, 400, "depth.data"),
        ("wrong format", with_depth(b"GIF89a" + bytes(100)), 415, "depth"),
        ("encoding lies", with_depth(png, encoding="tiff"), 415, "depth"),
        ("unknown encoding", with_depth(png, encoding="webp"), 415, "depth"),
        ("8-bit depth png", with_depth(cv2.imencode(".png", np.full((48, 64), 9, np.uint8))[1].tobytes()), 422,
         "depth"),
        ("float64 npy", with_depth(_npy(np.ones((48, 64))), encoding="npy", depth_scale=1.0), 422, "depth"),
        ("pickled npy", with_depth(_npy(np.array([{"a": 1}], dtype=object), allow_pickle=True), encoding=None), 415,
         "depth"),
        ("raw size wrong", with_depth(bytes(100), encoding="16UC1", width=64, height=48), 400, "depth"),
        ("raw without size", with_depth(bytes(100), encoding="32FC1"), 422, "depth"),
        ("pixel bomb header", with_depth(_png_header_only(100_000, 100_000)), 413, "depth"),
        ("rgb size mismatch", {**good, "rgb": {"data": kit.b64(kit.png8(rgb[:100, :100])), "encoding": "png"}}, 422,
         "rgb"),
        ("rgb 16-bit", {**good, "rgb": {"data": kit.b64(png), "encoding": "png"}}, 422, "rgb"),
        ("all-invalid depth", with_depth(kit.png16(np.zeros_like(depth))), 422, "depth"),
        ("negative fx", {**good, "intrinsics": {**K, "fx": -1}}, 422, "intrinsics.fx"),
        ("zero fy", {**good, "intrinsics": {**K, "fy": 0}}, 422, "intrinsics.fy"),
        ("K[0] == 0", {**good, "intrinsics": {"K": [0, 0, 320, 0, 471, 240, 0, 0, 1]}}, 422, "intrinsics"),
        ("K too short", {**good, "intrinsics": {"K": [474, 0, 320]}}, 422, "intrinsics.K"),
        ("no intrinsics", {k: v for k, v in good.items() if k != "intrinsics"}, 422, "intrinsics"),
        ("intrinsics width", {**good, "intrinsics": {**K, "width": 1280}}, 422, "intrinsics.width"),
        ("non-rigid extrinsics", {**good, "extrinsics": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, 422,
         "extrinsics"),
        ("3x3 extrinsics", {**good, "extrinsics": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, 422, "extrinsics.0"),
        ("unknown mode", {**good, "options": {"mode": "thermal"}}, 422, "options.mode"),
        ("mode not loaded", {**good, "options": {"mode": "grey_depth"}}, 422, "options.mode"),
        ("rgbd without rgb", {**{k: v for k, v in good.items() if k != "rgb"}, "options": {"mode": "rgbd"}}, 422,
         "rgb"),
        ("roi outside", {**good, "options": {"roi": [600, 400, 100, 100]}}, 422, "options.roi"),
        ("top_k zero", {**good, "options": {"top_k": 0}}, 422, "options.top_k"),
        ("table_z without extrinsics", {**{k: v for k, v in good.items() if k != "extrinsics"},
                                        "options": {"table_z": 0.0}}, 422, "options.table_z"),
    ]


NAMES = [
    "truncated png", "not base64", "wrong format", "encoding lies", "unknown encoding", "8-bit depth png",
    "float64 npy", "pickled npy", "raw size wrong", "raw without size", "pixel bomb header", "rgb size mismatch",
    "rgb 16-bit", "all-invalid depth", "negative fx", "zero fy", "K[0] == 0", "K too short", "no intrinsics",
    "intrinsics width", "non-rigid extrinsics", "3x3 extrinsics", "unknown mode", "mode not loaded",
    "rgbd without rgb", "roi outside", "top_k zero", "table_z without extrinsics",
]


@pytest.fixture(scope="module")
def cases(kit, scene):
    return {name: (body, status, field) for name, body, status, field in _cases(kit, scene)}


def test_every_case_is_parametrized(cases):
    assert sorted(cases) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_bad_input_gets_documented_error_naming_field(client, cases, name):
    body, status, field = cases[name]
    r = client.post("/grasp", json=body)
    assert r.status_code == status, r.text
    error = r.json()["error"]
    assert error["field"] == field, error
    assert error["code"] and error["message"]


def test_nan_intrinsics_are_422(client, cases):
    body = cases["negative fx"][0]
    raw = json.dumps({**body, "intrinsics": {**body["intrinsics"], "fx": float("nan")}}, allow_nan=True)
    r = client.post("/grasp", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert r.json()["error"]["field"] == "intrinsics.fx"


@pytest.mark.parametrize(
    ("body", "status"),
    [
        (b"", 400),
        (b"\x89PNG garbage", 400),
        (b"[1, 2, 3]", 400),
        (b"[" * 5000 + b"]" * 5000, 400),
        (b'{"depth": ' * 3000 + b"}" * 3000, 400),
    ],
)
def test_malformed_json_is_400(client, body, status):
    r = client.post("/grasp", content=body, headers={"content-type": "application/json"})
    assert r.status_code == status, r.text
    assert r.json()["error"]["code"] == "malformed"


def test_unsupported_media_type_is_415(client):
    r = client.post("/grasp", content=b"depth=1", headers={"content-type": "application/x-www-form-urlencoded"})
    assert r.status_code == 415
    assert r.json()["error"]["field"] == "content-type"


def test_multipart_errors_name_the_part(client, kit, scene):
    depth, rgb, K, T = scene
    r = client.post("/grasp", files={"depth": ("d.png", kit.png16(depth))})
    assert r.status_code == 422 and r.json()["error"]["field"] == "request"
    r = client.post("/grasp", **kit.multipart(kit.png16(depth), None, {"intrinsics": {"fx": 0}}))
    assert r.status_code == 422 and r.json()["error"]["field"].startswith("request.intrinsics")
    r = client.post("/grasp", files={"depth": ("d.png", b"x")}, data={"request": "{not json"})
    assert r.status_code == 400 and r.json()["error"]["field"] == "request"
    r = client.post("/grasp", content=b"--abc\r\nContent-Disposition: form-data; name=\"depth\"\r\n\r\nxx",
                    headers={"content-type": "multipart/form-data; boundary=abc"})
    assert r.status_code == 400
    r = client.post("/grasp", content=b"--abc--", headers={"content-type": "multipart/form-data"})
    assert r.status_code == 400 and r.json()["error"]["field"] == "content-type"


def test_unknown_route_and_method_use_error_shape(client):
    assert client.get("/nope").json()["error"]["code"] == "not_found"
    r = client.get("/grasp")
    assert r.status_code == 405 and r.json()["error"]["code"] == "method_not_allowed"
