"""Plausibility of a decoded frame: values each valid on their own that together describe no real camera.

A depth scale off by a factor of 1000, a principal point half a frame away or a camera kilometres from the robot
base would give a grasp anyway, confidently wrong. Each check answers 422 naming the field to fix.
"""

from __future__ import annotations

import numpy as np

from service.errors import invalid

# how far outside the frame the principal point may lie, in frame sizes (real lenses: well inside)
PRINCIPAL_MARGIN = 0.5


def check_depth_range(depth_m: np.ndarray, valid: np.ndarray, max_depth_m: float, scale_field: str | None) -> None:
    """Some reading must lie within max_depth_m; scale_field names the depth scale the client sent, if any."""
    nearest = float(depth_m[valid].min())
    if nearest > max_depth_m:
        hint = " (check depth_scale: metres per stored unit)" if scale_field else ""
        raise invalid(f"every depth reading is beyond {max_depth_m:g} m (nearest {nearest:.3g} m){hint}",
                      scale_field or "depth", "implausible_depth")


def check_principal_point(cx: float, cy: float, width: int, height: int, k_given: bool) -> None:
    for name, value, size, k_index in (("cx", cx, width, 2), ("cy", cy, height, 5)):
        if not -PRINCIPAL_MARGIN * size <= value <= (1 + PRINCIPAL_MARGIN) * size:
            field = f"intrinsics.K[{k_index}]" if k_given else f"intrinsics.{name}"
            raise invalid(f"principal point {name} = {value:g} px is far outside the {width}x{height} frame",
                          field, "implausible_intrinsics")


def check_translation(T: np.ndarray, max_translation_m: float) -> None:
    distance = float(np.linalg.norm(T[:3, 3]))
    if distance > max_translation_m:
        raise invalid(f"the camera is {distance:.3g} m from the base (limit {max_translation_m:g} m)", "extrinsics",
                      "implausible_extrinsics")


# the surface the objects stand on lies within this height of the robot's base on any real cell (tables, bins,
# shelves, the floor under a mobile base)
MAX_SUPPORT_OFFSET_M = 2.0


def check_support_height(T_base_camera: np.ndarray, support_camera: np.ndarray, depth_scale: float | None,
                         scale_field: str) -> None:
    """The support found in the depth must lie where the extrinsics allow a table to be: a depth unit off by a
    factor of ten puts it metres below the base while the camera hangs half a metre above it. The message names
    the depth scale that would bring the support to the base's height."""
    p = T_base_camera[:3, :3] @ support_camera
    support_z = float(p[2] + T_base_camera[2, 3])
    if abs(support_z) <= MAX_SUPPORT_OFFSET_M:
        return
    factor = -float(T_base_camera[2, 3]) / float(p[2]) if abs(p[2]) > 1e-9 else float("nan")
    used = f"{depth_scale:g}" if depth_scale is not None else "the default"
    hint = ""
    if np.isfinite(factor) and factor > 0:
        suggestion = f"{depth_scale * factor:.3g}" if depth_scale is not None else f"{factor:.3g} x the default"
        hint = f"; depth_scale {suggestion} would put it at the base's height"
    raise invalid(f"the surface the objects stand on reads {support_z:.2f} m from the base's height with "
                  f"depth_scale {used} (limit {MAX_SUPPORT_OFFSET_M:g} m): check depth_scale, metres per stored "
                  f"unit{hint}", scale_field, "implausible_depth_scale")
