"""An oracle grasp planner: the grasp computed from the object's true shape and pose, served over HTTP.

It answers POST /v1/grasp with the service's contract (pixel, camera and robot grasp, validity against
`table_z` and `workspace`), so trials run against it exactly as against the real service. Success with the
oracle proves the robot side, the frames and the client independently of any trained model. It is a test
instrument: it reads the simulator's ground truth, which no real planner has.

The shape is read by casting vertical rays at the object (PyBullet's batch ray test, not in `Physics`);
the grasp closes across the narrowest extent through the footprint's centre, at the top surface height.
"""
from __future__ import annotations

import email.parser
import email.policy
import json
import math
import threading
import time
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from client.camera import parse_extrinsics, parse_intrinsics
from service.gripper import PANDA
from service.postprocess import wrap_angle
from sim_harness.physics import Physics, Pose

GRASP_PATHS = ("/grasp", "/v1/grasp")
MODEL_INFO = {"name": "oracle", "mode": "oracle", "version": "1", "sha256": ""}


@dataclass(frozen=True)
class OracleGrasp:
    """A top-down grasp in the robot base frame: centre on the top surface, closing-axis yaw, opening."""

    centre: tuple[float, float, float]
    yaw: float
    width_m: float


def top_surface_points(physics: Physics, body: int, grid_m: float = 0.002) -> np.ndarray:
    """World points N x 3 where vertical rays from above first hit `body` (its visible top surface)."""
    lo, hi = physics.aabb(body)
    xs = np.arange(lo[0], hi[0] + grid_m, grid_m)
    ys = np.arange(lo[1], hi[1] + grid_m, grid_m)
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys))
    top, bottom = hi[2] + 0.05, lo[2] - 0.01
    hits = []
    batch = p.MAX_RAY_INTERSECTION_BATCH_SIZE
    for start in range(0, len(gx), batch):
        sl = slice(start, start + batch)
        froms = np.c_[gx[sl], gy[sl], np.full(len(gx[sl]), top)]
        tos = np.c_[gx[sl], gy[sl], np.full(len(gx[sl]), bottom)]
        for hit in p.rayTestBatch(froms.tolist(), tos.tolist(), physicsClientId=physics.client):
            if hit[0] == body:
                hits.append(hit[3])
    return np.asarray(hits, float).reshape(-1, 3)


def plan_grasp(points: np.ndarray, finger_width_m: float = PANDA.pad_width_m,
               angles: int = 36) -> tuple[np.ndarray, float, float]:
    """(centre xyz, closing angle in the x-y plane, opening) of the narrowest grasp through the footprint centre.

    Candidate closing axes every 180/`angles` degrees; each is scored by the extent of the footprint inside a
    band as wide as the finger pads; the centre is then moved to the middle of that extent.
    """
    xy = points[:, :2]
    centre = xy[np.argmin(np.linalg.norm(xy - xy.mean(axis=0), axis=1))]
    best = (math.inf, 0.0, centre)
    for theta in np.linspace(0.0, math.pi, angles, endpoint=False):
        axis = np.array([math.cos(theta), math.sin(theta)])
        rel = xy - centre
        band = np.abs(rel @ np.array([-axis[1], axis[0]])) <= finger_width_m / 2
        along = rel[band] @ axis
        width = float(along.max() - along.min())
        if width < best[0]:
            best = (width, float(theta), centre + axis * (along.max() + along.min()) / 2)
    width, theta, mid = best
    near = np.linalg.norm(xy - mid, axis=1) <= max(finger_width_m / 4, 0.004)
    z = float(np.median(points[near, 2])) if near.any() else float(points[:, 2].max())
    return np.array([mid[0], mid[1], z]), theta, width


def oracle_grasp(physics: Physics, body: int, base: Pose,
                 finger_width_m: float = PANDA.pad_width_m) -> OracleGrasp | None:
    """The oracle's grasp on `body` in the frame of the robot base at world pose `base`; None if it is not seen."""
    points = top_surface_points(physics, body)
    if len(points) < 3:
        return None
    centre_w, theta_w, width = plan_grasp(points, finger_width_m)
    world_to_base = np.linalg.inv(base.matrix())
    centre_b = world_to_base @ np.r_[centre_w, 1.0]
    axis_b = world_to_base[:3, :3] @ np.array([math.cos(theta_w), math.sin(theta_w), 0.0])
    yaw = wrap_angle(math.atan2(axis_b[1], axis_b[0]))
    return OracleGrasp(tuple(float(v) for v in centre_b[:3]), yaw, width)


