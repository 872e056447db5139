"""Exact rewrites of an exported graph that ONNX Runtime runs faster: the numbers it computes do not change.

- `fuse_output_heads`: the networks end in four one-channel convolutions (q, cos 2phi, sin 2phi, width) that read
  the same features. Run separately, each one reads the whole 304 x 304 feature map again and ORT converts it to
  its blocked layout again; one convolution with four output channels and a Split reads it once. On int8 graphs
  the heads are float, so the feature map is also dequantised once instead of four times.
- `upconvs_as_depth_to_space`: a 2x2 stride-2 ConvTranspose (U-Net up-sampling) writes, for each input pixel, one
  2x2 block of outputs: that is a 1x1 convolution to 4x the channels followed by DepthToSpace (CRD order). ORT's
  int8 quantisation runs a Conv in int8 but keeps a ConvTranspose in float (dequantise, up-convolve, quantise
  again), so the rewrite lets the up-sampling run in int8. For float32 the ConvTranspose kernel is as fast, so it
  is applied before quantising only.
- `channels_last_depth_to_space`: ORT runs an int8 graph channels-last, but DepthToSpace only channels-first, so it
  puts a transpose on each side of every one and shuffles single bytes in between (about 5 of 38 ms of a U-Net
  frame on one core). With the producing convolution's output channels put in (dy, dx, c) order, the same shuffle
  is spelt as to-NHWC, reshape, a transpose that moves whole rows of channels, reshape, back to NCHW: ORT's layout
  pass cancels the outer transposes against its own, the concatenation with the skip runs channels-last too, and
  the middle transpose is block copies (about 1 ms). Applied to quantised graphs, where the DepthToSpace is.
- `any_input_size`: the exported graph fixes the input's height and width; nothing in a U-Net needs them, so the
  axes become symbolic and the shuffles' reshapes read their sizes from their inputs: the service runs one
  network on a whole frame at the trained scale.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import helper, numpy_helper

from service.manifest import Manifest, sha256_file

CONV_SHAPE_ATTRIBUTES = ("kernel_shape", "pads", "strides", "dilations", "group", "auto_pad")
PARITY_TOLERANCE = 1e-5  # float rounding of a different accumulation order, nothing more


def _attributes(node: onnx.NodeProto) -> dict:
    return {a.name: helper.get_attribute_value(a) for a in node.attribute}


def _replace_nodes(graph: onnx.GraphProto, replaced: dict[int, list[onnx.NodeProto]]) -> None:
    """Put each node index's replacement (possibly several nodes) in its place, keeping the topological order."""
    nodes = [new for i, node in enumerate(graph.node) for new in replaced.get(i, [node])]
    del graph.node[:]
    graph.node.extend(nodes)


def _drop_unused_initializers(graph: onnx.GraphProto) -> None:
    used = {name for node in graph.node for name in node.input}
    kept = [t for t in graph.initializer if t.name in used]
    del graph.initializer[:]
    graph.initializer.extend(kept)


