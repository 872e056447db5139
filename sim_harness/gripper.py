"""Floating parallel-jaw gripper (max opening 8 cm) for labelling grasps and for closed-loop trials.

The recipe is the one that behaves in PyBullet: a free base dragged by a fixed constraint that is
updated every step (max force 300 N), the two fingers coupled by a gear constraint (ratio -1) and
closed by velocity control capped at ~20 N, and base pose, velocity and fingers reset after every
`restoreState` (saved states do not hold constraint targets). It does not decide where to grasp.

Gripper frame: z = approach (palm towards fingertips), x = closing axis, y = z cross x. Poses given
to this class are TCP poses: the point midway between the fingertips.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from service.gripper import PANDA
from sim_harness.physics import Physics, Pose

URDF = Path(__file__).parent / "assets" / "parallel_jaw.urdf"
FINGER_JOINTS = (0, 1)
PARK = Pose((0.0, 0.0, 2.0))  # above any camera used here, so never in view


@dataclass(frozen=True)
class GripperConfig:
    """Geometry must match `assets/parallel_jaw.urdf`; forces are what a small electric gripper exerts."""

    max_opening_m: float = PANDA.max_opening_m
    finger_length_m: float = 0.06  # palm face to fingertip
    finger_width_m: float = PANDA.pad_width_m  # pad size across the closing axis: the "jaw size" of a grasp rectangle
    pad_friction: float = 1.0
    close_force_n: float = 20.0
    close_speed_mps: float = 0.2
    base_max_force_n: float = 300.0


def tcp_pose(centre: np.ndarray, approach: np.ndarray, closing: np.ndarray) -> Pose:
    """Gripper pose with z = approach and x = closing (made orthogonal to z), per the conventions."""
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    x = np.asarray(closing, float) - np.dot(closing, z) * z
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = centre
    return Pose.from_matrix(T)


class Gripper:
    """A loaded gripper; create it once per world, before `Physics.save_state`."""

    def __init__(self, physics: Physics, config: GripperConfig | None = None,
                 park: Pose = PARK) -> None:
        self.physics = physics
        self.config = config or GripperConfig()
        self._tcp_offset = Pose((0.0, 0.0, -self.config.finger_length_m))
        self.body = physics.load_urdf(str(URDF), park * self._tcp_offset)
        for link in FINGER_JOINTS:
            physics.set_dynamics(self.body, link, lateralFriction=self.config.pad_friction,
                                 spinningFriction=0.002)
        self.gear = physics.gear(self.body, FINGER_JOINTS[0], FINGER_JOINTS[1], ratio=-1.0, max_force=100.0)
        self.constraint = physics.fix_to_world(self.body, park * self._tcp_offset, self.config.base_max_force_n)
        self.target = park
        self.reset(park, self.config.max_opening_m)

    def reset(self, tcp: Pose, opening_m: float) -> None:
        """Teleports the open gripper to `tcp` (call after every restoreState)."""
        base = tcp * self._tcp_offset
        self.physics.set_pose(self.body, base)
        half = float(np.clip(opening_m, 0.0, self.config.max_opening_m)) / 2
        for j in FINGER_JOINTS:
            self.physics.reset_joint(self.body, j, half)
            self.physics.drive_joint_position(self.body, j, half, self.config.close_force_n)
        self.target = tcp
        self.physics.move_constraint(self.constraint, base, self.config.base_max_force_n)

    def opening(self) -> float:
        return sum(self.physics.joint_position(self.body, j) for j in FINGER_JOINTS)

    def tcp(self) -> Pose:
        return self.physics.pose(self.body) * Pose((0.0, 0.0, self.config.finger_length_m))

    def move_to(self, tcp: Pose, duration_s: float) -> None:
        """Drags the constraint target linearly (slerp for rotation) from the last target to `tcp`."""
        steps = self.physics.seconds_to_steps(duration_s)
        start = self.target
        p0, p1 = np.asarray(start.position), np.asarray(tcp.position)
        rotations = Rotation.from_quat([start.orientation, tcp.orientation])
        turning = rotations[0].inv() * rotations[1]
        if turning.magnitude() > 1e-6:
            rotations = Slerp([0.0, 1.0], rotations)(np.linspace(0.0, 1.0, steps + 1))
        else:
            rotations = Rotation.from_quat(np.repeat([tcp.orientation], steps + 1, axis=0))
        quats = rotations.as_quat()
        palm_offsets = -self.config.finger_length_m * rotations.as_matrix()[:, :, 2]
        for i in range(1, steps + 1):
            s = i / steps
            base = Pose(tuple(p0 + s * (p1 - p0) + palm_offsets[i]), tuple(quats[i]))
            self.physics.move_constraint(self.constraint, base, self.config.base_max_force_n)
            self.physics.step()
        self.target = tcp

    def hold(self, duration_s: float) -> None:
        self.physics.step(self.physics.seconds_to_steps(duration_s))

    def close(self, duration_s: float) -> float:
        """Force-limited closing; returns the opening reached (near 0: nothing between the pads)."""
        for j in FINGER_JOINTS:
            self.physics.drive_joint_velocity(self.body, j, -self.config.close_speed_mps, self.config.close_force_n)
        self.physics.step(self.physics.seconds_to_steps(duration_s))
        return self.opening()

    def touching(self, body: int) -> tuple[bool, bool]:
        """Whether each finger touches `body`."""
        return tuple(bool(self.physics.contacts(self.body, body, link_a=j)) for j in FINGER_JOINTS)
