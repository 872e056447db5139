"""The one wrapper around PyBullet used by the dataset generator and the closed-loop harness.

Every pybullet call of the simulation goes through `Physics`, bound to its own client id, so two
simulations can live in one process and the solver settings (1/240 s step, 150 solver iterations)
are set in one place. This module knows nothing about grasps, cameras or datasets.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p
import pybullet_data
from scipy.spatial.transform import Rotation

Vec3 = Sequence[float]
Quat = Sequence[float]


@dataclass(frozen=True)
class PhysicsConfig:
    """Solver settings the working PyBullet grasp harnesses converge on."""

    time_step_s: float = 1.0 / 240.0
    solver_iterations: int = 150
    gravity_mps2: float = -9.81
    gui: bool = False


@dataclass(frozen=True)
class Part:
    """One primitive or mesh of a compound body, placed in the body frame (metres)."""

    shape: str  # "box", "cylinder" (along the body z axis) or "mesh"
    half_extents: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0
    length: float = 0.0
    mesh_path: str = ""
    mesh_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    vertices: tuple[tuple[float, float, float], ...] = ()  # "mesh" collision given as a convex hull's points

    @staticmethod
    def box(sx: float, sy: float, sz: float, x: float = 0.0, y: float = 0.0, z: float = 0.0,
            yaw: float = 0.0) -> Part:
        """A box of full sizes sx x sy x sz centred at (x, y, z), turned by `yaw` about the body's z axis."""
        orientation = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        return Part("box", half_extents=(sx / 2, sy / 2, sz / 2), position=(x, y, z), orientation=orientation)


_SHAPE_TYPES = {"box": p.GEOM_BOX, "cylinder": p.GEOM_CYLINDER, "mesh": p.GEOM_MESH}


def _shape_arrays(parts: Sequence[Part]) -> dict:
    return {
        "shapeTypes": [_SHAPE_TYPES[q.shape] for q in parts],
        "halfExtents": [q.half_extents for q in parts],
        "radii": [q.radius for q in parts],
        "lengths": [q.length for q in parts],
        "fileNames": [q.mesh_path for q in parts],
        "meshScales": [q.mesh_scale for q in parts],
    }


