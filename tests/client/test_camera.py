from types import SimpleNamespace

import numpy as np
import pytest

from client.camera import Intrinsics, parse_extrinsics, parse_intrinsics

K9 = [474.0, 0.0, 320.0, 0.0, 471.0, 240.0, 0.0, 0.0, 1.0]


def test_plain_dict_is_taken_as_is():
    assert parse_intrinsics({"fx": 474, "fy": 471, "cx": 320, "cy": 240}) == Intrinsics(474, 471, 320, 240)


def test_ros1_camera_info_uppercase_k_with_size():
    info = {"header": {}, "height": 480, "width": 640, "distortion_model": "plumb_bob",
            "D": [0.0] * 5, "K": K9, "R": [1, 0, 0, 0, 1, 0, 0, 0, 1], "P": K9[:3] + [0] + K9[3:6] + [0, 0, 0, 1, 0]}
    k = parse_intrinsics(info)
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (474, 471, 320, 240, 640, 480)
    assert k.to_wire() == {"fx": 474, "fy": 471, "cx": 320, "cy": 240, "width": 640, "height": 480}


def test_ros2_camera_info_message_object_lowercase_k():
    msg = SimpleNamespace(k=np.array(K9), width=640, height=480, d=[])
    k = parse_intrinsics(msg)
    assert (k.fx, k.cy, k.width) == (474, 240, 640)


def test_unset_size_in_camera_info_is_ignored():
    k = parse_intrinsics({"K": K9, "width": 0, "height": 0})
    assert k.width is None and "width" not in k.to_wire()


def test_three_by_three_matrix_accepted():
    assert parse_intrinsics(np.array(K9).reshape(3, 3)) == Intrinsics(474, 471, 320, 240)


@pytest.mark.parametrize("bad", [
    {"fx": -1, "fy": 471, "cx": 320, "cy": 240},
    {"fx": float("nan"), "fy": 471, "cx": 320, "cy": 240},
    {"fx": 474, "cx": 320, "cy": 240},
    {"K": [1, 2, 3]},
    {"width": 640},
])
def test_unusable_intrinsics_are_rejected_before_upload(bad):
    with pytest.raises(ValueError):
        parse_intrinsics(bad)


def test_extrinsics_must_be_four_by_four_and_finite():
    assert parse_extrinsics(np.eye(4)) == np.eye(4).tolist()
    assert parse_extrinsics(None) is None
    with pytest.raises(ValueError):
        parse_extrinsics(np.eye(3))
    with pytest.raises(ValueError):
        parse_extrinsics(np.full((4, 4), np.inf))
