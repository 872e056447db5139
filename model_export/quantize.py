"""Faster variants of an exported model: int8 (static, calibrated) and fp16, each with its own manifest.

`NAME.onnx` -> `NAME_int8.onnx` / `NAME_fp16.onnx` beside it, each with a `NAME_VARIANT.json` manifest that copies
the source's mode and pre/postprocessing (the variant must be fed exactly like its source), records the variant and
how it was made under `training`, and carries the sha256 of the new file. int8 is ONNX Runtime's static
quantisation in QDQ format, per-channel weights, calibrated on real frames prepared by `service.preprocess` (the
serving code path), so the activation ranges are the ones the service will see. The output heads stay float: they
are a negligible share of the compute, and quantising the Q, angle and width maps would coarsen the very numbers
the grasp is decoded from. fp16 stores every weight and activation as float16 while keeping the float32 input and
outputs of the source, so clients and the service see the same interface.

A variant is only as good as its accuracy: give `--eval-data` to measure source and variant with the offline
evaluation (`model_export.evaluate`) and record both figures and their difference in the variant's manifest.
"""
from __future__ import annotations

import argparse
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from model_export.graph import any_input_size, channels_last_depth_to_space, fix_input_size, upconvs_as_depth_to_space
from service.manifest import Manifest, sha256_file
from service.selfcheck import deviation, save_reference

VARIANTS = ("int8", "fp16")
CHECK_FRAMES = 2  # reference frames of the load-time check (service.selfcheck)
CHECK_SLACK, CHECK_MARGIN = 1.25, 0.02  # tolerance = slack x the deviation where the variant is made + margin
# Operators whose every float input may be float16 (ONNX defines them for float16; none reads a float
# input as a shape or scale). A graph with any other operator is refused rather than converted wrongly.
FP16_SAFE_OPS = frozenset({
    "Add", "AveragePool", "BatchNormalization", "Concat", "Conv", "ConvTranspose", "Dropout", "GlobalAveragePool",
    "Identity", "LeakyRelu", "MaxPool", "Mul", "Relu", "Sigmoid", "Split", "Sub", "Tanh",
})


class FrameReader:
    """Feeds calibration inputs to ONNX Runtime one [1, C, S, S] frame at a time (its CalibrationDataReader API)."""

    def __init__(self, input_name: str, inputs: Iterable[np.ndarray]) -> None:
        self.input_name = input_name
        self._inputs: Iterator[np.ndarray] = iter(inputs)

    def get_next(self) -> dict[str, np.ndarray] | None:
        x = next(self._inputs, None)
        if x is None:
            return None
        return {self.input_name: np.ascontiguousarray(x[None] if x.ndim == 3 else x, dtype=np.float32)}


def output_producers(model: onnx.ModelProto) -> list[str]:
    """Names of the nodes that make the graph outputs, kept in float by int8: the linear heads, and the Split
    between them and the outputs where they were fused into one convolution (`model_export.graph`)."""
    producer = {name: node for node in model.graph.node for name in node.output}
    found: dict[str, None] = {}
    wanted = [o.name for o in model.graph.output]
    while wanted:
        node = producer.get(wanted.pop())
        if node is None or node.name in found:
            continue
        found[node.name] = None
        if node.op_type == "Split":
            wanted.append(node.input[0])
    return list(found)


