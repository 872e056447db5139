"""`python -m client ros2`: a ROS 2 node without rclpy, on Cyclone DDS (the DDS of ROS 2's default
rmw_cyclonedds_cpp), answering a camera's depth with grasp poses.

It speaks ROS 2's wire conventions: topic `rt/<name>`, type names `<pkg>::msg::dds_::<Type>_`, XCDR1
little-endian payloads with ROS 2's field layout. The DDS types are generated from rosbags' message definitions
(Humble), so their bytes are those rosbags' `serialize_cdr` writes (tests/client/test_ros2_node.py checks it).
Camera topics are read best effort (what matches both a sensor-data and a reliable publisher), tf from `rt/tf` and
`rt/tf_static` (transient local, as tf2's static broadcaster latches). It publishes what `client bag` writes.
One frame is asked at a time; depth images that arrive meanwhile replace each other.

Not done here: the `ros_discovery_info` announcement, so `ros2 topic list` / `echo` see the topics but
`ros2 node list` does not list the node; no parameters server (flags only).
"""

from __future__ import annotations

import sys
import time
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from client import ros_messages as rm
from client.errors import GraspClientError, GraspServiceError
from client.grasp_client import GraspClient, ServiceUnreachableError

IMAGE, INFO, TF = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "tf2_msgs/msg/TFMessage"


class IdlTypes:
    """Cyclone DDS IDL classes for ROS 2 message types, built from rosbags' Humble definitions on first use."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.typestore = get_typestore(Stores.ROS2_HUMBLE)
        self._cache: dict[str, type] = {}

    def __getitem__(self, msgtype: str) -> type:
        if msgtype not in self._cache:
            self._cache[msgtype] = self._build(msgtype)
        return self._cache[msgtype]

    def _annotation(self, kind: Any, spec: Any) -> Any:
        import cyclonedds.idl.types as t
        from rosbags.interfaces import Nodetype

        prim = {"bool": bool, "byte": t.uint8, "char": t.uint8, "octet": t.uint8, "int8": t.int8, "uint8": t.uint8,
                "int16": t.int16, "uint16": t.uint16, "int32": t.int32, "uint32": t.uint32, "int64": t.int64,
                "uint64": t.uint64, "float32": t.float32, "float64": t.float64, "string": str}
        if kind == Nodetype.BASE:
            return prim[spec[0]]
        if kind == Nodetype.NAME:
            return self[spec]
        (inner_kind, inner_spec), length = spec
        inner = self._annotation(inner_kind, inner_spec)
        return t.array[inner, length] if kind == Nodetype.ARRAY else t.sequence[inner]

    def _build(self, msgtype: str) -> type:
        from dataclasses import dataclass as make

        from cyclonedds.idl import IdlStruct

        pkg, _, name = msgtype.split("/")
        _, fields = self.typestore.fielddefs[msgtype]
        annotations = {field: self._annotation(kind, spec) for field, (kind, spec) in fields}
        def body(ns: dict[str, Any]) -> None:
            ns.update(__annotations__=annotations, __module__=__name__)

        # through the metaclass (types.new_class), which reads the DDS type name from the class keywords
        return make(types.new_class(name, (IdlStruct,), {"typename": f"{pkg}::msg::dds_::{name}_"}, body))

    def build(self, msgtype: str, value: dict[str, Any] | None) -> Any:
        """An IDL message from `client.ros_messages`' dict form, ROS defaults for what it leaves out."""
        from rosbags.interfaces import Nodetype

        value = value or {}
        _, fields = self.typestore.fielddefs[msgtype]

        def convert(kind: Any, spec: Any, v: Any) -> Any:
            if kind == Nodetype.BASE:
                if spec[0] == "string":
                    return "" if v is None else str(v)
                if spec[0] == "bool":
                    return bool(v)
                return (float if spec[0].startswith("float") else int)(0 if v is None else v)
            if kind == Nodetype.NAME:
                return self.build(spec, v)
            (inner_kind, inner_spec), length = spec
            items = list(v) if v is not None else []
            if kind == Nodetype.ARRAY:
                items += [None] * (length - len(items))
            return [convert(inner_kind, inner_spec, item) for item in items]

        return self[msgtype](**{name: convert(kind, spec, value.get(name)) for name, (kind, spec) in fields})


def dds_topic(name: str) -> str:
    """ROS 2 topic name to its DDS topic (rmw's `rt/` prefix for topics)."""
    return "rt/" + name.lstrip("/")


@dataclass(frozen=True)
class Ros2Params:
    depth_topic: str
    info_topic: str
    rgb_topic: str | None
    base_frame: str | None
    camera_frame: str | None
    tolerance_s: float
    domain_id: int


