"""Closed-loop trial scenes: a table's edge with the floor beyond it, a bin, a tilted camera; each is built, seen as
a real camera would see it, and run end to end with the oracle planner and the Panda."""

import json
import math

import httpx
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from client import GraspClient
from client.result import parse_grasp
from sim_harness.camera import deproject, look_at_pose, render
from sim_harness.catalogue import ObjectSpec
from sim_harness.objects import ObjectLoader
from sim_harness.oracle import OracleGrasp, OracleService, grasp_response
from sim_harness.physics import Part, Physics, Pose
from sim_harness.report import write_report
from sim_harness.robot import make_robot
from sim_harness.scene import PLAIN_TABLE, Bin, build_scene
from sim_harness.trial_scenes import SCENES, SIDES, draw_trial_scene
from sim_harness.trials import TrialConfig, grasp_tcp, run_trials, table_z_in_base, trial_key

BOX = ObjectSpec("simple/box_4x8", parts=(Part("box", half_extents=(0.02, 0.04, 0.025)),))
CUBE = ObjectSpec("simple/cube_4", parts=(Part("box", half_extents=(0.02, 0.02, 0.02)),))
HEIGHT_M = 0.45


def scene_and_frame(physics, name, index, spec=BOX):
    where = draw_trial_scene(name, [0, 450, index])
    scene = build_scene(physics, ObjectLoader(), [spec], np.random.default_rng([0, 450, index]), layout=where.layout)
    T_world_camera = where.camera_pose(HEIGHT_M)
    return where, scene, render(physics, T_world_camera), T_world_camera


def seen_points(frame, T_world_camera):
    v, u = np.mgrid[0:frame.depth_m.shape[0]:4, 0:frame.depth_m.shape[1]:4]
    depth = frame.depth_m[::4, ::4]
    return deproject(u.ravel(), v.ravel(), depth.ravel(), frame.intrinsics, T_world_camera)


def test_the_table_scene_is_the_trials_table_as_before():
    where = draw_trial_scene("table", [0, 450, 3])
    with Physics() as physics:
        robot = make_robot("floating", physics)
        assert where.workspace(robot) == robot.workspace
    assert where.layout == PLAIN_TABLE and where.describe() == {}
    assert np.array_equal(where.camera_pose(HEIGHT_M), look_at_pose(np.zeros(3), HEIGHT_M))
    assert trial_key("rgbd", "panda", 0.45, 3) == trial_key("rgbd", "panda", 0.45, 3, "table") == "rgbd_panda_h45_003"
    keys = {trial_key("rgbd", "panda", 0.45, 3, s) for s in SCENES}
    assert len(keys) == len(SCENES)  # runs of different scenes never resume into each other


def test_a_trials_scene_is_drawn_from_its_seed_alone():
    assert draw_trial_scene("table_edge", [0, 450, 5]) == draw_trial_scene("table_edge", [0, 450, 5])
    edges = [draw_trial_scene("table_edge", [0, 450, i]) for i in range(24)]
    assert {e.edge_side for e in edges} == set(SIDES)
    assert all(0.05 <= e.edge_distance_m <= 0.09 for e in edges)
    assert {draw_trial_scene("tilted", [0, 450, i]).tilt_towards for i in range(24)} == set(SIDES)
    with pytest.raises(ValueError, match="scene must be one of"):
        draw_trial_scene("shelf", [0, 450, 0])


