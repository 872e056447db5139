"""End to end: the real `python -m service` on loopback with a tiny ONNX model, trials over HTTP, reports."""

import argparse
import json

import numpy as np
import pytest

from client import GraspClient, InvalidInputError
from service.launcher import ServiceProcess
from sim_harness.trials import add_arguments, run
from tests.tiny_models import build_model


@pytest.fixture
def models(tmp_path):
    folder = tmp_path / "models"
    folder.mkdir()
    build_model(folder, "tiny_rgbd", "rgbd", width_px=45.0)  # Q = 1 - depth: the nearest surface wins
    return folder


def test_client_round_trips_every_wire_format_through_the_real_service(models, tmp_path):
    h = 0.45
    depth = np.full((480, 640), h, np.float32)
    depth[200:280, 300:340] = h - 0.03  # a 3 cm tall block, nearest to the camera: the tiny model's peak
    depth[0:5, 0:5] = np.nan  # no reading
    rgb = np.full((480, 640, 3), 180, np.uint8)
    K = {"K": [474.0, 0, 320, 0, 471.0, 240, 0, 0, 1], "width": 640, "height": 480}
    T = [[1, 0, 0, 0.5], [0, -1, 0, 0.0], [0, 0, -1, h], [0, 0, 0, 1]]
    with ServiceProcess(models, tmp_path / "service.log") as server:
        url = server.url
        for wire in ("multipart", "json"):
            for encoding in ("png", "npy", "tiff"):
                with GraspClient(url, wire=wire, depth_encoding=encoding) as c:
                    result = c.predict(depth=depth, rgb=rgb, intrinsics=K, extrinsics=T, top_k=2, table_z=0.0)
                g = result.best
                assert result.frame == "base" and result.model.name == "tiny_rgbd" and g.valid
                assert abs(g.robot.x - 0.5) < 0.03 and abs(g.robot.y) < 0.05  # on the block, in the base frame
                assert g.robot.z == pytest.approx(0.03, abs=0.003)
        with GraspClient(url) as c:
            in_camera = c.predict(depth, K, rgb=rgb)
            assert in_camera.frame == "camera" and in_camera.best.robot.z == pytest.approx(h - 0.03, abs=0.003)
            with pytest.raises(InvalidInputError) as info:
                c.predict(depth, K, [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], rgb)
            assert info.value.field == "extrinsics"


def test_trials_against_the_real_service_write_consistent_reports(models, tmp_path, capsys):
    out = tmp_path / "out"
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--serve", str(models), "--heights", "0.45", "--trials", "2", "--robot", "floating",
                              "--mode", "rgbd", "--seed", "3", "--out", str(out), "--objects", "shapes"])
    assert run(args) == 0
    records = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    summary = json.loads((out / "summary.json").read_text())
    assert len(records) == 2
    assert all(r["model"]["name"] == "tiny_rgbd" and r["planning_ms"] > 0 for r in records)
    assert all(r["round_trip_ms"] >= r["planning_ms"] for r in records)
    [entry] = summary["runs"]
    assert entry["overall"]["trials"] == 2
    assert entry["overall"]["success_rate"] == pytest.approx(100 * np.mean([r["success"] for r in records]))
    assert entry["per_height"][0]["paper_success_rate"] == 94.05
    assert "(94.05)" in (out / "table_i.md").read_text() and "(94.05)" in capsys.readouterr().out
