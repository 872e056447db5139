"""The viewer page as the service serves it: small, self-contained, open without the API key (it holds no secret)
while the API stays guarded, outside the API schema, shipped in the package, and its sample frame a valid request.
What the page does in a browser is pinned in test_viewer_browser.py."""

from __future__ import annotations

import base64
import fnmatch
import json
import re
from pathlib import Path

from service import viewer

ROOT = Path(__file__).resolve().parents[2]
PAGE_FILES = ("/ui", "/ui/viewer.js", "/ui/viewer.css")


def test_page_is_small_self_contained_html_with_a_file_input(client):
    page = client.get("/ui")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert re.search(r"<input[^>]+type=\"file\"", page.text)
    bodies = {path: client.get(path) for path in PAGE_FILES}
    assert all(r.status_code == 200 for r in bodies.values())
    assert sum(len(r.content) for r in bodies.values()) < 100_000
    for path, r in bodies.items():
        assert not re.search(r"https?://", r.text), path  # no CDN, no absolute link anywhere, not even in comments


def test_page_may_load_nothing_from_elsewhere(client):
    policy = client.get("/ui").headers["content-security-policy"]
    assert "default-src 'none'" in policy
    for directive in ("script-src", "style-src", "connect-src"):
        assert f"{directive} 'self';" in policy
    assert client.get("/ui/viewer.js").headers["x-content-type-options"] == "nosniff"


def test_root_leads_to_the_page(client):
    r = client.get("/", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == viewer.PAGE
    assert client.get("/").url.path == viewer.PAGE


def test_unknown_page_files_are_not_found(client):
    assert client.get("/ui/viewer.py").status_code == 404
    assert client.get("/ui/sample/").status_code == 404


def test_page_and_sample_need_no_key_but_the_api_does(model_dir, kit):
    key = "page-test-key-" + "z" * 20
    with kit.make_client(model_dir, api_key=key) as c:
        served = {path: c.get(path) for path in viewer.FILES}
        assert {p: r.status_code for p, r in served.items()} == dict.fromkeys(viewer.FILES, 200)
        assert all(key not in r.text for r in served.values() if "image" not in r.headers["content-type"])
        assert c.get("/v1/models").status_code == 401
        assert c.post("/v1/grasp", json={}).status_code == 401


def test_page_is_not_part_of_the_api_schema(client):
    paths = client.get("/openapi.json").json()["paths"]
    assert not [p for p in paths if p == "/" or p.startswith(viewer.PAGE)]


def test_every_page_file_is_shipped_in_the_package():
    package_data = (ROOT / "pyproject.toml").read_text().partition("[tool.setuptools.package-data]")[2]
    patterns = json.loads(re.search(r"^service = (\[.*\])$", package_data, re.M).group(1))
    for name, _ in viewer.FILES.values():
        assert (viewer.STATIC / name).is_file(), name
        assert any(fnmatch.fnmatch(f"static/{name}", p) for p in patterns), name


def test_sample_frame_is_small_and_a_valid_request(client):
    sample = viewer.STATIC / "sample"
    assert sum(f.stat().st_size for f in sample.iterdir()) < 300_000
    camera = json.loads((sample / "camera.json").read_text())
    body = {
        "depth": {"data": base64.b64encode((sample / "depth.png").read_bytes()).decode(), "encoding": "png",
                  "depth_scale": camera["depth_scale"]},
        "rgb": {"data": base64.b64encode((sample / "rgb.png").read_bytes()).decode(), "encoding": "png"},
        "intrinsics": camera["intrinsics"], "extrinsics": camera["extrinsics"], "options": {"top_k": 3},
    }
    r = client.post("/v1/grasp", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["frame"] == "base" and r.json()["grasps"]
