"""The rendered camera obeys the project conventions: markers land where the written calibration says."""
import numpy as np
import pytest

from sim_harness import camera
from sim_harness.physics import Part, Physics, Pose

MARKERS = [(0.05, 0.03, 0.02), (-0.08, 0.06, 0.0), (0.10, -0.09, 0.05), (0.0, 0.0, 0.0)]


@pytest.fixture(scope="module")
def physics():
    with Physics() as ph:
        yield ph


@pytest.mark.parametrize("tilt_deg, yaw", [(0.0, 0.0), (5.0, 0.9), (3.0, -2.0)])
def test_marker_at_known_base_point_projects_to_its_pixel(physics, tilt_deg, yaw):
    physics.reset()
    bodies = [physics.create_body([Part("box", half_extents=(0.008, 0.008, 0.0002))], 0.0, Pose(m)) for m in MARKERS]
    T = camera.look_at_pose(np.array([0.01, 0.0, 0.0]), 0.45, np.deg2rad(tilt_deg), 0.7, yaw)
    frame = camera.render(physics, T, camera.CameraConfig(shadow=False))
    for body, marker in zip(bodies, MARKERS, strict=True):
        vs, us = np.nonzero(frame.segmentation == body)
        u, v, z = camera.project(np.array(marker), frame.intrinsics, frame.T_base_camera)[0]
        assert abs(us.mean() - u) < 0.5 and abs(vs.mean() - v) < 0.5
        # Depth is along the optical axis: deprojecting the marker's pixels lands on the marker.
        points = camera.deproject(us, vs, frame.depth_m[vs, us], frame.intrinsics, frame.T_base_camera)
        assert np.allclose(points.mean(0), marker, atol=1.5e-3)


def test_top_down_pose_follows_the_optical_frame_convention():
    T = camera.look_at_pose(np.zeros(3), 0.45)
    assert np.allclose(T[:3, :3], [[1, 0, 0], [0, -1, 0], [0, 0, -1]])
    assert np.allclose(T[:3, 3], [0, 0, 0.45])
    tilted = camera.look_at_pose(np.zeros(3), 0.5, np.deg2rad(5), 1.0, 0.3)
    R = tilted[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.isclose(tilted[2, 3], 0.5)


def test_intrinsics_default_to_an_sr300():
    intr = camera.CameraConfig().intrinsics
    assert (intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy) == (640, 480, 474.0, 471.0, 320.0, 240.0)
