"""`python -m client ros1`: a ROS 1 node that answers a camera's depth (and colour) with grasp poses.

It runs with rospy from the system's ROS 1 packages (Debian: `ros-core python3-rospy python3-message-filters
python3-tf2-ros ...`), so it imports nothing beyond what those and the client's own numpy, httpx and OpenCV
provide (Debian: `python3-numpy python3-httpx python3-opencv`). It subscribes to depth, camera info and
optional colour (message_filters' approximate time sync), looks the camera up in tf2, asks the service for the
newest frame (frames that arrive while a request is in flight replace each other: the node never builds a
backlog), and publishes what `client bag` writes: the best valid grasp as PoseStamped, the top-k as a
MarkerArray, and the whole response as JSON on a std_msgs/String. A `plan` service answers for one frame.

Message contents come from `client.ros_messages`; this file only wires them to rospy.
"""

from __future__ import annotations

import json
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from client import ros_messages as rm
from client.errors import GraspClientError, GraspServiceError
from client.grasp_client import GraspClient

NODE_NAME = "grasp_planner"
SERVICE_NAME = "plan"
SERVICE_TYPE = "ugnet_grasp/PlanGrasp"
# The service's definition; its Python types are generated at start-up with genpy, as catkin would at build time.
SERVICE_SRV = """\
sensor_msgs/Image depth
sensor_msgs/CameraInfo info
sensor_msgs/Image rgb
---
bool found
geometry_msgs/PoseStamped pose
visualization_msgs/MarkerArray markers
string result_json
"""


@dataclass(frozen=True)
class NodeParams:
    """The node's ROS parameters (private: `~depth_topic`, ...); defaults from the command line."""

    depth_topic: str
    info_topic: str
    rgb_topic: str
    base_frame: str
    camera_frame: str
    sync_slop_s: float
    tf_timeout_s: float
    queue_size: int


def read_params(args: Any, get_param: Callable[[str, Any], Any],
                request_options: dict[str, Any]) -> tuple[NodeParams, dict[str, Any]]:
    """ROS parameters win over the command line; request options as `~top_k`, `~mode`, `~min_quality`,
    `~table_z`, `~max_width_m` (unset = the command line's, or the service's default)."""
    params = NodeParams(
        depth_topic=get_param("~depth_topic", args.depth_topic),
        info_topic=get_param("~info_topic", args.info_topic),
        rgb_topic=get_param("~rgb_topic", args.rgb_topic or ""),
        base_frame=get_param("~base_frame", args.base_frame or ""),
        camera_frame=get_param("~camera_frame", args.camera_frame or ""),
        sync_slop_s=float(get_param("~sync_slop", args.tolerance)),
        tf_timeout_s=float(get_param("~tf_timeout", args.tf_timeout)),
        queue_size=int(get_param("~queue_size", 5)),
    )
    options = {key: get_param(f"~{key}", value) for key, value in request_options.items()}
    return params, options


def to_rospy(cls: type, value: dict[str, Any]) -> Any:
    """A rospy message from `client.ros_messages`' dict form; fields the message type lacks are skipped."""
    import genpy
    import roslib.message

    msg = cls()
    for name, slot_type in zip(cls.__slots__, cls._slot_types, strict=True):
        if name in value:
            setattr(msg, name, _rospy_value(slot_type, value[name], genpy, roslib.message))
    return msg


def _rospy_value(slot_type: str, v: Any, genpy: Any, message: Any) -> Any:
    if slot_type in ("time", "duration"):
        kind = genpy.Time if slot_type == "time" else genpy.Duration
        return kind(int(v.get("sec", 0)), int(v.get("nanosec", 0)))
    base, is_array = slot_type.split("[")[0], "[" in slot_type
    cls = message.get_message_class(base) if "/" in base or base == "Header" else None
    if cls is None:
        return v
    if is_array:
        return [to_rospy(cls, item) for item in v]
    return to_rospy(cls, v)


def plan_service_class() -> type:
    """PlanGrasp's rospy service class, generated from SERVICE_SRV with genpy and the message definitions the
    installed Python messages carry (no catkin workspace needed)."""
    import hashlib

    import genpy.dynamic
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import CameraInfo, Image
    from visualization_msgs.msg import MarkerArray

    request_text, response_text = SERVICE_SRV.split("---\n")

    def generate(name: str, text: str, deps: list[type]) -> type:
        full = text + "".join(f"\n{'=' * 80}\nMSG: {d._type}\n{d._full_text}" for d in deps)
        types = genpy.dynamic.generate_dynamic(f"ugnet_grasp/{name}", full)
        return types[f"ugnet_grasp/{name}"]

    request = generate("PlanGraspRequest", request_text, [Image, CameraInfo])
    response = generate("PlanGraspResponse", response_text, [PoseStamped, MarkerArray])
    # a service's md5 is that of its request's and response's md5 texts, concatenated (genmsg.gentools)
    digest = hashlib.md5((md5_text(request_text) + md5_text(response_text)).encode()).hexdigest()
    return type("PlanGrasp", (), {"_type": SERVICE_TYPE, "_md5sum": digest, "_request_class": request,
                                  "_response_class": response})


