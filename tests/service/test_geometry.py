"""Base-frame grasps from synthetic peaks: a known 3-D grasp is projected into the image, a model whose output
maps peak there is served, and the answer must match the grasp to 1 mm and 1 degree."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from service.geometry import Pinhole, centre_depth, rigid_transform, to_robot, validity
from service.postprocess import PixelGrasp
from service.preprocess import PreprocessConfig, choose_crop

W, H = 640, 480
CAM = Pinhole(474.0, 471.0, 318.5, 241.0)


def camera_pose(tilt_deg: float, height: float) -> np.ndarray:
    """T_base_camera looking down at (0.5, 0, 0), tilted about base x by tilt_deg."""
    down = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])  # optical z = base -z
    R = Rotation.from_euler("x", tilt_deg, degrees=True).as_matrix() @ down
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.array([0.5, 0.0, 0.0]) - R @ np.array([0.0, 0.0, height])  # optical axis hits (0.5, 0, 0)
    return T


def known_grasp(T: np.ndarray, model_rc: tuple[int, int], depth: float, yaw_hint: float, width_m: float):
    """A 3-D grasp centred on a model-pixel (so the map peak is exact) with its closing axis normal to the
    optical axis; returns the grasp and how it appears in the frame (pixel centre, angle, width_px)."""
    crop = choose_crop(np.zeros((H, W), np.float32), PreprocessConfig(), 474.0)
    u, v = crop.model_to_frame(model_rc[1], model_rc[0])
    p_cam = CAM.deproject(u, v, depth)
    R, t = T[:3, :3], T[:3, 3]
    approach = R[:, 2]
    hint = np.array([math.cos(yaw_hint), math.sin(yaw_hint), 0.0])
    x_axis = hint - approach * (hint @ approach)
    x_axis /= np.linalg.norm(x_axis)
    centre = R @ p_cam + t
    fingers_cam = [R.T @ (centre + s * width_m / 2 * x_axis - t) for s in (-1, 1)]
    (ua, va), (ub, vb) = [(CAM.fx * p[0] / p[2] + CAM.cx, CAM.fy * p[1] / p[2] + CAM.cy) for p in fingers_cam]
    angle = math.atan2(-(vb - va), ub - ua)
    width_px = math.hypot(ub - ua, vb - va)
    return centre, x_axis, approach, angle, width_px, crop


@pytest.mark.parametrize(
    ("tilt_deg", "yaw_hint_deg", "model_rc"),
    [(0.0, 30.0, (140, 170)), (0.0, 100.0, (152, 152)), (25.0, -60.0, (120, 180)), (-35.0, 10.0, (200, 100))],
)
def test_synthetic_peak_gives_known_base_grasp(tmp_path, kit, tilt_deg, yaw_hint_deg, model_rc):
    T = camera_pose(tilt_deg, 0.5)
    depth_at_centre = 0.47
    centre, x_axis, approach, angle, width_px, crop = known_grasp(
        T, model_rc, depth_at_centre, math.radians(yaw_hint_deg), 0.05
    )
    kit.build_model(tmp_path, "peak", "depth", q=kit.peak_map(*model_rc), angle=angle, width_px=width_px * crop.scale)
    depth = np.full((H, W), depth_at_centre, np.float32)
    body = kit.json_body(depth, None, {"fx": CAM.fx, "fy": CAM.fy, "cx": CAM.cx, "cy": CAM.cy}, T.tolist())
    with kit.make_client(tmp_path) as client:
        r = client.post("/grasp", json=body)
    assert r.status_code == 200, r.text
    g = r.json()["grasps"][0]
    robot = g["robot"]
    assert np.allclose([robot["x"], robot["y"], robot["z"]], centre, atol=1e-3)
    assert robot["width_m"] == pytest.approx(0.05, abs=1e-3)
    expected_yaw = (math.atan2(x_axis[1], x_axis[0]) + math.pi / 2) % math.pi - math.pi / 2
    assert abs(robot["yaw"] - expected_yaw) < math.radians(1)
    assert -math.pi / 2 <= robot["yaw"] < math.pi / 2
    assert np.allclose(robot["approach"], approach, atol=1e-6)
    axes = Rotation.from_quat(robot["quaternion"]).as_matrix()
    assert np.allclose(axes[:, 2], approach, atol=1e-6)
    assert abs(abs(axes[:, 0] @ x_axis) - 1) < 1e-4  # x = closing axis (either finger first)
    assert math.atan2(axes[1, 0], axes[0, 0]) == pytest.approx(robot["yaw"], abs=1e-6)  # and it points along yaw
    assert np.allclose(axes[:, 1], np.cross(axes[:, 2], axes[:, 0]), atol=1e-6)


@pytest.mark.parametrize("angle_deg", [95.0, -95.0, 90.0, 180.0, -179.0, 45.0])
def test_yaw_wraps_to_half_open_interval(angle_deg):
    T = rigid_transform([[1, 0, 0, 0.5], [0, -1, 0, 0], [0, 0, -1, 0.5], [0, 0, 0, 1]])
    g = PixelGrasp(u=320, v=240, angle=math.radians(angle_deg), width_px=50, quality=1)
    r = to_robot(g, 0.5, Pinhole(500, 500, 320, 240), T)
    assert -math.pi / 2 <= r.yaw < math.pi / 2
    wrapped = (math.radians(angle_deg) + math.pi / 2) % math.pi - math.pi / 2  # top-down: yaw = image angle
    assert r.yaw == pytest.approx(wrapped, abs=1e-9)
    x_axis = Rotation.from_quat(r.quaternion).as_matrix()[:, 0]
    assert math.atan2(x_axis[1], x_axis[0]) == pytest.approx(r.yaw, abs=1e-9)


def test_straight_down_identity_quaternion_axes():
    T = rigid_transform([[1, 0, 0, 0.5], [0, -1, 0, 0], [0, 0, -1, 0.5], [0, 0, 0, 1]])
    r = to_robot(PixelGrasp(320, 240, 0.0, 100, 1.0), 0.5, Pinhole(500, 500, 320, 240), T)
    assert np.allclose(r.position, [0.5, 0, 0])
    assert np.allclose(r.approach, [0, 0, -1])
    assert np.allclose(Rotation.from_quat(r.quaternion).as_matrix(), np.diag([1, -1, -1]))
    assert r.width_m == pytest.approx(0.1)


@pytest.mark.parametrize(
    "matrix",
    [
        [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],  # scaled
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]],  # reflection, det -1
        [[1, 0.01, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],  # sheared past 1e-3
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]],  # not homogeneous
    ],
)
def test_non_rigid_extrinsics_are_refused(matrix):
    with pytest.raises(ValueError):
        rigid_transform(matrix)


def test_rigid_within_tolerance_is_accepted():
    R = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R + 2e-4
    rigid_transform(T)


def test_centre_depth_is_median_of_valid_and_widens_over_holes():
    depth = np.full((100, 100), 0.5, np.float32)
    depth[48:53, 48:53] = 0.0
    depth[50, 50] = np.nan
    assert centre_depth(depth, 50, 50, 5) == pytest.approx(0.5)
    depth[45:56, 45:56] = 0.3
    depth[47, 47] = 9.0  # one spike does not move a median
    assert centre_depth(depth, 50, 50, 5) == pytest.approx(0.3)
    assert centre_depth(np.zeros((20, 20), np.float32), 10, 10, 5) is None


def test_validity_follows_algorithm_1():
    box = ([0.3, -0.2, -0.05], [0.7, 0.2, 0.3])
    assert validity(np.array([0.5, 0.0, 0.03]), box, 0.0) is None
    assert validity(np.array([0.9, 0.0, 0.03]), box, 0.0) == "outside_workspace"
    assert validity(np.array([0.5, 0.0, -0.01]), box, 0.0) == "below_table"
    assert validity(np.array([0.5, 0.0, 0.0]), None, 0.0) == "below_table"
    assert validity(np.array([0.5, 0.0, 0.03]), box, 0.0, width_m=0.09, max_width_m=0.08) == "too_wide"
    assert validity(np.array([0.5, 0.0, 0.03]), box, 0.0, width_m=0.07, max_width_m=0.08) is None


def test_quaternion_from_matrix_is_scipys_with_its_signs():
    from service.geometry import quaternion_from_matrix

    rotations = Rotation.random(500, random_state=3).as_matrix()
    special = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for R in [*rotations, *special]:  # every branch: trace largest, and each diagonal entry largest
        assert np.allclose(quaternion_from_matrix(R), Rotation.from_matrix(R).as_quat(), atol=1e-12)