def fuse_output_heads(model: onnx.ModelProto) -> int:
    """Convolutions that each write one graph output and share their input and shape attributes become one
    convolution + Split, with the outputs keeping their names. Returns the number of convolutions fused."""
    graph = model.graph
    outputs = {o.name for o in graph.output}
    weights = {t.name: t for t in graph.initializer}
    groups: dict[tuple, list[int]] = {}
    for i, node in enumerate(graph.node):
        if (node.op_type == "Conv" and len(node.output) == 1 and node.output[0] in outputs
                and all(name in weights for name in node.input[1:])):
            shape = tuple(sorted((k, str(v)) for k, v in _attributes(node).items() if k in CONV_SHAPE_ATTRIBUTES))
            groups.setdefault((node.input[0], shape), []).append(i)
    replaced: dict[int, list[onnx.NodeProto]] = {}
    fused = 0
    for (features, _), members in groups.items():
        if len(members) < 2:
            continue
        heads = [graph.node[i] for i in members]
        kernels = [numpy_helper.to_array(weights[h.input[1]]) for h in heads]
        biases = [numpy_helper.to_array(weights[h.input[2]]) if len(h.input) > 2
                  else np.zeros(k.shape[0], k.dtype) for h, k in zip(heads, kernels, strict=True)]
        name = f"{heads[0].name}_fused_heads"
        graph.initializer.extend([
            numpy_helper.from_array(np.concatenate(kernels), f"{name}.weight"),
            numpy_helper.from_array(np.concatenate(biases), f"{name}.bias"),
            numpy_helper.from_array(np.array([k.shape[0] for k in kernels], np.int64), f"{name}.split"),
        ])
        conv = helper.make_node("Conv", [features, f"{name}.weight", f"{name}.bias"], [f"{name}_out"], name=name)
        conv.attribute.extend(a for a in heads[0].attribute if a.name in CONV_SHAPE_ATTRIBUTES)
        split = helper.make_node("Split", [f"{name}_out", f"{name}.split"], [h.output[0] for h in heads],
                                 name=f"{name}_split", axis=1)
        replaced.update({i: [] for i in members[1:]})
        replaced[members[0]] = [conv, split]  # where the first head stood: its input exists by then
        fused += len(heads)
    if fused:
        _replace_nodes(graph, replaced)
        _drop_unused_initializers(graph)
    return fused


def upconvs_as_depth_to_space(model: onnx.ModelProto) -> int:
    """Every 2x2 stride-2 unpadded ConvTranspose -> 1x1 Conv + DepthToSpace; returns how many were rewritten."""
    graph = model.graph
    weights = {t.name: t for t in graph.initializer}
    replaced: dict[int, list[onnx.NodeProto]] = {}
    for i, node in enumerate(graph.node):
        if node.op_type != "ConvTranspose" or not all(name in weights for name in node.input[1:]):
            continue
        attrs = _attributes(node)
        kernel = numpy_helper.to_array(weights[node.input[1]])  # [in, out, kh, kw]
        if (kernel.shape[2:] != (2, 2) or list(attrs.get("strides", [])) != [2, 2] or any(attrs.get("pads", [0]))
                or attrs.get("group", 1) != 1 or any(attrs.get("output_padding", [0]))
                or any(d != 1 for d in attrs.get("dilations", [1])) or attrs.get("auto_pad", b"NOTSET") != b"NOTSET"
                or "output_shape" in attrs):
            continue
        out_channels = kernel.shape[1]
        bias = (numpy_helper.to_array(weights[node.input[2]]) if len(node.input) > 2
                else np.zeros(out_channels, kernel.dtype))
        # Output channel c*4 + dy*2 + dx of the 1x1 convolution is pixel (dy, dx) of channel c's 2x2 block: the
        # order DepthToSpace's CRD mode reads.
        pointwise = kernel.transpose(1, 2, 3, 0).reshape(out_channels * 4, kernel.shape[0], 1, 1)
        name = f"{node.name}_as_depth_to_space"
        graph.initializer.extend([numpy_helper.from_array(np.ascontiguousarray(pointwise), f"{name}.weight"),
                                  numpy_helper.from_array(np.repeat(bias, 4), f"{name}.bias")])
        replaced[i] = [
            helper.make_node("Conv", [node.input[0], f"{name}.weight", f"{name}.bias"], [f"{name}_blocks"],
                             name=f"{name}_conv", kernel_shape=[1, 1]),
            helper.make_node("DepthToSpace", [f"{name}_blocks"], list(node.output), name=name, blocksize=2,
                             mode="CRD"),
        ]
    if replaced:
        _replace_nodes(graph, replaced)
        _drop_unused_initializers(graph)
        del graph.value_info[:]  # shapes of the replaced tensors are inferred again by whoever needs them
    return len(replaced)


def _readers(graph: onnx.GraphProto) -> dict[str, list[onnx.NodeProto | None]]:
    """Tensor name -> the nodes that read it, and None for a graph output (read by the caller)."""
    found: dict[str, list[onnx.NodeProto | None]] = {}
    for node in graph.node:
        for name in node.input:
            found.setdefault(name, []).append(node)
    for output in graph.output:
        found.setdefault(output.name, []).append(None)
    return found