class Ros2GraspNode:
    def __init__(self, params: Ros2Params, client: GraspClient, options: dict[str, Any]) -> None:
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.qos import Policy, Qos
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.params, self.client, self.options = params, client, options
        self.types = IdlTypes()
        self.participant = dp = DomainParticipant(params.domain_id)
        sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
        tf_qos = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(100))
        static_qos = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal,
                         Policy.History.KeepLast(100))
        out_qos = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(10))

        def reader(topic: str, msgtype: str, qos: Any) -> Any:
            return DataReader(dp, Topic(dp, dds_topic(topic), self.types[msgtype]), qos=qos)

        def writer(topic: str, msgtype: str) -> Any:
            return DataWriter(dp, Topic(dp, dds_topic(topic), self.types[msgtype]), qos=out_qos)

        self.depth = reader(params.depth_topic, IMAGE, sensor)
        self.info = reader(params.info_topic, INFO, sensor)
        self.rgb = reader(params.rgb_topic, IMAGE, sensor) if params.rgb_topic else None
        self.tf = reader("/tf", TF, tf_qos)
        self.tf_static = reader("/tf_static", TF, static_qos)
        self.pose_out = writer(rm.POSE_TOPIC, rm.POSE_TYPE)
        self.markers_out = writer(rm.MARKERS_TOPIC, rm.MARKERS_TYPE)
        self.tree = rm.TransformTree(tolerance_ns=max(int(params.tolerance_s * rm.NS_PER_S), rm.NS_PER_S // 10))
        self._infos: list[Any] = []
        self._colours: list[Any] = []
        self._pending: Any = None

    def _take(self, reader: Any) -> list[Any]:
        return list(reader.take(N=100))

    def spin_once(self) -> bool:
        """Read what arrived; ask about the newest depth image once its partners are here. True if it asked."""
        for static, reader in ((True, self.tf_static), (False, self.tf)):
            for msg in self._take(reader):
                for ts in msg.transforms:
                    self.tree.add(rm.TransformRecord.from_message(ts, static=static))
        self._infos = (self._infos + self._take(self.info))[-50:]
        if self.rgb is not None:
            self._colours = (self._colours + self._take(self.rgb))[-10:]
        depths = self._take(self.depth)
        if depths:
            self._pending = depths[-1]
        if self._pending is None:
            return False
        ns = rm.stamp_ns(self._pending.header.stamp)
        tolerance = int(self.params.tolerance_s * rm.NS_PER_S)
        info = self._partner(self._infos, ns, tolerance)
        rgb = self._partner(self._colours, ns, tolerance) if self.rgb is not None else None
        if info is None or (self.rgb is not None and rgb is None):
            return False
        depth, self._pending = self._pending, None
        self.answer(depth, info, rgb)
        return True

    @staticmethod
    def _partner(messages: list[Any], ns: int, tolerance: int) -> Any:
        stamps = [rm.stamp_ns(m.header.stamp) for m in messages]
        order = sorted(range(len(stamps)), key=stamps.__getitem__)
        i = rm.nearest([stamps[j] for j in order], ns, tolerance)
        return None if i is None else messages[order[i]]

    def answer(self, depth: Any, info: Any, rgb: Any) -> None:
        ns = rm.stamp_ns(depth.header.stamp)
        camera = (self.params.camera_frame or depth.header.frame_id).lstrip("/")
        frame_id, extrinsics = camera, None
        try:
            depth_arr, scale = rm.depth_from_image(depth.encoding, depth.height, depth.width, depth.step,
                                                   depth.is_bigendian, bytes(depth.data))
            colour = None if rgb is None else rm.colour_from_image(rgb.encoding, rgb.height, rgb.width, rgb.step,
                                                                    bytes(rgb.data))
            if self.params.base_frame:
                extrinsics = self.tree.lookup(self.params.base_frame, camera, ns)
                frame_id = self.params.base_frame
            result = self.client.predict(depth_arr, info, extrinsics, colour, depth_scale=scale, **self.options)
        except ServiceUnreachableError:
            raise
        except (rm.TransformError, GraspServiceError, GraspClientError, ValueError) as exc:
            print(f"frame at {ns / rm.NS_PER_S:.3f} s: {exc}", file=sys.stderr)
            return
        self.markers_out.write(self.types.build(rm.MARKERS_TYPE, rm.marker_array(result.grasps, frame_id, ns)))
        best = rm.best_valid(result.grasps)
        if best is not None:
            self.pose_out.write(self.types.build(rm.POSE_TYPE, rm.pose_stamped(best, frame_id, ns)))


def add_arguments(p: Any) -> None:
    p.add_argument("--depth-topic", default="/camera/depth/image_rect_raw",
                   help="sensor_msgs/msg/Image depth, 16UC1 mm or 32FC1 m")
    p.add_argument("--info-topic", default="/camera/depth/camera_info", help="sensor_msgs/msg/CameraInfo of the depth")
    p.add_argument("--rgb-topic", help="sensor_msgs/msg/Image colour registered to the depth")
    p.add_argument("--base-frame", help="tf frame for the grasps, e.g. base_link; default: the camera's")
    p.add_argument("--camera-frame", help="tf frame of the depth images instead of header.frame_id")
    p.add_argument("--tolerance", type=float, default=0.02,
                   help="largest stamp difference in seconds between depth and its camera info or colour")
    p.add_argument("--domain-id", type=int, default=None, help="DDS domain (default: ROS_DOMAIN_ID, else 0)")


def run(args: Any, request_options: dict[str, Any], make_client: Callable[[], GraspClient]) -> int:
    import os

    try:
        import cyclonedds  # noqa: F401
        import rosbags  # noqa: F401
    except ImportError as exc:
        print(f"error: `client ros2` needs the ros extra (pip install 'ugnet-grasp[ros]'): {exc}", file=sys.stderr)
        return 1
    domain = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))
    params = Ros2Params(args.depth_topic, args.info_topic, args.rgb_topic, args.base_frame, args.camera_frame,
                        args.tolerance, domain)
    with make_client() as client:
        node = Ros2GraspNode(params, client, request_options)
        print(f"grasp planner on DDS domain {domain}: {dds_topic(params.depth_topic)} -> "
              f"{dds_topic(rm.POSE_TOPIC)}, {dds_topic(rm.MARKERS_TOPIC)}", file=sys.stderr, flush=True)
        try:
            while True:
                if not node.spin_once():
                    time.sleep(0.005)
        except KeyboardInterrupt:
            return 0
        except ServiceUnreachableError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
