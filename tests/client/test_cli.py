import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from client.__main__ import main


class _Canned(BaseHTTPRequestHandler):
    """Answers every POST with `response` and remembers the request."""

    seen: list[dict] = []
    response: dict = {}

    def do_POST(self):  # noqa: N802 (http.server API)
        length = int(self.headers["content-length"])
        self.seen.append({"path": self.path, "type": self.headers["content-type"], "body": self.rfile.read(length)})
        payload = json.dumps(self.response).encode()
        self.send_response(200)
        self.send_header("content-type", "application/json")
        self.send_header("content-length", str(len(payload)))
        self.end_headers()
        self.wfile.write(payload)

    def log_message(self, *args):
        pass


@pytest.fixture
def server(grasp_body):
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _Canned)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    _Canned.seen.clear()
    _Canned.response = grasp_body()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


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
    assert _Canned.seen[0]["path"] == "/v1/grasp" and b'"top_k": 3' in _Canned.seen[0]["body"]
    assert b'"max_width_m": 0.08' in _Canned.seen[0]["body"]
    drawn = cv2.imread(str(overlay))[:, :, ::-1]
    assert drawn.shape == rgb.shape and not np.array_equal(drawn, rgb)