def quantize_int8(source: str | Path, out: str | Path, inputs: Iterable[np.ndarray], input_name: str = "input",
                  per_channel: bool = True) -> dict[str, Any]:
    """Static int8 quantisation (QDQ); returns how it was made, for the manifest.

    Activations are unsigned and weights signed (U8S8): the combination ONNX Runtime's x86 kernels run fastest.
    Weights use the reduced 7-bit range: on AVX2 / AVX-512 CPUs without VNNI, ORT multiplies with VPMADDUBSW,
    whose pairwise u8 x s8 sums saturate at 16 bits unless |weight| <= 64 (2 x 255 x 64 < 32767), so full-range
    weights give CPU-dependent results while 7-bit ones compute the same integers on every x86 CPU. (U8U8 and S8S8
    QDQ are also exact everywhere but ran slower than float32 here.) The graph is first run through ORT's
    quantisation pre-processing (shape inference and fusions), as ORT's documentation asks, so the quantised graph
    has the fused convolutions the runtime executes. Before that the 2x2 up-convolutions are rewritten as 1x1
    convolutions + DepthToSpace (`model_export.graph`, exact), which int8 runs in int8 instead of in float, and
    after it each DepthToSpace is spelt channels-last, as ORT runs the int8 graph (exact too).
    """
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    inputs = list(inputs)
    if not inputs:
        raise ValueError("int8 calibration needs at least one input frame")
    with tempfile.TemporaryDirectory() as scratch:
        rewritten, prepared = Path(scratch) / "rewritten.onnx", Path(scratch) / "prepared.onnx"
        graph = onnx.load(str(source))
        fix_input_size(graph, *inputs[0].shape[-2:])  # quantising and its rewrites read sizes; freed at the end
        upconvs = upconvs_as_depth_to_space(graph)
        onnx.save(graph, str(rewritten))
        quant_pre_process(str(rewritten), str(prepared))
        keep_float = output_producers(onnx.load(prepared))
        quantize_static(
            str(prepared), str(out), FrameReader(input_name, inputs), quant_format=QuantFormat.QDQ,
            per_channel=per_channel, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
            nodes_to_exclude=keep_float, calibrate_method=CalibrationMethod.MinMax, reduce_range=True,
        )
    quantised = onnx.load(str(out))
    shuffles = channels_last_depth_to_space(quantised)
    any_input_size(quantised)
    onnx.save(quantised, str(out))
    return {"method": "onnxruntime.quantization.quantize_static", "format": "QDQ", "per_channel": per_channel,
            "activations": "uint8", "weights": "int8", "reduce_range": True, "calibration": "MinMax",
            "calibration_frames": len(inputs), "float_nodes": keep_float,
            "upconvs_as_depth_to_space": upconvs, "channels_last_shuffles": shuffles}


def _to_fp16(tensor: TensorProto) -> TensorProto:
    return numpy_helper.from_array(numpy_helper.to_array(tensor).astype(np.float16), tensor.name)


def convert_fp16(source: str | Path, out: str | Path) -> dict[str, Any]:
    """float32 -> float16 weights and activations, float32 input and outputs kept by two Casts at the edges."""
    model = onnx.load(str(source))
    graph = model.graph
    unsupported = sorted({n.op_type for n in graph.node if n.domain in ("", "ai.onnx")} - FP16_SAFE_OPS
                         | {f"{n.domain}.{n.op_type}" for n in graph.node if n.domain not in ("", "ai.onnx")})
    if unsupported:
        raise ValueError(f"fp16 conversion does not handle operators {unsupported}")
    for i, tensor in enumerate(graph.initializer):
        if tensor.data_type == TensorProto.FLOAT:
            graph.initializer[i].CopyFrom(_to_fp16(tensor))
    renamed = {i.name: f"{i.name}_fp16" for i in graph.input if i.type.tensor_type.elem_type == TensorProto.FLOAT}
    produced = {o.name: f"{o.name}_fp16" for o in graph.output if o.type.tensor_type.elem_type == TensorProto.FLOAT}
    for node in graph.node:
        node.input[:] = [renamed.get(name, name) for name in node.input]
        node.output[:] = [produced.get(name, name) for name in node.output]
    edges_in = [helper.make_node("Cast", [name], [half], to=TensorProto.FLOAT16, name=f"{name}_to_fp16")
                for name, half in renamed.items()]
    edges_out = [helper.make_node("Cast", [half], [name], to=TensorProto.FLOAT, name=f"{name}_to_fp32")
                 for name, half in produced.items()]
    nodes = edges_in + list(graph.node) + edges_out
    del graph.node[:]
    graph.node.extend(nodes)
    del graph.value_info[:]
    model = onnx.shape_inference.infer_shapes(model)
    onnx.checker.check_model(model)
    onnx.save(model, str(out))
    return {"method": "float16 weights and activations, float32 input and outputs",
            "edge_casts": len(edges_in) + len(edges_out)}


