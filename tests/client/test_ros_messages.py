"""ROS message fields to the service's inputs and back, without any ROS library."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from client import ros_messages as rm
from client.result import parse_grasp

S = rm.NS_PER_S


def test_16uc1_stays_millimetres_and_row_padding_is_dropped():
    mm = np.arange(12, dtype="<u2").reshape(3, 4) + 400
    rows = np.hstack([mm.view(np.uint8), np.full((3, 6), 255, np.uint8)])  # 6 bytes of padding a row
    depth, scale = rm.depth_from_image("16UC1", 3, 4, rows.shape[1], False, rows.tobytes())
    assert scale == 0.001 and depth.dtype == np.uint16 and np.array_equal(depth, mm)


def test_big_endian_32fc1_is_read_as_metres():
    m = np.array([[0.4, 0.5], [np.nan, 0.6]], ">f4")
    depth, scale = rm.depth_from_image("32FC1", 2, 2, 8, True, m.tobytes())
    assert scale is None and depth.dtype == np.float32
    assert np.allclose(depth, m.astype(np.float32), equal_nan=True)


def test_unknown_encoding_and_short_data_are_refused_by_name():
    with pytest.raises(rm.BagFormatError, match="'8UC1'"):
        rm.depth_from_image("8UC1", 2, 2, 2, False, bytes(4))
    with pytest.raises(rm.BagFormatError, match="too short"):
        rm.depth_from_image("16UC1", 2, 2, 4, False, bytes(6))


def test_bgr8_and_bgra8_become_rgb():
    rgb = np.array([[[10, 20, 30], [40, 50, 60]]], np.uint8)
    assert np.array_equal(rm.colour_from_image("bgr8", 1, 2, 6, rgb[..., ::-1].tobytes()), rgb)
    bgra = np.concatenate([rgb[..., ::-1], np.full((1, 2, 1), 255, np.uint8)], axis=2)
    assert np.array_equal(rm.colour_from_image("bgra8", 1, 2, 8, bgra.tobytes()), rgb)


def test_compressed_depth_16uc1_and_quantised_32fc1():
    mm = np.array([[400, 0], [450, 1000]], np.uint16)
    png = cv2.imencode(".png", mm)[1].tobytes()
    header = np.array([0], "<i4").tobytes() + np.array([0.0, 0.0], "<f4").tobytes()
    depth, scale = rm.depth_from_compressed("16UC1; compressedDepth png", header + png)
    assert scale == 0.001 and np.array_equal(depth, mm)
    # image_transport's 32FC1 defaults: z0 = 100, depth_max = 10 m, a = z0 (z0 + 1), b = 1 - a / depth_max;
    # q = a / z + b, 0 = no reading
    a = np.float32(100.0 * 101.0)
    b = np.float32(1.0 - a / 10.0)
    z = np.array([[0.4, 0.0], [0.5, 0.9]], np.float32)
    q = np.where(z > 0, np.rint(a / np.where(z > 0, z, 1) + b), 0).astype(np.uint16)
    header = np.array([0], "<i4").tobytes() + np.array([a, b], "<f4").tobytes()
    depth, scale = rm.depth_from_compressed("32FC1; compressedDepth png", header + cv2.imencode(".png", q)[1].tobytes())
    assert scale is None and depth[0, 1] == 0 and np.allclose(depth[z > 0], z[z > 0], atol=2e-3)


def test_compressed_colour_is_decoded_to_rgb():
    rgb = np.zeros((4, 4, 3), np.uint8)
    rgb[..., 0] = 250
    png = cv2.imencode(".png", rgb[..., ::-1])[1].tobytes()
    assert np.array_equal(rm.colour_from_compressed("rgb8; png compressed bgr8", png), rgb)


def _tf(parent, child, sec, xyz, q=(0, 0, 0, 1), static=False):
    return rm.TransformRecord(parent, child, int(sec * S), tuple(map(float, xyz)), tuple(map(float, q)), static)


def test_lookup_chains_up_and_down_the_tree():
    tree = rm.TransformTree()
    tree.add(_tf("base", "arm", 0, (1, 0, 0), static=True))
    tree.add(_tf("arm", "cam", 0, (0, 0, 1), (1, 0, 0, 0), static=True))  # turned 180 degrees about x
    tree.add(_tf("base", "table", 0, (0, 2, 0), static=True))
    t_table_cam = tree.lookup("table", "cam", 5 * S)
    assert np.allclose(t_table_cam @ [0, 0, 0.5, 1], [1, -2, 0.5, 1])  # 0.5 m along the camera's z is down
    assert np.allclose(tree.lookup("cam", "table", 0) @ t_table_cam, np.eye(4))


def test_dynamic_transforms_interpolate_and_refuse_to_extrapolate_far():
    tree = rm.TransformTree(tolerance_ns=S // 10)
    half_turn_z = (0, 0, 1, 0)
    tree.add(_tf("base", "arm", 3, (2, 0, 0), half_turn_z))
    tree.add(_tf("base", "arm", 1, (0, 0, 0)))  # out of order on purpose
    t = tree.lookup("base", "arm", 2 * S)
    assert np.allclose(t[:3, 3], [1, 0, 0]) and np.allclose(t[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-9)
    assert np.allclose(tree.lookup("base", "arm", 3 * S + S // 20)[:3, 3], [2, 0, 0])
    with pytest.raises(rm.TransformError, match="'base' to 'arm'.* not at 4.000 s"):
        tree.lookup("base", "arm", 4 * S)


def test_unconnected_frames_name_both_and_the_known_ones():
    tree = rm.TransformTree()
    tree.add(_tf("base_link", "cam", 0, (0, 0, 0), static=True))
    with pytest.raises(rm.TransformError, match="no transform from 'world' to 'cam'.*base_link, cam"):
        tree.lookup("world", "cam", 0)


def test_nearest_pairs_within_tolerance_only():
    stamps = [10, 20, 40]
    assert rm.nearest(stamps, 24, 5) == 1 and rm.nearest(stamps, 31, 5) is None and rm.nearest([], 1, 5) is None
    assert rm.nearest(stamps, 36, 5) == 2


def test_stamps_read_ros1_and_ros2_time():
    assert rm.stamp_ns(SimpleNamespace(sec=3, nanosec=7)) == rm.stamp_ns(SimpleNamespace(secs=3, nsecs=7)) == 3 * S + 7
    assert rm.stamp_dict(3 * S + 7) == {"sec": 3, "nanosec": 7}


def test_pose_is_the_best_valid_grasp_and_markers_draw_each_grasp_at_its_width(grasp_body):
    g = grasp_body()["grasps"][0]
    invalid = parse_grasp({**g, "valid": False, "reason": "edge"})
    valid = parse_grasp(g)
    assert rm.best_valid([invalid, valid]) is valid and rm.best_valid([invalid]) is None
    pose = rm.pose_stamped(valid, "base_link", 2 * S)
    assert pose["header"] == {"stamp": {"sec": 2, "nanosec": 0}, "frame_id": "base_link"}
    assert pose["pose"]["orientation"] == {"x": 0.0, "y": 1.0, "z": 0.0, "w": 0.0}
    markers = rm.marker_array([valid, invalid], "base_link", 0)["markers"]
    assert [m["action"] for m in markers] == [rm.MARKER_DELETEALL, rm.MARKER_ADD, rm.MARKER_ADD]
    xs = [p["x"] for p in markers[1]["points"]]
    assert max(xs) - min(xs) == pytest.approx(0.054) and markers[2]["color"]["a"] == 0.5
