"""The generator's real-camera scenes: layouts (table edge with the floor below, bins), hard shapes, glare, and
more table textures; a table-only dataset stays what it was."""
import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from sim_harness.camera import SR300
from sim_harness.catalogue import object_set
from sim_harness.dataset import LayoutConfig, parse_layouts
from sim_harness.hard_shapes import COMPOSITE_COUNTS, composite_parts, superquadric_vertices
from sim_harness.noise import NoiseConfig, add_depth_noise
from sim_harness.objects import ObjectLoader, TextureBank, _texture_image, random_appearance
from sim_harness.physics import Physics, Pose
from sim_harness.scene import PLAIN_TABLE, SIDES, SceneConfig, build_scene

HALF = SceneConfig().table_half_size_m


def test_layouts_parse_with_weights_and_refuse_what_is_not_a_layout():
    assert parse_layouts("table=0.4,table_edge=0.3,bin") == (("table", 0.4), ("table_edge", 0.3), ("bin", 1.0))
    for bad in ("floor=1", "bin=-1", "table=0", "bin=much"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_layouts(bad)


def test_a_table_only_config_draws_the_plain_table():
    rng = np.random.default_rng(0)
    assert all(LayoutConfig().draw(rng, HALF) is PLAIN_TABLE for _ in range(20))


def test_edge_and_bin_layouts_are_drawn_within_their_ranges():
    cfg = LayoutConfig(weights=(("table_edge", 1.0), ("bin", 1.0)))
    rng = np.random.default_rng(1)
    drawn = [cfg.draw(rng, HALF) for _ in range(200)]
    edges, bins = [d for d in drawn if d.kind == "table_edge"], [d for d in drawn if d.kind == "bin"]
    assert 70 < len(edges) < 130 and len(edges) + len(bins) == 200
    sides = set()
    for e in edges:
        cx, cy = e.table_centre_m
        distance = HALF - max(abs(cx), abs(cy))  # the nearest edge to the drop point
        assert cfg.edge_distance_m[0] - 1e-9 <= distance <= cfg.edge_distance_m[1] + 1e-9
        assert cfg.floor_below_m[0] <= e.floor_below_m <= cfg.floor_below_m[1]
        sides.add(next(s for s, d in SIDES.items() if (np.sign(-cx), np.sign(-cy)) == d))
    assert sides == set(SIDES)
    for b in bins:
        assert all(cfg.bin_inner_half_m[0] <= h <= cfg.bin_inner_half_m[1] for h in b.bin.inner_half_m)
        assert cfg.bin_wall_height_m[0] <= b.bin.wall_height_m <= cfg.bin_wall_height_m[1]


def test_objects_settle_inside_a_bin_on_its_floor():
    cfg = LayoutConfig(weights=(("bin", 1.0),))
    layout = cfg.draw(np.random.default_rng(3), HALF)
    with Physics() as physics:
        scene = build_scene(physics, ObjectLoader(), object_set("shapes"), np.random.default_rng(4),
                            cfg=SceneConfig(objects_per_scene=(3, 3)), layout=layout)
        hx, hy = layout.bin.inner_half_m
        assert scene.objects
        for obj in scene.objects:
            x, y, z = physics.pose(obj.body).position
            assert abs(x) < hx and abs(y) < hy and z > layout.support_z_m


def test_composites_are_multi_part_and_fixed_by_their_id():
    for kind in COMPOSITE_COUNTS:
        a, b = (composite_parts(kind, np.random.default_rng(5)) for _ in range(2))
        assert a == b and len(a) >= 2
    assert composite_parts("chain", np.random.default_rng(5)) != composite_parts("chain", np.random.default_rng(6))


@pytest.mark.parametrize("e1, e2", [(0.25, 0.25), (1.0, 1.0), (0.5, 0.9)])
def test_superquadrics_are_convex_closed_meshes_on_their_implicit_surface(e1, e2):
    a, b, c = 0.05, 0.02, 0.015
    vertices, faces = superquadric_vertices(a, b, c, e1, e2)
    x, y, z = np.abs(vertices).T
    inside = ((x / a) ** (2 / e2) + (y / b) ** (2 / e2)) ** (e2 / e1) + (z / c) ** (2 / e1)
    assert np.allclose(inside, 1.0, atol=1e-6)
    edges = {}
    for f in faces:
        for i in range(3):
            key = tuple(sorted((f[i], f[(i + 1) % 3])))
            edges[key] = edges.get(key, 0) + 1
    assert set(edges.values()) == {2}  # every edge shared by two triangles: closed
    hull = ConvexHull(vertices)
    assert hull.volume > 0.9 * ConvexHull(vertices[hull.vertices]).volume


def test_every_hard_shape_loads_and_rests_within_reach_of_the_gripper_sizes():
    specs = object_set("hard")
    assert len({s.object_id for s in specs}) == len(specs) > 200
    assert all(s.object_id not in {t.object_id for t in object_set("test")} for s in specs)
    rng = np.random.default_rng(0)
    with Physics() as physics:
        loader = ObjectLoader()
        for spec in specs[::10]:
            obj = loader.load(physics, spec, Pose((0.0, 0.0, 0.2)), random_appearance(spec, rng, 0), [])
            lo, hi = physics.aabb(obj.body)
            assert 0.02 < max(hi[:2] - lo[:2]) < 0.25, spec.object_id
            physics.remove_body(obj.body)


def test_glare_takes_depth_from_bright_surfaces_facing_the_camera_only():
    depth = np.full((SR300.height, SR300.width), 0.5, np.float32)
    bright, dull = np.full((*depth.shape, 3), 240, np.uint8), np.full((*depth.shape, 3), 120, np.uint8)
    glare = NoiseConfig(glare_at_ref=0.002)
    lost = {name: np.mean(add_depth_noise(depth, rgb, SR300, np.random.default_rng(0), cfg) == 0)
            for name, rgb, cfg in (("bright", bright, glare), ("dull", dull, glare), ("none", bright, NoiseConfig()))}
    assert lost["bright"] > lost["none"] + 0.1
    assert abs(lost["dull"] - lost["none"]) < 0.01


def test_four_texture_kinds_keep_the_bank_as_it_was_and_six_add_wood_and_tiles():
    rng = np.random.default_rng(0)
    before = [_texture_image(i % 4, rng) for i in range(16)]
    bank = TextureBank()
    assert all(np.array_equal(cv2.cvtColor(cv2.imread(p), cv2.COLOR_BGR2RGB), img)
               for p, img in zip(bank.paths, before, strict=True))
    six = TextureBank(count=6, kinds=6)
    images = [cv2.imread(p) for p in six.paths]
    assert len({img.tobytes() for img in images}) == 6


def test_verify_rebuilds_the_very_scene_a_real_camera_image_shows(tmp_path):
    """`verify` and `calibrate` execute grasps in the scene rebuilt from the dataset's seed: with layouts and more
    textures it must be the scene the image was rendered from (its clean depth), not a plain-table redraw."""
    from dataclasses import replace

    from service.camera import Pinhole
    from sim_harness.__main__ import main
    from sim_harness.camera import CameraConfig, render
    from sim_harness.dataset import image_stem
    from sim_harness.verify import SceneCache, generator_config

    assert main(["dataset", "--out", str(tmp_path), "--images", "2", "--views", "2", "--seed", "5",
                 "--antipodal", "10", "--random", "3", "--retests", "1", "--samples", "0", "--workers", "1",
                 "--layouts", "bin=1,table_edge=1", "--table-textures", "1", "--texture-kinds", "6",
                 "--clutter", "2", "3", "--objects", "train_real"]) == 0
    cfg, seed = generator_config(tmp_path)
    assert cfg.texture_kinds == 6 and cfg.layouts.weights == (("bin", 1.0), ("table_edge", 1.0))
    cache = SceneCache(cfg, seed)
    try:
        cache.load(0)
        meta = json.loads(Path(f"{image_stem(tmp_path, 0)}meta.json").read_text())
        assert cache.scene.layout.kind == meta["layout"] != "table"
        assert cache.scene.object_ids == meta["object_ids"]
        camera = replace(CameraConfig(), intrinsics=Pinhole(**meta["intrinsics"]))
        again = render(cache.physics, np.array(meta["T_base_camera"]), camera).depth_m
        clean = cv2.imread(str(image_stem(tmp_path, 0).parent / meta["clean_depth"]), cv2.IMREAD_UNCHANGED)
        assert np.mean(np.abs(again - clean) < 0.001) > 0.99
    finally:
        cache.close()