def max_abs_diff(source: str | Path, variant: str | Path, inputs: list[np.ndarray], input_name: str,
                 output_names: list[str]) -> float:
    """Largest output difference between source and variant on the same frames (a sanity figure, not accuracy)."""
    from model_export.evaluate import onnx_predictor

    reference, candidate = onnx_predictor(source), onnx_predictor(variant)
    worst = 0.0
    for x in inputs:
        batch = x[None] if x.ndim == 3 else x
        for a, b in zip(reference(batch), candidate(batch), strict=True):
            worst = max(worst, float(np.max(np.abs(a - b))))
    return worst


def reference_check(source: str | Path, variant: str | Path, frames: list[np.ndarray], input_name: str,
                    output_names: list[str]) -> dict[str, Any]:
    """Write VARIANT.check.npz (frames and the source's outputs) for the service's load-time check.

    The tolerance leaves room for the float rounding that differs between CPUs, not for a kernel that saturates.
    """
    from model_export.evaluate import onnx_predictor

    inputs = np.stack([x if x.ndim == 3 else x[0] for x in frames]).astype(np.float16).astype(np.float32)
    reference, candidate = onnx_predictor(source), onnx_predictor(variant)
    outputs = [np.concatenate(maps) for maps in zip(*(reference(inputs[i : i + 1]) for i in range(len(inputs))),
                                                    strict=True)]
    path = Path(variant).with_suffix(".check.npz")
    sha = save_reference(path, inputs, outputs, output_names)
    found = deviation(candidate, inputs, outputs)
    return {"file": path.name, "sha256": sha, "frames": len(inputs), "deviation_at_export": round(found, 4),
            "tolerance": round(CHECK_SLACK * found + CHECK_MARGIN, 4),
            "metric": "max |output - reference| / reference spread, any output map"}


def variant_manifest(source: Manifest, onnx_out: Path, variant: str, how: dict[str, Any],
                     evaluation: dict[str, Any], check: dict[str, Any]) -> Manifest:
    """The source's manifest with the new file, name and checksum; the source's accuracy is not the variant's."""
    sha = sha256_file(onnx_out)
    return replace(
        source, name=f"{source.name}_{variant}", onnx_file=onnx_out.name, sha256=sha,
        version=f"{source.version}-{variant}",
        training={**source.training, "variant": variant, "source_model": source.name,
                  "source_sha256": source.sha256, variant: how},
        evaluation={"variant": variant, "source_evaluation": source.evaluation, **evaluation}, check=check,
    )


def calibration_inputs(data: str | Path, manifest: Manifest, count: int, seed: int = 0, layout: str = "auto",
                       split: str | Path | None = None) -> list[np.ndarray]:
    """Model inputs of `count` dataset frames (training part when a split is given), prepared as the service does."""
    from model_export.datasets import load_dataset
    from model_export.datasets.splits import Split
    from model_export.example import make_example

    samples = load_dataset(data, layout)
    if split is not None:
        samples = Split.load(split).select(samples, "train")
    order = np.random.default_rng(seed).permutation(len(samples))[:count]
    return [make_example(samples[i], manifest.mode, manifest.preprocess).input for i in sorted(order)]


def offline_accuracy(onnx_path: Path, manifest: Manifest, data: str | Path, layout: str, split: str | Path | None,
                     subset: str) -> dict[str, Any]:
    """Top-1 / top-5 of the rectangle metric on the evaluation images, through the service's own decoding."""
    from model_export.datasets import load_dataset
    from model_export.datasets.splits import Split
    from model_export.evaluate import evaluate, onnx_predictor

    samples = load_dataset(data, layout)
    if split is not None:
        samples = Split.load(split).select(samples, subset)
    report = evaluate(onnx_predictor(onnx_path), samples, manifest.mode, manifest.preprocess, manifest.postprocess,
                      progress=False)
    return {"images": report["images"], "top1_accuracy": report["top1_accuracy"],
            "top5_accuracy": report["top5_accuracy"], "metric": report["metric"],
            "subset": subset if split is not None else "all"}


