"""Which loaded model answers a request that names only a mode."""
import json

import pytest

from service.registry import Registry
from service.settings import Settings
from tests.tiny_models import build_model


def test_a_mode_picks_the_float32_original_before_its_variants(tmp_path):
    for name in ("a_rgbd_int8", "b_rgbd"):  # the variant sorts first by name
        build_model(tmp_path, name, "rgbd")
    manifest = tmp_path / "a_rgbd_int8.json"
    manifest.write_text(json.dumps({**json.loads(manifest.read_text()), "training": {"variant": "int8"}}))
    registry = Registry.load(tmp_path, Settings(model_dir=tmp_path))
    assert registry.by_mode("rgbd").manifest.name == "b_rgbd"
    assert registry.choose(None, True).manifest.name == "b_rgbd"
    assert registry.choose(None, True, "a_rgbd_int8").manifest.name == "a_rgbd_int8"


def _set_evaluation(directory, name, object_wise, closed_loop=None):
    path = directory / f"{name}.json"
    evaluation = {"object_wise": {"top1_accuracy": object_wise}} if object_wise is not None else {}
    if closed_loop is not None:
        evaluation["closed_loop"] = {"success_rate": closed_loop, "trials": 300, "objects": "test"}
    path.write_text(json.dumps({**json.loads(path.read_text()), "evaluation": evaluation}))


@pytest.mark.parametrize(("rgbd", "depth", "default"), [
    (0.66, 0.735, "depth"), (0.70, 0.60, "rgbd"), (0.70, 0.70, "rgbd"), (None, None, "rgbd"), (None, 0.5, "depth"),
])
def test_the_default_for_rgb_and_depth_is_the_most_accurate_model_they_can_feed(tmp_path, rgbd, depth, default):
    for mode, accuracy in (("rgbd", rgbd), ("depth", depth)):
        build_model(tmp_path, mode, mode)
        _set_evaluation(tmp_path, mode, accuracy)
    registry = Registry.load(tmp_path, Settings(model_dir=tmp_path))
    assert registry.default_for(True).manifest.name == default
    assert registry.default_for(False).manifest.name == "depth"


@pytest.mark.parametrize(("rgbd", "depth", "default"), [
    ((0.66, 73.3), (0.735, 63.7), "rgbd"),  # offline accuracy says depth, the closed loop says rgbd: the loop wins
    ((0.66, None), (0.735, 63.7), "depth"),  # a model with closed-loop figures ranks before one without
    ((0.70, 80.0), (0.60, 80.0), "rgbd"),  # equal in the loop: offline accuracy decides
])
def test_the_default_is_the_best_closed_loop_model_where_trials_are_recorded(tmp_path, rgbd, depth, default):
    for mode, (accuracy, success) in (("rgbd", rgbd), ("depth", depth)):
        build_model(tmp_path, mode, mode)
        _set_evaluation(tmp_path, mode, accuracy, success)
    registry = Registry.load(tmp_path, Settings(model_dir=tmp_path))
    assert registry.default_for(True).manifest.name == default


def test_a_variant_without_trials_ranks_by_its_sources_closed_loop_figures(tmp_path):
    from service.manifest import Manifest
    from service.registry import closed_loop_success

    build_model(tmp_path, "v", "depth")
    path = tmp_path / "v.json"
    source_loop = {"success_rate": 91.0, "trials": 400, "objects": "test"}

    def with_evaluation(evaluation: dict) -> Manifest:
        path.write_text(json.dumps({**json.loads(path.read_text()), "evaluation": evaluation}))
        return Manifest.load(path)

    assert closed_loop_success(with_evaluation({"source_evaluation": {"closed_loop": source_loop}})) == 91.0
    assert closed_loop_success(with_evaluation({"closed_loop": {"success_rate": 87.0},
                                                "source_evaluation": {"closed_loop": source_loop}})) == 87.0
    assert closed_loop_success(with_evaluation({})) == -1.0


def test_offline_accuracy_is_read_from_a_flat_report_and_a_variant_uses_the_figures_measured_beside_it(tmp_path):
    from service.manifest import Manifest
    from service.registry import held_out_accuracy

    build_model(tmp_path, "m", "depth")
    path = tmp_path / "m.json"

    def accuracy(evaluation: dict) -> float:
        path.write_text(json.dumps({**json.loads(path.read_text()), "evaluation": evaluation}))
        return held_out_accuracy(Manifest.load(path))

    flat = {"data": "unseen", "images": 400, "top1_accuracy": 0.93}  # an export with one --evaluation report
    assert accuracy(flat) == 0.93
    assert accuracy({**flat, "object_wise": {"top1_accuracy": 0.88}}) == 0.88  # a keyed report wins
    variant = {"source_evaluation": flat, "source_top1_accuracy": 0.898, "top1_cost_points": 0.5}
    assert accuracy(variant) == pytest.approx(0.893)  # the source measured on the variant's images, less the cost
    assert accuracy({"source_evaluation": flat, "top1_cost_points": 0.5}) == pytest.approx(0.925)


def test_an_evaluation_report_beside_a_model_is_not_read_as_a_manifest(tmp_path):
    # `model_export evaluate --onnx DIR/rgbd.onnx` writes DIR/rgbd_eval_test.json by default
    build_model(tmp_path, "rgbd", "rgbd")
    (tmp_path / "rgbd_eval_test.json").write_text(json.dumps({"model": "rgbd.onnx", "top1_accuracy": 0.7}))
    registry = Registry.load(tmp_path, Settings(model_dir=tmp_path))
    assert registry.problems == []
    assert registry.ready


def test_a_broken_manifest_still_keeps_the_service_unready(tmp_path):
    build_model(tmp_path, "rgbd", "rgbd")
    build_model(tmp_path, "depth", "depth")
    manifest = tmp_path / "depth.json"
    manifest.write_text(json.dumps({**json.loads(manifest.read_text()), "stray_field": 1}))
    registry = Registry.load(tmp_path, Settings(model_dir=tmp_path))
    assert [problem.split(":")[0] for problem in registry.problems] == ["depth.json"]
    assert not registry.ready
