"""The robot that executes grasps in closed-loop trials: a Franka Panda from pybullet_data, or the floating gripper.

Both expose the same small interface (`Robot`) in terms of TCP poses in the robot base frame: the point midway
between the fingertips with z = approach and x = closing axis (the conventions' gripper frame), so a trial never
knows which it drives. The base sits at `base` in the world, so grasps must come back in the base frame, not the
simulator's, for trials to succeed: the frames are tested, not assumed.
The Panda moves by inverse kinematics and joint position control; its reachability check is the workspace test
of the paper's Algorithm 1, with what any arm's motion planner adds: the pose must be kinematically reachable and
keep the arm and hand off the fixed bodies around (the 20 cm hand does not fit everywhere in a bin). This module
plans no grasps and reads no images.

PyBullet's kinematics queries (IK, link state) are not in `Physics`, which wraps the simulation for every user;
they are called here, on the same client, because only the arm needs them.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import pybullet as p
import pybullet_data
from scipy.spatial.transform import Rotation

from service.gripper import PANDA
from sim_harness.gripper import FINGER_JOINTS, Gripper, GripperConfig
from sim_harness.physics import Physics, Pose

PANDA_URDF = "franka_panda/panda.urdf"
PANDA_ARM_JOINTS = tuple(range(7))
PANDA_FINGER_JOINTS = (9, 10)
PANDA_EE_LINK = 11  # panda_grasptarget
PANDA_FINGER_MESH = Path(pybullet_data.getDataPath()) / "franka_panda" / "meshes" / "collision" / "finger.obj"
PANDA_FINGER_JOINT_Z_M = 0.0584  # panda.urdf: finger joints' origin in the hand frame
PANDA_EE_Z_M = 0.105  # panda.urdf: panda_grasptarget in the hand frame
ON_TOP_COS = math.cos(math.radians(45))  # `pressing_from_above`: a contact normal this near the vertical
URDF_MESH_MARGIN_M = 0.001  # PyBullet keeps a URDF's convex hulls this far outside their vertices


def mesh_reach_m(path: Path) -> float:
    """Largest z of an OBJ's vertices: how far a finger reaches beyond its joint.

    Read from the vertices because PyBullet's AABB is padded by about 4 mm, which once put the TCP 2.8 mm beyond
    the fingertips' contact surface and every Panda grasp that much higher than the labeller's.
    """
    return max(float(line.split()[3]) for line in path.read_text().splitlines() if line.startswith("v "))


# the fingertips' contact surface is this far past panda_grasptarget (8.2 mm)
PANDA_TIP_BEYOND_EE_M = PANDA_FINGER_JOINT_Z_M + mesh_reach_m(PANDA_FINGER_MESH) + URDF_MESH_MARGIN_M - PANDA_EE_Z_M
# panda_grasptarget closes along its y axis; the conventions' gripper frame closes along x.
_CONVENTION_TO_PANDA = Pose((0.0, 0.0, -PANDA_TIP_BEYOND_EE_M),
                            tuple(Rotation.from_euler("z", -90, degrees=True).as_quat()))
_PANDA_TO_CONVENTION = Pose.from_matrix(np.linalg.inv(_CONVENTION_TO_PANDA.matrix()))
_TURN_HALF = Pose((0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))  # pi about the approach axis


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box in the base frame (metres) where the robot may put its TCP."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]

    def contains(self, point: np.ndarray) -> bool:
        return bool(np.all(np.asarray(point) >= self.min) and np.all(np.asarray(point) <= self.max))

    def to_wire(self) -> dict[str, list[float]]:
        """The /grasp `options.workspace` object."""
        return {"min": list(self.min), "max": list(self.max)}


# The robot stands behind the table (whose centre is the world origin), facing +x: table centre = base (0.5, 0, 0).
DEFAULT_BASE = Pose((-0.5, 0.0, 0.0))
DEFAULT_WORKSPACE = Workspace((0.25, -0.35, -0.01), (0.75, 0.35, 0.60))
FLOATING_HOME = Pose((0.31, 0.0, 0.47), (1.0, 0.0, 0.0, 0.0))  # where the Panda's hand rests, pointing down
ROBOT_KINDS = ("panda", "floating")


class Robot(Protocol):
    """What a grasp trial needs from a robot, in TCP poses in its base frame."""

    base: Pose  # the base frame's pose in the world
    home: Pose  # TCP at rest, out of the camera's view
    workspace: Workspace
    max_opening_m: float

    def reset_home(self, opening_m: float | None = None) -> None:
        """Teleport to the home pose, fingers at `opening_m` (default fully open); call after `restoreState`."""

    def reachable(self, tcp: Pose) -> bool:
        """Whether the TCP can be placed at this pose (inside the workspace, kinematically reachable, and for an
        arm, with its links clear of the fixed surroundings: table, floor, bin walls)."""

    def move_to(self, tcp: Pose, duration_s: float) -> None:
        """Straight-line TCP motion from the last target."""

    def close(self, duration_s: float) -> float:
        """Force-limited closing; returns the opening reached."""

    def opening(self) -> float: ...

    def tcp(self) -> Pose: ...

    def touching(self, body: int) -> tuple[bool, bool]:
        """Whether each finger touches `body`."""

    def finger_on_top(self, bodies: Sequence[int]) -> bool:
        """Whether a finger rests on one of `bodies` from above (`pressing_from_above`)."""


@dataclass(frozen=True)
class PandaConfig:
    """Home pose with the hand pointing down, out of the view of a camera above the table centre."""

    home_joints: tuple[float, ...] = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
    arm_force_nm: tuple[float, ...] = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)  # URDF effort limits
    max_opening_m: float = PANDA.max_opening_m
    close_force_n: float = 20.0
    finger_friction: float = 1.0
    control_every_steps: int = 4  # IK at 60 Hz along a motion
    settle_s: float = 0.25  # after a motion, let the joint controllers converge
    ik_iterations: int = 200
    reach_tolerance_m: float = 0.01
    reach_tolerance_rad: float = 0.05
    workspace: Workspace = DEFAULT_WORKSPACE


class PandaRobot:
    """Franka Panda with its base at world pose `base`; IK on panda_grasptarget, joint position control.

    Loaded without self-collision: link 6 touches the hand permanently and grasps would go 2 cm off.
    """

    def __init__(self, physics: Physics, base: Pose, config: PandaConfig | None = None):
        self.physics = physics
        self.base = base
        self._world_to_base = Pose.from_matrix(np.linalg.inv(base.matrix()))
        self.config = config or PandaConfig()
        self.workspace = self.config.workspace
        self.max_opening_m = self.config.max_opening_m
        self.body = physics.load_urdf(PANDA_URDF, base, fixed=True)
        info = [p.getJointInfo(self.body, j, physicsClientId=physics.client) for j in PANDA_ARM_JOINTS]
        self._lower = np.array([i[8] for i in info])
        self._upper = np.array([i[9] for i in info])
        for link in PANDA_FINGER_JOINTS:
            physics.set_dynamics(self.body, link, lateralFriction=self.config.finger_friction,
                                 spinningFriction=0.002, frictionAnchor=1)
        self._set_joints(np.asarray(self.config.home_joints))
        self.home = self._world_to_base * self._ee_pose() * _PANDA_TO_CONVENTION
        self._target = self.home
        self.reset_home()

    # ------------------------------------------------------------------ kinematics
    def _ee_pose(self) -> Pose:
        state = p.getLinkState(self.body, PANDA_EE_LINK, computeForwardKinematics=True,
                               physicsClientId=self.physics.client)
        return Pose(tuple(state[4]), tuple(state[5]))

    def _ik(self, tcp: Pose) -> np.ndarray:
        """Arm joints for a TCP pose, seeded from the current joints, biased towards the home posture."""
        ee = self.base * self._nearer_twin(tcp) * _CONVENTION_TO_PANDA
        solution = p.calculateInverseKinematics(
            self.body, PANDA_EE_LINK, ee.position, ee.orientation,
            lowerLimits=self._lower.tolist(), upperLimits=self._upper.tolist(),
            jointRanges=(self._upper - self._lower).tolist(), restPoses=list(self.config.home_joints),
            maxNumIterations=self.config.ik_iterations, residualThreshold=1e-5, physicsClientId=self.physics.client)
        return np.clip(np.asarray(solution[: len(PANDA_ARM_JOINTS)]), self._lower, self._upper)

    def _set_joints(self, q: np.ndarray) -> None:
        for j, qj in zip(PANDA_ARM_JOINTS, q, strict=True):
            self.physics.reset_joint(self.body, j, float(qj))

    def _command(self, q: np.ndarray) -> None:
        for j, qj, force in zip(PANDA_ARM_JOINTS, q, self.config.arm_force_nm, strict=True):
            self.physics.drive_joint_position(self.body, j, float(qj), force)

    # ------------------------------------------------------------------ Robot interface
    def tcp(self) -> Pose:
        return self._world_to_base * self._ee_pose() * _PANDA_TO_CONVENTION

    def _nearer_twin(self, tcp: Pose) -> Pose:
        """Of a grasp and the same grasp turned by pi about the approach, the one nearer the home hand yaw.

        A parallel-jaw grasp is symmetric; picking the twin keeps joint 7 inside its limits.
        """
        twin = tcp * _TURN_HALF
        home = Rotation.from_quat(self.home.orientation)
        turns = [float((home.inv() * Rotation.from_quat(pose.orientation)).magnitude()) for pose in (tcp, twin)]
        return tcp if turns[0] <= turns[1] else twin

    def reset_home(self, opening_m: float | None = None) -> None:
        self._set_joints(np.asarray(self.config.home_joints))
        self._command(np.asarray(self.config.home_joints))
        half = float(np.clip(self.max_opening_m if opening_m is None else opening_m, 0.0, self.max_opening_m)) / 2
        for j in PANDA_FINGER_JOINTS:
            self.physics.reset_joint(self.body, j, half)
            self.physics.drive_joint_position(self.body, j, half, self.config.close_force_n)
        self._target = self.tcp()

    def reachable(self, tcp: Pose) -> bool:
        """Workspace box, then IK from home refined on a scratch copy of the state, checked by forward kinematics,
        with the arm there clear of every fixed body (the fingers as they are now: fully open before a grasp)."""
        if not self.workspace.contains(tcp.position):
            return False
        state = self.physics.save_state()
        try:
            self._set_joints(np.asarray(self.config.home_joints))
            for _ in range(3):
                q = self._ik(tcp)
                self._set_joints(q)
            reached = self.tcp()
            clear = self._clear_of_fixed_bodies()
        finally:
            self.physics.restore_state(state)
            self.physics.remove_state(state)
        goal = self._nearer_twin(tcp)
        position_error = np.linalg.norm(np.subtract(reached.position, goal.position))
        turn = Rotation.from_quat(reached.orientation).inv() * Rotation.from_quat(goal.orientation)
        return bool(clear and position_error <= self.config.reach_tolerance_m
                    and turn.magnitude() <= self.config.reach_tolerance_rad)

    def _clear_of_fixed_bodies(self) -> bool:
        """Whether no link but the base (mounted where it stands) touches a fixed body where the arm stands now."""
        fixed = [b for b in self.physics.body_ids() if b != self.body and self.physics.mass(b) == 0.0]
        return not any(point[3] != -1 for b in fixed for point in self.physics.closest_points(self.body, b, 0.0))

    def move_to(self, tcp: Pose, duration_s: float) -> None:
        tcp = self._nearer_twin(tcp)  # before interpolating, so no waypoint flips to the other twin
        steps = self.physics.seconds_to_steps(duration_s)
        start = self._target
        p0, p1 = np.asarray(start.position), np.asarray(tcp.position)
        r0, r1 = Rotation.from_quat(start.orientation), Rotation.from_quat(tcp.orientation)
        turn = (r0.inv() * r1).as_rotvec()
        every = self.config.control_every_steps
        for i in range(every, steps + every, every):
            s = min(i, steps) / steps
            waypoint = Pose(tuple(p0 + s * (p1 - p0)), tuple((r0 * Rotation.from_rotvec(s * turn)).as_quat()))
            self._command(self._ik(waypoint))
            self.physics.step(min(every, steps - i + every))
        self._target = tcp
        for _ in range(3):  # refine at the goal: one IK from a moving arm leaves millimetres
            self._command(self._ik(tcp))
            self.physics.step(self.physics.seconds_to_steps(self.config.settle_s / 3))

    def close(self, duration_s: float) -> float:
        for j in PANDA_FINGER_JOINTS:
            self.physics.drive_joint_position(self.body, j, 0.0, self.config.close_force_n)
        self.physics.step(self.physics.seconds_to_steps(duration_s))
        return self.opening()

    def opening(self) -> float:
        return sum(self.physics.joint_position(self.body, j) for j in PANDA_FINGER_JOINTS)

    def touching(self, body: int) -> tuple[bool, bool]:
        return tuple(bool(self.physics.contacts(self.body, body, link_a=j)) for j in PANDA_FINGER_JOINTS)

    def finger_on_top(self, bodies: Sequence[int]) -> bool:
        return pressing_from_above(self.physics, self.body, PANDA_FINGER_JOINTS, bodies)


class FloatingRobot:
    """The floating parallel-jaw gripper with a home pose and a workspace box: fast trials, no arm kinematics."""

    def __init__(self, physics: Physics, base: Pose, home: Pose, workspace: Workspace,
                 config: GripperConfig | None = None):
        self.physics = physics
        self.base = base
        self._world_to_base = Pose.from_matrix(np.linalg.inv(base.matrix()))
        self.home = home
        self.workspace = workspace
        self.gripper = Gripper(physics, config, park=base * home)
        self.max_opening_m = self.gripper.config.max_opening_m
        self.body = self.gripper.body

    def reset_home(self, opening_m: float | None = None) -> None:
        self.gripper.reset(self.base * self.home, self.max_opening_m if opening_m is None else opening_m)

    def reachable(self, tcp: Pose) -> bool:
        return self.workspace.contains(tcp.position)

    def move_to(self, tcp: Pose, duration_s: float) -> None:
        self.gripper.move_to(self.base * tcp, duration_s)

    def close(self, duration_s: float) -> float:
        return self.gripper.close(duration_s)

    def opening(self) -> float:
        return self.gripper.opening()

    def tcp(self) -> Pose:
        return self._world_to_base * self.gripper.tcp()

    def touching(self, body: int) -> tuple[bool, bool]:
        return self.gripper.touching(body)

    def finger_on_top(self, bodies: Sequence[int]) -> bool:
        return pressing_from_above(self.physics, self.gripper.body, FINGER_JOINTS, bodies)


def pressing_from_above(physics: Physics, hand: int, fingers: Sequence[int], bodies: Sequence[int]) -> bool:
    """Whether one of the `fingers` (links of `hand`) touches one of `bodies` where the contact normal lies within
    45 degrees of the vertical: the finger came down on the body's top. A pad that meets a side, the contact a grasp
    is made of, has a horizontal normal."""
    return any(contact[7][2] > ON_TOP_COS for body in bodies for link in fingers
               for contact in physics.contacts(hand, body, link_a=link))


def make_robot(kind: str, physics: Physics, base: Pose = DEFAULT_BASE) -> Robot:
    """`panda` or `floating`, loaded into `physics` (before its state is saved)."""
    if kind == "panda":
        return PandaRobot(physics, base)
    if kind == "floating":
        return FloatingRobot(physics, base, FLOATING_HOME, DEFAULT_WORKSPACE)
    raise ValueError(f"robot must be one of {ROBOT_KINDS}, got {kind!r}")