def _static_dims(model: onnx.ModelProto) -> dict[str, list[int]]:
    """Tensor name -> its inferred dimensions (0 where one is not a fixed number)."""
    inferred = onnx.shape_inference.infer_shapes(model)
    infos = [*inferred.graph.value_info, *inferred.graph.input, *inferred.graph.output]
    return {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim] for v in infos}


def _shuffle_source(node: onnx.NodeProto, producer: dict, consumers: dict
                    ) -> tuple[onnx.NodeProto, onnx.NodeProto | None] | None:
    """The Conv that alone feeds a DepthToSpace (directly or through one quantise/dequantise pair), and the
    dequantise the DepthToSpace reads where there is one; None when there is no such Conv or its output is read
    elsewhere too."""
    between: list[onnx.NodeProto] = []
    tensor = node.input[0]
    while True:
        source = producer.get(tensor)
        if source is None or len(consumers.get(tensor, [])) != 1:
            return None
        if source.op_type == "Conv":  # grouped, its output channels could not be reordered freely
            if _attributes(source).get("group", 1) != 1:
                return None
            return source, between[0] if between and between[0].op_type == "DequantizeLinear" else None
        if source.op_type not in ("QuantizeLinear", "DequantizeLinear") or len(between) == 2:
            return None
        between.append(source)
        tensor = source.input[0]


def _permute_output_channels(conv: onnx.NodeProto, order: np.ndarray, producer: dict, consumers: dict,
                             weights: dict) -> bool:
    """Reorder a Conv's output channels: its weight and bias, or the int8 initialisers (values, per-channel scales
    and zero points) they are dequantised from. False, changing nothing, when one is not a constant or is shared
    with another node."""
    arrays, readers = [], {id(conv)}
    for name in conv.input[1:]:
        dequantise = producer.get(name)
        names = [n for n in dequantise.input if n] if dequantise is not None else [name]
        if dequantise is not None:
            if dequantise.op_type != "DequantizeLinear":
                return False
            readers.add(id(dequantise))
        if not all(n in weights for n in names):
            return False
        arrays += [n for n in names if numpy_helper.to_array(weights[n]).shape[:1] == order.shape]
    if any(id(reader) not in readers for name in arrays for reader in consumers.get(name, [])):
        return False
    for name in dict.fromkeys(arrays):
        values = numpy_helper.to_array(weights[name])
        weights[name].CopyFrom(numpy_helper.from_array(np.ascontiguousarray(values[order]), name))
    return True


