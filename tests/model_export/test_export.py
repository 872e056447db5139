import json
import subprocess
import sys

import numpy as np
import onnx
import pytest

from model_export.__main__ import main
from model_export.checkpoint import load_checkpoint, model_from_checkpoint
from model_export.datasets import load_dataset
from model_export.example import make_example
from model_export.export import PARITY_TOLERANCE, export, parity
from service.manifest import Manifest, sha256_file
from service.preprocess import PreprocessConfig


@pytest.fixture(scope="module")
def exported(trained_run, tmp_path_factory):
    data, run = trained_run
    out = tmp_path_factory.mktemp("export") / "models" / "ugnet_tiny.onnx"
    export(run / "best.pt", out)
    return data, run, out


def test_onnx_has_the_named_io_and_dynamic_batch_height_and_width(exported):
    _, _, out = exported
    graph = onnx.load(str(out)).graph
    assert [i.name for i in graph.input] == ["input"]
    assert [o.name for o in graph.output] == ["q", "cos2", "sin2", "width"]
    dims = graph.input[0].type.tensor_type.shape.dim
    assert dims[0].dim_param and dims[1].dim_value == 4 and dims[2].dim_param and dims[3].dim_param
    import onnxruntime as ort

    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    maps = session.run(None, {"input": np.zeros((1, 4, 96, 128), np.float32)})
    assert all(m.shape == (1, 1, 96, 128) for m in maps)
    assert onnx.load(str(out)).opset_import[0].version >= 18


@pytest.mark.parametrize("batch", [1, 3])
def test_onnxruntime_matches_torch_on_random_inputs(exported, batch):
    _, run, out = exported
    model = model_from_checkpoint(load_checkpoint(run / "best.pt"))
    x = np.random.default_rng(batch).random((batch, 4, 64, 64), dtype=np.float32)
    assert parity(model, out, x) <= PARITY_TOLERANCE


def test_onnxruntime_matches_torch_on_dataset_inputs(exported):
    data, run, out = exported
    model = model_from_checkpoint(load_checkpoint(run / "best.pt"))
    pre = PreprocessConfig(input_size=64)
    x = np.stack([make_example(s, "rgbd", pre).input for s in load_dataset(data)[:4]])
    assert parity(model, out, x) <= PARITY_TOLERANCE


def test_manifest_beside_the_model_describes_it(exported):
    _, run, out = exported
    manifest = Manifest.load(out.with_suffix(".json"))
    assert manifest.verify(out.with_suffix(".json")) == out
    assert manifest.sha256 == sha256_file(out)
    assert (manifest.mode, manifest.channels, manifest.input_size) == ("rgbd", ["r", "g", "b", "depth"], 64)
    assert manifest.parameters == 2_324_036
    assert manifest.training["images"] == 10 and manifest.training["split"]["test"] == 2
    assert manifest.training["epochs"] == 1
    assert manifest.training["dataset"] == {"generator_version": "1.0.0", "seed": 7, "args": {"images": 10}}
    assert manifest.evaluation["subset"] == "val" and 0 <= manifest.evaluation["top1_accuracy"] <= 1
    assert manifest.evaluation["onnx_parity_max_abs_diff"] <= PARITY_TOLERANCE


def test_export_command_records_an_evaluation_report(exported, tmp_path):
    _, run, _ = exported
    report = tmp_path / "eval.json"
    report.write_text(json.dumps({"subset": "test", "images": 2, "top1_accuracy": 0.5, "per_image": [{}]}))
    out = tmp_path / "m.onnx"
    subprocess.run([sys.executable, "-m", "model_export", "export", "--checkpoint", str(run / "best.pt"),
                    "--out", str(out), "--evaluation", str(report), "--name", "ugnet_x"],
                   check=True, capture_output=True)
    manifest = Manifest.load(tmp_path / "m.json")
    assert manifest.name == "ugnet_x"
    assert manifest.evaluation["top1_accuracy"] == 0.5 and "per_image" not in manifest.evaluation


def test_evaluating_the_onnx_file_matches_evaluating_the_checkpoint(exported, tmp_path):
    data, run, out = exported
    reports = []
    for flag, path in (("--checkpoint", run / "best.pt"), ("--onnx", out)):
        report = tmp_path / f"{flag[2:]}.json"
        main(["evaluate", flag, str(path), "--data", str(data), "--out", str(report)])
        reports.append(json.loads(report.read_text()))
    assert reports[0]["subset"] == "all" and reports[0]["images"] == 10
    torch_grasps, onnx_grasps = ([list(r["grasp"].values()) for r in report["per_image"]] for report in reports)
    assert np.allclose(torch_grasps, onnx_grasps, atol=1e-3)


def test_evaluate_records_its_report_in_the_manifest_in_place_of_a_flat_one(exported, tmp_path):
    data, _, out = exported
    model = tmp_path / "m.onnx"
    model.write_bytes(out.read_bytes())
    manifest = json.loads(out.with_suffix(".json").read_text())
    manifest["evaluation"] = {"images": 400, "top1_accuracy": 0.93, "closed_loop": {"success_rate": 90.0}}
    (tmp_path / "m.json").write_text(json.dumps(manifest))
    main(["evaluate", "--onnx", str(model), "--data", str(data), "--out", str(tmp_path / "r.json"),
          "--record", "object_wise"])
    evaluation = Manifest.load(tmp_path / "m.json").evaluation
    assert set(evaluation) == {"object_wise", "closed_loop"}  # the old flat figures replaced, the loop's kept
    assert evaluation["object_wise"]["images"] == 10 and "per_image" not in evaluation["object_wise"]
    with pytest.raises(SystemExit):
        main(["evaluate", "--checkpoint", str(tmp_path / "none.pt"), "--data", str(data), "--record", "object_wise"])
