"""Shipped ONNX models -> a Triton Inference Server model repository (also what KServe's Triton runtime reads).

Triton scales the bare network (dynamic batching, CPU instance groups); the grasp pipeline around it — decoding,
`service.preprocess`, `service.postprocess`, camera geometry — stays on the client side, exactly as the service runs
it. Each model becomes `ugnet_<mode>/config.pbtxt` + `ugnet_<mode>/1/model.onnx`, with names and shapes read from
the manifest and checked against the ONNX graph itself, so the config cannot disagree with the file it serves.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import onnx

from service.manifest import Manifest, is_manifest

DTYPES = {onnx.TensorProto.FLOAT: "TYPE_FP32", onnx.TensorProto.FLOAT16: "TYPE_FP16"}


def graph_io(path: Path) -> tuple[dict[str, tuple[str, list[int]]], dict[str, tuple[str, list[int]]]]:
    """{name: (triton dtype, dims without the batch axis)} for the graph's inputs and outputs; -1 where an axis
    takes any size (the networks' height and width: the service sends whole frames)."""

    def describe(values) -> dict[str, tuple[str, list[int]]]:
        out = {}
        for v in values:
            t = v.type.tensor_type
            dims = [d.dim_value if d.dim_value > 0 else -1 for d in t.shape.dim[1:]]
            out[v.name] = (DTYPES[t.elem_type], dims)
        return out

    model = onnx.load(str(path), load_external_data=False)
    return describe(model.graph.input), describe(model.graph.output)


def tensor_block(kind: str, io: dict[str, tuple[str, list[int]]]) -> str:
    entries = [
        f'  {{\n    name: "{name}"\n    data_type: {dtype}\n    dims: [ {", ".join(map(str, dims))} ]\n  }}'
        for name, (dtype, dims) in io.items()
    ]
    return f"{kind} [\n" + ",\n".join(entries) + "\n]\n"


def config_pbtxt(name: str, onnx_path: Path, max_batch_size: int, instances: int, threads: int) -> str:
    """Triton's protobuf-text model configuration for one ONNX grasp network on CPU."""
    inputs, outputs = graph_io(onnx_path)
    return (
        f'name: "{name}"\nplatform: "onnxruntime_onnx"\nmax_batch_size: {max_batch_size}\n'
        + tensor_block("input", inputs)
        + tensor_block("output", outputs)
        + "dynamic_batching {\n  max_queue_delay_microseconds: 2000\n}\n"
        + f"instance_group [\n  {{\n    count: {instances}\n    kind: KIND_CPU\n  }}\n]\n"
        + f'parameters {{\n  key: "intra_op_thread_count"\n  value: {{ string_value: "{threads}" }}\n}}\n'
    )


def build_repository(models_dir: Path, out: Path, max_batch_size: int = 8, instances: int = 1,
                     threads: int = 2) -> list[Path]:
    """Write one Triton model per verified manifest in models_dir; returns the config paths."""
    written = []
    for manifest_path in sorted(filter(is_manifest, models_dir.glob("*.json"))):
        manifest = Manifest.load(manifest_path)
        onnx_path = manifest.verify(manifest_path)
        variant = manifest.training.get("variant")  # int8 / fp16 keep their own name beside the fp32 original
        name = f"ugnet_{manifest.mode}" if manifest.arch == "ugnet_v2" and variant is None else manifest.name
        version_dir = out / name / "1"
        version_dir.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(onnx_path, version_dir / "model.onnx")
        config = out / name / "config.pbtxt"
        config.write_text(config_pbtxt(name, onnx_path, max_batch_size, instances, threads))
        written.append(config)
    if not written:
        raise SystemExit(f"no NAME.json manifests in {models_dir}")
    return written


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="repository folder to write, e.g. model_repository/")
    p.add_argument("--models", type=Path, default=Path(__file__).resolve().parents[1] / "service" / "models",
                   help="folder of NAME.onnx + NAME.json pairs (default: the service's shipped models)")
    p.add_argument("--max-batch-size", type=int, default=8, help="largest batch Triton's dynamic batcher forms")
    p.add_argument("--instances", type=int, default=1, help="model instances per server (CPU instance group)")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads per instance")


def run(args: argparse.Namespace) -> None:
    for config in build_repository(args.models, args.out, args.max_batch_size, args.instances, args.threads):
        print(f"wrote {config} and {config.parent / '1' / 'model.onnx'}")