def channels_last_depth_to_space(model: onnx.ModelProto) -> int:
    """Every DepthToSpace (CRD) fed by a convolution of constant weights -> that convolution with its channels in
    (dy, dx, c) order + the channels-last spelling of the shuffle; exact. Between a dequantise and a quantise each
    step is quantised again with the dequantise's own scale, which is exact, so ORT runs every step on the bytes.
    Returns how many were rewritten."""
    graph = model.graph
    weights = {t.name: t for t in graph.initializer}
    producer = {name: node for node in graph.node for name in node.output}
    consumers = _readers(graph)
    dims = _static_dims(model)
    replaced: dict[int, list[onnx.NodeProto]] = {}
    for i, node in enumerate(graph.node):
        if node.op_type != "DepthToSpace":
            continue
        attrs, shape = _attributes(node), dims.get(node.input[0], [])
        found = _shuffle_source(node, producer, consumers)
        if attrs.get("mode") != b"CRD" or len(shape) != 4 or not all(shape[1:]) or found is None:
            continue
        block, (_, depth, height, width) = attrs["blocksize"], shape
        channels = depth // (block * block)
        order = np.array([c * block * block + d for d in range(block * block) for c in range(channels)])
        if not _permute_output_channels(found[0], order, producer, consumers, weights):
            continue
        scale = list(found[1].input[1:]) if found[1] is not None else None  # the bytes' scale and zero point
        name = f"{node.name}_channels_last"
        graph.initializer.extend(numpy_helper.from_array(np.array(d, np.int64), f"{name}.shape{k}") for k, d in
                                 enumerate(([0, height, width, block, block * channels],
                                            [0, block * height, block * width, channels])))
        steps = [("Transpose", [], {"perm": [0, 2, 3, 1]}), ("Reshape", [f"{name}.shape0"], {}),
                 ("Transpose", [], {"perm": [0, 1, 3, 2, 4]}),  # rows of (dx, c) move whole: block copies
                 ("Reshape", [f"{name}.shape1"], {}), ("Transpose", [], {"perm": [0, 3, 1, 2]})]
        nodes, x = [], node.input[0]
        for k, (op, extra, op_attrs) in enumerate(steps):
            y = node.output[0] if k == len(steps) - 1 else f"{name}_{k}"
            nodes.append(helper.make_node(op, [x, *extra], [y], name=f"{name}_{op.lower()}{k}", **op_attrs))
            x = y
            if scale is not None and k < len(steps) - 1:
                nodes += [helper.make_node("QuantizeLinear", [y, *scale], [f"{y}_q"], name=f"{y}_quantise"),
                          helper.make_node("DequantizeLinear", [f"{y}_q", *scale], [f"{y}_dq"], name=f"{y}_dequantise")]
                x = f"{y}_dq"
        replaced[i] = nodes
    if replaced:
        _replace_nodes(graph, replaced)
        del graph.value_info[:]
    return len(replaced)


SIZE_STEP = 16  # four 2x poolings: a U-Net input's height and width must be multiples of this


def any_input_size(model: onnx.ModelProto) -> int:
    """Let a fully convolutional graph take inputs of any height and width (multiples of SIZE_STEP), so the
    service can show it a whole frame at the trained scale; exact at the exported size.

    The input's and outputs' spatial axes become symbolic. Convolutions, poolings and concatenations need nothing
    more; the reshapes of `channels_last_depth_to_space` carry the exported size as constants, so the first
    becomes [0, 0, 0, block, -1] (copy N, H, W) and the second's target is computed from its input's shape
    (N, H * block, W * block, C). Returns how many axes and reshapes changed (0: nothing to do)."""
    graph = model.graph
    changed = 0
    for value in [*graph.input, *graph.output]:
        dims = value.type.tensor_type.shape.dim
        if len(dims) == 4:
            for axis, name in ((2, "height"), (3, "width")):
                if dims[axis].dim_value:
                    dims[axis].dim_param = name
                    changed += 1
    weights = {t.name: t for t in graph.initializer}
    replaced: dict[int, list[onnx.NodeProto]] = {}
    for i, node in enumerate(graph.node):
        target = weights.get(node.input[1]) if node.op_type == "Reshape" and len(node.input) > 1 else None
        if target is None or not node.name.endswith("_channels_last_reshape1") and \
                not node.name.endswith("_channels_last_reshape3"):
            continue
        shape = numpy_helper.to_array(target)
        if node.name.endswith("reshape1") and len(shape) == 5 and shape[1] > 0:
            fixed = numpy_helper.from_array(np.array([0, 0, 0, shape[3], -1], np.int64), f"{target.name}_any")
            graph.initializer.append(fixed)
            replaced[i] = [helper.make_node("Reshape", [node.input[0], fixed.name], list(node.output), name=node.name)]
        elif node.name.endswith("reshape3") and len(shape) == 4 and shape[1] > 0:
            name, block = node.name, int(shape[1]) // _exported_rows(shape, node, graph)
            consts = {f"{name}.zero": [0], f"{name}.block": [block], f"{name}.channels": [int(shape[3])]}
            graph.initializer.extend(numpy_helper.from_array(np.array(v, np.int64), k) for k, v in consts.items())
            replaced[i] = [
                helper.make_node("Shape", [node.input[0]], [f"{name}.rows"], name=f"{name}_rows", start=1, end=2),
                helper.make_node("Shape", [node.input[0]], [f"{name}.cols"], name=f"{name}_cols", start=3, end=4),
                helper.make_node("Mul", [f"{name}.rows", f"{name}.block"], [f"{name}.rows2"], name=f"{name}_rows2"),
                helper.make_node("Mul", [f"{name}.cols", f"{name}.block"], [f"{name}.cols2"], name=f"{name}_cols2"),
                helper.make_node("Concat", [f"{name}.zero", f"{name}.rows2", f"{name}.cols2", f"{name}.channels"],
                                 [f"{name}.target"], name=f"{name}_target", axis=0),
                helper.make_node("Reshape", [node.input[0], f"{name}.target"], list(node.output), name=name),
            ]
    if replaced:
        _replace_nodes(graph, replaced)
        _drop_unused_initializers(graph)
    if changed or replaced:
        del graph.value_info[:]
    return changed + len(replaced)


