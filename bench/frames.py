"""The frames every benchmark sends: generator output when a dataset folder is given, else synthetic scenes.

Synthetic scenes are 640 x 480 top-down views of a table with a few boxes and sparse sensor dropouts (0 = no
reading), so decode, inpainting and the rest of the pipeline do the work a real frame costs. Each frame carries
its request bodies pre-built (PNG parts for multipart, base64 for JSON) so that load generators spend their time
waiting for the service, not encoding.
"""
from __future__ import annotations

import base64
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import httpx
import numpy as np

FRAME_W, FRAME_H = 640, 480
INTRINSICS = {"fx": 474.0, "fy": 471.0, "cx": 320.0, "cy": 240.0}


@dataclass(frozen=True)
class BenchFrame:
    depth_m: np.ndarray  # H x W float32 metres, 0 = no reading
    rgb: np.ndarray  # H x W x 3 uint8, R, G, B
    intrinsics: dict[str, float]
    T_base_camera: list[list[float]]
    depth_png: bytes  # 16-bit millimetres
    rgb_png: bytes

    def meta(self, **options: object) -> dict:
        """The multipart `request` part: everything but the images."""
        return {"depth_scale": 0.001, "intrinsics": self.intrinsics, "extrinsics": self.T_base_camera,
                "options": options}

    def multipart(self, raw: bool = False, **options: object) -> tuple[bytes, str]:
        """(body, content-type) of the fast-path request, encoded once by httpx as a client would.

        raw=True sends the images as ROS `16UC1` / `rgb8` row-major bytes instead of PNG: larger on the wire,
        but nothing to inflate on the server.
        """
        meta = self.meta(**options)
        if raw:
            height, width = self.depth_m.shape
            meta.update(encoding="16UC1", rgb_encoding="rgb8", width=width, height=height)
            depth = millimetres(self.depth_m).astype("<u2").tobytes()
            files = {"depth": ("depth.raw", depth, "application/octet-stream"),
                     "rgb": ("rgb.raw", np.ascontiguousarray(self.rgb).tobytes(), "application/octet-stream")}
        else:
            files = {"depth": ("depth.png", self.depth_png, "image/png"),
                     "rgb": ("rgb.png", self.rgb_png, "image/png")}
        request = httpx.Request("POST", "http://bench/grasp", data={"request": json.dumps(meta)}, files=files)
        return request.read(), request.headers["content-type"]

    def json_body(self, **options: object) -> bytes:
        return json.dumps({
            "depth": {"data": base64.b64encode(self.depth_png).decode(), "encoding": "png", "depth_scale": 0.001},
            "rgb": {"data": base64.b64encode(self.rgb_png).decode(), "encoding": "png"},
            "intrinsics": self.intrinsics, "extrinsics": self.T_base_camera, "options": options,
        }).encode()


def millimetres(depth_m: np.ndarray) -> np.ndarray:
    """Depth as a 16-bit millimetre image (ROS 16UC1; 0 = no reading)."""
    return np.clip(np.round(np.nan_to_num(depth_m) * 1000.0), 0, 65535).astype(np.uint16)


def encode_png(depth_m: np.ndarray, rgb: np.ndarray) -> tuple[bytes, bytes]:
    """16-bit millimetre depth PNG and 8-bit RGB PNG (OpenCV writes B, G, R, hence the flip)."""
    ok_d, depth_buf = cv2.imencode(".png", millimetres(depth_m))
    ok_c, rgb_buf = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))
    if not (ok_d and ok_c):
        raise RuntimeError("OpenCV could not encode a PNG")
    return depth_buf.tobytes(), rgb_buf.tobytes()


def make_frame(depth_m: np.ndarray, rgb: np.ndarray, intrinsics: dict[str, float],
               T_base_camera: list[list[float]]) -> BenchFrame:
    depth_png, rgb_png = encode_png(depth_m, rgb)
    return BenchFrame(depth_m.astype(np.float32), rgb, intrinsics, T_base_camera, depth_png, rgb_png)


def synthetic_frame(rng: np.random.Generator, height_m: float = 0.45, spread: bool = False) -> BenchFrame:
    """A table `height_m` below a top-down camera with 1-3 boxes near the frame's centre (`spread`: one near each
    corner, so that relief spans the frame), depth noise and a few dropout blobs."""
    depth = np.full((FRAME_H, FRAME_W), height_m, np.float32)
    rgb = np.full((FRAME_H, FRAME_W, 3), 180, np.uint8)
    corners_uv = [(u, v) for u in (80, FRAME_W - 80) for v in (70, FRAME_H - 70)]
    for k in range(4 if spread else int(rng.integers(1, 4))):
        centre = corners_uv[k] if spread else (float(rng.uniform(200, 440)), float(rng.uniform(150, 330)))
        size = (float(rng.uniform(20, 50)), float(rng.uniform(40, 110)))
        corners = cv2.boxPoints((centre, size, float(rng.uniform(0, 180)))).astype(np.int32)
        cv2.fillPoly(depth, [corners], float(height_m - rng.uniform(0.02, 0.06)))
        cv2.fillPoly(rgb, [corners], tuple(int(c) for c in rng.integers(20, 240, 3)))
    depth += rng.normal(0.0, 0.001, depth.shape).astype(np.float32)
    for _ in range(20):
        u, v = int(rng.integers(0, FRAME_W)), int(rng.integers(0, FRAME_H))
        cv2.circle(depth, (u, v), int(rng.integers(2, 6)), 0.0, -1)
    T = [[1.0, 0.0, 0.0, 0.5], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, height_m], [0.0, 0.0, 0.0, 1.0]]
    return make_frame(depth, rgb, dict(INTRINSICS), T)


def synthetic_frames(count: int, seed: int = 0) -> list[BenchFrame]:
    rng = np.random.default_rng(seed)
    return [synthetic_frame(rng) for _ in range(count)]


def dataset_frames(root: Path, count: int, seed: int = 0) -> list[BenchFrame]:
    """`count` frames of a generator (Cornell-layout) dataset, with the intrinsics and extrinsics it recorded."""
    from model_export.datasets import load_dataset

    samples = load_dataset(root)
    order = np.random.default_rng(seed).permutation(len(samples))[:count]
    frames = []
    for i in sorted(order):
        sample = samples[i]
        meta = sample.meta
        intrinsics = {k: float(meta["intrinsics"][k]) for k in ("fx", "fy", "cx", "cy")} if "intrinsics" in meta \
            else dict(INTRINSICS)
        T = meta.get("T_base_camera") or [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]
        frames.append(make_frame(sample.load_depth_m(), sample.load_rgb(), intrinsics, T))
    return frames


def load_frames(data: Path | None, count: int, seed: int = 0) -> tuple[list[BenchFrame], str]:
    """Frames and a one-line description of where they came from (recorded in every result)."""
    if data is not None:
        frames = dataset_frames(data, count, seed)
        return frames, f"{len(frames)} frames of the dataset {data.name}"
    return synthetic_frames(count, seed), f"{count} synthetic {FRAME_W}x{FRAME_H} table-top frames (seed {seed})"
