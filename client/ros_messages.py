"""ROS messages to the service's inputs, and the service's answers back to ROS messages, with no ROS library.

Shared by `client bag` (rosbags), the ROS 1 node (rospy) and the ROS 2 node (DDS): each reads its messages with
its own library, then calls these functions on the fields, which have the same names and meaning in ROS 1 and
ROS 2 (`CameraInfo.K` / `k` aside, which `client.camera` reads either way). Outgoing messages are built as
plain nested dicts with ROS 2 field names and stamps as `{"sec", "nanosec"}`; each library's adapter turns them
into its message objects. Nothing here imports rospy, rosbags or cyclonedds, so it is tested on its own.

Units follow the project's conventions: depth in metres (`16UC1` is millimetres), colour as R, G, B.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from client.result import Grasp

NS_PER_S = 1_000_000_000
DEPTH_MM_SCALE = 0.001  # metres per unit of 16UC1 / mono16 depth (REP 118)

POSE_TOPIC = "/grasp/pose"
MARKERS_TOPIC = "/grasp/markers"
RESULT_TOPIC = "/grasp/result"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
MARKERS_TYPE = "visualization_msgs/msg/MarkerArray"

# visualization_msgs/Marker constants
MARKER_LINE_LIST = 5
MARKER_ADD = 0
MARKER_DELETEALL = 3
JAW_LENGTH_M = 0.02  # length of each drawn jaw, across the closing line
LINE_WIDTH_M = 0.003

_DEPTH_DTYPES = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
_COLOUR_CHANNELS = {"rgb8": (3, False), "bgr8": (3, True), "rgba8": (4, False), "bgra8": (4, True)}


class BagFormatError(ValueError):
    """A message the service cannot be asked about (unknown encoding, truncated data)."""


class TransformError(LookupError):
    """No transform between two frames at a stamp; the message names both frames."""


# ---------------------------------------------------------------------------------------------------------------
# stamps


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a ROS 2 `Time` (sec, nanosec), a ROS 1 `rospy.Time` (secs, nsecs) or a dict of either."""
    if isinstance(stamp, dict):
        sec, nsec = stamp.get("sec", stamp.get("secs", 0)), stamp.get("nanosec", stamp.get("nsecs", 0))
    elif hasattr(stamp, "nanosec"):
        sec, nsec = stamp.sec, stamp.nanosec
    else:
        sec, nsec = stamp.secs, stamp.nsecs
    return int(sec) * NS_PER_S + int(nsec)


