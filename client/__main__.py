"""`python -m client predict`: send one saved frame to the service and print its grasps as JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from client.encoding import DEPTH_ENCODINGS
from client.errors import GraspClientError, GraspServiceError
from client.grasp_client import GraspClient
from client.overlay import depth_to_rgb, draw_grasps, save_png
from client.retry import RetryPolicy

CAMERA_HELP = """\
camera JSON: intrinsics as {"fx", "fy", "cx", "cy"}, {"K": [9 numbers]} or a ROS CameraInfo
(K or k, width, height), optionally with "extrinsics": T_base_camera as a 4x4 row-major list;
without extrinsics the grasp comes back in the camera frame."""


def read_depth(path: Path, depth_scale: float | None) -> tuple[np.ndarray, float | None]:
    """Depth file to (array, depth_scale to send): uint16 keeps its units, float becomes metres."""
    if path.suffix.lower() == ".npy":
        depth = np.load(path, allow_pickle=False)
    else:
        depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if depth is None:
            raise ValueError(f"cannot read depth image {path}")
    if depth.dtype == np.uint16:
        return depth, depth_scale
    if np.issubdtype(depth.dtype, np.floating):
        return depth.astype(np.float32) * np.float32(depth_scale or 1.0), None
    raise ValueError(f"{path}: depth must be 16-bit (PNG/TIFF/NPY) or float32 (TIFF/NPY), got {depth.dtype}")


def read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"cannot read colour image {path}")
    return bgr[:, :, ::-1].copy()


def cmd_predict(args: argparse.Namespace) -> int:
    camera: dict[str, Any] = json.loads(Path(args.camera).read_text())
    extrinsics = camera.pop("extrinsics", None)
    depth, depth_scale = read_depth(Path(args.depth), args.depth_scale)
    rgb = read_rgb(Path(args.rgb)) if args.rgb else None
    options = {"top_k": args.top_k, "mode": args.mode, "min_quality": args.min_quality, "table_z": args.table_z,
               "max_width_m": args.max_width}
    client = GraspClient(args.server, timeout=args.timeout, retry=RetryPolicy(retries=args.retries),
                         wire="json" if args.json else "multipart", depth_encoding=args.depth_encoding,
                         api_key=args.api_key)
    try:
        with client:
            result = client.predict(depth, camera, extrinsics, rgb, depth_scale=depth_scale, **options)
    except GraspServiceError as exc:
        print(json.dumps({"status": exc.status_code, "error": exc.body}), file=sys.stderr)
        return 1
    except (GraspClientError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps({**result.raw, "round_trip_ms": round(result.timing.round_trip_ms, 2)}, indent=2))
    if args.overlay:
        metres = depth.astype(np.float32) * np.float32(depth_scale or 0.001) if depth.dtype == np.uint16 else depth
        background = rgb if rgb is not None else depth_to_rgb(metres)
        save_png(args.overlay, draw_grasps(background, result.grasps))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m client", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("predict", help="POST one RGB-D frame to /v1/grasp and print the response as JSON",
                       description="POST one RGB-D frame to /v1/grasp and print the response as JSON.",
                       epilog=CAMERA_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--server", required=True, help="service base URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--depth", required=True,
                   help="depth image: 16-bit PNG/TIFF/NPY (units set by --depth-scale) or float32 TIFF/NPY metres")
    p.add_argument("--depth-scale", type=float, default=None,
                   help="metres per stored depth unit (default 0.001 for 16-bit, 1.0 for float)")
    p.add_argument("--rgb", help="colour image registered to the depth (PNG/JPEG)")
    p.add_argument("--camera", required=True, help="camera JSON file (see below)")
    p.add_argument("--top-k", type=int, default=1, help="number of grasps to return (default 1)")
    p.add_argument("--mode", choices=["depth", "grey_depth", "rgbd"], help="model to use (default: best for inputs)")
    p.add_argument("--min-quality", type=float, help="drop grasps below this quality")
    p.add_argument("--table-z", type=float, help="base-frame table height; grasps not above it are invalid")
    p.add_argument("--max-width", type=float, help="the gripper's largest opening in metres; wider grasps are invalid")
    p.add_argument("--depth-encoding", choices=DEPTH_ENCODINGS, default="png",
                   help="how depth goes on the wire (png = 16-bit mm, npy/tiff = float32 m)")
    p.add_argument("--json", action="store_true", help="send a JSON body (base64 images) instead of multipart")
    p.add_argument("--timeout", type=float, default=30.0, help="seconds per request (default 30)")
    p.add_argument("--retries", type=int, default=3, help="retries on 503 or refused connection (default 3)")
    p.add_argument("--api-key", help="API key, if the service requires one")
    p.add_argument("--overlay", help="write the frame with the grasps drawn to this PNG")
    p.set_defaults(func=cmd_predict)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
