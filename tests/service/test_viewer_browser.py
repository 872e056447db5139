"""The viewer in a real browser (headless Chromium) against a live `python -m service`: the page posts the sample
and a user-chosen file and shows what the JSON API returns for the same frame, shows the service's own error for a
file it refuses, sends the API key typed in it and stores it nowhere, and loads under 100 kB from this service alone.

Skipped only where the browser is not installed (scripts/test.sh installs it with apt-get where it can).
"""

from __future__ import annotations

import base64
import json
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.remote.webdriver import WebDriver
from selenium.webdriver.support.ui import WebDriverWait

from bench.server import CHECK_ENV, ServiceProcess
from service import viewer
from tests import browser

pytestmark = pytest.mark.skipif(browser.binaries() is None, reason=browser.MISSING)

KEY = "viewer-key-" + "q" * 24
SHOWN = {"return_maps": True, "return_overlay": True}  # what the page always asks for
SR300 = {"fx": 474.0, "fy": 471.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}  # the page's first preset


@pytest.fixture(scope="module")
def live(model_dir) -> Iterator[ServiceProcess]:
    with ServiceProcess(model_dir, env=CHECK_ENV) as server:
        yield server


@pytest.fixture(scope="module")
def guarded(model_dir) -> Iterator[ServiceProcess]:
    with ServiceProcess(model_dir, env={**CHECK_ENV, "GRASP_API_KEY": KEY}) as server:
        yield server


@pytest.fixture(scope="module")
def chromium() -> Iterator[WebDriver]:
    with browser.chromium() as session:
        yield session


def open_page(page: WebDriver, server: ServiceProcess) -> WebDriver:
    page.get(server.url + viewer.PAGE)
    WebDriverWait(page, 30).until(lambda p: p.execute_script("return document.readyState") == "complete")
    return page


def by_id(page: WebDriver, element_id: str):
    return page.find_element(By.ID, element_id)


def type_into(page: WebDriver, element_id: str, text: str) -> None:
    field = by_id(page, element_id)
    field.clear()
    field.send_keys(text)


def b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


def sample_body(**options) -> dict:
    """The JSON request for the sample frame, as the page builds it from the same files."""
    sample = viewer.STATIC / "sample"
    camera = json.loads((sample / "camera.json").read_text())
    return {
        "depth": {"data": b64((sample / "depth.png").read_bytes()), "depth_scale": camera["depth_scale"]},
        "rgb": {"data": b64((sample / "rgb.png").read_bytes())},
        "intrinsics": camera["intrinsics"], "extrinsics": camera["extrinsics"], "options": options,
    }


def shown_grasps(page: WebDriver) -> list[dict[str, str]]:
    rows = by_id(page, "grasps").find_elements(By.CSS_SELECTOR, "tbody tr")
    return [{td.get_attribute("data-field"): td.text for td in row.find_elements(By.TAG_NAME, "td")} for row in rows]


def assert_page_shows(page: WebDriver, answer: dict) -> None:
    """The table holds the answer's grasps, rounded as displayed; the overlay is the answer's PNG."""
    rows = shown_grasps(page)
    assert len(rows) == len(answer["grasps"]) > 0
    for rank, (row, grasp) in enumerate(zip(rows, answer["grasps"], strict=True), start=1):
        assert row.pop("rank") == str(rank)
        assert row.pop("valid") == ("yes" if grasp["valid"] else "no")
        assert row.pop("reason") == (grasp["reason"] or "")
        for field, text in row.items():
            value = grasp
            for key in field.split("."):
                value = value[key]
            decimals = len(text.partition(".")[2])
            assert float(text) == pytest.approx(value, abs=0.5 * 10.0**-decimals + 1e-9), field
    assert by_id(page, "overlay").get_attribute("src") == "data:image/png;base64," + answer["overlay"]
    stages = by_id(page, "timing").find_elements(By.CSS_SELECTOR, "td[data-field]")
    assert [td.get_attribute("data-field") for td in stages] == list(answer["timing_ms"])


