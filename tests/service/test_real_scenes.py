"""Real scenes, shipped models: every grasp the service calls valid is on an object, measured across it, and leaves
the fingers room — with the floor beyond the table's edge, bin walls, a tilted camera, missing depth, a neighbour,
an object cut by the view's edge and a wrong depth unit. Each scene here was answered with confident valid grasps
on the floor, the bare table or a cut edge before the support fit and the validity rules."""

from __future__ import annotations

import base64
import io

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import DEFAULT_MODEL_DIR, Settings
from tests.real_scenes import CX, CY, FX, FY, HEIGHT, INTRINSICS, WIDTH, Box, Scene, camera_pose, render_depth

TARGET = (0.5, 0.0, 0.0)
TOP = camera_pose(TARGET, 0.45)
BOX = Box(0.5, 0.0)


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(Settings(model_dir=DEFAULT_MODEL_DIR, warmup_runs=1))) as c:
        yield c


def answer(client, depth: np.ndarray, T: np.ndarray, scale: float = 0.001, **options) -> dict:
    png = cv2.imencode(".png", np.clip(np.round(depth / scale), 0, 65535).astype(np.uint16))[1].tobytes()
    body = {"depth": {"data": base64.b64encode(png).decode(), "encoding": "png", "depth_scale": scale},
            "intrinsics": INTRINSICS, "extrinsics": T.tolist(),
            "options": {"top_k": 5, "mode": "depth", "max_width_m": 0.06, **options}}
    r = client.post("/grasp", json=body)
    assert r.status_code == 200, r.text
    return r.json()


def ask(client, depth: np.ndarray, T: np.ndarray, scale: float = 0.001, **options) -> list[dict]:
    return answer(client, depth, T, scale, **options)["grasps"]


def problems(grasps: list[dict], targets: list[Box], others: list[Box] = ()) -> list[str]:
    """What is wrong with the valid grasps: off every target, a width off the target's chord, or a finger (1.5 cm
    beyond the contact, where a hand opened 2 cm wider than the chord puts its pad) on another box."""
    found = []
    for k, g in enumerate(grasps):
        if not g["valid"]:
            continue
        r = g["robot"]
        on = [b for b in targets if b.holds(r["x"], r["y"])]
        if not on or r["z"] < 0.005:
            found.append(f"#{k} valid off the object at ({r['x']:.3f}, {r['y']:.3f}, {r['z']:.3f})")
            continue
        if abs(r["width_m"] - on[0].chord(r["yaw"])) > 0.005:
            found.append(f"#{k} width {r['width_m']:.3f} m across a {on[0].chord(r['yaw']):.3f} m chord")
        for side in (1, -1):
            reach = side * (r["width_m"] / 2 + 0.015)
            finger = (r["x"] + reach * np.cos(r["yaw"]), r["y"] + reach * np.sin(r["yaw"]))
            if any(o.holds(*finger, margin=0.0) for o in [*others, *[b for b in targets if b not in on]]):
                found.append(f"#{k} a finger lands on a neighbour")
    return found


def assert_trustworthy(grasps: list[dict], targets: list[Box], others: list[Box] = (), must_find: bool = True):
    assert not problems(grasps, targets, others), problems(grasps, targets, others)
    if must_find:
        assert any(g["valid"] for g in grasps), [g["reason"] for g in grasps]


def test_no_valid_grasp_on_the_bare_table_beside_a_box(client):
    grasps = ask(client, render_depth(Scene([BOX]), TOP), TOP)
    assert_trustworthy(grasps, [BOX])
    assert {g["reason"] for g in grasps if not g["valid"]} <= {"no_object", "edge", "collision", "too_wide"}


@pytest.mark.parametrize("edge_m", [0.085, 0.065])
def test_the_floor_beyond_the_table_edge_is_never_grasped_nor_hides_the_box(client, edge_m):
    scene = Scene([BOX], table_max_x=0.5 + edge_m)
    assert_trustworthy(ask(client, render_depth(scene, TOP), TOP), [BOX])


def test_in_a_bin_the_box_is_grasped_not_the_walls(client):
    inside = {"min": [0.395, -0.115, -0.05], "max": [0.605, 0.115, 0.5]}
    grasps = ask(client, render_depth(Scene([BOX], walls=BIN_WALLS), TOP), TOP, workspace=inside)
    assert_trustworthy(grasps, [BOX], BIN_WALLS)