@pytest.mark.parametrize("index", [0, 2])
def test_the_camera_sees_the_floor_beyond_the_table_edge_beside_the_object(index):
    with Physics() as physics:
        where, scene, frame, T = scene_and_frame(physics, "table_edge", index)
        robot = make_robot("floating", physics)
        workspace = where.workspace(robot)
        object_xy = np.asarray(physics.pose(scene.objects[0].body).position[:2])
    direction = np.array(SIDES[where.edge_side])
    edge_along = float(np.dot(where.layout.table_centre_m, direction)) + 0.4  # the table's edge on that side
    assert 0.05 <= edge_along - float(object_xy @ direction) <= 0.09
    points = seen_points(frame, T)
    floor = np.abs(points[:, 2] + 0.70) < 0.005
    assert floor.mean() > 0.2  # a real share of the frame is floor
    assert np.all(points[floor, :2] @ direction > edge_along - 0.005)  # all of it beyond the edge
    assert np.all(np.abs(points[~floor, 2]) < 0.1)  # the rest is the table and the object on it
    # the workspace the request carries ends at the table's edge (base = world shifted by the robot's base)
    edge_in_base = edge_along * direction - np.asarray(robot.base.position[:2])
    bound = workspace.max if direction.sum() > 0 else workspace.min
    axis = int(np.argmax(np.abs(direction)))
    assert bound[axis] == pytest.approx(edge_in_base[axis])


def test_the_object_stands_on_the_bins_floor_and_the_camera_sees_the_walls():
    with Physics() as physics:
        where, scene, frame, T = scene_and_frame(physics, "bin", 1)
        robot = make_robot("floating", physics)
        workspace = where.workspace(robot)
        lo, _ = physics.aabb(scene.objects[0].body)
    b = where.layout.bin
    assert where.layout.support_z_m == b.floor_m
    assert lo[2] == pytest.approx(b.floor_m, abs=0.006)  # AABBs are padded by a few millimetres
    points = seen_points(frame, T)
    rims = np.abs(points[:, 2] - b.wall_height_m) < 0.003
    inner = np.abs(points[:, 2] - b.floor_m) < 0.003
    assert rims.mean() > 0.03 and inner.mean() > 0.1
    hx, hy = b.inner_half_m
    assert np.all((np.abs(points[rims, 0]) > hx - 0.003) | (np.abs(points[rims, 1]) > hy - 0.003))
    inside_walls = (np.abs(points[:, 0]) < hx) & (np.abs(points[:, 1]) < hy)
    steep = (points[:, 2] > b.floor_m + 0.01) & ~rims
    assert np.any(steep & ~inside_walls)  # the walls' outer faces and the table outside the bin are in view
    base_xy = -np.asarray(robot.base.position[:2])
    clear = where.cfg.bin_wall_clearance_m  # the inside, less where a pad would be in a wall
    assert clear == pytest.approx(0.01)
    assert workspace.min[:2] == pytest.approx(tuple(base_xy + (clear - hx, clear - hy)))
    assert workspace.max[:2] == pytest.approx(tuple(base_xy + (hx - clear, hy - clear)))
    assert workspace.min[2] == pytest.approx(table_z_in_base(robot, b.floor_m))


def test_the_tilted_camera_sees_the_table_obliquely_from_the_same_distance():
    with Physics() as physics:
        where, scene, frame, T = scene_and_frame(physics, "tilted", 0)
    axis = T[:3, 2]
    assert math.degrees(math.acos(-axis[2])) == pytest.approx(30.0)
    assert np.linalg.norm(T[:3, 3]) == pytest.approx(HEIGHT_M)  # the drop point is the world origin
    direction = np.array([*SIDES[where.tilt_towards], 0.0])
    assert np.dot(T[:3, 3], direction) > 0.2  # moved off the vertical towards its side
    depth = frame.depth_m
    seen = depth < 1.5
    rows, cols = np.nonzero(seen)
    # the table's depth changes across the frame: along the tilt, by tens of centimetres
    design = np.c_[cols, rows, np.ones(len(rows))]
    a, b, c = np.linalg.lstsq(design, 1.0 / depth[rows, cols], rcond=None)[0]
    plane = 1.0 / (design @ (a, b, c))
    assert np.ptp(plane) > 0.2
    assert np.median(np.abs(plane - depth[rows, cols])) < 0.002  # ... and it is one plane (inverse depth affine)
    u, v = frame.intrinsics.project(np.linalg.inv(T)[:3, :3] @ -T[:3, 3])[0, :2]
    assert (u, v) == pytest.approx((320, 240), abs=1.0)  # aimed at the drop point


