"""int8 and fp16 variants: written beside the source with their own manifest, close to it, loadable."""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import pytest
from fastapi.testclient import TestClient
from onnx import TensorProto, helper, numpy_helper

from model_export.evaluate import onnx_predictor
from model_export.quantize import add_arguments, calibration_inputs, convert_fp16, make_variant, run
from service.app import create_app
from service.manifest import Manifest, sha256_file
from service.registry import Registry
from service.settings import Settings


@pytest.fixture()
def source(model_dir: Path, tmp_path: Path) -> Path:
    for f in model_dir.iterdir():
        shutil.copy(f, tmp_path / f.name)
    return tmp_path / "small_rgbd.onnx"


def frames(n: int, seed: int = 1) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.random((4, 304, 304), dtype=np.float32) for _ in range(n)]


@pytest.mark.parametrize("variant, tolerance", [("int8", 0.05), ("fp16", 0.01)])
def test_variant_outputs_stay_close_to_the_source(source: Path, variant: str, tolerance: float) -> None:
    out, manifest = make_variant(source, variant, frames(4))
    x = np.stack(frames(2, seed=7))
    reference = onnx_predictor(source)(x)
    candidate = onnx_predictor(out)(x)
    for ref, got in zip(reference, candidate, strict=True):
        spread = float(ref.max() - ref.min())
        assert float(np.abs(got - ref).max()) <= tolerance * spread
    assert manifest.evaluation["max_abs_diff_vs_source"] > 0  # it really is a different graph


@pytest.mark.parametrize("variant", ["int8", "fp16"])
def test_variant_manifest_names_the_new_file_and_copies_the_preprocessing(source: Path, variant: str) -> None:
    out, manifest = make_variant(source, variant, frames(2))
    original = Manifest.load(source.with_suffix(".json"))
    saved = Manifest.load(out.with_suffix(".json"))
    assert out.name == f"small_rgbd_{variant}.onnx"
    assert saved.sha256 == sha256_file(out) != original.sha256
    assert saved.name == f"small_rgbd_{variant}"
    assert (saved.mode, saved.preprocess, saved.postprocess) == (original.mode, original.preprocess,
                                                                  original.postprocess)
    assert saved.training["variant"] == variant and saved.training["source_sha256"] == original.sha256


def test_service_registry_loads_source_and_variants_side_by_side(source: Path) -> None:
    for variant in ("int8", "fp16"):
        make_variant(source, variant, frames(2))
    registry = Registry.load(source.parent, Settings(model_dir=source.parent, intra_op_threads=1, warmup_runs=1))
    assert registry.ready, registry.problems
    assert sorted(registry.models) == ["small_rgbd", "small_rgbd_fp16", "small_rgbd_int8"]
    assert registry.by_mode("rgbd").name == "small_rgbd"  # the float original stays the default


def test_int8_keeps_the_output_heads_in_float(source: Path) -> None:
    out, manifest = make_variant(source, "int8", frames(2))
    graph = onnx.load(out).graph
    producers = {o: n for n in graph.node for o in n.output}
    assert all(producers[name].op_type == "Conv" for name in ("q", "cos2", "sin2", "width"))
    assert any(n.op_type == "QuantizeLinear" for n in graph.node)
    assert manifest.training["int8"]["per_channel"] is True


def test_fp16_refuses_operators_it_cannot_convert_safely(tmp_path: Path) -> None:
    graph = helper.make_graph(
        [helper.make_node("Resize", ["input", "", "scales"], ["q"])], "g",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, 1, 4, 4])],
        [helper.make_tensor_value_info("q", TensorProto.FLOAT, None)],
        [helper.make_tensor("scales", TensorProto.FLOAT, [4], [1, 1, 2, 2])])
    path = tmp_path / "resize.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)]), path)
    with pytest.raises(ValueError, match="Resize"):
        convert_fp16(path, tmp_path / "resize_fp16.onnx")