def _md5_of(kind: str) -> str:
    if "/" not in kind:
        return kind
    import roslib.message

    return roslib.message.get_message_class(kind)._md5sum


def md5_text(text: str) -> str:
    """genmsg's md5 text of a definition: constants, then each field with message types replaced by their md5."""
    return "\n".join(f"{_md5_of(kind)} {name}" for kind, name in (line.split() for line in text.strip().splitlines()))


class Ros1GraspNode:
    def __init__(self, params: NodeParams, client: GraspClient, options: dict[str, Any]) -> None:
        import message_filters
        import rospy
        import tf2_ros
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import CameraInfo, Image
        from std_msgs.msg import String
        from visualization_msgs.msg import MarkerArray

        self.rospy, self.params, self.client, self.options = rospy, params, client, options
        self._pose_cls, self._markers_cls, self._string_cls = PoseStamped, MarkerArray, String
        self.tf_buffer = tf2_ros.Buffer(rospy.Duration(30))
        self._tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        self._tf_errors = (tf2_ros.LookupException, tf2_ros.ConnectivityException, tf2_ros.ExtrapolationException)
        self.pose_pub = rospy.Publisher(rm.POSE_TOPIC.lstrip("/"), PoseStamped, queue_size=1)
        self.markers_pub = rospy.Publisher(rm.MARKERS_TOPIC.lstrip("/"), MarkerArray, queue_size=1)
        self.result_pub = rospy.Publisher(rm.RESULT_TOPIC.lstrip("/"), String, queue_size=1)
        subs = [message_filters.Subscriber(params.depth_topic, Image),
                message_filters.Subscriber(params.info_topic, CameraInfo)]
        if params.rgb_topic:
            subs.append(message_filters.Subscriber(params.rgb_topic, Image))
        self._sync = message_filters.ApproximateTimeSynchronizer(subs, params.queue_size, params.sync_slop_s)
        self._sync.registerCallback(self._on_frame)
        self._latest: tuple[Any, ...] | None = None
        self._wake = threading.Condition()
        self._worker = threading.Thread(target=self._work, name="grasp-requests", daemon=True)
        self._worker.start()
        self._service = None
        try:
            self._service = rospy.Service(f"~{SERVICE_NAME}", plan_service_class(), self._on_plan)
        except Exception as exc:  # genpy could not generate the types on this system: topics still work
            rospy.logwarn("grasp service ~%s not offered: %s", SERVICE_NAME, exc)

    def _on_frame(self, depth: Any, info: Any, rgb: Any = None) -> None:
        with self._wake:
            self._latest = (depth, info, rgb)
            self._wake.notify()

    def _work(self) -> None:
        while not self.rospy.is_shutdown():
            with self._wake:
                while self._latest is None and not self.rospy.is_shutdown():
                    self._wake.wait(0.5)
                frame, self._latest = self._latest, None
            if frame is not None:
                self.publish(*self.plan(*frame))

    def plan(self, depth: Any, info: Any, rgb: Any = None) -> tuple[dict[str, Any], Any, str, int]:
        """(line, result or None, frame id, stamp ns) for one frame; errors become the line's `error`."""
        ns = rm.stamp_ns(depth.header.stamp)
        camera = (self.params.camera_frame or depth.header.frame_id).lstrip("/")
        frame_id, extrinsics = camera, None
        try:
            depth_arr, scale = rm.depth_from_image(depth.encoding, depth.height, depth.width, depth.step,
                                                   depth.is_bigendian, depth.data)
            colour = None if rgb is None else rm.colour_from_image(rgb.encoding, rgb.height, rgb.width, rgb.step,
                                                                    rgb.data)
            if self.params.base_frame:
                extrinsics = self.lookup(self.params.base_frame, camera, depth.header.stamp)
                frame_id = self.params.base_frame
            result = self.client.predict(depth_arr, info, extrinsics, colour, depth_scale=scale, **self.options)
        except rm.TransformError as exc:
            return self._error(ns, "no_transform", str(exc)), None, frame_id, ns
        except GraspServiceError as exc:
            return self._error(ns, exc.code, exc.message, exc.status_code), None, frame_id, ns
        except (GraspClientError, ValueError) as exc:
            return self._error(ns, "invalid_input", str(exc)), None, frame_id, ns
        return {**result.raw, "stamp": rm.stamp_dict(ns)}, result, frame_id, ns

    def _error(self, ns: int, code: str, message: str, status: int | None = None) -> dict[str, Any]:
        self.rospy.logwarn_throttle(5.0, f"grasp planning failed: {message}")
        error: dict[str, Any] = {"code": code, "message": message}
        if status is not None:
            error["status"] = status
        return {"stamp": rm.stamp_dict(ns), "error": error}

    def lookup(self, base: str, camera: str, stamp: Any) -> Any:
        """T_base_camera from tf2 at the image's stamp, waiting up to tf_timeout for it."""
        try:
            ts = self.tf_buffer.lookup_transform(base, camera, stamp, self.rospy.Duration(self.params.tf_timeout_s))
        except self._tf_errors as exc:
            raise rm.TransformError(f"no transform from {base!r} to {camera!r} at {stamp.to_sec():.3f} s: "
                                    f"{exc}") from exc
        tr, q = ts.transform.translation, ts.transform.rotation
        return rm.matrix((tr.x, tr.y, tr.z), (q.x, q.y, q.z, q.w))

    def messages(self, result: Any, frame_id: str, ns: int) -> tuple[Any, Any]:
        """(PoseStamped or None, MarkerArray) of one answer."""
        best = rm.best_valid(result.grasps) if result is not None else None
        pose = to_rospy(self._pose_cls, rm.pose_stamped(best, frame_id, ns)) if best is not None else None
        markers = to_rospy(self._markers_cls, rm.marker_array(result.grasps if result else (), frame_id, ns))
        return pose, markers

    def publish(self, line: dict[str, Any], result: Any, frame_id: str, ns: int) -> None:
        pose, markers = self.messages(result, frame_id, ns)
        if pose is not None:
            self.pose_pub.publish(pose)
        self.markers_pub.publish(markers)
        self.result_pub.publish(self._string_cls(data=json.dumps(line)))

    def _on_plan(self, request: Any) -> Any:
        rgb = request.rgb if request.rgb.width else None
        line, result, frame_id, ns = self.plan(request.depth, request.info, rgb)
        pose, markers = self.messages(result, frame_id, ns)
        response = self._service.service_class._response_class()
        response.found = pose is not None
        if pose is not None:
            response.pose = pose
        response.markers = markers
        response.result_json = json.dumps(line)
        return response


