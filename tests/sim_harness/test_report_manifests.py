"""Closed-loop figures go into the manifest of the exact model that produced them, and nowhere else."""
import json

from sim_harness.report import record_in_manifests


def summary(name, sha):
    run = {"mode": "rgbd", "robot": "panda", "model": {"name": name, "sha256": sha},
           "overall": {"success_rate": 90.0, "robust_rate": 85.0, "trials": 40},
           "per_height": [{"height_m": 0.35, "success_rate": 95.0}, {"height_m": 0.7, "success_rate": 85.0}]}
    return {"runs": [run]}


def test_figures_are_recorded_for_the_model_file_that_ran(tmp_path):
    (tmp_path / "m.json").write_text(json.dumps({"name": "m", "sha256": "abc", "evaluation": {"object_wise": {}}}))
    assert record_in_manifests(summary("m", "abc"), tmp_path, "test") == ["m"]
    evaluation = json.loads((tmp_path / "m.json").read_text())["evaluation"]
    assert evaluation["object_wise"] == {}  # the rest of the manifest is kept
    loop = evaluation["closed_loop"]
    assert loop["success_rate"] == 90.0 and loop["trials"] == 40 and loop["objects"] == "test"
    assert loop["per_height"] == {"0.35": 95.0, "0.70": 85.0}


def test_a_model_file_that_changed_since_the_trials_keeps_its_manifest(tmp_path):
    before = json.dumps({"name": "m", "sha256": "new"})
    (tmp_path / "m.json").write_text(before)
    assert record_in_manifests(summary("m", "old"), tmp_path, "test") == []
    assert (tmp_path / "m.json").read_text() == before
    assert record_in_manifests(summary("absent", "x"), tmp_path, "test") == []