@dataclass(frozen=True)
class Pose:
    """Position (m) and quaternion (x, y, z, w) of a body in the world (= robot base) frame."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    @staticmethod
    def from_matrix(T: np.ndarray) -> Pose:
        T = np.asarray(T, float)
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        return Pose(tuple(float(x) for x in T[:3, 3]), tuple(float(x) for x in q))

    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(self.orientation).as_matrix()
        T[:3, 3] = self.position
        return T

    def __mul__(self, other: Pose) -> Pose:
        """Composition: `(a * b).matrix() == a.matrix() @ b.matrix()`."""
        return Pose.from_matrix(self.matrix() @ other.matrix())


class Physics:
    """A PyBullet client with the project's solver settings; use as a context manager."""

    def __init__(self, config: PhysicsConfig | None = None) -> None:
        self.config = config or PhysicsConfig()
        self.client = p.connect(p.GUI if self.config.gui else p.DIRECT)
        self.reset()

    def __enter__(self) -> Physics:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.client >= 0:
            p.disconnect(physicsClientId=self.client)
            self.client = -1

    def reset(self) -> None:
        """Empties the world and re-applies the solver settings (resetSimulation clears them)."""
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        p.setGravity(0, 0, self.config.gravity_mps2, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=self.config.time_step_s,
                                    numSolverIterations=self.config.solver_iterations,
                                    deterministicOverlappingPairs=1, physicsClientId=c)

    # ---------------------------------------------------------------- time and state
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)

    def seconds_to_steps(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.config.time_step_s)))

    def save_state(self) -> int:
        return p.saveState(physicsClientId=self.client)

    def restore_state(self, state_id: int) -> None:
        p.restoreState(stateId=state_id, physicsClientId=self.client)

    def remove_state(self, state_id: int) -> None:
        p.removeState(state_id, physicsClientId=self.client)

    # ---------------------------------------------------------------- bodies
    def load_urdf(self, path: str, pose: Pose, scale: float = 1.0, fixed: bool = False) -> int:
        return p.loadURDF(path, pose.position, pose.orientation, useFixedBase=fixed,
                          globalScaling=scale, physicsClientId=self.client)

    def create_body(self, parts: Sequence[Part], mass_kg: float, pose: Pose,
                    rgba: Sequence[float] = (0.7, 0.7, 0.7, 1.0), visual_parts: Sequence[Part] | None = None) -> int:
        """One rigid body (a single link) whose compound shape is the union of `parts`.

        `visual_parts` (default: `parts`) lets a detailed mesh be drawn over a simplified collision hull.
        """
        c = self.client
        visual_parts = parts if visual_parts is None else visual_parts
        if len(parts) == 1 and parts[0].vertices:
            q = parts[0]
            col = p.createCollisionShape(p.GEOM_MESH, vertices=[list(x) for x in q.vertices],
                                         collisionFramePosition=q.position, collisionFrameOrientation=q.orientation,
                                         physicsClientId=c)
        else:
            col = p.createCollisionShapeArray(collisionFramePositions=[q.position for q in parts],
                                              collisionFrameOrientations=[q.orientation for q in parts],
                                              physicsClientId=c, **_shape_arrays(parts))
        vis = p.createVisualShapeArray(visualFramePositions=[q.position for q in visual_parts],
                                       visualFrameOrientations=[q.orientation for q in visual_parts],
                                       rgbaColors=[list(rgba)] * len(visual_parts), physicsClientId=c,
                                       **_shape_arrays(visual_parts))
        return p.createMultiBody(mass_kg, col, vis, pose.position, pose.orientation, physicsClientId=c)

    def remove_body(self, body: int) -> None:
        p.removeBody(body, physicsClientId=self.client)

    def body_ids(self) -> list[int]:
        c = self.client
        return [p.getBodyUniqueId(i, physicsClientId=c) for i in range(p.getNumBodies(physicsClientId=c))]

    def pose(self, body: int) -> Pose:
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return Pose(tuple(pos), tuple(orn))

    def set_pose(self, body: int, pose: Pose) -> None:
        c = self.client
        p.resetBasePositionAndOrientation(body, pose.position, pose.orientation, physicsClientId=c)
        p.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0), physicsClientId=c)

    def velocity(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        lin, ang = p.getBaseVelocity(body, physicsClientId=self.client)
        return np.asarray(lin), np.asarray(ang)

    def aabb(self, body: int, link: int = -1) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = p.getAABB(body, link, physicsClientId=self.client)
        return np.asarray(lo), np.asarray(hi)

    def set_dynamics(self, body: int, link: int = -1, **kwargs: float) -> None:
        """`changeDynamics` keywords: lateralFriction, spinningFriction, mass, restitution, ..."""
        p.changeDynamics(body, link, physicsClientId=self.client, **kwargs)

    def set_colour(self, body: int, rgba: Sequence[float], link: int = -1, texture: int | None = None) -> None:
        kwargs = {"textureUniqueId": texture} if texture is not None else {}
        p.changeVisualShape(body, link, rgbaColor=list(rgba), physicsClientId=self.client, **kwargs)

    def load_texture(self, path: str) -> int:
        return p.loadTexture(path, physicsClientId=self.client)

    def mass(self, body: int, link: int = -1) -> float:
        """Mass in kg; 0 for a fixed (static) body such as the table."""
        return p.getDynamicsInfo(body, link, physicsClientId=self.client)[0]

    def closest_points(self, body_a: int, body_b: int, max_distance_m: float) -> list[tuple]:
        """Pairs of points of the two bodies nearer than `max_distance_m` where they stand now (no step taken)."""
        return p.getClosestPoints(body_a, body_b, max_distance_m, physicsClientId=self.client)

    def contacts(self, body_a: int, body_b: int, link_a: int | None = None) -> list[tuple]:
        kwargs = {} if link_a is None else {"linkIndexA": link_a}
        return p.getContactPoints(body_a, body_b, physicsClientId=self.client, **kwargs)

    # ---------------------------------------------------------------- joints and constraints
    def joint_position(self, body: int, joint: int) -> float:
        return p.getJointState(body, joint, physicsClientId=self.client)[0]

    def reset_joint(self, body: int, joint: int, position: float) -> None:
        p.resetJointState(body, joint, position, 0.0, physicsClientId=self.client)

    def drive_joint_velocity(self, body: int, joint: int, velocity: float, max_force: float) -> None:
        p.setJointMotorControl2(body, joint, p.VELOCITY_CONTROL, targetVelocity=velocity, force=max_force,
                                physicsClientId=self.client)

    def drive_joint_position(self, body: int, joint: int, position: float, max_force: float) -> None:
        p.setJointMotorControl2(body, joint, p.POSITION_CONTROL, targetPosition=position, force=max_force,
                                physicsClientId=self.client)

    def fix_to_world(self, body: int, pose: Pose, max_force: float) -> int:
        """A fixed constraint from `body`'s base to a world pose; move it with `move_constraint`."""
        cid = p.createConstraint(body, -1, -1, -1, p.JOINT_FIXED, (0, 0, 0), (0, 0, 0), pose.position,
                                 childFrameOrientation=pose.orientation, physicsClientId=self.client)
        p.changeConstraint(cid, maxForce=max_force, physicsClientId=self.client)
        return cid

    def move_constraint(self, constraint: int, pose: Pose, max_force: float) -> None:
        p.changeConstraint(constraint, jointChildPivot=pose.position, jointChildFrameOrientation=pose.orientation,
                           maxForce=max_force, physicsClientId=self.client)

    def gear(self, body: int, joint_a: int, joint_b: int, ratio: float, max_force: float) -> int:
        """Couples two joints of one body so that they move together (ratio -1: mirrored fingers)."""
        cid = p.createConstraint(body, joint_a, body, joint_b, p.JOINT_GEAR, (1, 0, 0), (0, 0, 0), (0, 0, 0),
                                 physicsClientId=self.client)
        p.changeConstraint(cid, gearRatio=ratio, erp=0.1, maxForce=max_force, physicsClientId=self.client)
        return cid

    # ---------------------------------------------------------------- rendering
    def render(self, width: int, height: int, view: Sequence[float], projection: Sequence[float],
               light_direction: Vec3 | None = None, shadow: bool = False
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """TinyRenderer image: rgb uint8 HxWx3, raw depth buffer float32 HxW, segmentation int32 HxW."""
        kwargs = {"lightDirection": list(light_direction)} if light_direction is not None else {}
        _, _, rgba, depth, seg = p.getCameraImage(width, height, list(view), list(projection), shadow=int(shadow),
                                                  renderer=p.ER_TINY_RENDERER, physicsClientId=self.client,
                                                  **kwargs)
        rgb = np.asarray(rgba, np.uint8).reshape(height, width, 4)[:, :, :3].copy()
        return rgb, np.asarray(depth, np.float32).reshape(height, width), np.asarray(seg, np.int32).reshape(height,
                                                                                                            width)