def make_variant(source_onnx: str | Path, variant: str, calibration: list[np.ndarray],
                 accuracy: dict[str, Any] | None = None, eval_args: dict[str, Any] | None = None,
                 out_dir: str | Path | None = None) -> tuple[Path, Manifest]:
    """Write NAME_VARIANT.onnx + .json; `calibration` frames calibrate int8 and measure the output difference.

    With `eval_args` (data, layout, split, subset) the variant's offline accuracy is measured and compared with
    the source's (`accuracy`, measured once by the caller for all variants).
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; expected one of {VARIANTS}")
    source_onnx = Path(source_onnx)
    source = Manifest.load(source_onnx.with_suffix(".json"))
    source.verify(source_onnx.with_suffix(".json"))
    out = Path(out_dir or source_onnx.parent) / f"{source_onnx.stem}_{variant}.onnx"
    out.parent.mkdir(parents=True, exist_ok=True)
    if variant == "int8":
        how = quantize_int8(source_onnx, out, calibration, source.input_name)
    else:
        how = convert_fp16(source_onnx, out)
    evaluation: dict[str, Any] = {
        "max_abs_diff_vs_source": max_abs_diff(source_onnx, out, calibration, source.input_name,
                                               source.output_names),
        "diff_frames": len(calibration),
    }
    if eval_args is not None and accuracy is not None:
        mine = offline_accuracy(out, source, **eval_args)
        evaluation.update(mine)
        evaluation["source_top1_accuracy"] = accuracy["top1_accuracy"]
        evaluation["top1_cost_points"] = round(100 * (accuracy["top1_accuracy"] - mine["top1_accuracy"]), 2)
    check = reference_check(source_onnx, out, calibration[:CHECK_FRAMES], source.input_name, source.output_names)
    manifest = variant_manifest(source, out, variant, how, evaluation, check)
    manifest.save(out.with_suffix(".json"))
    return out, manifest


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--onnx", required=True, type=Path,
                        help="source model, e.g. service/models/ugnet_rgbd.onnx (its NAME.json must sit beside it)")
    parser.add_argument("--data", required=True, type=Path,
                        help="dataset folder whose frames calibrate int8 (generator output or Cornell layout)")
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS),
                        help="variants to write (default: int8 fp16)")
    parser.add_argument("--calibration-frames", type=int, default=32, help="frames used to calibrate int8 (32)")
    parser.add_argument("--layout", choices=["auto", "cornell", "jacquard"], default="auto")
    parser.add_argument("--split", type=Path,
                        help="split JSON: calibrate on its train part and evaluate on --subset (recommended)")
    parser.add_argument("--eval-data", type=Path,
                        help="measure source and variant accuracy on this dataset and record the cost in the manifest")
    parser.add_argument("--subset", choices=["train", "val", "test"], default="test",
                        help="evaluation subset of --split (default test)")
    parser.add_argument("--out-dir", type=Path, help="where to write the variants (default: beside the source)")
    parser.add_argument("--seed", type=int, default=0, help="picks the calibration frames")


def run(args: argparse.Namespace) -> None:
    source = Manifest.load(args.onnx.with_suffix(".json"))
    calibration = calibration_inputs(args.data, source, args.calibration_frames, args.seed, args.layout, args.split)
    eval_args = accuracy = None
    if args.eval_data is not None:
        eval_args = {"data": args.eval_data, "layout": args.layout, "split": args.split, "subset": args.subset}
        accuracy = offline_accuracy(args.onnx, source, **eval_args)
        print(f"{source.name}: top-1 {accuracy['top1_accuracy']:.3f} on {accuracy['images']} images")
    for variant in args.variants:
        out, manifest = make_variant(args.onnx, variant, calibration, accuracy, eval_args, args.out_dir)
        e = manifest.evaluation
        line = f"wrote {out} and {out.with_suffix('.json').name}: max |diff| {e['max_abs_diff_vs_source']:.2e}"
        if "top1_accuracy" in e:
            line += f", top-1 {e['top1_accuracy']:.3f} (cost {e['top1_cost_points']:+.2f} points)"
        print(line)
