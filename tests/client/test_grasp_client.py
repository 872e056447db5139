import asyncio
import base64
import json

import cv2
import httpx
import numpy as np
import pytest

from client import (
    AsyncGraspClient,
    GraspClient,
    GraspServiceError,
    InvalidInputError,
    PayloadTooLargeError,
    ResponseFormatError,
    RetryPolicy,
    ServiceUnavailableError,
    ServiceUnreachableError,
    UnauthorizedError,
)

FAST = RetryPolicy(retries=2, backoff_s=0.0)


def client_with(handler, **kwargs) -> GraspClient:
    return GraspClient("http://svc", transport=httpx.MockTransport(handler), retry=FAST, **kwargs)


def test_multipart_sends_raw_image_parts_and_request_json(frame, camera, ok_response, multipart_parts):
    depth, rgb = frame
    K, T = camera
    seen = []

    def handler(request):
        seen.append(request)
        return ok_response(request)

    with client_with(handler) as c:
        c.predict(depth, K, T, rgb, top_k=3, table_z=None)
    request = seen[0]
    assert request.url.path == "/v1/grasp"
    assert request.headers["content-type"].startswith("multipart/form-data")
    parts = multipart_parts(request)
    meta = json.loads(parts["request"])
    assert meta == {"depth_scale": 0.001, "encoding": "png", "rgb_encoding": "png", "intrinsics": K,
                    "extrinsics": T, "options": {"top_k": 3}}
    mm = cv2.imdecode(np.frombuffer(parts["depth"], np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(mm, np.rint(depth * 1000).astype(np.uint16))
    colour = cv2.imdecode(np.frombuffer(parts["rgb"], np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    np.testing.assert_array_equal(colour, rgb)


def test_json_wire_carries_base64_images_with_encoding(frame, camera, ok_response):
    depth, _ = frame
    K, _ = camera
    seen = []

    def handler(request):
        seen.append(json.loads(request.content))
        return ok_response(request)

    with client_with(handler, wire="json", depth_encoding="npy") as c:
        c.predict(depth, K)
    body = seen[0]
    assert body["depth"]["encoding"] == "npy" and body["depth"]["depth_scale"] == 1.0
    assert "rgb" not in body and "extrinsics" not in body
    assert base64.b64decode(body["depth"]["data"]).startswith(b"\x93NUMPY")


def test_response_is_parsed_into_typed_fields(frame, camera, ok_response):
    depth, rgb = frame
    K, T = camera
    with client_with(ok_response) as c:
        result = c.predict(depth, K, T, rgb)
    g = result.best
    assert g is not None and g.valid and g.quality == pytest.approx(0.93)
    assert (g.pixel.u, g.pixel.width_px) == (32.5, 21.0)
    assert g.robot.quaternion == (0.0, 1.0, 0.0, 0.0) and g.robot.approach == (0.0, 0.0, -1.0)
    assert g.camera.z == pytest.approx(0.42)
    assert result.model.mode == "rgbd" and result.frame == "base" and result.request_id == "req-1"
    assert result.timing.total_ms == pytest.approx(37.4) and result.timing.round_trip_ms > 0


def test_503_is_retried_honouring_retry_after(frame, camera, ok_response, multipart_parts):
    depth, _ = frame
    K, _ = camera
    calls = []

    def handler(request):
        calls.append(request)
        if len(calls) < 3:
            return httpx.Response(503, headers={"Retry-After": "0"},
                                  json={"error": {"code": "busy", "message": "at capacity", "field": None}})
        return ok_response(request)

    with client_with(handler) as c:
        assert c.predict(depth, K).best is not None
    assert len(calls) == 3
    assert multipart_parts(calls[0]) == multipart_parts(calls[2])  # the same request is resent


def test_503_after_last_retry_raises_service_unavailable(frame, camera):
    depth, _ = frame
    K, _ = camera
    calls = []

    def handler(request):
        calls.append(1)
        return httpx.Response(503, headers={"Retry-After": "0"},
                              json={"error": {"code": "not_ready", "message": "warming up", "field": None}})

    with client_with(handler) as c, pytest.raises(ServiceUnavailableError) as info:
        c.predict(depth, K)
    assert len(calls) == FAST.retries + 1
    assert info.value.code == "not_ready"


@pytest.mark.parametrize("status,cls", [(422, InvalidInputError), (413, PayloadTooLargeError),
                                        (401, UnauthorizedError), (418, GraspServiceError)])
def test_error_status_maps_to_exception_with_service_body(frame, camera, status, cls):
    depth, _ = frame
    K, _ = camera
    body = {"error": {"code": "bad_intrinsics", "message": "fx must be positive", "field": "intrinsics.fx"}}
    calls = []

    def handler(request):
        calls.append(1)
        return httpx.Response(status, json=body, headers={"X-Request-ID": "r9"})

    with client_with(handler) as c, pytest.raises(cls) as info:
        c.predict(depth, K)
    err = info.value
    assert type(err) is cls and len(calls) == 1  # client errors are not retried
    assert (err.status_code, err.code, err.field, err.request_id) == (status, "bad_intrinsics", "intrinsics.fx", "r9")
    assert "fx must be positive" in str(err)


def test_error_without_contract_body_keeps_the_text(frame, camera):
    depth, _ = frame
    K, _ = camera
    with client_with(lambda r: httpx.Response(502, text="upstream gone")) as c, \
            pytest.raises(GraspServiceError) as info:
        c.predict(depth, K)
    assert info.value.message == "upstream gone" and info.value.code == "502"


def test_200_that_breaks_the_contract_is_reported(frame, camera):
    depth, _ = frame
    K, _ = camera
    with client_with(lambda r: httpx.Response(200, json={"grasps": [{"quality": 1}]})) as c, \
            pytest.raises(ResponseFormatError):
        c.predict(depth, K)


def test_refused_connection_is_retried_then_reported(frame, camera):
    depth, _ = frame
    K, _ = camera
    calls = []

    def handler(request):
        calls.append(1)
        raise httpx.ConnectError("refused", request=request)

    with client_with(handler) as c, pytest.raises(ServiceUnreachableError):
        c.predict(depth, K)
    assert len(calls) == FAST.retries + 1


def test_api_key_is_sent_as_header(frame, camera, ok_response):
    depth, _ = frame
    K, _ = camera
    seen = []

    def handler(request):
        seen.append(request.headers.get("x-api-key"))
        return ok_response(request)

    with client_with(handler, api_key="s3cret") as c:
        c.predict(depth, K)
    assert seen == ["s3cret"]


def test_mismatched_rgb_size_fails_before_any_request(frame, camera):
    depth, rgb = frame
    K, _ = camera
    with client_with(lambda r: pytest.fail("no request expected")) as c, pytest.raises(ValueError):
        c.predict(depth, K, rgb=rgb[:10])


def test_async_client_retries_and_parses(frame, camera, grasp_body):
    depth, rgb = frame
    K, T = camera
    calls = []

    async def handler(request):
        calls.append(1)
        if len(calls) == 1:
            return httpx.Response(503, headers={"Retry-After": "0"}, json={"error": {"code": "busy", "message": ""}})
        return httpx.Response(200, json=grasp_body(0.4))

    async def run():
        async with AsyncGraspClient("http://svc", transport=httpx.MockTransport(handler), retry=FAST) as c:
            return await c.predict(depth, K, T, rgb)

    result = asyncio.run(run())
    assert len(calls) == 2 and result.best.quality == pytest.approx(0.4)
