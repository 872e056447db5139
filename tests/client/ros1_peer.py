"""The camera side of the ROS 1 node's test, run with the system's python3 and rospy (the test's own interpreter
has no rospy): latches the camera's pose on /tf_static, publishes each frame of FRAMES_DIR (depth_K.npy, 16UC1
millimetres, and camera.json) as sensor_msgs/Image + CameraInfo, waits for the node's answer to that frame, then
calls the node's plan service on the first frame, and writes everything it received to OUT as JSON.

Usage: python3 ros1_peer.py FRAMES_DIR OUT NODE_NAME
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rospy
import tf2_ros
from geometry_msgs.msg import PoseStamped, TransformStamped
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

DEPTH, INFO = "/camera/depth/image_rect_raw", "/camera/depth/camera_info"
OPT = "camera_depth_optical_frame"


def pose_json(p: PoseStamped) -> dict:
    q, x = p.pose.orientation, p.pose.position
    return {"frame_id": p.header.frame_id, "stamp": p.header.stamp.to_nsec(), "position": [x.x, x.y, x.z],
            "orientation": [q.x, q.y, q.z, q.w]}


def main() -> None:
    frames_dir, out, node = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
    camera = json.loads((frames_dir / "camera.json").read_text())
    rospy.init_node("camera_peer", anonymous=True)
    got: dict[str, dict] = {"pose": {}, "result": {}, "markers": {}}
    lock = threading.Condition()

    def keep(kind: str, stamp_ns: int, value: object) -> None:
        with lock:
            got[kind][stamp_ns] = value
            lock.notify_all()

    rospy.Subscriber("/grasp/pose", PoseStamped, lambda m: keep("pose", m.header.stamp.to_nsec(), pose_json(m)))
    rospy.Subscriber("/grasp/markers", MarkerArray, lambda m: keep(
        "markers", m.markers[0].header.stamp.to_nsec(), [[mk.action, mk.id, len(mk.points)] for mk in m.markers]))
    rospy.Subscriber("/grasp/result", String, lambda m: keep(
        "result", (lambda d: d["stamp"]["sec"] * 10**9 + d["stamp"]["nanosec"])(json.loads(m.data)),
        json.loads(m.data)))
    depth_pub = rospy.Publisher(DEPTH, Image, queue_size=5)
    info_pub = rospy.Publisher(INFO, CameraInfo, queue_size=5)

    t = camera["T_base_camera"]
    static = TransformStamped()
    static.header.stamp, static.header.frame_id, static.child_frame_id = rospy.Time(1), "base_link", OPT
    static.transform.translation.x, static.transform.translation.y, static.transform.translation.z = t
    (static.transform.rotation.x, static.transform.rotation.y, static.transform.rotation.z,
     static.transform.rotation.w) = camera["q_base_camera"]
    broadcaster = tf2_ros.StaticTransformBroadcaster()
    broadcaster.sendTransform(static)

    deadline = time.time() + 60
    while depth_pub.get_num_connections() == 0 or info_pub.get_num_connections() == 0:
        if time.time() > deadline:
            raise SystemExit("the node never subscribed to the camera topics")
        time.sleep(0.1)
    time.sleep(1.0)  # the node's own subscriptions to /grasp/* and tf settle

    def messages(k: int, stamp: rospy.Time) -> tuple[Image, CameraInfo]:
        mm = np.load(frames_dir / f"depth_{k}.npy").astype("<u2")
        img = Image(height=mm.shape[0], width=mm.shape[1], encoding="16UC1", is_bigendian=0,
                    step=mm.shape[1] * 2, data=mm.tobytes())
        info = CameraInfo(height=mm.shape[0], width=mm.shape[1], distortion_model="plumb_bob",
                          K=camera["K"], D=[0.0] * 5, R=[1, 0, 0, 0, 1, 0, 0, 0, 1], P=[0.0] * 12)
        for msg in (img, info):
            msg.header.stamp, msg.header.frame_id = stamp, OPT
        return img, info

    count = len(list(frames_dir.glob("depth_*.npy")))
    stamps = []
    for k in range(count):
        stamp = rospy.Time(100 + k, 5_000_000)
        stamps.append(stamp.to_nsec())
        img, info = messages(k, stamp)
        for _ in range(20):  # republish until answered: the first frames may race the node's subscriptions
            info_pub.publish(info)
            depth_pub.publish(img)
            with lock:
                if lock.wait_for(lambda s=stamps[-1]: s in got["result"] and s in got["markers"], timeout=3.0):
                    break
        with lock:
            lock.wait_for(lambda s=stamps[-1]: s in got["pose"] or not got["result"][s].get("grasps"), timeout=2.0)

    service = f"/{node}/plan"
    rospy.wait_for_service(service, timeout=30)
    from client.ros1_node import plan_service_class  # the node's own generated types: what a caller imports

    plan = rospy.ServiceProxy(service, plan_service_class())
    img, info = messages(0, rospy.Time(200))
    answer = plan(depth=img, info=info, rgb=Image())
    out.write_text(json.dumps({
        "stamps": stamps,
        "poses": [got["pose"].get(s) for s in stamps],
        "results": [got["result"].get(s) for s in stamps],
        "markers": [got["markers"].get(s) for s in stamps],
        "service": {"found": answer.found, "pose": pose_json(answer.pose), "result": json.loads(answer.result_json),
                    "markers": len(answer.markers.markers)},
    }))


if __name__ == "__main__":
    main()