def test_sample_shows_the_grasps_overlay_and_timing_the_json_api_returns(live, chromium):
    page = open_page(chromium, live)
    by_id(page, "sample").click()
    browser.answered(page)
    answer = httpx.post(live.url + "/v1/grasp", json=sample_body(top_k=5, **SHOWN), timeout=30).json()
    assert_page_shows(page, answer)
    assert by_id(page, "preset").get_attribute("value") == "sr300"  # the sample's camera is the training camera


def test_q_map_covers_the_model_crop_and_toggles(live, chromium):
    page = open_page(chromium, live)
    by_id(page, "sample").click()
    browser.answered(page)
    crop = httpx.post(live.url + "/v1/grasp", json=sample_body(**SHOWN), timeout=30).json()["maps"]["crop"]
    alpha = page.execute_script(
        "const c = document.getElementById('heat').getContext('2d');"
        "return [c.getImageData(arguments[0], arguments[1], 1, 1).data[3], c.getImageData(0, 0, 1, 1).data[3]];",
        crop["x0"] + crop["width"] // 2, crop["y0"] + crop["height"] // 2)
    assert alpha[0] > 0 and alpha[1] == 0  # drawn over the crop only (the frame's corner is outside it)
    assert by_id(page, "heat").is_displayed()
    by_id(page, "show-q").click()
    assert not by_id(page, "heat").is_displayed() and by_id(page, "overlay").is_displayed()


def test_a_chosen_float_npy_with_typed_intrinsics_matches_the_json_api(live, chromium, scene, tmp_path):
    depth, _, K, T = scene
    path = tmp_path / "frame.npy"
    np.save(path, depth.astype(np.float32), allow_pickle=False)
    page = open_page(chromium, live)
    by_id(page, "depth").send_keys(str(path))
    for name in ("width", "height"):
        by_id(page, name).clear()
    for name, value in K.items():
        type_into(page, name, str(value))
    type_into(page, "extrinsics", json.dumps(T))
    type_into(page, "top-k", "3")
    assert by_id(page, "preset").get_attribute("value") == "custom"
    by_id(page, "submit").click()
    browser.answered(page)
    body = {"depth": {"data": b64(path.read_bytes())}, "intrinsics": K, "extrinsics": T,
            "options": {"top_k": 3, **SHOWN}}
    answer = httpx.post(live.url + "/v1/grasp", json=body, timeout=30).json()
    assert answer["frame"] == "base"
    assert_page_shows(page, answer)


def test_a_file_the_service_refuses_shows_its_error(live, chromium, tmp_path):
    path = tmp_path / "depth.png"
    path.write_bytes(b"this is not an image")
    page = open_page(chromium, live)
    by_id(page, "depth").send_keys(str(path))
    by_id(page, "submit").click()
    browser.answered(page)
    meta = {"intrinsics": SR300, "options": {"top_k": 5, **SHOWN}}
    refused = httpx.post(live.url + "/v1/grasp", files={"depth": ("depth.png", path.read_bytes())},
                         data={"request": json.dumps(meta)}, timeout=30)
    assert refused.status_code >= 400
    error = refused.json()["error"]
    assert by_id(page, "error").is_displayed() and not by_id(page, "grasps").is_displayed()
    assert by_id(page, "error-message").text.startswith(f"{refused.status_code} {error['code']}: {error['message']}")
    assert json.loads(by_id(page, "error-body").text) == refused.json()


def test_a_refusal_is_never_shown_beside_the_last_answer(live, chromium, tmp_path):
    path = tmp_path / "depth.png"
    path.write_bytes(b"this is not an image")
    page = open_page(chromium, live)
    by_id(page, "sample").click()
    browser.answered(page)
    assert by_id(page, "grasps").is_displayed()
    by_id(page, "depth").send_keys(str(path))
    by_id(page, "submit").click()
    WebDriverWait(page, 30).until(lambda p: by_id(p, "error").is_displayed())
    assert not by_id(page, "grasps").is_displayed() and not by_id(page, "picture").is_displayed()


def test_page_loads_under_100_kB_and_requests_only_this_service(live, chromium):
    page = open_page(chromium, live)
    loaded = page.execute_script(
        "return performance.getEntriesByType('navigation').concat(performance.getEntriesByType('resource'))"
        ".map((e) => [e.name, e.decodedBodySize]);")
    assert 0 < sum(size for _, size in loaded) < 100_000, loaded
    by_id(page, "sample").click()
    browser.answered(page)
    requested = page.execute_script("return performance.getEntriesByType('resource').map((e) => e.name);")
    assert f"{live.url}/v1/grasp" in requested
    assert all(url.startswith(live.url + "/") for url, _ in loaded), loaded
    assert all(url.startswith(live.url + "/") for url in requested), requested


def test_the_key_typed_in_the_page_is_sent_and_stored_nowhere(guarded, chromium):
    page = open_page(chromium, guarded)
    WebDriverWait(page, 10).until(lambda p: "API key" in by_id(p, "models-note").text)
    by_id(page, "sample").click()
    browser.answered(page)
    assert by_id(page, "error-message").text.startswith("401 unauthorized")
    by_id(page, "api-key").send_keys(KEY, Keys.TAB)
    WebDriverWait(page, 10).until(lambda p: len(by_id(p, "model").find_elements(By.TAG_NAME, "option")) > 1)
    by_id(page, "sample").click()
    WebDriverWait(page, 30).until(lambda p: by_id(p, "grasps").is_displayed())
    assert not by_id(page, "error").is_displayed()
    stored = page.execute_script("return [localStorage.length, sessionStorage.length, document.cookie];")
    assert stored == [0, 0, ""]


CAMERA_INFOS = {
    "ros1 echo": "height: 480\nwidth: 640\ndistortion_model: plumb_bob\nD: [0.0, 0.0, 0.0, 0.0, 0.0]\n"
                 "K: [600.5, 0.0, 321.0, 0.0, 601.5, 241.0, 0.0, 0.0, 1.0]\nroi:\n  height: 0\n  width: 0\n",
    "ros2 echo": "height: 480\nwidth: 640\nk:\n- 600.5\n- 0.0\n- 321.0\n- 0.0\n- 601.5\n- 241.0\n- 0.0\n- 0.0\n"
                 "- 1.0\nr:\n- 1.0\n",
    "calibration file": "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                        "  data: [600.5, 0, 321.0,\n         0, 601.5, 241.0,\n         0, 0, 1]\n"
                        "distortion_coefficients:\n  data: [0, 0, 0, 0, 0]\n",
    "json": json.dumps({"width": 640, "height": 480, "K": [600.5, 0, 321, 0, 601.5, 241, 0, 0, 1]}),
}


@pytest.mark.parametrize("kind", CAMERA_INFOS)
def test_a_pasted_camera_info_fills_the_intrinsics(live, chromium, kind):
    page = open_page(chromium, live)
    type_into(page, "camera-info", CAMERA_INFOS[kind])
    by_id(page, "use-camera-info").click()
    values = {name: float(by_id(page, name).get_attribute("value")) for name in SR300}
    assert values == {"fx": 600.5, "fy": 601.5, "cx": 321.0, "cy": 241.0, "width": 640, "height": 480}
    assert by_id(page, "preset").get_attribute("value") == "custom"


def test_dropped_files_go_to_depth_and_rgb_by_their_content(live, chromium):
    page = open_page(chromium, live)
    page.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "const file = async (url, name) => new File([await (await fetch(url)).blob()], name);"
        "Promise.all([file('/ui/sample/rgb.png', 'a.png'), file('/ui/sample/depth.png', 'b.png')]).then((files) => {"
        "  const dropped = new DataTransfer(); files.forEach((f) => dropped.items.add(f));"
        "  document.getElementById('drop').dispatchEvent("
        "    new DragEvent('drop', {dataTransfer: dropped, bubbles: true, cancelable: true}));"
        "  done(); });")
    chosen = "return ['depth', 'rgb'].map((id) => document.getElementById(id).files[0]?.name);"
    WebDriverWait(page, 10).until(lambda p: p.execute_script(chosen) == ["b.png", "a.png"])
