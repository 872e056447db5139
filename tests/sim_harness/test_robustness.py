"""`robust-labels` re-tests the grasps that held and carries each one's robustness to the views that see it."""
import json
import shutil
from pathlib import Path

import pytest

from model_export.datasets.cornell import load_cornell
from sim_harness.__main__ import main
from sim_harness.dataset import image_stem, scene_path
from sim_harness.labelling import execute_grasp
from sim_harness.robustness import executed_pose, view_robust
from sim_harness.verify import SceneCache, generator_config

SMALL = ["--images", "4", "--views", "2", "--seed", "7", "--antipodal", "10", "--random", "3", "--retests", "1",
         "--samples", "0"]


@pytest.fixture(scope="module")
def relabelled(tmp_path_factory):
    out = tmp_path_factory.mktemp("robust")
    assert main(["dataset", "--out", str(out), "--workers", "1", *SMALL]) == 0
    assert main(["robust-labels", "--data", str(out), "--retests", "2", "--workers", "1"]) == 0
    return out


def test_every_grasp_gets_a_share_of_three_executions_and_failures_stay_zero(relabelled):
    grasps = [g for s in (0, 1) for g in json.loads(scene_path(relabelled, s).read_text())["grasps"]]
    assert any(g["success"] for g in grasps)
    for g in grasps:
        assert g["robust_retests"] == 2
        assert g["robust"] in ((0.3333, 0.6667, 1.0) if g["success"] else (0.0,))
    report = json.loads((relabelled / "robustness.json").read_text())
    assert report["held"] == sum(g["success"] for g in grasps) and report["retests"] == 2


def test_each_view_lists_the_robustness_of_its_own_positives_in_cpos_order(relabelled):
    for i in range(4):
        meta = json.loads(Path(f"{image_stem(relabelled, i)}meta.json").read_text())
        scene = json.loads(scene_path(relabelled, meta["scene"]).read_text())
        assert len(meta["positive_robust"]) == meta["n_pos"] and meta["robust_retests"] == 2
        by_width = {round(g["width_m"], 6): g["robust"] for g in scene["grasps"] if g["success"]}
        assert all(by_width[w] == r for w, r in zip(meta["positive_width_m"], meta["positive_robust"], strict=True))
    samples = load_cornell(relabelled)
    assert all(s.positive_robust == tuple(s.meta["positive_robust"]) for s in samples)


def test_a_rerun_skips_scenes_already_re_tested(relabelled):
    assert main(["robust-labels", "--data", str(relabelled), "--retests", "2", "--workers", "1"]) == 0
    assert json.loads((relabelled / "robustness.json").read_text())["scenes_labelled"] == 0


def test_the_rebuilt_scene_repeats_each_labelled_outcome(relabelled):
    cfg, seed = generator_config(relabelled)
    cache = SceneCache(cfg, seed)
    try:
        cache.load(0)
        for g in json.loads(scene_path(relabelled, 0).read_text())["grasps"]:
            cache.physics.restore_state(cache.state)
            held = execute_grasp(cache.physics, cache.gripper, executed_pose(g), g["opening_m"], cache.bodies,
                                 cfg.trial).success
            assert held == g["success"]
    finally:
        cache.close()


def test_a_view_whose_positives_do_not_match_its_scene_is_refused(relabelled, tmp_path):
    data = tmp_path / "copy"
    shutil.copytree(relabelled, data)
    grasps = json.loads(scene_path(data, 0).read_text())["grasps"]
    held = [g for g in grasps if g["success"]]
    held[0]["success"] = False  # the scene now has one positive fewer than its views were written with
    with pytest.raises(ValueError, match="positives"):
        view_robust(data, 0, grasps, generator_config(data)[0].occlusion_m, 2)


def test_shares_are_seeded(relabelled, tmp_path):
    data = tmp_path / "again"
    shutil.copytree(relabelled, data)
    before = json.loads(scene_path(data, 1).read_text())["grasps"]
    content = json.loads(scene_path(data, 1).read_text())
    content.pop("robust_perturbation")
    scene_path(data, 1).write_text(json.dumps(content))
    assert main(["robust-labels", "--data", str(data), "--retests", "2", "--workers", "1"]) == 0
    after = json.loads(scene_path(data, 1).read_text())["grasps"]
    assert [g["robust"] for g in after] == [g["robust"] for g in before]
    assert json.loads((data / "robustness.json").read_text())["scenes_labelled"] == 1