def test_a_grasp_with_an_oblique_approach_is_executed_top_down_at_its_position_and_yaw():
    T_tilted = draw_trial_scene("tilted", [0, 450, 0]).camera_pose(HEIGHT_M)
    T_tilted[:3, 3] += (0.5, 0.0, 0.0)  # the camera in the base frame of a robot at world x = -0.5
    request = {"intrinsics": {"fx": 474, "fy": 471, "cx": 320, "cy": 240}, "extrinsics": T_tilted.tolist()}
    g = parse_grasp(grasp_response(OracleGrasp((0.52, 0.01, 0.04), 0.4, 0.05), request)["grasps"][0])
    assert g.robot.approach[2] == pytest.approx(-math.cos(math.radians(30)))
    cfg = TrialConfig()
    pre, tcp = grasp_tcp(g, 0.0, cfg)
    frame = Rotation.from_quat(tcp.orientation).as_matrix()
    assert frame[:, 2] == pytest.approx([0, 0, -1])  # approach straight down
    assert math.atan2(frame[1, 0], frame[0, 0]) == pytest.approx(0.4)  # closing along the returned yaw
    assert tcp.position == pytest.approx((0.52, 0.01, 0.04 - cfg.grasp_depth_m))
    assert pre.position == pytest.approx((0.52, 0.01, 0.04 - cfg.grasp_depth_m + cfg.pregrasp_m))
    looking_down = look_at_pose(np.zeros(3), HEIGHT_M)
    looking_down[:3, 3] += (0.5, 0.0, 0.0)
    down = parse_grasp(grasp_response(OracleGrasp((0.52, 0.01, 0.04), 0.4, 0.05),
                                      {**request, "extrinsics": looking_down.tolist()})["grasps"][0])
    assert grasp_tcp(down, 0.0, cfg)[1].orientation == tuple(down.robot.quaternion)  # as returned


def test_the_panda_hand_descends_into_the_bin_at_every_yaw_without_touching_its_walls():
    with Physics() as physics:
        where, scene, _, _ = scene_and_frame(physics, "bin", 0, CUBE)
        physics.remove_body(scene.objects[0].body)
        robot = make_robot("panda", physics)
        walls = [b for b in physics.body_ids() if b not in (scene.table, robot.body)]
        assert len(walls) == 1
        cfg = TrialConfig()
        floor_z = table_z_in_base(robot, where.layout.support_z_m)
        centre = np.asarray(robot.base.position) * -1  # the bin's centre (the world origin) in the base frame
        for yaw_deg in range(0, 180, 15):
            yaw = math.radians(yaw_deg)
            quat = tuple(Rotation.from_matrix(np.column_stack([[math.cos(yaw), math.sin(yaw), 0],
                                                               [math.sin(yaw), -math.cos(yaw), 0],
                                                               [0, 0, -1]])).as_quat())
            low = Pose((centre[0], centre[1], floor_z + cfg.tip_clearance_m), quat)
            robot.reset_home(0.08)
            robot.move_to(Pose((low.position[0], low.position[1], low.position[2] + cfg.pregrasp_m), quat), 1.0)
            robot.move_to(low, cfg.descend_s)
            assert not physics.contacts(robot.body, walls[0]), f"the hand touches the bin at yaw {yaw_deg} deg"
            assert robot.tcp().position == pytest.approx(low.position, abs=0.005), yaw_deg
            robot.reset_home()
            assert robot.reachable(low), yaw_deg


def test_a_grasp_that_would_put_the_panda_hand_into_a_bin_wall_is_unreachable():
    with Physics() as physics:
        where, scene, _, _ = scene_and_frame(physics, "bin", 0, CUBE)
        physics.remove_body(scene.objects[0].body)
        robot = make_robot("panda", physics)
        floor_z = table_z_in_base(robot, where.layout.support_z_m) + TrialConfig().tip_clearance_m
        along_x = tuple(Rotation.from_matrix(np.diag([1.0, -1.0, -1.0])).as_quat())  # closing along base x
        along_y = tuple(Rotation.from_matrix(np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])).as_quat())
        near_wall = (0.5 + where.layout.bin.inner_half_m[0] - 0.07, 0.0, floor_z)  # 7 cm from the +x wall
        assert not robot.reachable(Pose(near_wall, along_x))  # the 20 cm hand reaches over the wall
        assert robot.reachable(Pose(near_wall, along_y))  # turned, it fits
        assert robot.reachable(Pose((near_wall[0], 0.0, floor_z + 0.06), along_x))  # higher, above the wall