def stamp_dict(ns: int) -> dict[str, int]:
    """`builtin_interfaces/msg/Time` as a dict: the form stamps take in the jsonl and in outgoing messages."""
    return {"sec": int(ns // NS_PER_S), "nanosec": int(ns % NS_PER_S)}


# ---------------------------------------------------------------------------------------------------------------
# images


def _raw_bytes(data: Any) -> np.ndarray:
    if isinstance(data, np.ndarray):
        return data.view(np.uint8).ravel()
    return np.frombuffer(bytes(data), np.uint8)


def _rows(height: int, width: int, step: int, data: Any, bytes_per_pixel: int) -> np.ndarray:
    """H x (W * bpp) bytes of a row-major image whose rows are `step` bytes apart (padding dropped)."""
    buf = _raw_bytes(data)
    row = width * bytes_per_pixel
    step = step or row
    if step < row or buf.size < step * (height - 1) + row:
        raise BagFormatError(f"image data of {buf.size} bytes is too short for {width}x{height} with step {step}")
    if buf.size < step * height:  # last row's padding may be missing
        buf = np.concatenate([buf, np.zeros(step * height - buf.size, np.uint8)])
    return buf[: step * height].reshape(height, step)[:, :row]


def depth_from_image(encoding: str, height: int, width: int, step: int, is_bigendian: int | bool,
                     data: Any) -> tuple[np.ndarray, float | None]:
    """`sensor_msgs/Image` depth to (array, depth_scale): 16UC1 stays uint16 millimetres, 32FC1 is float metres."""
    if encoding not in _DEPTH_DTYPES:
        raise BagFormatError(f"depth encoding {encoding!r} is not one of {sorted(_DEPTH_DTYPES)}")
    kind = _DEPTH_DTYPES[encoding]
    dtype = np.dtype((">" if is_bigendian else "<") + kind)
    rows = _rows(height, width, step, data, dtype.itemsize)
    depth = np.ascontiguousarray(rows).view(dtype).reshape(height, width).astype(dtype.newbyteorder("="))
    return (depth, DEPTH_MM_SCALE) if kind == "u2" else (depth.astype(np.float32), None)


def colour_from_image(encoding: str, height: int, width: int, step: int, data: Any) -> np.ndarray:
    """`sensor_msgs/Image` colour (rgb8, bgr8, rgba8, bgra8, mono8) to H x W x 3 uint8 R, G, B."""
    if encoding == "mono8":
        grey = _rows(height, width, step, data, 1)
        return np.repeat(grey[:, :, None], 3, axis=2)
    if encoding not in _COLOUR_CHANNELS:
        raise BagFormatError(f"colour encoding {encoding!r} is not one of {sorted(_COLOUR_CHANNELS) + ['mono8']}")
    channels, bgr = _COLOUR_CHANNELS[encoding]
    pixels = _rows(height, width, step, data, channels).reshape(height, width, channels)[:, :, :3]
    return np.ascontiguousarray(pixels[:, :, ::-1] if bgr else pixels)


def colour_from_compressed(fmt: str, data: Any) -> np.ndarray:
    """`sensor_msgs/CompressedImage` (JPEG or PNG, as image_transport's `compressed` writes) to R, G, B."""
    bgr = cv2.imdecode(_raw_bytes(data), cv2.IMREAD_COLOR)
    if bgr is None:
        raise BagFormatError(f"cannot decode compressed colour image (format {fmt!r})")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def depth_from_compressed(fmt: str, data: Any) -> tuple[np.ndarray, float | None]:
    """`compressedDepth` (image_transport's depth plugin: a 12-byte header, then PNG) to depth as
    `depth_from_image` returns it. 16UC1 is the PNG's millimetres; 32FC1 is stored as quantised inverse depth,
    `depth = a / (q - b)` with `a, b` in the header (0 = no reading)."""
    buf = _raw_bytes(data)
    encoding = fmt.split(";")[0].strip()
    if "rvl" in fmt.lower():
        raise BagFormatError(f"compressedDepth format {fmt!r}: RVL is not supported, record with png")
    header, png = (buf[:12], buf[12:]) if buf[:8].tobytes() != b"\x89PNG\r\n\x1a\n" else (None, buf)
    image = cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint16:
        raise BagFormatError(f"cannot decode compressedDepth image (format {fmt!r})")
    if encoding in ("16UC1", "mono16"):
        return image, DEPTH_MM_SCALE
    if encoding == "32FC1":
        if header is None:
            raise BagFormatError("32FC1 compressedDepth without its quantisation header")
        quant_a, quant_b = np.frombuffer(header[4:12].tobytes(), "<f4")
        q = image.astype(np.float32)
        with np.errstate(divide="ignore"):
            depth = np.where(q > 0, quant_a / (q - quant_b), 0.0).astype(np.float32)
        return depth, None
    raise BagFormatError(f"compressedDepth encoding {encoding!r} is not 16UC1 or 32FC1")


def metres(depth: np.ndarray, depth_scale: float | None) -> np.ndarray:
    """Depth as float32 metres, whichever form `depth_from_*` returned."""
    return depth.astype(np.float32) * np.float32(depth_scale) if depth_scale is not None else depth


# ---------------------------------------------------------------------------------------------------------------
# transforms


def quaternion_matrix(q: Any) -> np.ndarray:
    """3x3 rotation of a unit quaternion (x, y, z, w), as geometry_msgs orders it."""
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (tf2 interpolates rotations this way)."""
    q0, q1 = q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1)
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + t * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(dot)
    return (math.sin((1 - t) * theta) * q0 + math.sin(t * theta) * q1) / math.sin(theta)


def matrix(translation: Any, rotation: Any) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = quaternion_matrix(rotation)
    t[:3, 3] = np.asarray(translation, float)
    return t


@dataclass(frozen=True)
class TransformRecord:
    """One `geometry_msgs/TransformStamped` of /tf or /tf_static: `T_parent_child` at `stamp_ns`."""

    parent: str
    child: str
    stamp_ns: int
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]  # x, y, z, w
    static: bool

    @classmethod
    def from_message(cls, ts: Any, static: bool) -> TransformRecord:
        tr, rot = ts.transform.translation, ts.transform.rotation
        return cls(ts.header.frame_id.lstrip("/"), ts.child_frame_id.lstrip("/"), stamp_ns(ts.header.stamp),
                   (tr.x, tr.y, tr.z), (rot.x, rot.y, rot.z, rot.w), static)


class TransformTree:
    """The tf tree of a recording: chains transforms between any two connected frames at a stamp.

    Static transforms hold at every stamp. Dynamic ones are interpolated (translation linearly, rotation by
    slerp) between the samples around the stamp, and held for `tolerance_ns` before the first or after the
    last sample; beyond that the lookup fails, as tf2's extrapolation does.
    """

    def __init__(self, tolerance_ns: int = NS_PER_S // 10) -> None:
        self.tolerance_ns = tolerance_ns
        self._static: dict[str, TransformRecord] = {}
        self._dynamic: dict[str, list[TransformRecord]] = {}

    def add(self, record: TransformRecord) -> None:
        if record.static:
            self._static[record.child] = record
            return
        samples = self._dynamic.setdefault(record.child, [])
        if samples and samples[-1].stamp_ns <= record.stamp_ns:
            samples.append(record)
        else:
            bisect.insort(samples, record, key=lambda r: r.stamp_ns)

    @property
    def frames(self) -> set[str]:
        known = set(self._static) | set(self._dynamic)
        return known | {r.parent for r in self._static.values()} | {s[-1].parent for s in self._dynamic.values()}

    def records(self) -> list[TransformRecord]:
        return list(self._static.values()) + [r for samples in self._dynamic.values() for r in samples]

    def _parent(self, child: str) -> str | None:
        if child in self._static:
            return self._static[child].parent
        if child in self._dynamic:
            return self._dynamic[child][-1].parent
        return None

    def _edge(self, child: str, at_ns: int) -> np.ndarray:
        """T_parent_child at the stamp."""
        if child in self._static:
            r = self._static[child]
            return matrix(r.translation, r.rotation)
        samples = self._dynamic[child]
        stamps = [r.stamp_ns for r in samples]
        i = bisect.bisect_left(stamps, at_ns)
        if i < len(samples) and stamps[i] == at_ns:
            return matrix(samples[i].translation, samples[i].rotation)
        if i == 0 or i == len(samples):
            nearest = samples[0] if i == 0 else samples[-1]
            if abs(nearest.stamp_ns - at_ns) > self.tolerance_ns:
                raise TransformError(
                    f"transform from {nearest.parent!r} to {child!r} is recorded from {stamps[0] / NS_PER_S:.3f} s "
                    f"to {stamps[-1] / NS_PER_S:.3f} s, not at {at_ns / NS_PER_S:.3f} s")
            return matrix(nearest.translation, nearest.rotation)
        a, b = samples[i - 1], samples[i]
        t = (at_ns - a.stamp_ns) / (b.stamp_ns - a.stamp_ns)
        translation = (1 - t) * np.asarray(a.translation) + t * np.asarray(b.translation)
        return matrix(translation, slerp(np.asarray(a.rotation), np.asarray(b.rotation), t))

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while (parent := self._parent(chain[-1])) is not None and parent not in chain:
            chain.append(parent)
        return chain

    def lookup(self, target: str, source: str, at_ns: int) -> np.ndarray:
        """`T_target_source` at the stamp: maps a point in `source` to `target` (tf2's lookup_transform order).
        Raises TransformError naming both frames when they are not connected."""
        target, source = target.lstrip("/"), source.lstrip("/")
        up_source, up_target = self._chain(source), self._chain(target)
        common = next((f for f in up_source if f in up_target), None)
        if common is None:
            known = ", ".join(sorted(self.frames)) or "none"
            raise TransformError(f"no transform from {target!r} to {source!r} in the recording's tf "
                                 f"(frames known: {known})")

        def to_common(chain: list[str]) -> np.ndarray:
            t = np.eye(4)
            for child in chain[: chain.index(common)]:
                t = self._edge(child, at_ns) @ t
            return t

        return np.linalg.inv(to_common(up_target)) @ to_common(up_source)


# ---------------------------------------------------------------------------------------------------------------
# pairing


def nearest(stamps: list[int], at_ns: int, tolerance_ns: int) -> int | None:
    """Index of the stamp nearest `at_ns` in a sorted list, or None if none is within the tolerance."""
    i = bisect.bisect_left(stamps, at_ns)
    best = min((j for j in (i - 1, i) if 0 <= j < len(stamps)), key=lambda j: abs(stamps[j] - at_ns), default=None)
    if best is None or abs(stamps[best] - at_ns) > tolerance_ns:
        return None
    return best


# ---------------------------------------------------------------------------------------------------------------
# outgoing messages (ROS 2 field names, stamps as dicts)


def header(frame_id: str, ns: int) -> dict[str, Any]:
    return {"stamp": stamp_dict(ns), "frame_id": frame_id}


def best_valid(grasps: tuple[Grasp, ...] | list[Grasp]) -> Grasp | None:
    """The first valid grasp with a pose (the service sorts best first)."""
    return next((g for g in grasps if g.valid and g.robot is not None), None)


def pose_dict(grasp: Grasp) -> dict[str, Any]:
    r = grasp.robot
    assert r is not None
    x, y, z, w = r.quaternion
    return {"position": {"x": r.x, "y": r.y, "z": r.z}, "orientation": {"x": x, "y": y, "z": z, "w": w}}


def pose_stamped(grasp: Grasp, frame_id: str, ns: int) -> dict[str, Any]:
    """`geometry_msgs/PoseStamped` of a grasp: the gripper pose of the contract (z = approach, x = closing)."""
    return {"header": header(frame_id, ns), "pose": pose_dict(grasp)}


def quality_colour(quality: float, valid: bool) -> dict[str, float]:
    """Red (0) to green (1) by quality; invalid grasps grey and half transparent."""
    if not valid:
        return {"r": 0.5, "g": 0.5, "b": 0.5, "a": 0.5}
    q = min(max(float(quality), 0.0), 1.0)
    return {"r": 1.0 - q, "g": q, "b": 0.0, "a": 1.0}


def marker_array(grasps: tuple[Grasp, ...] | list[Grasp], frame_id: str, ns: int,
                 namespace: str = "grasps") -> dict[str, Any]:
    """`visualization_msgs/MarkerArray`: a DELETEALL, then one LINE_LIST per grasp, drawn in the gripper frame:
    the closing line at the grasp's width and a jaw across each end. Marker id = rank (0 = best)."""
    markers: list[dict[str, Any]] = [{"header": header(frame_id, ns), "ns": namespace, "id": 0,
                                      "action": MARKER_DELETEALL}]
    for rank, g in enumerate(grasps):
        if g.robot is None:
            continue
        half, jaw = g.robot.width_m / 2, JAW_LENGTH_M / 2
        segments = [(-half, 0.0), (half, 0.0), (-half, -jaw), (-half, jaw), (half, -jaw), (half, jaw)]
        colour = quality_colour(g.quality, g.valid)
        markers.append({
            "header": header(frame_id, ns), "ns": namespace, "id": rank, "type": MARKER_LINE_LIST,
            "action": MARKER_ADD, "pose": pose_dict(g), "scale": {"x": LINE_WIDTH_M, "y": 0.0, "z": 0.0},
            "color": colour, "points": [{"x": x, "y": y, "z": 0.0} for x, y in segments],
            "text": f"{rank}: q={g.quality:.2f}{'' if g.valid else ' ' + str(g.reason)}",
        })
    return {"markers": markers}
