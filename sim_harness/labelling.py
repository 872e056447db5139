"""Labels grasp candidates by executing them with the floating gripper in the settled scene.

Each trial restores the saved state of the scene, so trials are independent and the scene the camera
saw is the scene every candidate meets. A trial approaches along the camera's optical axis, closes
with force control, lifts 10 cm, shakes for 0.5 s and succeeds when an object is still lifted and
touching a pad. In a scene of several objects the fingers must meet one object alone: a grasp whose fingers
touch a neighbour (at the end of the descent or after closing), or that lifts one with its target, fails as
`neighbour`, because a robot that drives its fingers into the next object or takes two at once has not made the
grasp it planned. The perturbation re-test (+-2 mm, +-5 deg) measures how trustworthy the labels are:
a label that flips under a tremor the robot itself has would mislead training.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from service.camera import Pinhole
from service.chord import MIN_CHORD_RELIEF_M
from service.gripper import PANDA
from sim_harness.camera import deproject
from sim_harness.grasp_sampling import ImageGrasp
from sim_harness.gripper import Gripper, tcp_pose
from sim_harness.physics import Physics, Pose


@dataclass(frozen=True)
class ExecutionConfig:
    """How the labeller (and `verify`) executes one grasp with the floating gripper; the closed-loop trials have
    their own motion (`trials.TrialConfig`) but descend alike: to the service's jaw reach, above its table floor."""

    pregrasp_m: float = 0.05  # start this far back along the approach
    grasp_depth_m: float = PANDA.jaw_reach_m  # fingertips this far beyond the surface at the centre ...
    table_clearance_m: float = MIN_CHORD_RELIEF_M  # ... but no closer to the table than this
    descend_s: float = 0.2
    close_s: float = 0.2
    lift_m: float = 0.10
    lift_s: float = 0.3
    shake_m: float = 0.01
    hold_s: float = 0.5
    min_lift_m: float = 0.06  # an object raised this much with the gripper counts as held
    empty_opening_m: float = 0.002  # pads closer than this after closing: nothing between them


# closed on nothing, touched or lifted a second object, lost while lifting, lost while shaken
FAILURES = ("empty", "neighbour", "dropped", "shaken_off")


@dataclass(frozen=True)
class TrialResult:
    success: bool
    held_body: int  # -1 when nothing was held
    opening_m: float
    failure: str | None = None  # one of FAILURES when not a success: the stage the grasp was lost in


def table_depth(u: float, v: float, intr: Pinhole, T_base_camera: np.ndarray) -> float:
    """Depth along the optical axis at which pixel (u, v)'s ray meets the table plane z = 0."""
    ray = intr.deproject(u, v, 1.0)
    return float(-T_base_camera[2, 3] / (T_base_camera[2, :3] @ ray))


def grasp_pose(grasp: ImageGrasp, intr: Pinhole, T_base_camera: np.ndarray, cfg: ExecutionConfig) -> Pose:
    """TCP pose in the base frame: fingertips `grasp_depth_m` beyond the surface, above the table."""
    tip_depth = min(grasp.surface_depth_m + cfg.grasp_depth_m,
                    table_depth(grasp.u, grasp.v, intr, T_base_camera) - cfg.table_clearance_m)
    axis = grasp.axis()
    ends = deproject([grasp.u - axis[0], grasp.u + axis[0]], [grasp.v - axis[1], grasp.v + axis[1]],
                     [tip_depth, tip_depth], intr, T_base_camera)
    centre = deproject(grasp.u, grasp.v, tip_depth, intr, T_base_camera)[0]
    return tcp_pose(centre, T_base_camera[:3, 2], ends[1] - ends[0])