def add_arguments(p: Any) -> None:
    p.add_argument("--depth-topic", default="camera/depth/image_rect_raw",
                   help="sensor_msgs/Image depth, 16UC1 mm or 32FC1 m (param ~depth_topic)")
    p.add_argument("--info-topic", default="camera/depth/camera_info",
                   help="sensor_msgs/CameraInfo of the depth camera (param ~info_topic)")
    p.add_argument("--rgb-topic", help="sensor_msgs/Image colour registered to the depth (param ~rgb_topic)")
    p.add_argument("--base-frame", help="tf frame for the grasps, e.g. base_link (param ~base_frame); default: "
                                        "the camera's")
    p.add_argument("--camera-frame", help="tf frame of the depth images instead of header.frame_id "
                                          "(param ~camera_frame)")
    p.add_argument("--tolerance", type=float, default=0.02,
                   help="approximate time sync slop in seconds (param ~sync_slop, default 0.02)")
    p.add_argument("--tf-timeout", type=float, default=0.5,
                   help="seconds to wait for the camera's transform (param ~tf_timeout, default 0.5)")


def run(args: Any, request_options: dict[str, Any], make_client: Callable[[], GraspClient]) -> int:
    try:
        import rospy
    except ImportError as exc:
        print(f"error: `client ros1` needs rospy (Debian: apt-get install python3-rospy python3-message-filters "
              f"python3-tf2-ros python3-sensor-msgs python3-geometry-msgs python3-visualization-msgs): {exc}",
              file=sys.stderr)
        return 1
    rospy.init_node(NODE_NAME, argv=sys.argv)
    params, options = read_params(args, rospy.get_param, request_options)
    with make_client() as client:
        Ros1GraspNode(params, client, options)
        rospy.loginfo(f"grasp planner: {params.depth_topic} -> {rospy.resolve_name(rm.POSE_TOPIC.lstrip('/'))}")
        rospy.spin()
    return 0
