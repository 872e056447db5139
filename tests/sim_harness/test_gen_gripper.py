"""The floating gripper holds what fits its 8 cm opening and not what does not."""
import numpy as np
import pytest

from sim_harness.gripper import Gripper, tcp_pose
from sim_harness.labelling import FAILURES, execute_grasp
from sim_harness.physics import Part, Physics, Pose


def _box_world(physics, width_m):
    physics.reset()
    physics.create_body([Part("box", half_extents=(0.5, 0.5, 0.02))], 0.0, Pose((0.0, 0.0, -0.02)))
    box = physics.create_body([Part("box", half_extents=(width_m / 2, 0.02, 0.03))], 0.1, Pose((0.0, 0.0, 0.03)))
    physics.set_dynamics(box, lateralFriction=1.0)
    physics.step(50)
    gripper = Gripper(physics)
    return box, gripper, physics.save_state()


@pytest.mark.parametrize("width_m, holds", [(0.04, True), (0.095, False)])
def test_top_down_grasp_lifts_a_box_only_if_it_fits(width_m, holds):
    with Physics() as physics:
        box, gripper, state = _box_world(physics, width_m)
        physics.restore_state(state)
        pose = tcp_pose(np.array([0.0, 0.0, 0.035]), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
        result = execute_grasp(physics, gripper, pose, 0.08, [box])
        assert result.success is holds
        assert (result.failure is None) is holds and (holds or result.failure in FAILURES)
        if holds:
            left, right = (physics.joint_position(gripper.body, j) for j in (0, 1))
            assert abs(left - right) < 0.002  # the gear keeps the fingers mirrored
            assert abs(result.opening_m - width_m) < 0.005


def test_a_grasp_beside_the_object_is_lost_as_closing_on_nothing():
    with Physics() as physics:
        box, gripper, state = _box_world(physics, 0.04)
        physics.restore_state(state)
        pose = tcp_pose(np.array([0.0, 0.12, 0.035]), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
        result = execute_grasp(physics, gripper, pose, 0.08, [box])
        assert not result.success and result.failure == "empty"


def test_restoring_the_state_replays_a_trial_identically():
    with Physics() as physics:
        box, gripper, state = _box_world(physics, 0.05)
        pose = tcp_pose(np.array([0.005, 0.0, 0.035]), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.2, 0.0]))
        outcomes = []
        for _ in range(2):
            physics.restore_state(state)
            execute_grasp(physics, gripper, pose, 0.07, [box])
            outcomes.append(physics.pose(box))
        assert outcomes[0] == outcomes[1]


def _boxes_world(physics, boxes):
    """Boxes 3 cm deep and 6 cm high standing on a table: (centre x, width along x) each."""
    physics.reset()
    physics.create_body([Part("box", half_extents=(0.5, 0.5, 0.02))], 0.0, Pose((0.0, 0.0, -0.02)))
    bodies = []
    for x, width_m in boxes:
        body = physics.create_body([Part("box", half_extents=(width_m / 2, 0.015, 0.03))], 0.1, Pose((x, 0.0, 0.03)))
        physics.set_dynamics(body, lateralFriction=1.0)
        bodies.append(body)
    physics.step(50)
    gripper = Gripper(physics)
    return bodies, gripper, physics.save_state()


@pytest.mark.parametrize("neighbour_x, failure", [
    (0.2, None),  # far away: the grasp holds
    (0.06, "neighbour"),  # where a finger comes down: it lands on the neighbour
    (0.027, "neighbour"),  # 2 mm beside the target: both between the pads
])
def test_a_grasp_whose_fingers_meet_a_neighbour_fails(neighbour_x, failure):
    with Physics() as physics:
        bodies, gripper, state = _boxes_world(physics, [(0.0, 0.03), (neighbour_x, 0.02)])
        physics.restore_state(state)
        pose = tcp_pose(np.array([0.0, 0.0, 0.035]), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
        result = execute_grasp(physics, gripper, pose, 0.08, bodies)
        assert result.success is (failure is None) and result.failure == failure
        if failure is None:
            assert result.held_body == bodies[0]


def test_a_grasp_that_lifts_a_second_object_with_its_target_fails():
    with Physics() as physics:
        bodies, gripper, _ = _boxes_world(physics, [(0.0, 0.03)])
        rider = physics.create_body([Part("box", half_extents=(0.008, 0.008, 0.005))], 0.02, Pose((0.0, 0.0, 0.066)))
        physics.step(50)
        state = physics.save_state()
        pose = tcp_pose(np.array([0.0, 0.0, 0.03]), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
        alone = execute_grasp(physics, gripper, pose, 0.08, bodies)
        physics.restore_state(state)
        ridden = execute_grasp(physics, gripper, pose, 0.08, [*bodies, rider])
        assert alone.success and not ridden.success and ridden.failure == "neighbour"