def grasp_response(grasp: OracleGrasp | None, request: dict[str, Any]) -> dict[str, Any]:
    """The contract's response for `grasp`, seen through the request's camera and checked against its options."""
    k = parse_intrinsics(request["intrinsics"])
    T_base_camera = np.asarray(parse_extrinsics(request["extrinsics"]))
    options = request.get("options") or {}
    grasps = []
    if grasp is not None:
        centre = np.asarray(grasp.centre)
        closing = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw), 0.0])
        ends_base = [centre - closing * grasp.width_m / 2, centre + closing * grasp.width_m / 2]
        camera_from_base = np.linalg.inv(T_base_camera)
        cam = [camera_from_base @ np.r_[q, 1.0] for q in (centre, *ends_base)]
        pix = [np.array([k.fx * c[0] / c[2] + k.cx, k.fy * c[1] / c[2] + k.cy]) for c in cam]
        d = pix[2] - pix[1]
        approach = T_base_camera[:3, 2]
        x = closing - np.dot(closing, approach) * approach
        x /= np.linalg.norm(x)
        quat = Rotation.from_matrix(np.column_stack([x, np.cross(approach, x), approach])).as_quat()
        valid, reason = True, None
        table_z, box, widest = options.get("table_z"), options.get("workspace"), options.get("max_width_m")
        if widest is not None and grasp.width_m > widest:
            valid, reason = False, "too_wide"
        elif table_z is not None and centre[2] <= table_z:
            valid, reason = False, "below_table"
        elif box is not None and not (np.all(centre >= box["min"]) and np.all(centre <= box["max"])):
            valid, reason = False, "outside_workspace"
        grasps.append({
            "quality": 1.0, "valid": valid, "reason": reason,
            "pixel": {"u": float(pix[0][0]), "v": float(pix[0][1]),
                      "angle": wrap_angle(math.atan2(-d[1], d[0])), "width_px": float(np.linalg.norm(d))},
            "camera": {"x": float(cam[0][0]), "y": float(cam[0][1]), "z": float(cam[0][2])},
            "robot": {"x": float(centre[0]), "y": float(centre[1]), "z": float(centre[2]), "yaw": grasp.yaw,
                      "width_m": grasp.width_m, "quaternion": [float(q) for q in quat],
                      "approach": [float(a) for a in approach]},
        })
    return {"grasps": grasps, "frame": "base", "model": MODEL_INFO}


def _request_json(content_type: str, body: bytes) -> dict[str, Any]:
    """The request's JSON object, from a JSON body or from the `request` part of a multipart body."""
    if content_type.startswith("multipart/form-data"):
        head = f"Content-Type: {content_type}\r\n\r\n".encode()
        message = email.parser.BytesParser(policy=email.policy.HTTP).parsebytes(head + body)
        for part in message.iter_parts():
            if part.get_param("name", header="content-disposition") == "request":
                return json.loads(part.get_payload(decode=True))
        raise ValueError("multipart body without a request part")
    return json.loads(body)


class OracleService:
    """Serves the current `OracleGrasp` on a free loopback port; set it with `set_grasp` before each request."""

    def __init__(self) -> None:
        self._grasp: OracleGrasp | None = None
        self._lock = threading.Lock()
        oracle = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server API)
                if self.path in ("/healthz", "/readyz"):
                    self._reply(200, {"status": "ok"})
                else:
                    self._reply(404, {"error": {"code": "not_found", "message": self.path, "field": None}})

            def do_POST(self) -> None:  # noqa: N802
                start = time.perf_counter()
                body = self.rfile.read(int(self.headers.get("content-length", 0)))
                if self.path not in GRASP_PATHS:
                    self._reply(404, {"error": {"code": "not_found", "message": self.path, "field": None}})
                    return
                try:
                    request = _request_json(self.headers.get("content-type", ""), body)
                    if request.get("extrinsics") is None:
                        raise ValueError("the oracle needs extrinsics (T_base_camera)")
                    with oracle._lock:
                        answer = grasp_response(oracle._grasp, request)
                except (ValueError, KeyError, TypeError) as exc:
                    self._reply(422, {"error": {"code": "invalid_value", "message": str(exc), "field": None}})
                    return
                total = (time.perf_counter() - start) * 1e3
                answer["timing_ms"] = {"decode": 0.0, "preprocess": 0.0, "inference": 0.0, "postprocess": total,
                                       "total": total}
                self._reply(200, answer)

            def _reply(self, status: int, payload: dict[str, Any]) -> None:
                data = json.dumps(payload).encode()
                self.send_response(status)
                self.send_header("content-type", "application/json")
                self.send_header("content-length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *args: Any) -> None:
                pass

        self._server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self._server.server_address[1]}"
        self._thread = threading.Thread(target=self._server.serve_forever, name="oracle-http", daemon=True)

    def set_grasp(self, grasp: OracleGrasp | None) -> None:
        with self._lock:
            self._grasp = grasp

    def __enter__(self) -> OracleService:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join()