def execute_grasp(physics: Physics, gripper: Gripper, tcp: Pose, opening_m: float, bodies: Sequence[int],
                  cfg: ExecutionConfig = ExecutionConfig()) -> TrialResult:
    """One top-down grasp from the current state (restore the scene first)."""
    R = Rotation.from_quat(tcp.orientation).as_matrix()
    target = np.asarray(tcp.position)
    start_z = {b: physics.pose(b).position[2] for b in bodies}
    gripper.reset(Pose(tuple(target - cfg.pregrasp_m * R[:, 2]), tcp.orientation), opening_m)
    gripper.move_to(tcp, cfg.descend_s)
    struck = _touched(gripper, bodies)
    opening = gripper.close(cfg.close_s)
    held = _touched(gripper, bodies)
    if opening < cfg.empty_opening_m or not held:
        return TrialResult(False, -1, opening, "empty")
    if len(struck | held) > 1:
        return TrialResult(False, -1, opening, "neighbour")
    lifted = target + np.array([0.0, 0.0, cfg.lift_m])
    gripper.move_to(Pose(tuple(lifted), tcp.orientation), cfg.lift_s)
    raised = [b for b in bodies if physics.pose(b).position[2] - start_z[b] > cfg.min_lift_m]
    if not raised:
        return TrialResult(False, -1, gripper.opening(), "dropped")  # no need to shake
    if len(raised) > 1:
        return TrialResult(False, -1, gripper.opening(), "neighbour")
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, 0)):
        offset = cfg.shake_m * (dx * R[:, 0] + dy * R[:, 1])
        gripper.move_to(Pose(tuple(lifted + offset), tcp.orientation), cfg.hold_s / 4)
    for b in bodies:
        if physics.pose(b).position[2] - start_z[b] > cfg.min_lift_m and any(gripper.touching(b)):
            return TrialResult(True, b, gripper.opening())
    return TrialResult(False, -1, gripper.opening(), "shaken_off")


def _touched(gripper: Gripper, bodies: Sequence[int]) -> set[int]:
    """The objects either finger touches now."""
    return {b for b in bodies if any(gripper.touching(b))}


def perturb(tcp: Pose, rng: np.random.Generator, shift_m: float = 0.002, turn_deg: float = 5.0) -> Pose:
    """The same grasp shifted across the approach axis by up to `shift_m` and turned about it."""
    R = Rotation.from_quat(tcp.orientation)
    axes = R.as_matrix()
    shift = rng.uniform(-shift_m, shift_m) * axes[:, 0] + rng.uniform(-shift_m, shift_m) * axes[:, 1]
    turn = Rotation.from_rotvec(np.deg2rad(rng.uniform(-turn_deg, turn_deg)) * axes[:, 2])
    return Pose(tuple(np.asarray(tcp.position) + shift), tuple((turn * R).as_quat()))


@dataclass
class Labels:
    grasps: list[ImageGrasp]
    success: list[bool]
    contact_opening_m: list[float]  # jaw opening after closing: the chord the pads met (positives' width label)
    poses: list[Pose]
    retest_positive: list[bool]  # outcome of perturbed re-tests of a sample of positives
    retest_negative: list[bool]


def label_grasps(physics: Physics, gripper: Gripper, state: int, grasps: Sequence[ImageGrasp], intr: Pinhole,
                 T_base_camera: np.ndarray, bodies: Sequence[int], rng: np.random.Generator, retests: int = 3,
                 cfg: ExecutionConfig = ExecutionConfig()) -> Labels:
    """Executes every candidate, then re-tests up to `retests` positives and negatives under perturbation."""
    poses = [grasp_pose(g, intr, T_base_camera, cfg) for g in grasps]
    success, openings = [], []
    for grasp, pose in zip(grasps, poses, strict=True):
        physics.restore_state(state)
        result = execute_grasp(physics, gripper, pose, grasp.opening_m, bodies, cfg)
        success.append(result.success)
        openings.append(result.opening_m)
    retest = {}
    for outcome in (True, False):
        chosen = [i for i, s in enumerate(success) if s == outcome]
        picks = rng.permutation(chosen)[:retests]
        held = []
        for i in picks:
            physics.restore_state(state)
            held.append(execute_grasp(physics, gripper, perturb(poses[i], rng), grasps[i].opening_m, bodies,
                                      cfg).success)
        retest[outcome] = held
    return Labels(list(grasps), success, openings, poses, retest[True], retest[False])
