"""The robot side alone: both robots put the TCP where they are told, in the base frame, and stay out of view."""

import numpy as np
import pybullet as p
import pytest

from sim_harness.camera import CameraConfig, look_at_pose, render
from sim_harness.gripper import tcp_pose
from sim_harness.physics import Part, Physics, Pose
from sim_harness.robot import make_robot


def top_down(x: float, y: float, z: float, yaw: float) -> Pose:
    return tcp_pose(np.array([x, y, z]), np.array([0.0, 0.0, -1.0]), np.array([np.cos(yaw), np.sin(yaw), 0.0]))


@pytest.fixture
def physics():
    with Physics() as ph:
        yield ph


@pytest.mark.parametrize("kind", ["panda", "floating"])
def test_tcp_reaches_commanded_pose_in_base_frame(physics, kind):
    robot = make_robot(kind, physics)
    goal = top_down(0.5, 0.05, 0.05, 0.6)
    robot.move_to(top_down(0.5, 0.05, 0.15, 0.6), 0.8)
    robot.move_to(goal, 0.5)
    reached = robot.tcp()
    assert np.linalg.norm(np.subtract(reached.position, goal.position)) < 0.005
    closing = np.asarray(reached.matrix())[:3, 0]
    assert abs(abs(np.dot(closing, goal.matrix()[:3, 0])) - 1) < 1e-2  # same axis; the Panda may take the twin


@pytest.mark.parametrize("kind", ["panda", "floating"])
def test_fingertips_are_at_the_tcp(physics, kind):
    """Surface to surface, as contacts see it: an AABB carries the collision margin (about 4 mm) and cannot tell."""
    robot = make_robot(kind, physics)
    slab_top = 0.01
    slab = physics.create_body([Part("box", half_extents=(0.1, 0.1, slab_top / 2))], 0.0,
                               robot.base * Pose((0.5, 0.0, slab_top / 2)))
    robot.move_to(top_down(0.5, 0.0, 0.05, 0.0), 1.0)
    gap = min(c[8] for c in p.getClosestPoints(robot.body, slab, 0.2, physicsClientId=physics.client))
    assert gap == pytest.approx(robot.tcp().position[2] - slab_top, abs=0.001)


def test_panda_reachability_is_the_workspace_and_kinematic_test(physics):
    robot = make_robot("panda", physics)
    assert robot.reachable(top_down(0.5, 0.0, 0.02, 0.0))
    assert robot.reachable(top_down(0.6, -0.2, 0.02, 1.4))
    assert not robot.reachable(top_down(1.2, 0.0, 0.02, 0.0))  # outside the workspace box
    assert not robot.reachable(Pose((0.5, 0.0, 0.05), (0.0, 0.0, 0.0, 1.0)))  # hand pointing up: no IK solution


def test_panda_takes_the_symmetric_twin_of_a_grasp_beyond_its_wrist_range(physics):
    robot = make_robot("panda", physics)
    assert robot.reachable(top_down(0.5, 0.0, 0.02, 3.0))
    robot.move_to(top_down(0.5, 0.0, 0.05, 3.0), 1.0)
    assert np.linalg.norm(np.subtract(robot.tcp().position, (0.5, 0.0, 0.05))) < 0.005


@pytest.mark.parametrize("kind", ["panda", "floating"])
@pytest.mark.parametrize("height", [0.35, 0.55])
def test_robot_at_home_is_not_in_the_camera_image(physics, kind, height):
    robot = make_robot(kind, physics)
    frame = render(physics, look_at_pose(np.zeros(3), height), CameraConfig(shadow=False))
    assert not np.any((frame.segmentation & ((1 << 24) - 1)) == robot.body)
