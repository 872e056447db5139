"""Typed view of a /grasp response.

Parsing is tolerant of added fields (the contract lets the service add them) and keeps the raw JSON,
so a newer service never breaks an older client.
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass, field
from typing import Any

_TIMING_KEYS = ("decode", "preprocess", "inference", "postprocess", "total")


@dataclass(frozen=True)
class PixelGrasp:
    """Grasp in pixels of the frame as sent; `angle` of the closing axis, counter-clockwise from +u."""

    u: float
    v: float
    angle: float
    width_px: float


@dataclass(frozen=True)
class CameraPoint:
    """Grasp centre in the camera optical frame (x right, y down, z forward), metres."""

    x: float
    y: float
    z: float


@dataclass(frozen=True)
class RobotGrasp:
    """The paper's 5D grasp (x, y, z, yaw, width_m) in the response frame, plus the full gripper pose."""

    x: float
    y: float
    z: float
    yaw: float
    width_m: float
    quaternion: tuple[float, float, float, float]
    approach: tuple[float, float, float]


@dataclass(frozen=True)
class Grasp:
    quality: float
    valid: bool
    reason: str | None
    pixel: PixelGrasp
    camera: CameraPoint | None
    robot: RobotGrasp | None


@dataclass(frozen=True)
class ModelInfo:
    name: str
    mode: str
    version: str
    sha256: str


@dataclass(frozen=True)
class Timing:
    """Server-side stages in ms (planning time as the paper defines it is `total_ms`) and the client round trip."""

    decode_ms: float
    preprocess_ms: float
    inference_ms: float
    postprocess_ms: float
    total_ms: float
    round_trip_ms: float


@dataclass(frozen=True)
class GraspResult:
    grasps: tuple[Grasp, ...]
    frame: str
    model: ModelInfo
    timing: Timing
    request_id: str | None = None
    overlay_png: bytes | None = field(default=None, repr=False)
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def best(self) -> Grasp | None:
        """Highest-quality grasp (the service sorts best first), or None when it found none."""
        return self.grasps[0] if self.grasps else None


def _floats(values: Any, n: int) -> tuple[float, ...]:
    out = tuple(float(x) for x in values)
    if len(out) != n:
        raise ValueError(f"expected {n} numbers, got {len(out)}")
    return out


def parse_grasp(g: dict[str, Any]) -> Grasp:
    """One grasp of a response body (or its `dataclasses.asdict` form, which has the same keys)."""
    p = g["pixel"]
    cam, rob = g.get("camera"), g.get("robot")
    return Grasp(
        quality=float(g["quality"]),
        valid=bool(g.get("valid", True)),
        reason=g.get("reason"),
        pixel=PixelGrasp(float(p["u"]), float(p["v"]), float(p["angle"]), float(p["width_px"])),
        camera=CameraPoint(float(cam["x"]), float(cam["y"]), float(cam["z"])) if cam else None,
        robot=RobotGrasp(
            float(rob["x"]), float(rob["y"]), float(rob["z"]), float(rob["yaw"]), float(rob["width_m"]),
            _floats(rob["quaternion"], 4), _floats(rob["approach"], 3),  # type: ignore[arg-type]
        ) if rob else None,
    )


def parse_result(body: dict[str, Any], round_trip_ms: float, request_id: str | None = None) -> GraspResult:
    """GraspResult from a 200 body; raises KeyError/ValueError/TypeError if it breaks the contract."""
    model = body.get("model") or {}
    timing = body.get("timing_ms") or {}
    server = [float(timing.get(k, math.nan)) for k in _TIMING_KEYS]
    return GraspResult(
        grasps=tuple(parse_grasp(g) for g in body["grasps"]),
        frame=str(body.get("frame", "base")),
        model=ModelInfo(*(str(model.get(k, "")) for k in ("name", "mode", "version", "sha256"))),
        timing=Timing(*server, round_trip_ms=round_trip_ms),
        request_id=request_id,
        overlay_png=base64.b64decode(body["overlay"]) if body.get("overlay") else None,
        raw=body,
    )