def test_a_bin_trial_sends_the_bins_inside_as_workspace_and_its_floor_as_table_z(tmp_path):
    asked = []

    def refuse(request):
        meta = json.loads(request.content)
        asked.append(meta["options"])
        body = grasp_response(OracleGrasp((0.5, 0.0, 0.0), 0.0, 0.04), meta)  # on the floor: below table_z
        body["timing_ms"] = {"decode": 0, "preprocess": 0, "inference": 0, "postprocess": 0, "total": 1.0}
        return httpx.Response(200, json=body)

    cfg = TrialConfig(heights_m=(0.45,), trials_per_height=1, max_predictions=1, scene="bin")
    with GraspClient("http://planner", transport=httpx.MockTransport(refuse), wire="json") as client:
        [record] = run_trials(client, [CUBE], cfg, tmp_path)
    hx, hy = (half - 0.01 for half in Bin().inner_half_m)
    assert asked[0]["table_z"] == pytest.approx(Bin().floor_m)
    assert asked[0]["workspace"]["min"] == pytest.approx([0.5 - hx, -hy, Bin().floor_m])
    assert asked[0]["workspace"]["max"][:2] == pytest.approx([0.5 + hx, hy])
    assert record["rejected"] == ["below_table"] and record["scene"] == "bin"


def test_oracle_trials_run_in_every_scene_and_report_a_row_per_scene(tmp_path):
    shapes = [BOX, CUBE]
    with OracleService() as oracle, GraspClient(oracle.url) as client:
        for scene in SCENES:
            cfg = TrialConfig(heights_m=(0.45,), trials_per_height=2, robot="panda", seed=2, scene=scene)
            run_trials(client, shapes, cfg, tmp_path, oracle)
        records = run_trials(client, shapes, cfg, tmp_path, oracle)  # resumes: nothing left to run
    assert len(records) == 2 * len(SCENES) == len({r["trial"] for r in records})
    assert [r["scene"] for r in records] == [s for s in SCENES for _ in range(2)]
    for r in records:
        assert r["executed"] and r["centre_on_object"], (r["scene"], r["rejected"])
        assert r["success"], (r["scene"], r["object"], r["lift_m"], r["opening_m"])
    tilted = [r for r in records if r["scene"] == "tilted"]
    assert all(r["grasp"]["robot"]["approach"][2] > -0.9 for r in tilted)  # the service's approach was oblique
    assert all(r["scene_layout"]["edge_side"] in SIDES for r in records if r["scene"] == "table_edge")
    summary = write_report(records, tmp_path)
    assert [run["scene"] for run in summary["runs"]] == sorted(SCENES)
    assert all(run["overall"]["trials"] == 2 for run in summary["runs"])
    assert [h["paper_success_rate"] is None for run in summary["runs"] for h in run["per_height"]] == [
        run["scene"] != "table" for run in summary["runs"]]
    table = (tmp_path / "table_i.md").read_text()
    for scene in ("table_edge", "bin", "tilted"):
        assert f"Depth+RGB [panda, {scene}]" in table and f"rgbd / panda / {scene} |" in table


def test_an_unbounded_bin_trial_is_the_same_bin_and_sends_the_robots_whole_workspace():
    bounded = draw_trial_scene("bin", [0, 450, 1])
    with Physics() as physics:
        unbounded, scene, frame, T = scene_and_frame(physics, "bin_unbounded", 1)
        robot = make_robot("floating", physics)
        assert unbounded.layout == bounded.layout and unbounded.describe() == bounded.describe()
        assert unbounded.workspace(robot) == robot.workspace != bounded.workspace(robot)
    b = unbounded.layout.bin
    rims = np.abs(seen_points(frame, T)[:, 2] - b.wall_height_m) < 0.003
    assert rims.mean() > 0.03