def test_calibration_frames_come_through_the_serving_preprocessing(source: Path, dataset_dir: Path) -> None:
    manifest = Manifest.load(source.with_suffix(".json"))
    inputs = calibration_inputs(dataset_dir, manifest, count=3)
    assert len(inputs) == 3
    assert all(x.shape == (4, 304, 304) and x.dtype == np.float32 for x in inputs)
    assert all(0.0 <= x.min() and x.max() <= 1.0 for x in inputs)


def test_cli_records_the_accuracy_cost_in_the_variant_manifest(source: Path, dataset_dir: Path,
                                                               capsys: pytest.CaptureFixture) -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    run(parser.parse_args(["--onnx", str(source), "--data", str(dataset_dir), "--eval-data", str(dataset_dir),
                           "--variants", "int8", "--calibration-frames", "2"]))
    saved = Manifest.load(source.with_name("small_rgbd_int8.json"))
    e = saved.evaluation
    assert e["images"] == 4
    assert e["top1_cost_points"] == pytest.approx(100 * (e["source_top1_accuracy"] - e["top1_accuracy"]))
    assert "cost" in capsys.readouterr().out


def test_int8_weights_fit_the_range_no_x86_kernel_saturates(source: Path) -> None:
    """|w| <= 64: VPMADDUBSW's pairwise u8 x s8 sums (AVX2 / AVX-512 without VNNI) stay within 16 bits."""
    out, manifest = make_variant(source, "int8", frames(2))
    weights = [numpy_helper.to_array(t) for t in onnx.load(out).graph.initializer
               if t.data_type == TensorProto.INT8 and len(t.dims) == 4]
    assert weights and max(int(np.abs(w.astype(np.int32)).max()) for w in weights) <= 64
    assert manifest.training["int8"]["reduce_range"] is True


def test_variant_carries_a_reference_check_that_passes_on_this_cpu(source: Path) -> None:
    out, manifest = make_variant(source, "int8", frames(3))
    check = manifest.check
    assert (source.parent / check["file"]).is_file() and check["frames"] == 2
    assert check["deviation_at_export"] <= check["tolerance"]
    registry = Registry.load(source.parent, Settings(model_dir=source.parent, intra_op_threads=1, warmup_runs=0))
    assert registry.ready and "small_rgbd_int8" in registry.models and not registry.refused


def test_a_variant_that_misses_its_reference_is_not_served_and_the_others_are(
        source: Path, caplog: pytest.LogCaptureFixture) -> None:
    out, manifest = make_variant(source, "int8", frames(2))
    check_file = source.parent / manifest.check["file"]
    with np.load(check_file) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["output_q"] = arrays["output_q"] + np.float16(0.5)  # as if this CPU's kernels computed other maps
    np.savez_compressed(check_file, **arrays)
    saved = json.loads(out.with_suffix(".json").read_text())
    saved["check"]["sha256"] = sha256_file(check_file)
    out.with_suffix(".json").write_text(json.dumps(saved))
    settings = Settings(model_dir=source.parent, intra_op_threads=1, warmup_runs=0)
    with caplog.at_level("ERROR", logger="service.registry"), TestClient(create_app(settings)) as client:
        listed = client.get("/v1/models").json()
        assert client.get("/readyz").status_code == 200  # the float models serve
    assert [m["name"] for m in listed["models"]] == ["small_rgbd"]
    assert listed["refused"][0]["name"] == "small_rgbd_int8" and "deviate" in listed["refused"][0]["reason"]
    lines = [r.getMessage() for r in caplog.records if "small_rgbd_int8" in r.getMessage()]
    assert len(lines) == 1 and "not served" in lines[0]


def test_a_variant_whose_check_file_is_missing_is_a_problem_not_a_silent_skip(source: Path) -> None:
    out, manifest = make_variant(source, "int8", frames(2))
    (source.parent / manifest.check["file"]).unlink()
    registry = Registry.load(source.parent, Settings(model_dir=source.parent, intra_op_threads=1, warmup_runs=0))
    assert not registry.ready and any("reference check file missing" in p for p in registry.problems)
