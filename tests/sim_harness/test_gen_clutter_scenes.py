"""The generator's clutter scenes: piles and packed scenes built as the clutter benchmark builds its rounds,
recorded in the scene files and rebuilt by `verify` from dataset.json."""
import argparse
import json
from dataclasses import replace

import numpy as np
import pytest

from sim_harness.__main__ import main
from sim_harness.catalogue import object_set
from sim_harness.clutter_scene import ClutterSceneConfig, inside_workspace
from sim_harness.dataset import GeneratorConfig, LayoutConfig, parse_object_ids, scene_path, settle_scene
from sim_harness.objects import ObjectLoader, TextureBank
from sim_harness.physics import Physics
from sim_harness.scene import SceneConfig
from sim_harness.verify import SceneCache, generator_config


def _scenes(cfg: GeneratorConfig, indices):
    with Physics() as physics:
        loader, textures, pool = ObjectLoader(), TextureBank(kinds=cfg.texture_kinds), object_set("shapes")
        out = []
        for s in indices:
            scene, _ = settle_scene(physics, loader, pool, textures, cfg, 3, s)
            out.append((scene.arrangement, scene.layout.kind, [physics.pose(o.body).position for o in scene.objects]))
        loader.close()
        return out


def test_piles_and_packed_scenes_stand_in_the_workspace_and_keep_the_layout_draw():
    layouts = LayoutConfig(weights=(("table", 1.0), ("bin", 1.0)))
    cfg = GeneratorConfig(scene=SceneConfig(objects_per_scene=(3, 5)), layouts=layouts)
    mixed = _scenes(replace(cfg, arrangements=("drop", "pile", "packed")), range(6))
    dropped = _scenes(cfg, range(6))
    assert {a for a, _, _ in mixed} == {"drop", "pile", "packed"}
    workspace = ClutterSceneConfig()
    for (arrangement, layout, positions), (_, dropped_layout, _) in zip(mixed, dropped, strict=True):
        if arrangement == "drop":
            assert layout == dropped_layout  # drawn before the arrangement, from the same generator
        else:
            assert layout == "table" and 1 <= len(positions) <= 5
            assert all(inside_workspace(p, workspace) for p in positions)


def test_a_packed_dataset_records_its_arrangement_and_verify_rebuilds_it(tmp_path):
    out = tmp_path / "packed"
    assert main(["dataset", "--out", str(out), "--images", "2", "--views", "2", "--seed", "5", "--workers", "1",
                 "--objects", "shapes", "--arrangements", "packed", "--clutter", "3", "4", "--antipodal", "12",
                 "--random", "2", "--retests", "1", "--samples", "0"]) == 0
    scene = json.loads(scene_path(out, 0).read_text())
    assert scene["arrangement"] == "packed" and 1 <= len(scene["object_ids"]) <= 4
    cfg, seed = generator_config(out)
    assert cfg.arrangements == ("packed",) and seed == 5
    cache = SceneCache(cfg, seed)  # what `verify` executes grasps in
    try:
        cache.load(0)
        assert cache.scene.object_ids == scene["object_ids"]
    finally:
        cache.close()
    assert np.isfinite(json.loads((out / "dataset.json").read_text())["positives_per_scene"])


def test_excluded_objects_are_never_drawn_and_excluding_all_is_refused():
    from sim_harness.dataset import generator_pool

    shapes = [s.object_id for s in object_set("shapes")]
    pool = generator_pool(GeneratorConfig(objects="shapes", exclude_objects=tuple(shapes[:3])))
    assert [s.object_id for s in pool] == shapes[3:]
    with pytest.raises(ValueError, match="exclude-objects"):
        generator_pool(GeneratorConfig(objects="shapes", exclude_objects=tuple(shapes)))


def test_an_unreadable_exclusion_list_is_refused_naming_the_file(tmp_path):
    (tmp_path / "ids.json").write_text('["shapes/box_00", "shapes/cylinder_01"]')
    assert parse_object_ids(str(tmp_path / "ids.json")) == ("shapes/box_00", "shapes/cylinder_01")
    (tmp_path / "bad.json").write_text('{"not": "a list"}')
    for bad in ("bad.json", "missing.json"):
        with pytest.raises(argparse.ArgumentTypeError, match=bad):
            parse_object_ids(str(tmp_path / bad))
