import json

import cv2
import numpy as np

from client.__main__ import main
from tests.client.conftest import CannedServer


def test_predict_command_prints_response_and_writes_overlay(server, tmp_path, capsys, frame, camera):
    depth, rgb = frame
    K, T = camera
    cv2.imwrite(str(tmp_path / "d.png"), np.rint(depth * 1000).astype(np.uint16))
    cv2.imwrite(str(tmp_path / "r.png"), rgb[:, :, ::-1])
    (tmp_path / "cam.json").write_text(json.dumps({**K, "extrinsics": T}))
    overlay = tmp_path / "o.png"
    rc = main(["predict", "--server", server, "--depth", str(tmp_path / "d.png"), "--depth-scale", "0.001",
               "--rgb", str(tmp_path / "r.png"), "--camera", str(tmp_path / "cam.json"), "--top-k", "3",
               "--max-width", "0.08", "--overlay", str(overlay)])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["grasps"][0]["pixel"]["u"] == 32.5 and printed["round_trip_ms"] > 0
    assert CannedServer.seen[0]["path"] == "/v1/grasp" and b'"top_k": 3' in CannedServer.seen[0]["body"]
    assert b'"max_width_m": 0.08' in CannedServer.seen[0]["body"]
    drawn = cv2.imread(str(overlay))[:, :, ::-1]
    assert drawn.shape == rgb.shape and not np.array_equal(drawn, rgb)
