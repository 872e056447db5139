"""Depth frames of scenes as real cameras see them, for the validity tests: axis-aligned boxes standing on a
table that may end (the floor far below), seen through a pinhole from any pose. Drawn by casting one ray a pixel
against the scene's planes and boxes; no physics, so a test builds its scene in milliseconds."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FX, FY, CX, CY, WIDTH, HEIGHT = 474.0, 471.0, 320.0, 240.0, 640, 480
INTRINSICS = {"fx": FX, "fy": FY, "cx": CX, "cy": CY}


@dataclass(frozen=True)
class Box:
    """A box on the table: centre (x, y) in the base frame, sizes in metres, standing on z = base_z."""

    x: float
    y: float
    size_x: float = 0.04
    size_y: float = 0.10
    size_z: float = 0.03
    base_z: float = 0.0

    @property
    def low(self) -> np.ndarray:
        return np.array([self.x - self.size_x / 2, self.y - self.size_y / 2, self.base_z])

    @property
    def high(self) -> np.ndarray:
        return np.array([self.x + self.size_x / 2, self.y + self.size_y / 2, self.base_z + self.size_z])

    def holds(self, x: float, y: float, margin: float = 0.005) -> bool:
        (x0, y0, _), (x1, y1, _) = self.low - margin, self.high + margin
        return bool(x0 <= x <= x1 and y0 <= y <= y1)

    def chord(self, yaw: float) -> float:
        """The length of a closing line at yaw (base frame) across the box's footprint."""
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        return min(self.size_x / c if c > 1e-6 else np.inf, self.size_y / s if s > 1e-6 else np.inf)


@dataclass(frozen=True)
class Scene:
    boxes: list[Box]
    table_max_x: float = np.inf  # the table ends here; beyond it the floor
    floor_z: float = -0.70
    walls: list[Box] = field(default_factory=list)


def camera_pose(target: tuple[float, float, float], distance_m: float, tilt_deg: float = 0.0) -> np.ndarray:
    """T_base_camera (optical frame: z forward, y down) looking at `target` from `distance_m`, the optical axis
    tilted from the vertical by tilt_deg about the base's x axis."""
    t = np.deg2rad(tilt_deg)
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(t), -np.sin(t)], [0.0, np.sin(t), np.cos(t)]])
    T = np.eye(4)
    T[:3, :3] = down @ tilt
    T[:3, 3] = np.asarray(target) - T[:3, 2] * distance_m
    return T


def render_depth(scene: Scene, T: np.ndarray, noise_m: float = 0.0008, seed: int = 0) -> np.ndarray:
    """Depth in metres along the optical axis; 0 where a ray meets nothing."""
    u, v = np.meshgrid(np.arange(WIDTH, dtype=np.float64), np.arange(HEIGHT, dtype=np.float64))
    rays = np.stack([(u - CX) / FX, (v - CY) / FY, np.ones_like(u)], axis=-1) @ T[:3, :3].T  # z_cam = 1 per ray
    origin = T[:3, 3]
    nearest = np.full(u.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = -origin[2] / rays[..., 2]
        on_table = origin[0] + t_table * rays[..., 0] <= scene.table_max_x
        t_floor = (scene.floor_z - origin[2]) / rays[..., 2]
        for t, keep in ((t_table, on_table), (t_floor, ~on_table)):
            nearest = np.where(keep & (t > 0) & (t < nearest), t, nearest)
        for b in [*scene.boxes, *scene.walls]:
            t1, t2 = (b.low - origin) / rays, (b.high - origin) / rays
            enter, leave = np.minimum(t1, t2).max(axis=-1), np.maximum(t1, t2).min(axis=-1)
            hit = (enter <= leave) & (enter > 0) & (enter < nearest)
            nearest = np.where(hit, enter, nearest)
    depth = np.where(np.isfinite(nearest), nearest, 0.0)
    depth = depth + np.random.default_rng(seed).normal(0.0, noise_m, depth.shape) * (depth > 0)
    return depth.astype(np.float32)
