"""A simulated RGB-D camera like the Intel RealSense SR300 (640x480, fx ~ 474, fy ~ 471).

Renders through `Physics.render` with an OpenGL projection built from the pinhole intrinsics
(`service.camera.Pinhole`, the service's own camera model), so a point projects to the same pixel in the image
and with the written intrinsics; depth is linearised with the projection's own near/far, which gives depth along
the optical axis (not ray length).
Frames follow the project conventions: camera = optical frame (x right, y down, z forward) and
`T_base_camera` maps camera points to the base frame. Depth noise is applied elsewhere (`noise.py`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.camera import Pinhole
from sim_harness.physics import Physics

# Optical frame -> OpenGL camera frame (x right, y up, looking along -z).
_OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


SR300 = Pinhole(fx=474.0, fy=471.0, cx=320.0, cy=240.0, width=640, height=480)  # nominal: the training camera


@dataclass(frozen=True)
class CameraConfig:
    intrinsics: Pinhole = SR300
    near_m: float = 0.05
    far_m: float = 2.0
    shadow: bool = True


@dataclass
class Frame:
    """One rendered view: images plus the calibration needed to use them."""

    rgb: np.ndarray  # H x W x 3 uint8, R, G, B
    depth_m: np.ndarray  # H x W float32, along the optical axis, clean
    segmentation: np.ndarray  # H x W int32, PyBullet body id per pixel (-1: nothing)
    intrinsics: Pinhole
    T_base_camera: np.ndarray  # 4 x 4


def look_at_pose(target: np.ndarray, height_m: float, tilt_rad: float = 0.0, tilt_azimuth_rad: float = 0.0,
                 yaw_rad: float = 0.0) -> np.ndarray:
    """`T_base_camera` of a camera `height_m` above the table plane through `target`, aimed at it.

    With zero tilt and yaw the camera looks straight down with x = base +x, y = base -y. The tilt
    moves the camera off the vertical towards `tilt_azimuth_rad`; the yaw turns it about its axis.
    """
    target = np.asarray(target, float)
    offset = height_m * np.tan(tilt_rad)
    position = target + np.array([offset * np.cos(tilt_azimuth_rad), offset * np.sin(tilt_azimuth_rad), height_m])
    z = target - position
    z /= np.linalg.norm(z)
    x = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
    x -= np.dot(x, z) * z
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = position
    return T


def projection_matrix(intr: Pinhole, near_m: float, far_m: float) -> np.ndarray:
    """OpenGL projection of a pinhole camera, for pixel centres at integer (u, v).

    The +1 on cy is TinyRenderer's row flip (row = H - 1 - y), measured with markers to < 0.1 px.
    """
    w, h = intr.width, intr.height
    return np.array([
        [2 * intr.fx / w, 0.0, 1 - 2 * intr.cx / w, 0.0],
        [0.0, 2 * intr.fy / h, 2 * (intr.cy + 1) / h - 1, 0.0],
        [0.0, 0.0, -(far_m + near_m) / (far_m - near_m), -2 * far_m * near_m / (far_m - near_m)],
        [0.0, 0.0, -1.0, 0.0],
    ])


def linearise_depth(buffer: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """OpenGL depth buffer -> metric depth along the optical axis."""
    return (far_m * near_m / (far_m - (far_m - near_m) * buffer)).astype(np.float32)


def project(points_base: np.ndarray, intr: Pinhole, T_base_camera: np.ndarray) -> np.ndarray:
    """Base-frame points N x 3 -> pixels N x 2 (u, v) and their depth N, stacked as N x 3."""
    pts = np.atleast_2d(points_base)
    return intr.project((np.linalg.inv(T_base_camera) @ np.c_[pts, np.ones(len(pts))].T).T[:, :3])


def deproject(u: np.ndarray, v: np.ndarray, depth_m: np.ndarray, intr: Pinhole,
              T_base_camera: np.ndarray) -> np.ndarray:
    """Pixels and depths -> base-frame points N x 3: the harness knows where its camera is, the service may not."""
    cam = intr.deproject(*(np.atleast_1d(np.asarray(a, float)) for a in (u, v, depth_m)))
    return cam @ T_base_camera[:3, :3].T + T_base_camera[:3, 3]


def render(physics: Physics, T_base_camera: np.ndarray, config: CameraConfig = CameraConfig(),
           light_direction: np.ndarray | None = None) -> Frame:
    """Renders RGB, clean metric depth and segmentation from `T_base_camera`."""
    intr = config.intrinsics
    view = np.linalg.inv(T_base_camera @ _OPTICAL_TO_GL)
    proj = projection_matrix(intr, config.near_m, config.far_m)
    rgb, buffer, seg = physics.render(intr.width, intr.height, view.T.ravel(), proj.T.ravel(),
                                      light_direction=light_direction, shadow=config.shadow)
    return Frame(rgb, linearise_depth(buffer, config.near_m, config.far_m), seg, intr, np.array(T_base_camera))
