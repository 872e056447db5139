"""`python -m client`: send frames to the grasp service.

`predict` sends one saved frame and prints its grasps as JSON; `bag` replays a ROS 1 / ROS 2 recording through the
service and writes its grasps as JSON lines and a ROS 2 bag (the `ros` extra); `ros1` and `ros2` run a node that
answers a live camera's topics with grasp poses (docs/ros.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from client import bag, ros1_node, ros2_node
from client import ros_messages as rm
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


def request_options(args: argparse.Namespace) -> dict[str, Any]:
    """The contract's options from the command line (None = the service's default)."""
    return {"top_k": args.top_k, "mode": args.mode, "min_quality": args.min_quality, "table_z": args.table_z,
            "max_width_m": args.max_width}


def make_client(args: argparse.Namespace) -> GraspClient:
    return GraspClient(args.server, timeout=args.timeout, retry=RetryPolicy(retries=args.retries),
                       wire="json" if args.json else "multipart", depth_encoding=args.depth_encoding,
                       api_key=args.api_key)


def cmd_predict(args: argparse.Namespace) -> int:
    camera: dict[str, Any] = json.loads(Path(args.camera).read_text())
    extrinsics = camera.pop("extrinsics", None)
    depth, depth_scale = read_depth(Path(args.depth), args.depth_scale)
    rgb = read_rgb(Path(args.rgb)) if args.rgb else None
    options = request_options(args)
    try:
        with make_client(args) as client:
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


def add_request_arguments(p: argparse.ArgumentParser, top_k: int = 1) -> None:
    """The service URL, the request's options and how the client talks: the same flags for every command."""
    p.add_argument("--server", required=True, help="service base URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--top-k", type=int, default=top_k, help=f"number of grasps to return (default {top_k})")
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


def cmd_bag(args: argparse.Namespace) -> int:
    return bag.run(args, request_options(args), lambda: make_client(args))


def cmd_ros1(args: argparse.Namespace) -> int:
    return ros1_node.run(args, request_options(args), lambda: make_client(args))


BAG_HELP = f"""\
Replay a ROS 1 .bag or a ROS 2 bag (sqlite3 or MCAP) through the service. Each depth image is paired with the
camera info (and colour image) nearest its header stamp; with --base-frame the camera's pose comes from the
recording's /tf and /tf_static at that stamp. Writes OUT/{bag.OUT_JSONL} (one line per depth frame: the service's
response with "stamp" added, or "error") and OUT/{bag.OUT_BAG}, a ROS 2 bag (MCAP) with {rm.POSE_TOPIC}
(geometry_msgs/msg/PoseStamped of the best valid grasp), {rm.MARKERS_TOPIC} (visualization_msgs/msg/MarkerArray of
the top-k) and the recording's tf. Exits 1 if any frame failed. Needs the ros extra."""


ROS1_HELP = f"""\
A ROS 1 node ({ros1_node.NODE_NAME}) for a live camera: depth + camera info (+ colour) in, approximately time
synchronised; the camera's pose from tf2 when a base frame is set. Publishes {rm.POSE_TOPIC.lstrip("/")}
(geometry_msgs/PoseStamped, the best valid grasp), {rm.MARKERS_TOPIC.lstrip("/")} (visualization_msgs/MarkerArray,
the top-k) and {rm.RESULT_TOPIC.lstrip("/")} (std_msgs/String, the response as JSON) in the node's namespace, and
offers the service ~{ros1_node.SERVICE_NAME} ({ros1_node.SERVICE_TYPE}) for one frame. Every flag below is also a
private ROS parameter (~depth_topic, ~base_frame, ~top_k, ~max_width_m, ...), which wins; ROS remappings
(name:=value) pass through. Runs with the system's rospy (docs/ros.md)."""


def cmd_ros2(args: argparse.Namespace) -> int:
    return ros2_node.run(args, request_options(args), lambda: make_client(args))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m client", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("predict", help="POST one RGB-D frame to /v1/grasp and print the response as JSON",
                       description="POST one RGB-D frame to /v1/grasp and print the response as JSON.",
                       epilog=CAMERA_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--depth", required=True,
                   help="depth image: 16-bit PNG/TIFF/NPY (units set by --depth-scale) or float32 TIFF/NPY metres")
    p.add_argument("--depth-scale", type=float, default=None,
                   help="metres per stored depth unit (default 0.001 for 16-bit, 1.0 for float)")
    p.add_argument("--rgb", help="colour image registered to the depth (PNG/JPEG)")
    p.add_argument("--camera", required=True, help="camera JSON file (see below)")
    add_request_arguments(p)
    p.add_argument("--overlay", help="write the frame with the grasps drawn to this PNG")
    p.set_defaults(func=cmd_predict)

    p = sub.add_parser("bag", help="replay a ROS 1 / ROS 2 recording through the service; grasps out as a ROS 2 bag",
                       description=BAG_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    bag.add_arguments(p)
    add_request_arguments(p, top_k=5)
    p.set_defaults(func=cmd_bag)

    p = sub.add_parser("ros1", help="run a ROS 1 node: camera topics in, grasp poses out (needs rospy)",
                       description=ROS1_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    ros1_node.add_arguments(p)
    add_request_arguments(p, top_k=5)
    p.set_defaults(func=cmd_ros1)

    p = sub.add_parser("ros2", help="run a ROS 2 node over Cyclone DDS, without rclpy (needs the ros extra)",
                       description=ros2_node.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ros2_node.add_arguments(p)
    add_request_arguments(p, top_k=5)
    p.set_defaults(func=cmd_ros2)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["ros1"]:  # ROS remappings and private parameters (a:=b, _p:=v) are rospy's, not ours
        argv = [a for a in argv if ":=" not in a]
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
