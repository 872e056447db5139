"""`python -m client ros2` on Cyclone DDS: a second participant here plays the camera, with every message it sends
serialised by rosbags' CDR serialiser (the bytes ROS 2 sends), and decodes the node's answers with rosbags' CDR
deserialiser; the poses must equal what the service answers for the same frames over HTTP."""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")

from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.qos import Policy, Qos  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

from bench.server import CHECK_ENV, ServiceProcess  # noqa: E402
from client import ros_messages as rm  # noqa: E402
from client.grasp_client import GraspClient  # noqa: E402
from client.ros2_node import IdlTypes  # noqa: E402
from tests.client.conftest import ROS_FX, ROS_FY, ROS_H, ROS_W, box_scene_mm  # noqa: E402
from tests.tiny_models import build_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FX, FY, W, H = ROS_FX, ROS_FY, ROS_W, ROS_H
OPT = "camera_depth_optical_frame"
T_BASE_CAMERA = [[1, 0, 0, 0.5], [0, -1, 0, 0.0], [0, 0, -1, 0.45], [0, 0, 0, 1]]


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    models = tmp_path_factory.mktemp("models")
    build_model(models, "tiny_depth", "depth")
    with ServiceProcess(models, env=CHECK_ENV) as server:
        yield server.url


def test_dds_type_names_and_bytes_are_ros2s():
    types, ts = IdlTypes(), IdlTypes().typestore
    assert types["sensor_msgs/msg/Image"].__idl_typename__ == "sensor_msgs::msg::dds_::Image_"
    value = rm.marker_array([], "base_link", 7 * rm.NS_PER_S + 9)
    idl_bytes = bytes(types.build(rm.MARKERS_TYPE, value).serialize())
    back = ts.deserialize_cdr(idl_bytes, rm.MARKERS_TYPE)
    assert back.markers[0].action == rm.MARKER_DELETEALL and back.markers[0].header.stamp.nanosec == 9
    assert bytes(ts.serialize_cdr(back, rm.MARKERS_TYPE)) == idl_bytes


def test_node_answers_a_ros2_camera_with_the_services_grasps(service, tmp_path):
    domain = random.randint(100, 200)
    types = IdlTypes()
    ts = types.typestore
    log = open(tmp_path / "node.log", "w")
    node = subprocess.Popen([sys.executable, "-m", "client", "ros2", "--server", service, "--base-frame", "base_link",
                             "--top-k", "2", "--domain-id", str(domain)], cwd=ROOT, stdout=log,
                            stderr=subprocess.STDOUT, env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    try:
        dp = DomainParticipant(domain)
        reliable = Policy.Reliability.Reliable(1_000_000_000)

        def writer(topic, msgtype, *policies):
            return DataWriter(dp, Topic(dp, "rt" + topic, types[msgtype]), qos=Qos(*policies))

        def reader(topic, msgtype):
            return DataReader(dp, Topic(dp, "rt" + topic, types[msgtype]), qos=Qos(reliable, Policy.History.KeepAll))

        # a camera driver's sensor-data QoS; tf2's static broadcaster's latched QoS
        depth_w = writer("/camera/depth/image_rect_raw", "sensor_msgs/msg/Image", Policy.Reliability.BestEffort)
        info_w = writer("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", Policy.Reliability.BestEffort)
        static_w = writer("/tf_static", "tf2_msgs/msg/TFMessage", reliable, Policy.Durability.TransientLocal,
                          Policy.History.KeepLast(1))
        pose_r = reader(rm.POSE_TOPIC, rm.POSE_TYPE)
        markers_r = reader(rm.MARKERS_TOPIC, rm.MARKERS_TYPE)

        def send(w, msgtype, value):
            """Serialised by rosbags (ROS 2's bytes), put on the wire through the binding's type."""
            raw = bytes(ts.serialize_cdr(_rosbags(ts, msgtype, value), msgtype))
            w.write(types[msgtype].deserialize(raw))

        send(static_w, "tf2_msgs/msg/TFMessage", {"transforms": [{
            "header": rm.header("base_link", 1), "child_frame_id": OPT,
            "transform": {"translation": {"x": 0.5, "y": 0.0, "z": 0.45}, "rotation": {"x": 1.0, "w": 0.0}}}]})
        frames = [box_scene_mm(dx, k) for k, dx in enumerate((0.0, 0.03))]
        K = [FX, 0, W / 2, 0, FY, H / 2, 0, 0, 1]
        poses, markers = {}, {}
        for k, mm in enumerate(frames):
            ns = (100 + k) * rm.NS_PER_S + 5_000_000
            image = {"header": rm.header(OPT, ns), "height": H, "width": W, "encoding": "16UC1", "is_bigendian": 0,
                     "step": 2 * W, "data": np.frombuffer(mm.astype("<u2").tobytes(), np.uint8)}
            info = {"header": rm.header(OPT, ns), "height": H, "width": W, "distortion_model": "plumb_bob",
                    "k": K, "d": [0.0] * 5}
            deadline = time.time() + 60
            while ns not in markers and time.time() < deadline:
                send(info_w, "sensor_msgs/msg/CameraInfo", info)
                send(depth_w, "sensor_msgs/msg/Image", image)
                end = time.time() + 2
                while ns not in markers and time.time() < end:
                    for sample in pose_r.take(N=10):
                        msg = ts.deserialize_cdr(bytes(sample.serialize()), rm.POSE_TYPE)
                        poses[rm.stamp_ns(msg.header.stamp)] = msg
                    for sample in markers_r.take(N=10):
                        msg = ts.deserialize_cdr(bytes(sample.serialize()), rm.MARKERS_TYPE)
                        markers[rm.stamp_ns(msg.markers[0].header.stamp)] = msg
                    time.sleep(0.05)
            assert ns in markers, (tmp_path / "node.log").read_text()[-3000:]
            time.sleep(0.3)
            for sample in pose_r.take(N=10):
                msg = ts.deserialize_cdr(bytes(sample.serialize()), rm.POSE_TYPE)
                poses[rm.stamp_ns(msg.header.stamp)] = msg
    finally:
        node.terminate()
        node.wait(15)
        log.close()

    checked = 0
    with GraspClient(service) as http:
        for k, mm in enumerate(frames):
            ns = (100 + k) * rm.NS_PER_S + 5_000_000
            answer = http.predict(mm, {"K": K, "width": W, "height": H}, T_BASE_CAMERA, depth_scale=0.001, top_k=2)
            assert len(markers[ns].markers) == 1 + len(answer.grasps)
            best = next((g for g in answer.grasps if g.valid), None)
            if best is None:
                assert ns not in poses
                continue
            pose = poses[ns]
            assert pose.header.frame_id == "base_link"
            p, q = pose.pose.position, pose.pose.orientation
            assert np.allclose([p.x, p.y, p.z], [best.robot.x, best.robot.y, best.robot.z], atol=1e-9)
            assert np.allclose([q.x, q.y, q.z, q.w], best.robot.quaternion, atol=1e-9)
            checked += 1
    assert checked >= 1


def _rosbags(ts, msgtype, value):
    from client.bag import build_message

    return build_message(ts, msgtype, value)