def fix_input_size(model: onnx.ModelProto, rows: int, cols: int) -> None:
    """Give symbolic spatial input axes a size again, for rewrites that read sizes from shape inference
    (`channels_last_depth_to_space`); `any_input_size` frees them afterwards."""
    for value in model.graph.input:
        dims = value.type.tensor_type.shape.dim
        if len(dims) == 4:
            dims[2].dim_value, dims[3].dim_value = rows, cols
    del model.graph.value_info[:]


def _exported_rows(shape: np.ndarray, node: onnx.NodeProto, graph: onnx.GraphProto) -> int:
    """The rows before the shuffle of a `channels_last_depth_to_space` spelling: its first reshape's constant."""
    first = node.name.replace("reshape3", "reshape1")
    weights = {t.name: t for t in graph.initializer}
    for other in graph.node:
        if other.name == first:
            return int(numpy_helper.to_array(weights[other.input[1]])[1])
    raise ValueError(f"{node.name}: no matching first reshape")


def outputs_agree(before: onnx.ModelProto, after: onnx.ModelProto, seed: int = 0) -> float:
    """Largest output difference between two graphs of the same interface on one random frame (0 when equal)."""
    import onnxruntime as ort

    sessions = [ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
                for m in (before, after)]
    source = sessions[0].get_inputs()[0]
    shape = [d if isinstance(d, int) else 1 for d in source.shape]  # the exported size: `before` fixes it
    feed = {source.name: np.random.default_rng(seed).random(shape, dtype=np.float32)}
    results = [s.run(None, feed) for s in sessions]
    return max(float(np.max(np.abs(a - b))) for a, b in zip(*results, strict=True))


def optimise_file(onnx_path: str | Path) -> dict[str, Any]:
    """Apply the exact rewrites that fit a shipped NAME.onnx in place (fused heads; channels-last shuffles of an
    int8 graph) and give NAME.json the new checksum, after checking that the outputs did not change
    (`PARITY_TOLERANCE`). A graph that has nothing to rewrite is left untouched."""
    onnx_path = Path(onnx_path)
    manifest_path = onnx_path.with_suffix(".json")
    manifest = Manifest.load(manifest_path)
    manifest.verify(manifest_path)
    before = onnx.load(str(onnx_path))
    after = onnx.ModelProto()
    after.CopyFrom(before)
    done = {"fused_heads": fuse_output_heads(after), "channels_last_shuffles": channels_last_depth_to_space(after)}
    done["any_input_size"] = any_input_size(after)
    if not any(done.values()):
        return {"model": manifest.name, **done}
    onnx.checker.check_model(after)
    diff = outputs_agree(before, after)
    if diff > PARITY_TOLERANCE:
        raise RuntimeError(f"{onnx_path}: the rewrite changed the outputs by {diff:.2e}; nothing written")
    onnx.save(after, str(onnx_path))
    sha = sha256_file(onnx_path)
    version = manifest.version.replace(manifest.sha256[:12], sha[:12])
    replace(manifest, sha256=sha, version=version).save(manifest_path)
    return {"model": manifest.name, **done, "max_abs_diff": diff, "sha256": sha}
