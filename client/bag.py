"""`python -m client bag`: a ROS 1 `.bag` or ROS 2 bag (sqlite3 or MCAP) in, grasps out as JSON lines and as a
ROS 2 bag of `PoseStamped` / `MarkerArray` that Foxglove or RViz replays beside the recording.

Reading and writing bags is rosbags' (the `ros` extra); turning messages into requests and answers into
messages is `client.ros_messages`; talking to the service is `GraspClient`. This module only walks the
recording: it pairs depth, colour and camera info by header stamp, chains tf to the camera at each stamp, and
streams the frames to the service in stamp order, holding no more images than the pairing needs.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from client import ros_messages as rm
from client.errors import GraspClientError, GraspServiceError
from client.grasp_client import GraspClient, ServiceUnreachableError

TF_TOPICS = ("/tf", "tf")
TF_STATIC_TOPICS = ("/tf_static", "tf_static")
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
OUT_BAG = "grasps"
OUT_JSONL = "grasps.jsonl"
TF_OUT = "/tf"
TF_STATIC_OUT = "/tf_static"

_NUMPY = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "octet": np.uint8, "int8": np.int8,
          "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
          "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64}


def build_message(typestore: Any, msgtype: str, value: dict[str, Any] | None = None) -> Any:
    """A rosbags message of `msgtype` from a nested dict (`client.ros_messages`' form); fields the dict leaves
    out get ROS's defaults (0, "", empty sequences), so one dict serves every distribution's variant."""
    from rosbags.interfaces import Nodetype

    value = value or {}
    _, fields = typestore.fielddefs[msgtype]

    def convert(kind: Any, spec: Any, v: Any) -> Any:
        if kind == Nodetype.BASE:
            name = spec[0]
            if name == "string":
                return "" if v is None else str(v)
            if name == "bool":
                return bool(v)
            return _NUMPY[name](0 if v is None else v).item()
        if kind == Nodetype.NAME:
            return build_message(typestore, spec, v)
        (inner_kind, inner_spec), length = spec
        if inner_kind == Nodetype.BASE and inner_spec[0] != "string":
            count = length if kind == Nodetype.ARRAY else 0
            return np.asarray(v, _NUMPY[inner_spec[0]]) if v is not None else np.zeros(count, _NUMPY[inner_spec[0]])
        items = list(v or [])
        if kind == Nodetype.ARRAY:
            items += [None] * (length - len(items))
        return [convert(inner_kind, inner_spec, item) for item in items]

    return typestore.types[msgtype](**{name: convert(kind, spec, value.get(name)) for name, (kind, spec) in fields})


def transform_message(record: rm.TransformRecord) -> dict[str, Any]:
    x, y, z = record.translation
    qx, qy, qz, qw = record.rotation
    return {"header": rm.header(record.parent, record.stamp_ns), "child_frame_id": record.child,
            "transform": {"translation": {"x": x, "y": y, "z": z}, "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}}


@dataclass(frozen=True)
class BagOptions:
    """What to read: the topics, the frames and how near stamps must be to pair."""

    depth_topic: str
    info_topic: str
    rgb_topic: str | None = None
    base_frame: str | None = None
    camera_frame: str | None = None
    tolerance_s: float = 0.02


@dataclass
class Frame:
    """One depth image with what the service needs: colour if any, camera info, and the camera's frame."""

    stamp_ns: int
    depth: np.ndarray
    depth_scale: float | None
    info: Any
    frame_id: str
    rgb: np.ndarray | None = None


@dataclass
class Plan:
    """Pass one's result: which messages make up each frame, the tf tree, and the depth frames left out."""

    frames: list[tuple[int, int, int | None]] = field(default_factory=list)  # depth stamp, info index, rgb index
    infos: list[Any] = field(default_factory=list)
    rgb_stamps: list[int] = field(default_factory=list)
    tree: rm.TransformTree = field(default_factory=rm.TransformTree)
    unpaired: list[tuple[int, str]] = field(default_factory=list)  # depth stamp, why


def open_reader(path: Path) -> Any:
    """AnyReader for a ROS 1 bag file or a ROS 2 bag folder; ROS 2 types default to Humble's definitions."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    return AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def _connections(reader: Any, topic: str) -> list[Any]:
    found = [c for c in reader.connections if c.topic == topic]
    if not found:
        topics = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections}))
        raise rm.BagFormatError(f"topic {topic!r} is not in the recording; it has: {topics}")
    for c in found:
        if c.msgtype not in (IMAGE, COMPRESSED, "sensor_msgs/msg/CameraInfo"):
            raise rm.BagFormatError(f"topic {topic!r} holds {c.msgtype}, not an image or camera info")
    return found


def plan_frames(reader: Any, options: BagOptions) -> Plan:
    """Pass one: stamps of every image, all camera infos and tf; each depth image paired with the nearest
    camera info (and colour image) within the tolerance."""
    plan = Plan(tree=rm.TransformTree(tolerance_ns=max(int(options.tolerance_s * rm.NS_PER_S), rm.NS_PER_S // 10)))
    depth_conns = _connections(reader, options.depth_topic)
    info_conns = _connections(reader, options.info_topic)
    rgb_conns = _connections(reader, options.rgb_topic) if options.rgb_topic else []
    tf_conns = [c for c in reader.connections if c.topic in TF_TOPICS + TF_STATIC_TOPICS and c.msgtype == TF_MESSAGE]
    depth_stamps, infos, rgb_stamps = set(), [], set()
    kinds = {**{c.id: "depth" for c in depth_conns}, **{c.id: "info" for c in info_conns},
             **{c.id: "rgb" for c in rgb_conns}, **{c.id: "tf" for c in tf_conns}}
    for con, _, raw in reader.messages(connections=depth_conns + info_conns + rgb_conns + tf_conns):
        msg = reader.deserialize(raw, con.msgtype)
        kind = kinds[con.id]
        if kind == "tf":
            for ts in msg.transforms:
                plan.tree.add(rm.TransformRecord.from_message(ts, static=con.topic in TF_STATIC_TOPICS))
        elif kind == "info":
            infos.append((rm.stamp_ns(msg.header.stamp), msg))
        else:
            (depth_stamps if kind == "depth" else rgb_stamps).add(rm.stamp_ns(msg.header.stamp))
    infos.sort(key=lambda pair: pair[0])
    plan.infos = [msg for _, msg in infos]
    info_stamps = [stamp for stamp, _ in infos]
    plan.rgb_stamps = sorted(rgb_stamps)
    tolerance_ns = int(options.tolerance_s * rm.NS_PER_S)
    for stamp in sorted(depth_stamps):
        i = rm.nearest(info_stamps, stamp, tolerance_ns)
        j = rm.nearest(plan.rgb_stamps, stamp, tolerance_ns) if options.rgb_topic else None
        if i is None:
            plan.unpaired.append((stamp, f"no camera info on {options.info_topic} within {options.tolerance_s} s"))
        elif options.rgb_topic and j is None:
            plan.unpaired.append((stamp, f"no colour image on {options.rgb_topic} within {options.tolerance_s} s"))
        else:
            plan.frames.append((stamp, i, j))
    return plan


def decode_depth(msg: Any, msgtype: str) -> tuple[np.ndarray, float | None]:
    if msgtype == COMPRESSED:
        return rm.depth_from_compressed(msg.format, msg.data)
    return rm.depth_from_image(msg.encoding, msg.height, msg.width, msg.step, msg.is_bigendian, msg.data)


def decode_colour(msg: Any, msgtype: str) -> np.ndarray:
    if msgtype == COMPRESSED:
        return rm.colour_from_compressed(msg.format, msg.data)
    return rm.colour_from_image(msg.encoding, msg.height, msg.width, msg.step, msg.data)


def iter_frames(reader: Any, options: BagOptions, plan: Plan) -> Iterator[Frame]:
    """Pass two: the planned frames in stamp order, each image decoded once and dropped once no frame needs it."""
    depth_conns = _connections(reader, options.depth_topic)
    rgb_conns = _connections(reader, options.rgb_topic) if options.rgb_topic else []
    wanted_depth = {stamp: k for k, (stamp, _, _) in enumerate(plan.frames)}
    uses_rgb: dict[int, int] = {}
    for _, _, j in plan.frames:
        if j is not None:
            uses_rgb[j] = uses_rgb.get(j, 0) + 1
    wanted_rgb = {plan.rgb_stamps[j]: j for j in uses_rgb}
    depth_ids = {c.id for c in depth_conns}
    depths: dict[int, tuple[np.ndarray, float | None, str]] = {}
    colours: dict[int, np.ndarray] = {}
    next_k = 0
    for con, _, raw in reader.messages(connections=depth_conns + rgb_conns):
        msg = reader.deserialize(raw, con.msgtype)
        stamp = rm.stamp_ns(msg.header.stamp)
        if con.id in depth_ids:
            k = wanted_depth.pop(stamp, None)
            if k is not None:
                depths[k] = (*decode_depth(msg, con.msgtype), options.camera_frame or msg.header.frame_id)
        elif stamp in wanted_rgb:
            colours[wanted_rgb.pop(stamp)] = decode_colour(msg, con.msgtype)
        while next_k < len(plan.frames) and next_k in depths:
            stamp_k, i, j = plan.frames[next_k]
            if j is not None and j not in colours:
                break
            depth, scale, frame_id = depths.pop(next_k)
            rgb = None if j is None else colours[j]
            if j is not None:
                uses_rgb[j] -= 1
                if uses_rgb[j] == 0:
                    del colours[j]
            yield Frame(stamp_k, depth, scale, plan.infos[i], frame_id.lstrip("/"), rgb)
            next_k += 1


class GraspBagWriter:
    """`DIR/grasps`: a ROS 2 bag (MCAP) of the best valid grasp's PoseStamped, the top-k MarkerArray and the
    recording's tf (so a viewer can place the base frame), each message stamped with its frame's stamp."""

    def __init__(self, path: Path) -> None:
        from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.typestore = get_typestore(Stores.ROS2_HUMBLE)
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        never = QosTime(0x7FFFFFFF, 0xFFFFFFFF)
        latched = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, never,
                      never, QosLiveliness.AUTOMATIC, never, False)
        add = self._writer.add_connection
        self._pose = add(rm.POSE_TOPIC, rm.POSE_TYPE, typestore=self.typestore)
        self._markers = add(rm.MARKERS_TOPIC, rm.MARKERS_TYPE, typestore=self.typestore)
        self._tf = add(TF_OUT, TF_MESSAGE, typestore=self.typestore)
        self._tf_static = add(TF_STATIC_OUT, TF_MESSAGE, typestore=self.typestore, offered_qos_profiles=[latched])

    def _write(self, connection: Any, msgtype: str, value: dict[str, Any], at_ns: int) -> None:
        msg = build_message(self.typestore, msgtype, value)
        self._writer.write(connection, at_ns, self.typestore.serialize_cdr(msg, msgtype))

    def write_tf(self, records: list[rm.TransformRecord], first_ns: int) -> None:
        static = [transform_message(r) for r in records if r.static]
        if static:
            self._write(self._tf_static, TF_MESSAGE, {"transforms": static}, first_ns)
        for r in sorted((r for r in records if not r.static), key=lambda r: r.stamp_ns):
            self._write(self._tf, TF_MESSAGE, {"transforms": [transform_message(r)]}, r.stamp_ns)

    def write_grasps(self, grasps: Any, frame_id: str, at_ns: int) -> bool:
        """Markers for every grasp; a pose only when one is valid. True if a pose was written."""
        self._write(self._markers, rm.MARKERS_TYPE, rm.marker_array(grasps, frame_id, at_ns), at_ns)
        best = rm.best_valid(grasps)
        if best is not None:
            self._write(self._pose, rm.POSE_TYPE, rm.pose_stamped(best, frame_id, at_ns), at_ns)
        return best is not None

    def close(self) -> None:
        self._writer.close()


def _error_line(stamp_ns: int, code: str, message: str, status: int | None = None) -> dict[str, Any]:
    error: dict[str, Any] = {"code": code, "message": message}
    if status is not None:
        error["status"] = status
    return {"stamp": rm.stamp_dict(stamp_ns), "error": error}


@dataclass
class BagSummary:
    frames: int = 0
    answered: int = 0
    poses: int = 0
    failures: list[str] = field(default_factory=list)


def process_bag(path: Path, out_dir: Path, options: BagOptions, client: GraspClient, request_options: dict[str, Any],
                progress: Callable[[int], Any] | None = None) -> BagSummary:
    """Ask the service about every paired depth frame of the recording; write DIR/grasps.jsonl and DIR/grasps.

    A frame that cannot be asked about (unpaired, no transform, a message the service refuses) gets a line with
    `error` instead of the response, so the jsonl has one line per depth frame; an unreachable service stops
    the run (ServiceUnreachableError)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    bag_path = out_dir / OUT_BAG
    if bag_path.exists():
        raise FileExistsError(f"{bag_path} exists; remove it or choose another --out")
    summary = BagSummary()
    with open_reader(path) as reader:
        plan = plan_frames(reader, options)
        summary.frames = len(plan.frames) + len(plan.unpaired)
        lines: list[tuple[int, dict[str, Any]]] = [(s, _error_line(s, "unpaired", why)) for s, why in plan.unpaired]
        summary.failures += [f"{s / rm.NS_PER_S:.3f} s: {why}" for s, why in plan.unpaired]
        bar = progress(len(plan.frames)) if progress else None
        writer = GraspBagWriter(bag_path)
        try:
            records = plan.tree.records()
            if records:
                writer.write_tf(records, min([r.stamp_ns for r in records] + [s for s, _, _ in plan.frames[:1]]))
            for frame in iter_frames(reader, options, plan):
                line = _ask(frame, plan.tree, options, client, request_options, writer, summary)
                lines.append((frame.stamp_ns, line))
                if bar is not None:
                    bar.update(1)
        finally:
            writer.close()
            if bar is not None:
                bar.close()
            lines.sort(key=lambda pair: pair[0])
            with open(out_dir / OUT_JSONL, "w") as jsonl:
                for _, line in lines:
                    jsonl.write(json.dumps(line) + "\n")
    return summary


def _ask(frame: Frame, tree: rm.TransformTree, options: BagOptions, client: GraspClient,
         request_options: dict[str, Any], writer: GraspBagWriter, summary: BagSummary) -> dict[str, Any]:
    when = f"{frame.stamp_ns / rm.NS_PER_S:.3f} s"
    extrinsics, frame_id = None, frame.frame_id
    try:
        if options.base_frame:
            extrinsics = tree.lookup(options.base_frame, frame.frame_id, frame.stamp_ns)
            frame_id = options.base_frame
        result = client.predict(frame.depth, frame.info, extrinsics, frame.rgb, depth_scale=frame.depth_scale,
                                **request_options)
    except rm.TransformError as exc:
        summary.failures.append(f"{when}: {exc}")
        return _error_line(frame.stamp_ns, "no_transform", str(exc))
    except ServiceUnreachableError:
        raise
    except GraspServiceError as exc:
        summary.failures.append(f"{when}: {exc}")
        return _error_line(frame.stamp_ns, exc.code, exc.message, exc.status_code)
    except (GraspClientError, ValueError) as exc:
        summary.failures.append(f"{when}: {exc}")
        return _error_line(frame.stamp_ns, "invalid_input", str(exc))
    summary.answered += 1
    summary.poses += writer.write_grasps(result.grasps, frame_id, frame.stamp_ns)
    return {**result.raw, "stamp": rm.stamp_dict(frame.stamp_ns)}


def add_arguments(p: Any) -> None:
    p.add_argument("bag", help="a ROS 1 .bag file or a ROS 2 bag folder (sqlite3 or MCAP storage)")
    p.add_argument("--depth-topic", required=True,
                   help="sensor_msgs/Image (16UC1 mm or 32FC1 m) or CompressedImage (compressedDepth)")
    p.add_argument("--info-topic", required=True, help="sensor_msgs/CameraInfo of the depth camera")
    p.add_argument("--rgb-topic", help="colour registered to the depth: Image (rgb8, bgr8, ...) or CompressedImage")
    p.add_argument("--base-frame", help="tf frame the grasps are given in (e.g. base_link); default: the camera's")
    p.add_argument("--camera-frame", help="use this tf frame for the depth images instead of their header.frame_id")
    p.add_argument("--tolerance", type=float, default=0.02,
                   help="largest stamp difference in seconds between a depth image and its camera info or colour "
                        "(default 0.02)")
    p.add_argument("--out", default="grasps-out", help="output folder for grasps.jsonl and the grasps bag "
                                                       "(default grasps-out)")


def run(args: Any, request_options: dict[str, Any], make_client: Callable[[], GraspClient]) -> int:
    try:
        import rosbags  # noqa: F401
        from tqdm import tqdm
    except ImportError as exc:
        print(f"error: `client bag` needs the ros extra (pip install 'ugnet-grasp[ros]'): {exc}", file=sys.stderr)
        return 1

    options = BagOptions(args.depth_topic, args.info_topic, args.rgb_topic, args.base_frame, args.camera_frame,
                         args.tolerance)
    out_dir = Path(args.out)
    try:
        with make_client() as client:
            summary = process_bag(Path(args.bag), out_dir, options, client, request_options,
                                  progress=lambda n: tqdm(total=n, unit="frame", file=sys.stderr, disable=None))
    except (rm.BagFormatError, FileExistsError, FileNotFoundError, ServiceUnreachableError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # rosbags' reader errors have no common base: name the file and what went wrong
        if type(exc).__module__.startswith("rosbags"):
            print(f"error: cannot read {args.bag}: {exc}", file=sys.stderr)
            return 1
        raise
    for failure in summary.failures:
        print(f"frame at {failure}", file=sys.stderr)
    print(f"{summary.answered} of {summary.frames} frames answered, {summary.poses} poses; wrote "
          f"{out_dir / OUT_JSONL} and {out_dir / OUT_BAG} ({rm.POSE_TOPIC}, {rm.MARKERS_TOPIC})", file=sys.stderr)
    return 0 if not summary.failures else 1