BIN_WALLS = [Box(0.385, 0.0, 0.01, 0.24, 0.10), Box(0.615, 0.0, 0.01, 0.24, 0.10),
             Box(0.5, -0.125, 0.24, 0.01, 0.10), Box(0.5, 0.125, 0.24, 0.01, 0.10)]


def test_in_a_bin_sent_without_its_inside_no_rim_is_valid_and_the_box_is_grasped(client):
    """A robot that does not know where its bin is: the walls' rims are closed 1 cm chords standing 10 cm above the
    bin's floor, which the network rates highly, yet no hand can lift a bin by its rim."""
    grasps = ask(client, render_depth(Scene([BOX], walls=BIN_WALLS), TOP), TOP)
    assert_trustworthy(grasps, [BOX], BIN_WALLS)


@pytest.mark.parametrize("walls", [
    [Box(0.69, 0.0, 0.012, 1.0, 0.08)],  # one wall crossing the whole view
    [Box(0.69, 0.0, 0.012, 1.0, 0.08), Box(0.5, 0.16, 1.0, 0.012, 0.08)],  # a bin's corner, both walls out of view
], ids=["wall", "corner"])
def test_a_bin_larger_than_the_view_leaves_its_walls_ungrasped(client, walls):
    grasps = ask(client, render_depth(Scene([BOX], walls=walls), TOP), TOP)
    assert_trustworthy(grasps, [BOX], walls)


@pytest.mark.parametrize("tilt_deg", [20.0, 30.0])
def test_a_tilted_camera_grasps_the_box_only(client, tilt_deg):
    T = camera_pose(TARGET, 0.50, tilt_deg)
    assert_trustworthy(ask(client, render_depth(Scene([BOX]), T, seed=int(tilt_deg)), T), [BOX])


def test_a_band_of_missing_depth_across_the_box_is_not_grasped_as_if_seen(client):
    depth = render_depth(Scene([BOX]), TOP)
    depth[225:255] = 0.0
    assert_trustworthy(ask(client, depth, TOP), [BOX])


def test_fingers_never_land_on_a_neighbour(client):
    neighbour = Box(0.555, 0.0275, 0.04, 0.045)  # 1.5 cm beside the box's upper half
    grasps = ask(client, render_depth(Scene([BOX, neighbour]), TOP), TOP)
    assert_trustworthy(grasps, [BOX, neighbour])


@pytest.mark.parametrize("offset_m", [0.11, 0.14])
def test_a_box_cut_by_the_view_edge_is_never_grasped_across_the_cut(client, offset_m):
    box = Box(0.5 + offset_m, 0.0)
    assert_trustworthy(ask(client, render_depth(Scene([box]), TOP), TOP), [box], must_find=False)


def test_a_tall_object_is_measured_at_its_top_not_where_the_relief_clips(client):
    tall = Box(0.5, 0.0, 0.05, 0.08, 0.15)
    grasps = ask(client, render_depth(Scene([tall]), TOP), TOP, max_width_m=0.07)
    assert_trustworthy(grasps, [tall])


def test_a_depth_unit_ten_times_too_small_is_refused_naming_the_scale(client):
    depth = render_depth(Scene([BOX]), TOP)
    png = cv2.imencode(".png", np.round(depth * 10000).astype(np.uint16))[1].tobytes()  # 0.1 mm units
    body = {"depth": {"data": base64.b64encode(png).decode(), "encoding": "png", "depth_scale": 0.001},
            "intrinsics": INTRINSICS, "extrinsics": TOP.tolist(), "options": {"top_k": 5}}
    r = client.post("/grasp", json=body)
    assert r.status_code == 422
    error = r.json()["error"]
    assert error["field"] == "depth.depth_scale" and "0.0001" in error["message"]


