"""`python -m client ros1` against a real roscore: the node runs with the system's python3 and rospy, a rospy
peer (ros1_peer.py) publishes box scenes as 16UC1 depth + CameraInfo with the camera on /tf_static, and what the
node publishes must equal what the service answers for the same frames over HTTP.

Needs Debian's ROS 1 (`scripts/test.sh` installs it with apt-get); skips, saying what is missing, without it.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import time
import xmlrpc.client
from pathlib import Path

import numpy as np
import pytest

from bench.server import CHECK_ENV, ServiceProcess
from client.grasp_client import GraspClient
from tests.client.conftest import ROS_FX, ROS_FY, ROS_H, ROS_W, box_scene_mm
from tests.tiny_models import build_model

ROOT = Path(__file__).resolve().parents[2]
SYSTEM_PYTHON = "/usr/bin/python3"
NODE = "grasp_planner"
FX, FY, W, H = ROS_FX, ROS_FY, ROS_W, ROS_H
T_BASE_CAMERA = [[1, 0, 0, 0.5], [0, -1, 0, 0.0], [0, 0, -1, 0.45], [0, 0, 0, 1]]
IMPORTS = "import rospy, tf2_ros, message_filters, genpy, numpy, httpx, cv2, sensor_msgs.msg, visualization_msgs.msg"


def _ros1_missing() -> str | None:
    if not shutil.which("roscore"):
        return "roscore not found (Debian: apt-get install ros-core; scripts/test.sh does)"
    if not Path(SYSTEM_PYTHON).exists():
        return f"{SYSTEM_PYTHON} not found"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", IMPORTS], capture_output=True, text=True, timeout=60)
    if probe.returncode != 0:
        return f"the system python3 cannot import the node's modules: {probe.stderr.strip().splitlines()[-1]}"
    return None


pytestmark = pytest.mark.skipif(bool(_ros1_missing()), reason=str(_ros1_missing()))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@pytest.fixture(scope="module")
def ros_env(tmp_path_factory):
    """A roscore of our own on a free loopback port, its logs under pytest's tmp dir."""
    home = tmp_path_factory.mktemp("ros")
    port = _free_port()
    env = {**os.environ, "ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_HOSTNAME": "127.0.0.1",
           "ROS_HOME": str(home), "ROS_LOG_DIR": str(home / "log"), "PYTHONPATH": str(ROOT),
           "PYTHONDONTWRITEBYTECODE": "1"}
    log = open(home / "roscore.log", "w")
    core = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT)
    master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
    deadline = time.time() + 60
    while True:
        try:
            master.getPid("/test")
            break
        except OSError:
            if core.poll() is not None or time.time() > deadline:
                pytest.fail(f"roscore did not start: {(home / 'roscore.log').read_text()[-2000:]}")
            time.sleep(0.3)
    yield env, home
    _stop(core)
    log.close()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    models = tmp_path_factory.mktemp("models")
    build_model(models, "tiny_depth", "depth")
    with ServiceProcess(models, env=CHECK_ENV) as server:
        yield server.url


def test_node_publishes_what_the_service_answers_over_http(ros_env, service, tmp_path):
    env, home = ros_env
    frames = [box_scene_mm(dx, k) for k, dx in enumerate((0.0, 0.03, -0.03))]
    K = [FX, 0, W / 2, 0, FY, H / 2, 0, 0, 1]
    for k, mm in enumerate(frames):
        np.save(tmp_path / f"depth_{k}.npy", mm)
    (tmp_path / "camera.json").write_text(json.dumps({"K": K, "T_base_camera": [0.5, 0.0, 0.45],
                                                      "q_base_camera": [1.0, 0.0, 0.0, 0.0]}))
    node_log = open(home / "node.log", "w")
    node = subprocess.Popen([SYSTEM_PYTHON, "-m", "client", "ros1", "--server", service, "--base-frame", "base_link",
                             "--top-k", "3", f"__name:={NODE}", "_top_k:=2"],  # the parameter wins
                            cwd=ROOT, env=env, stdout=node_log, stderr=subprocess.STDOUT)
    try:
        peer = subprocess.run([SYSTEM_PYTHON, str(Path(__file__).with_name("ros1_peer.py")), str(tmp_path),
                               str(tmp_path / "got.json"), NODE], cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=240)
        assert peer.returncode == 0, peer.stderr[-3000:] + (home / "node.log").read_text()[-3000:]
    finally:
        _stop(node)
        node_log.close()
    got = json.loads((tmp_path / "got.json").read_text())

    with GraspClient(service) as http:
        answers = [http.predict(mm, {"K": K, "width": W, "height": H}, T_BASE_CAMERA, depth_scale=0.001, top_k=2)
                   for mm in frames]
    poses = 0
    for k, answer in enumerate(answers):
        result = got["results"][k]
        assert result is not None, f"no answer for frame {k}: {(home / 'node.log').read_text()[-2000:]}"
        assert result["stamp"] == {"sec": 100 + k, "nanosec": 5_000_000}
        assert result["grasps"] == answer.raw["grasps"]  # the same bytes reached the service: the same grasps
        assert len(answer.grasps) == 2
        best = next((g for g in answer.grasps if g.valid), None)
        assert got["markers"][k][0][0] == 3 and len(got["markers"][k]) == 1 + len(answer.grasps)
        if best is None:
            assert got["poses"][k] is None
            continue
        pose = got["poses"][k]
        assert pose["frame_id"] == "base_link" and pose["stamp"] == (100 + k) * 10**9 + 5_000_000
        assert np.allclose(pose["position"], [best.robot.x, best.robot.y, best.robot.z], atol=1e-9)
        assert np.allclose(pose["orientation"], best.robot.quaternion, atol=1e-9)
        poses += 1
    assert poses >= 1, "no frame had a valid grasp: the comparison above checked no pose"
    service_answer = got["service"]
    assert service_answer["result"]["grasps"] == answers[0].raw["grasps"] and service_answer["markers"] >= 2
    assert service_answer["found"] == (next((g for g in answers[0].grasps if g.valid), None) is not None)


def test_missing_transform_is_reported_with_both_frames(ros_env, service, tmp_path):
    """A base frame nobody publishes: the node answers on grasp/result with an error naming both frames."""
    env, home = ros_env
    np.save(tmp_path / "depth_0.npy", box_scene_mm(0.0, 0))
    (tmp_path / "camera.json").write_text(json.dumps({"K": [FX, 0, W / 2, 0, FY, H / 2, 0, 0, 1],
                                                      "T_base_camera": [0.5, 0.0, 0.45],
                                                      "q_base_camera": [1.0, 0.0, 0.0, 0.0]}))
    node = subprocess.Popen([SYSTEM_PYTHON, "-m", "client", "ros1", "--server", service, f"__name:={NODE}",
                             "_base_frame:=world", "_tf_timeout:=0.2"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        peer = subprocess.run([SYSTEM_PYTHON, str(Path(__file__).with_name("ros1_peer.py")), str(tmp_path),
                               str(tmp_path / "got.json"), NODE], cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=240)
        assert peer.returncode == 0, peer.stderr[-3000:]
    finally:
        _stop(node)
    got = json.loads((tmp_path / "got.json").read_text())
    error = got["results"][0]["error"]
    assert error["code"] == "no_transform"
    assert "'world'" in error["message"] and "'camera_depth_optical_frame'" in error["message"]
    assert got["poses"] == [None] and got["service"]["found"] is False
