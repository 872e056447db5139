"""Fixtures for client tests: a canned /grasp response, a loopback server answering with it, and a multipart body
reader."""

from __future__ import annotations

import email.parser
import email.policy
import json
import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import httpx
import numpy as np
import pytest

K = {"fx": 474.0, "fy": 471.0, "cx": 32.0, "cy": 24.0}
T = [[1, 0, 0, 0.5], [0, -1, 0, 0.0], [0, 0, -1, 0.45], [0, 0, 0, 1]]


def _grasp_body(quality: float = 0.93) -> dict[str, Any]:
    return {
        "grasps": [{"quality": quality, "valid": True,
                    "pixel": {"u": 32.5, "v": 23.0, "angle": 0.12, "width_px": 21.0},
                    "camera": {"x": 0.001, "y": -0.001, "z": 0.42},
                    "robot": {"x": 0.501, "y": 0.001, "z": 0.03, "yaw": -0.12, "width_m": 0.054,
                              "quaternion": [0.0, 1.0, 0.0, 0.0], "approach": [0, 0, -1]},
                    "added_by_a_newer_service": 1}],
        "frame": "base",
        "model": {"name": "ugnet_rgbd", "mode": "rgbd", "version": "1", "sha256": "ab"},
        "timing_ms": {"decode": 2.1, "preprocess": 3.0, "inference": 30.2, "postprocess": 1.5, "total": 37.4},
    }


def _multipart_parts(request: httpx.Request) -> dict[str, bytes]:
    """Part name -> payload of a multipart/form-data request."""
    head = f"Content-Type: {request.headers['content-type']}\r\n\r\n".encode()
    message = email.parser.BytesParser(policy=email.policy.HTTP).parsebytes(head + request.content)
    return {part.get_param("name", header="content-disposition"): part.get_payload(decode=True)
            for part in message.iter_parts()}


@pytest.fixture
def frame() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.40, 0.45, (48, 64)).astype(np.float32)
    rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    return depth, rgb


def _ok_response(request: httpx.Request) -> httpx.Response:
    return httpx.Response(200, json=_grasp_body(), headers={"X-Request-ID": "req-1"})


@pytest.fixture
def camera() -> tuple[dict[str, float], list[list[float]]]:
    """Intrinsics for the 64 x 48 test frame and a top-down T_base_camera."""
    return K, T


@pytest.fixture
def grasp_body() -> Callable[..., dict[str, Any]]:
    """Factory for the contract's example response."""
    return _grasp_body


@pytest.fixture
def ok_response() -> Callable[[httpx.Request], httpx.Response]:
    return _ok_response


@pytest.fixture
def multipart_parts() -> Callable[[httpx.Request], dict[str, bytes]]:
    return _multipart_parts


class CannedServer(BaseHTTPRequestHandler):
    """Answers every POST with `response` and remembers the request."""

    seen: list[dict] = []
    response: dict = {}

    def do_POST(self):  # noqa: N802 (http.server API)
        length = int(self.headers["content-length"])
        self.seen.append({"path": self.path, "type": self.headers["content-type"], "body": self.rfile.read(length)})
        payload = json.dumps(self.response).encode()
        self.send_response(200)
        self.send_header("content-type", "application/json")
        self.send_header("content-length", str(len(payload)))
        self.end_headers()
        self.wfile.write(payload)

    def log_message(self, *args):
        pass


@pytest.fixture
def server(grasp_body):
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), CannedServer)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    CannedServer.seen.clear()
    CannedServer.response = grasp_body()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


ROS_FX, ROS_FY, ROS_W, ROS_H = 474.0, 471.0, 640, 480  # the camera the ROS nodes' tests publish as


def box_scene_mm(dx: float, seed: int) -> np.ndarray:
    """Top-down, table 0.45 m below the ROS tests' camera, a 4 x 10 x 3 cm box dx off centre: millimetres as
    16UC1."""
    depth = np.full((ROS_H, ROS_W), 0.45, np.float32)
    u0, v0 = int(ROS_W / 2 + dx * ROS_FX / 0.45), ROS_H // 2
    bw, bl = int(0.04 * ROS_FX / 0.45), int(0.10 * ROS_FY / 0.45)
    depth[v0 - bl // 2:v0 + bl // 2, u0 - bw // 2:u0 + bw // 2] = 0.42
    depth += np.random.default_rng(seed).normal(0, 0.001, depth.shape).astype(np.float32)
    return np.rint(depth * 1000).astype(np.uint16)