def test_a_gripper_from_the_request_changes_what_fits(client):
    depth = render_depth(Scene([BOX]), TOP)
    narrow = ask(client, depth, TOP, max_width_m=None, gripper={"preset": "panda", "max_opening_m": 0.05})
    assert all(g["reason"] == "too_wide" for g in narrow if g["robot"]["width_m"] > 0.03 + 1e-6 and
               g["reason"] not in ("no_object", "edge", "collision"))
    assert not any(g["valid"] and g["robot"]["width_m"] > 0.03 for g in narrow)
    r = client.post("/grasp", json={"depth": {"data": "", "encoding": "png"}, "intrinsics": INTRINSICS,
                                    "options": {"gripper": {"preset": "schunk"}}})
    assert r.status_code == 422 and "gripper" in r.json()["error"]["field"]


def test_valid_grasps_come_first_ranked_by_the_figure_reported(client):
    grasps = ask(client, render_depth(Scene([BOX]), TOP), TOP)
    flags = [g["valid"] for g in grasps]
    assert flags == sorted(flags, reverse=True)
    valid = [g["ranking"] for g in grasps if g["valid"]]
    assert valid == sorted(valid, reverse=True)


def test_boxes_near_the_frame_corners_are_all_grasped_at_the_trained_scale(client):
    boxes = [Box(0.5 + dx, dy, 0.04, 0.08) for dx in (-0.21, 0.21) for dy in (-0.13, 0.13)]
    grasps = ask(client, render_depth(Scene(boxes), TOP), TOP, top_k=8)
    assert_trustworthy(grasps, boxes)
    valid = [g["robot"] for g in grasps if g["valid"]]
    grasped = {i for i, b in enumerate(boxes) for r in valid if b.holds(r["x"], r["y"])}
    assert grasped == {0, 1, 2, 3}


def test_the_whole_view_is_the_frame_s_rectangle_and_the_response_says_so(client):
    maps = answer(client, render_depth(Scene([BOX]), TOP), TOP, return_maps=True, maps_format="npy")["maps"]
    c = maps["crop"]
    q = np.load(io.BytesIO(base64.b64decode(maps["q"]["data"])))
    assert q.shape == (c["out_height"], c["out_width"]) and c["out_width"] % 16 == 0 and c["out_height"] % 16 == 0
    assert c["out_height"] / c["out_width"] == pytest.approx(0.75, abs=0.03)
    assert c["out_width"] == c["out_size"] and c["width"] == c["size"]  # size / out_size: the one scale
    assert c["x0"] <= 0 and c["y0"] <= 0 and c["x0"] + c["width"] >= WIDTH and c["y0"] + c["height"] >= HEIGHT
    assert c["height"] == -(-c["out_height"] * c["size"] // c["out_size"])
    top, bottom, left, right = maps["window"]  # the network ran around the box only; its maps are 0 elsewhere
    assert maps["windows"] == [maps["window"]]  # one box: one window
    assert 0 <= top < bottom <= c["out_height"] and 0 <= left < right <= c["out_width"]
    far = np.ones_like(q, bool)  # beyond the returned maps' smoothing (sigma 2) of the window's edge
    far[max(top - 8, 0):bottom + 8, max(left - 8, 0):right + 8] = False
    assert far.any() and q[far].max() == 0


@pytest.mark.parametrize("dy", [0.18, -0.18])
def test_a_box_at_the_frame_s_top_or_bottom_is_grasped_where_the_square_view_grasps_it(client, dy):
    """The rectangle's rows map back to the frame as the square's do: the best grasp on a box near the top or
    bottom edge lands on the frame pixel that a square view of the box (an roi around it) finds, within 1 px."""
    edge = Box(0.5, dy, 0.04, 0.04)
    depth = render_depth(Scene([Box(0.5, 0.0, 0.04, 0.08), edge]), TOP)
    z = TOP[2, 3] - edge.size_z
    u, v = CX + (edge.x - TOP[0, 3]) * FX / z, CY - (edge.y - TOP[1, 3]) * FY / z
    top = int(min(max(v - 40, 0), HEIGHT - 80))
    whole = [g["pixel"] for g in ask(client, depth, TOP) if g["valid"] and edge.holds(g["robot"]["x"], g["robot"]["y"])]
    square = [g["pixel"] for g in ask(client, depth, TOP, view="square", roi=[int(u) - 40, top, 80, 80])
              if g["valid"] and edge.holds(g["robot"]["x"], g["robot"]["y"])]
    assert whole and square
    best = whole[0]
    assert min(np.hypot(best["u"] - p["u"], best["v"] - p["v"]) for p in square) <= 1.0, (best, square)
