"""A settled scene is at rest: what the camera sees is where the robot finds it.

Round bodies lying on their side (cylinders, mugs) rolled on a table without rolling resistance for more than 10 s
at up to 7 cm/s, so a trial's frame showed the object where it no longer was when the fingers arrived; the trials
counted that as the planner's `collision` though the robot never touched it."""

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from client.result import parse_grasp
from sim_harness.camera import look_at_pose
from sim_harness.catalogue import ObjectSpec, object_set
from sim_harness.clutter_scene import ClutterSceneConfig, build_clutter
from sim_harness.objects import ObjectLoader
from sim_harness.oracle import grasp_response, oracle_grasp
from sim_harness.physics import Part, Physics, Pose
from sim_harness.report import PUSH_M, failure_cause
from sim_harness.robot import make_robot
from sim_harness.scene import build_scene
from sim_harness.trial_scenes import draw_trial_scene
from sim_harness.trials import TrialConfig, TrialRunner, table_z_in_base

ROUND = [s for s in object_set("adversarial")
         if s.object_id.split("/")[1].rsplit("_", 1)[0] in ("mug", "lying_cylinder")]
TRIAL_S = 2.0  # from the frame to the fingers closing, longer than a trial's approach and descent


@contextmanager
def _oracle_grasp_on(spec: ObjectSpec, robot_kind: str) -> Iterator[tuple]:
    """(runner, robot, body, resting pose, grasp): `spec` settled alone on the table and the oracle's grasp on it as
    the wire returns it (camera 45 cm above), for a trial execution to be judged."""
    runner = TrialRunner(None, [spec], TrialConfig(robot=robot_kind))
    try:
        physics = runner.physics
        body = build_scene(physics, runner.loader, [spec], np.random.default_rng(0)).objects[0].body
        robot = make_robot(robot_kind, physics)
        request = {"intrinsics": {"fx": 474, "fy": 471, "cx": 320, "cy": 240},
                   "extrinsics": (np.linalg.inv(robot.base.matrix()) @ look_at_pose(np.zeros(3), 0.45)).tolist()}
        g = parse_grasp(grasp_response(oracle_grasp(physics, body, robot.base), request)["grasps"][0])
        yield runner, robot, body, physics.pose(body), g
    finally:
        runner.close()


@pytest.mark.parametrize("layout", ["table", "bin"])
def test_round_bodies_lying_on_their_side_stay_where_the_frame_saw_them(layout):
    moved = []
    with Physics() as physics:
        loader = ObjectLoader()
        for index, spec in enumerate(ROUND):
            seed = [0, 350, index]
            scene = build_scene(physics, loader, [spec], np.random.default_rng(seed),
                                layout=draw_trial_scene(layout, seed).layout)
            body = scene.objects[0].body
            before = np.array(physics.pose(body).position)
            physics.step(physics.seconds_to_steps(TRIAL_S))
            moved.append(float(np.linalg.norm(np.array(physics.pose(body).position) - before)))
    assert len(moved) == 16
    assert max(moved) < 0.002, [f"{s.object_id}: {m * 1000:.0f} mm" for s, m in zip(ROUND, moved, strict=True)
                               if m >= 0.002]


def test_an_object_that_moves_before_the_hand_descends_fails_as_moved_not_as_a_collision():
    """Where a scene is not at rest after all, the trials say so instead of blaming the grasp."""
    cube = ObjectSpec("simple/cube_4", parts=(Part("box", half_extents=(0.02, 0.02, 0.02)),))
    with _oracle_grasp_on(cube, "floating") as (runner, robot, body, start, g):
        x, y, z = start.position
        runner.physics.set_pose(body, Pose((x + 0.03, y, z), start.orientation))  # pushed away after the frame
        record = {"success": False, "centre_on_object": True,
                  **runner.execute(robot, body, g, table_z_in_base(robot), start)}
    assert record["moved_before_descent_m"] > PUSH_M and not record["success"]
    assert failure_cause(record) == "moved"


@pytest.mark.parametrize("robot_kind", ["panda", "floating"])
@pytest.mark.parametrize("turned", [False, True])
def test_a_finger_that_comes_down_on_the_object_is_a_collision_not_a_slip(robot_kind, turned):
    """A bar turned along the closing line after the frame: the fingers, opened to its width plus the margin, come
    down on its top and press it into the table without pushing it aside; the failure is the fingers', a
    `collision`, where it had read as a `slipped` grasp (the jaws touch the bar when they close)."""
    bar = ObjectSpec("simple/bar", parts=(Part("box", half_extents=(0.05, 0.012, 0.012)),))
    with _oracle_grasp_on(bar, robot_kind) as (runner, robot, body, start, g):
        if turned:
            quarter = Rotation.from_euler("z", 90, degrees=True) * Rotation.from_quat(start.orientation)
            runner.physics.set_pose(body, Pose(start.position, tuple(quarter.as_quat())))
        record = {"centre_on_object": True, **runner.execute(robot, body, g, table_z_in_base(robot), start)}
    assert record["finger_on_top"] == turned
    assert record["success"] != turned
    assert failure_cause(record) == ("collision" if turned else None)


def test_a_pile_is_at_rest_when_its_first_frame_is_taken():
    """Objects that rolled off the workspace are removed after the pile settles; what leant on them moved on once
    they were gone (2 to 7 cm in these rounds of the adversarial piles of 10, seed 7), so the first frame showed a
    scene that was not there. The pile now settles again after each removal."""
    specs = object_set("adversarial")
    cfg = ClutterSceneConfig()
    moved = {}
    with Physics() as physics:
        loader = ObjectLoader()
        for index in (7, 8, 12, 15, 16):
            scene = build_clutter(physics, loader, specs, "pile", 10, np.random.default_rng([7, index]), None, cfg)
            before = {o.spec.object_id: np.array(physics.pose(o.body).position) for o in scene.objects}
            physics.step(physics.seconds_to_steps(TRIAL_S))
            for o in scene.objects:
                moved[(index, o.spec.object_id)] = float(np.linalg.norm(physics.pose(o.body).position
                                                                         - before[o.spec.object_id]))
    assert max(moved.values()) < 0.005, {k: round(v, 3) for k, v in moved.items() if v >= 0.005}
