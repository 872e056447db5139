"""`client bag`: recordings written here with rosbags (ROS 2 MCAP and sqlite3, ROS 1), replayed against a canned
service that records what it was sent; the output bag is read back with rosbags."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

rosbags = pytest.importorskip("rosbags")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from client import ros_messages as rm  # noqa: E402
from client.__main__ import main  # noqa: E402
from client.bag import BagOptions, process_bag  # noqa: E402
from client.grasp_client import GraspClient  # noqa: E402

H, W = 48, 64
K = [474.0, 0, 32.0, 0, 471.0, 24.0, 0, 0, 1]
OPT = "camera_depth_optical_frame"
DEPTH, INFO, RGB = "/camera/depth/image_rect_raw", "/camera/depth/camera_info", "/camera/color/image_raw"
# camera 0.45 m above the table looking down: x_base = x_cam + 0.5, y_base = -y_cam, z_base = 0.45 - z_cam
T_BASE_CAMERA = np.array([[1, 0, 0, 0.5], [0, -1, 0, 0.0], [0, 0, -1, 0.45], [0, 0, 0, 1]], float)
Q_BASE_CAMERA = (1.0, 0.0, 0.0, 0.0)  # 180 degrees about x


def typestore(fmt: str):
    ts = get_typestore(Stores.ROS2_HUMBLE if fmt == "ros2" else Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # rosbags' Noetic store has no tf2_msgs
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return ts


class Recorder:
    """Writes a RealSense-like recording in one of three containers."""

    def __init__(self, path: Path, fmt: str, storage: str = "mcap") -> None:
        self.fmt, self.ts = fmt, typestore(fmt)
        if fmt == "ros2":
            from rosbags.rosbag2 import StoragePlugin, Writer
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.writer, self.ser = Writer(path, version=9, storage_plugin=plugin), self.ts.serialize_cdr
        else:
            from rosbags.rosbag1 import Writer
            self.writer, self.ser = Writer(path), self.ts.serialize_ros1
        self.writer.open()
        self.connections: dict[str, object] = {}

    def t(self, name: str):
        return self.ts.types[name]

    def header(self, ns: int, frame: str):
        stamp = self.t("builtin_interfaces/msg/Time")(sec=ns // 10**9, nanosec=ns % 10**9)
        extra = {} if self.fmt == "ros2" else {"seq": 0}
        return self.t("std_msgs/msg/Header")(**extra, stamp=stamp, frame_id=frame)

    def write(self, topic: str, msg, ns: int) -> None:
        msgtype = msg.__msgtype__
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.ts)
        self.writer.write(self.connections[topic], ns, self.ser(msg, msgtype))

    def transform(self, topic: str, ns: int, parent: str, child: str, xyz, q) -> None:
        t = self.t
        translation = t("geometry_msgs/msg/Vector3")(x=xyz[0], y=xyz[1], z=xyz[2])
        rotation = t("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3])
        tr = t("geometry_msgs/msg/Transform")(translation=translation, rotation=rotation)
        ts = t("geometry_msgs/msg/TransformStamped")(header=self.header(ns, parent), child_frame_id=child, transform=tr)
        self.write(topic, t("tf2_msgs/msg/TFMessage")(transforms=[ts]), ns)

    def image(self, topic: str, ns: int, encoding: str, pixels: np.ndarray, frame: str = OPT, pad: int = 0) -> None:
        rows = pixels.reshape(pixels.shape[0], -1).view(np.uint8)
        if pad:
            rows = np.hstack([rows, np.zeros((rows.shape[0], pad), np.uint8)])
        msg = self.t("sensor_msgs/msg/Image")(header=self.header(ns, frame), height=pixels.shape[0],
                                              width=pixels.shape[1], encoding=encoding, is_bigendian=0,
                                              step=rows.shape[1], data=np.ascontiguousarray(rows).ravel())
        self.write(topic, msg, ns)

    def info(self, ns: int, frame: str = OPT) -> None:
        t = self.t
        roi = t("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        kw = dict(header=self.header(ns, frame), height=H, width=W, distortion_model="plumb_bob", binning_x=0,
                  binning_y=0, roi=roi)
        mats = dict(d=np.zeros(5), k=np.array(K), r=np.eye(3).ravel(), p=np.zeros(12))
        if self.fmt == "ros1":
            mats = {name.upper(): value for name, value in mats.items()}
        self.write(INFO, t("sensor_msgs/msg/CameraInfo")(**kw, **mats), ns)

    def close(self) -> None:
        self.writer.close()


def depth_frame(k: int) -> np.ndarray:
    """Table at 0.45 m with a box 3 cm high that moves with k; millimetre-exact values."""
    depth = np.full((H, W), 0.45, np.float32)
    depth[16:32, 20 + 4 * k:30 + 4 * k] = 0.42
    return depth


def colour_frame(k: int) -> np.ndarray:
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 200, 10 * k, 30  # R, G, B distinct so a swap shows
    return rgb


def record(path: Path, fmt: str, frames: int = 3, depth_encoding: str = "16UC1", rgb: str | None = None,
           storage: str = "mcap", info_offset_ns: int = 0, static_tf: bool = True) -> None:
    rec = Recorder(path, fmt, storage)
    if static_tf:
        rec.transform("/tf_static", 10**9, "base_link", OPT, T_BASE_CAMERA[:3, 3], Q_BASE_CAMERA)
    for k in range(frames):
        ns = (2 + k) * 10**9 + 5_000_000
        d = depth_frame(k)
        rec.image(DEPTH, ns, depth_encoding,
                  np.rint(d * 1000).astype("<u2") if depth_encoding == "16UC1" else d.astype("<f4"), pad=4)
        rec.info(ns + info_offset_ns)
        if rgb:
            c = colour_frame(k)
            rec.image(RGB, ns + 3_000_000, rgb, c[..., ::-1].copy() if rgb == "bgr8" else c)
    rec.close()


class Canned:
    """A service stand-in: answers every request with one valid and one invalid grasp, remembers the parts."""

    def __init__(self, multipart_parts, grasp_body) -> None:
        self.parts: list[dict[str, bytes]] = []
        self._parse, self._body = multipart_parts, grasp_body

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.parts.append(self._parse(request))
        body = self._body()
        invalid = json.loads(json.dumps(body["grasps"][0]))
        invalid.update(valid=False, reason="edge", quality=0.4)
        invalid["robot"]["x"] = 0.6
        body["grasps"] = [invalid, body["grasps"][0]]  # best is invalid: the pose must be the valid one
        return httpx.Response(200, json=body)

    def depth_mm(self, k: int) -> np.ndarray:
        return cv2.imdecode(np.frombuffer(self.parts[k]["depth"], np.uint8), cv2.IMREAD_UNCHANGED)

    def request(self, k: int) -> dict:
        return json.loads(self.parts[k]["request"])


@pytest.fixture
def canned(multipart_parts, grasp_body):
    return Canned(multipart_parts, grasp_body)


def run_bag(path: Path, out: Path, canned: Canned, **options) -> object:
    opts = BagOptions(DEPTH, INFO, **{"base_frame": "base_link", **options})
    with GraspClient("http://grasp.test", transport=httpx.MockTransport(canned)) as client:
        return process_bag(path, out, opts, client, {"top_k": 2})


def read_output(out: Path) -> tuple[list[dict], list, list]:
    lines = [json.loads(line) for line in (out / "grasps.jsonl").read_text().splitlines()]
    with AnyReader([out / "grasps"]) as rd:
        msgs = [(con.topic, rd.deserialize(raw, con.msgtype)) for con, _, raw in rd.messages()]
    poses = [m for topic, m in msgs if topic == rm.POSE_TOPIC]
    markers = [m for topic, m in msgs if topic == rm.MARKERS_TOPIC]
    return lines, poses, markers


@pytest.mark.parametrize(("fmt", "storage"), [("ros2", "mcap"), ("ros2", "sqlite3"), ("ros1", None)])
def test_each_frame_is_asked_once_and_its_valid_grasp_lands_in_the_output_bag(tmp_path, canned, fmt, storage):
    bag = tmp_path / ("in.bag" if fmt == "ros1" else "in")
    record(bag, fmt, storage=storage or "mcap")
    summary = run_bag(bag, tmp_path / "out", canned)
    assert (summary.frames, summary.answered, summary.poses, summary.failures) == (3, 3, 3, [])
    for k in range(3):
        assert np.array_equal(canned.depth_mm(k), np.rint(depth_frame(k) * 1000).astype(np.uint16))
        req = canned.request(k)
        assert np.allclose(req["extrinsics"], T_BASE_CAMERA, atol=1e-9)
        assert req["intrinsics"] == {"fx": 474.0, "fy": 471.0, "cx": 32.0, "cy": 24.0, "width": W, "height": H}
        assert req["depth_scale"] == pytest.approx(0.001) and req["options"] == {"top_k": 2}
        assert "rgb" not in canned.parts[k]  # a bag without colour: depth only
    lines, poses, markers = read_output(tmp_path / "out")
    assert [line["stamp"] for line in lines] == [{"sec": 2 + k, "nanosec": 5_000_000} for k in range(3)]
    assert all(line["grasps"][1]["robot"]["x"] == 0.501 for line in lines)
    assert len(poses) == 3 and all(p.header.frame_id == "base_link" for p in poses)
    assert [(p.header.stamp.sec, p.header.stamp.nanosec) for p in poses] == [(2 + k, 5_000_000) for k in range(3)]
    assert poses[0].pose.position.x == 0.501 and poses[0].pose.orientation.y == 1.0  # the valid one, not the best
    arr = markers[0].markers
    assert [m.action for m in arr] == [rm.MARKER_DELETEALL, rm.MARKER_ADD, rm.MARKER_ADD]
    jaw_line = arr[2].points[:2]
    assert jaw_line[1].x - jaw_line[0].x == pytest.approx(0.054)  # the closing line at the grasp's width
    assert arr[2].color.g == pytest.approx(0.93) and arr[1].color.a == 0.5  # by quality; invalid greyed


def test_32fc1_depth_goes_to_the_service_in_metres(tmp_path, canned):
    record(tmp_path / "in.bag", "ros1", frames=1, depth_encoding="32FC1")
    run_bag(tmp_path / "in.bag", tmp_path / "out", canned)
    assert np.array_equal(canned.depth_mm(0), np.rint(depth_frame(0) * 1000).astype(np.uint16))


@pytest.mark.parametrize("encoding", ["bgr8", "rgb8"])
def test_colour_is_sent_in_rgb_order_whatever_the_recording_stores(tmp_path, canned, encoding):
    record(tmp_path / "in", "ros2", frames=2, rgb=encoding)
    run_bag(tmp_path / "in", tmp_path / "out", canned, rgb_topic=RGB)
    for k in range(2):
        sent = cv2.imdecode(np.frombuffer(canned.parts[k]["rgb"], np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
        assert np.array_equal(sent, colour_frame(k))


def test_stamps_that_do_not_pair_are_reported_and_not_sent(tmp_path, canned):
    record(tmp_path / "in", "ros2", frames=2, info_offset_ns=50_000_000)  # camera info 50 ms off
    summary = run_bag(tmp_path / "in", tmp_path / "out", canned, tolerance_s=0.02)
    assert canned.parts == [] and summary.answered == 0 and len(summary.failures) == 2
    lines, poses, _ = read_output(tmp_path / "out")
    assert [line["error"]["code"] for line in lines] == ["unpaired", "unpaired"]
    assert "no camera info on /camera/depth/camera_info within 0.02 s" in lines[0]["error"]["message"]
    assert poses == []
    summary = run_bag(tmp_path / "in", tmp_path / "out2", canned, tolerance_s=0.06)
    assert summary.answered == 2


def test_missing_colour_for_a_frame_is_unpaired_not_sent_without_it(tmp_path, canned):
    rec = Recorder(tmp_path / "in", "ros2")
    rec.transform("/tf_static", 10**9, "base_link", OPT, T_BASE_CAMERA[:3, 3], Q_BASE_CAMERA)
    for k, with_colour in enumerate((True, False)):
        ns = (2 + k) * 10**9
        rec.image(DEPTH, ns, "16UC1", np.rint(depth_frame(k) * 1000).astype("<u2"))
        rec.info(ns)
        if with_colour:
            rec.image(RGB, ns, "rgb8", colour_frame(k))
    rec.close()
    summary = run_bag(tmp_path / "in", tmp_path / "out", canned, rgb_topic=RGB)
    assert summary.answered == 1 and len(canned.parts) == 1 and "rgb" in canned.parts[0]
    assert "no colour image on /camera/color/image_raw" in summary.failures[0]


def test_without_base_frame_grasps_stay_in_the_camera_frame(tmp_path, canned):
    record(tmp_path / "in", "ros2", frames=1, static_tf=False)
    run_bag(tmp_path / "in", tmp_path / "out", canned, base_frame=None)
    assert "extrinsics" not in canned.request(0)
    _, poses, _ = read_output(tmp_path / "out")
    assert poses[0].header.frame_id == OPT


def test_transform_chain_through_a_moving_frame_is_interpolated_at_each_stamp(tmp_path, canned):
    """base_link -> arm (on /tf, moving 2 cm in x per second) -> camera (static)."""
    rec = Recorder(tmp_path / "in", "ros2")
    rec.transform("/tf_static", 10**9, "arm", OPT, (0.0, 0.0, 0.45), Q_BASE_CAMERA)
    for sec in (1, 3, 5):
        rec.transform("/tf", sec * 10**9, "base_link", "arm", (0.5 + 0.02 * (sec - 1), 0.0, 0.0), (0, 0, 0, 1))
    for sec in (2, 4):
        rec.image(DEPTH, sec * 10**9, "16UC1", np.rint(depth_frame(0) * 1000).astype("<u2"))
        rec.info(sec * 10**9)
    rec.close()
    run_bag(tmp_path / "in", tmp_path / "out", canned)
    for k, x in enumerate((0.52, 0.56)):
        expected = T_BASE_CAMERA.copy()
        expected[0, 3] = x
        assert np.allclose(canned.request(k)["extrinsics"], expected, atol=1e-9)


def test_missing_transform_fails_the_frame_with_both_frames_named(tmp_path, server, capsys):
    record(tmp_path / "in.bag", "ros1", frames=2)
    argv = ["bag", str(tmp_path / "in.bag"), "--server", server, "--depth-topic", DEPTH, "--info-topic", INFO,
            "--base-frame", "world", "--out", str(tmp_path / "out")]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "no transform from 'world' to 'camera_depth_optical_frame'" in err and "base_link" in err
    lines, poses, _ = read_output(tmp_path / "out")
    assert [line["error"]["code"] for line in lines] == ["no_transform"] * 2 and poses == []


def test_bag_command_writes_jsonl_and_bag_and_refuses_to_overwrite(tmp_path, server, capsys):
    record(tmp_path / "in", "ros2", frames=2)
    argv = ["bag", str(tmp_path / "in"), "--server", server, "--depth-topic", DEPTH, "--info-topic", INFO,
            "--base-frame", "base_link", "--out", str(tmp_path / "out")]
    assert main(argv) == 0
    assert "2 of 2 frames answered, 2 poses" in capsys.readouterr().err
    lines, poses, markers = read_output(tmp_path / "out")
    assert len(lines) == 2 and lines[0]["grasps"][0]["robot"]["x"] == 0.501 and len(poses) == len(markers) == 2
    assert main(argv) == 1 and "exists" in capsys.readouterr().err


def test_unknown_topic_is_named_with_the_topics_the_recording_has(tmp_path, server, capsys):
    record(tmp_path / "in", "ros2", frames=1)
    argv = ["bag", str(tmp_path / "in"), "--server", server, "--depth-topic", "/depth", "--info-topic", INFO,
            "--out", str(tmp_path / "out")]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "'/depth' is not in the recording" in err and DEPTH in err
