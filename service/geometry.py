"""Frame-pixel grasp -> camera and robot-base grasp (position, yaw, opening, orientation, validity).

Follows the project conventions: pinhole deprojection at a robust (median) depth around the centre,
p_base = T_base_camera @ p_cam, approach = optical axis in the base frame, gripper frame z = approach,
x = closing axis, y = z x x, quaternion (x, y, z, w) as scipy's `Rotation.as_quat` gives it. The closing axis is
sign-flipped so that the quaternion and the yaw (wrapped to [-pi/2, pi/2)) describe the same grasp.

`metres_per_pixel` is the project's one pixel <-> metre conversion (labels, sampling, oracle and service use it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from service.camera import Pinhole
from service.postprocess import PixelGrasp, wrap_angle
from service.preprocess import valid_depth_mask

RIGID_TOL = 1e-3


@dataclass(frozen=True)
class RobotGrasp:
    """A grasp in the camera frame and in the output frame (base, or camera when no extrinsics were given)."""

    camera: np.ndarray
    position: np.ndarray
    yaw: float
    width_m: float
    quaternion: np.ndarray
    approach: np.ndarray


def rigid_transform(matrix: list[list[float]] | np.ndarray) -> np.ndarray:
    """T_base_camera as 4x4 float64, or ValueError when it is not a rigid motion (conventions: tol 1e-3)."""
    T = np.asarray(matrix, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError("extrinsics must be a finite 4x4 matrix")
    if np.abs(T[3] - (0, 0, 0, 1)).max() > RIGID_TOL:
        raise ValueError("extrinsics' last row must be [0, 0, 0, 1]")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > RIGID_TOL or abs(np.linalg.det(R) - 1) > RIGID_TOL:
        raise ValueError("extrinsics' rotation must be orthonormal with determinant +1")
    return T


def metres_per_pixel(angle: float, z: float, fx: float, fy: float) -> float:
    """Metres spanned by one frame pixel along an image direction (angle from +u towards -v) at depth z.

    A pixel step (cos a, -sin a) deprojects at depth z to (z cos a / fx, -z sin a / fy): exact for fx != fy.
    """
    return z * math.hypot(math.cos(angle) / fx, math.sin(angle) / fy)


def metres_to_pixels(length_m: float, angle: float, z: float, fx: float, fy: float) -> float:
    return length_m / metres_per_pixel(angle, z, fx, fy)


def pixels_to_metres(length_px: float, angle: float, z: float, fx: float, fy: float) -> float:
    return length_px * metres_per_pixel(angle, z, fx, fy)


def centre_depth(depth_m: np.ndarray, u: float, v: float, window_px: int) -> float | None:
    """Median of valid depth in a window around (u, v), widened up to 4x when the sensor left a hole there."""
    h, w = depth_m.shape
    col, row = int(round(u)), int(round(v))
    for grow in (1, 2, 4):
        half = max(1, window_px * grow // 2)
        patch = depth_m[max(0, row - half) : row + half + 1, max(0, col - half) : col + half + 1]
        good = patch[valid_depth_mask(patch)]
        if good.size:
            return float(np.median(good))
    return None


def closing_axis_camera(angle: float, cam: Pinhole) -> np.ndarray:
    """Unit closing axis in the camera frame for an image angle (from +u towards -v) at any depth."""
    axis = np.array([math.cos(angle) / cam.fx, -math.sin(angle) / cam.fy, 0.0])
    return axis / np.linalg.norm(axis)


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix: Shepperd's method from the largest of the trace and the diagonal, as scipy's
    `Rotation.from_matrix(R).as_quat()` computes it (same signs; tested), without importing scipy for one call."""
    diagonal = np.diagonal(R)
    decision = np.append(diagonal, diagonal.sum())
    quat = np.empty(4)
    i = int(np.argmax(decision))
    if i == 3:
        quat[:] = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], 1 + decision[3]
    else:
        j, k = (i + 1) % 3, (i + 2) % 3
        quat[i] = 1 - decision[3] + 2 * R[i, i]
        quat[j] = R[j, i] + R[i, j]
        quat[k] = R[k, i] + R[i, k]
        quat[3] = R[k, j] - R[j, k]
    return quat / np.linalg.norm(quat)


def to_robot(grasp: PixelGrasp, z: float, cam: Pinhole, T_base_camera: np.ndarray) -> RobotGrasp:
    """A frame-pixel grasp at depth z (metres) -> position, yaw, width, quaternion and approach in T's frame.

    The width is the frame-pixel opening deprojected at z, or, for a measured chord, the distance between its ends
    deprojected at their own depths; `with_frame_width` gives predicted metric widths their pixels first.
    """
    p_cam = cam.deproject(grasp.u, grasp.v, z)
    width_m = pixels_to_metres(grasp.width_px, grasp.angle, z, cam.fx, cam.fy)
    if grasp.end_depths_m is not None:  # the measured chord's ends, each placed at its own depth
        half_u, half_v = grasp.width_px / 2 * math.cos(grasp.angle), -grasp.width_px / 2 * math.sin(grasp.angle)
        ends = [cam.deproject(grasp.u + k * half_u, grasp.v + k * half_v, d)
                for k, d in zip((1.0, -1.0), grasp.end_depths_m, strict=True)]
        width_m = abs(float((ends[0] - ends[1]) @ closing_axis_camera(grasp.angle, cam)))  # across the approach
    R, t = T_base_camera[:3, :3], T_base_camera[:3, 3]
    approach = R @ np.array([0.0, 0.0, 1.0])
    x_axis = R @ closing_axis_camera(grasp.angle, cam)
    yaw_raw = math.atan2(x_axis[1], x_axis[0])
    yaw = float(wrap_angle(yaw_raw))
    if abs(yaw_raw - yaw) > 1e-9:
        x_axis = -x_axis  # the same grasp turned by pi, so that the quaternion's x axis points along yaw
    y_axis = np.cross(approach, x_axis)
    quaternion = quaternion_from_matrix(np.column_stack([x_axis, y_axis, approach]))
    return RobotGrasp(
        camera=p_cam,
        position=R @ p_cam + t,
        yaw=yaw,
        width_m=width_m,
        quaternion=quaternion,
        approach=approach,
    )


def with_frame_width(grasp: PixelGrasp, z: float, cam: Pinhole) -> PixelGrasp:
    """A metric model's grasp with `width_px` redone in frame pixels from its `width_m` at the grasp depth z."""
    if grasp.width_m is None:
        return grasp
    return replace(grasp, width_px=metres_to_pixels(grasp.width_m, grasp.angle, z, cam.fx, cam.fy))


def validity(
    position: np.ndarray, workspace: tuple[list[float], list[float]] | None, table_z: float | None,
    width_m: float | None = None, max_width_m: float | None = None,
) -> str | None:
    """Why a grasp is invalid by the paper's Algorithm 1 (outside the workspace, not above the table), or because
    the gripper cannot open that wide; None when it is valid."""
    if max_width_m is not None and width_m is not None and width_m > max_width_m:
        return "too_wide"
    if workspace is not None:
        lo, hi = workspace
        if any(p < a or p > b for p, a, b in zip(position, lo, hi, strict=True)):
            return "outside_workspace"
    if table_z is not None and position[2] <= table_z:
        return "below_table"
    return None
