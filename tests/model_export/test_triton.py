"""The Triton repository serves exactly the shipped graph: names, dtypes and shapes come from the ONNX file."""

import json
import re
from pathlib import Path

import pytest

from model_export.triton import build_repository
from service.manifest import MODES, OUTPUT_NAMES, ManifestError, sha256_file
from tests.tiny_models import build_model


@pytest.fixture
def models(tmp_path) -> Path:
    folder = tmp_path / "models"
    folder.mkdir()
    for mode in ("depth", "rgbd"):
        build_model(folder, f"ugnet_{mode}", mode, size=32)
    return folder


def parse_tensors(config: str, kind: str) -> dict[str, tuple[str, list[int]]]:
    block = re.search(rf"^{kind} \[(.*?)^\]", config, re.S | re.M).group(1)
    found = re.findall(r'name: "(\w+)"\s+data_type: (\w+)\s+dims: \[ ([-\d, ]+) \]', block)
    return {n: (t, [int(d) for d in dims.split(",")]) for n, t, dims in found}


def test_configs_match_the_onnx_graphs(models, tmp_path):
    out = tmp_path / "repo"
    configs = build_repository(models, out, max_batch_size=4, instances=2, threads=3)
    assert sorted(c.parent.name for c in configs) == ["ugnet_depth", "ugnet_rgbd"]
    for config_path in configs:
        text = config_path.read_text()
        mode = config_path.parent.name.removeprefix("ugnet_")
        assert f'name: "ugnet_{mode}"' in text and 'platform: "onnxruntime_onnx"' in text
        assert "max_batch_size: 4" in text and "dynamic_batching" in text
        assert "kind: KIND_CPU" in text and "count: 2" in text and 'string_value: "3"' in text
        assert parse_tensors(text, "input") == {"input": ("TYPE_FP32", [MODES[mode], 32, 32])}
        assert parse_tensors(text, "output") == {n: ("TYPE_FP32", [1, 32, 32]) for n in OUTPUT_NAMES}
        served = config_path.parent / "1" / "model.onnx"
        assert sha256_file(served) == sha256_file(models / f"ugnet_{mode}.onnx")


def test_an_evaluation_report_beside_a_model_is_not_a_model(models, tmp_path):
    (models / "ugnet_rgbd_eval_test.json").write_text(json.dumps({"model": "ugnet_rgbd.onnx", "top1_accuracy": 0.7}))
    configs = build_repository(models, tmp_path / "repo")
    assert sorted(c.parent.name for c in configs) == ["ugnet_depth", "ugnet_rgbd"]


def test_a_model_that_does_not_match_its_manifest_is_refused(models, tmp_path):
    (models / "ugnet_depth.onnx").write_bytes(b"not the exported graph")
    with pytest.raises(ManifestError, match="sha256"):
        build_repository(models, tmp_path / "repo")


def test_a_variant_is_served_beside_its_original_not_over_it(models, tmp_path):
    build_model(models, "ugnet_rgbd_int8", "rgbd", size=32)
    for name, variant in (("ugnet_rgbd", None), ("ugnet_rgbd_int8", "int8")):
        path = models / f"{name}.json"
        manifest = json.loads(path.read_text())
        manifest["arch"] = "ugnet_v2"
        manifest["training"] = {**manifest["training"], **({"variant": variant} if variant else {})}
        path.write_text(json.dumps(manifest))
    out = tmp_path / "repo"
    configs = build_repository(models, out)
    assert sorted(c.parent.name for c in configs) == ["ugnet_depth", "ugnet_rgbd", "ugnet_rgbd_int8"]
    assert sha256_file(out / "ugnet_rgbd" / "1" / "model.onnx") == sha256_file(models / "ugnet_rgbd.onnx")


def test_a_shipped_network_that_takes_any_size_is_declared_with_variable_height_and_width():
    from model_export.triton import graph_io
    from service.settings import DEFAULT_MODEL_DIR

    inputs, outputs = graph_io(DEFAULT_MODEL_DIR / "ugnet_depth_int8.onnx")
    assert inputs["input"] == ("TYPE_FP32", [1, -1, -1])
    assert all(dims == [1, -1, -1] for _, dims in outputs.values())
