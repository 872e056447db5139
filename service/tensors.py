"""Tensors of the Open Inference Protocol in both of its encodings: JSON `data` lists and the binary tensor data
extension.

With the extension the body is a JSON header of `Inference-Header-Content-Length` bytes followed by each binary
tensor's raw little-endian bytes, in the order of the tensors, each as long as its `binary_data_size` parameter.
Raw FP32 costs 4 bytes a value and no parsing, against about 20 for a JSON number, so tritonclient sends binary
by default. Sizes are checked against the shape before any array is made.
"""

from __future__ import annotations

import json
import math

import numpy as np

from service.errors import invalid, malformed
from service.schemas_v2 import V2Tensor

FP32 = np.dtype("<f4")


def split_body(body: bytes, header_length: int | None) -> tuple[bytes, memoryview]:
    """Body -> (JSON header, binary part); without the header field the whole body is JSON."""
    if header_length is None:
        return body, memoryview(b"")
    if not 0 <= header_length <= len(body):
        raise malformed(f"Inference-Header-Content-Length is {header_length}, the body has {len(body)} bytes",
                        "inference-header-content-length")
    return body[:header_length], memoryview(body)[header_length:]


def binary_parts(tensors: list[V2Tensor], binary: memoryview) -> list[memoryview | None]:
    """Each tensor's slice of the binary part (None for a tensor sent as JSON); the slices cover it exactly."""
    parts: list[memoryview | None] = []
    offset = 0
    for i, tensor in enumerate(tensors):
        size = tensor.parameters.binary_data_size if tensor.parameters is not None else None
        if size is None:
            parts.append(None)
            continue
        if tensor.data is not None:
            raise malformed("a tensor has either data or binary_data_size, not both", f"inputs.{i}")
        if offset + size > len(binary):
            raise malformed(f"binary_data_size {size} runs past the {len(binary) - offset} bytes of binary data "
                            "left", f"inputs.{i}.parameters.binary_data_size")
        parts.append(binary[offset : offset + size])
        offset += size
    if offset != len(binary):
        raise malformed(f"{len(binary) - offset} bytes after the tensors' binary data", "body")
    return parts


def fp32_array(tensor: V2Tensor, binary: memoryview | None, field: str) -> np.ndarray:
    """One FP32 tensor of an already checked shape, from its JSON data or its binary bytes; finite values only."""
    count = math.prod(tensor.shape)
    if binary is None:
        if tensor.data is None:
            raise invalid("the tensor has neither data nor binary_data_size", f"{field}.data")
        if len(tensor.data) != count:
            raise invalid(f"shape {tensor.shape} needs {count} values, got {len(tensor.data)}", f"{field}.data",
                          "wrong_shape")
        return np.asarray(tensor.data, np.float32).reshape(tensor.shape)
    if len(binary) != count * FP32.itemsize:
        raise invalid(f"shape {tensor.shape} of FP32 needs {count * FP32.itemsize} bytes, binary_data_size is "
                      f"{len(binary)}", f"{field}.parameters.binary_data_size", "wrong_shape")
    array = np.frombuffer(binary, FP32).astype(np.float32).reshape(tensor.shape)
    if not np.isfinite(array).all():
        raise invalid("values must be finite (no NaN or infinity)", f"{field}.parameters.binary_data_size")
    return array


def encode_response(head: dict, arrays: dict[str, np.ndarray], binary: dict[str, bool]) -> tuple[bytes, int | None]:
    """Response head + output arrays -> (body, JSON header length when any output went binary, else None)."""
    outputs, blobs = [], []
    for name, array in arrays.items():
        tensor = {"name": name, "datatype": "FP32", "shape": list(array.shape)}
        if binary[name]:
            blob = np.ascontiguousarray(array, FP32).tobytes()
            tensor["parameters"] = {"binary_data_size": len(blob)}
            blobs.append(blob)
        else:
            tensor["data"] = array.ravel().tolist()
        outputs.append(tensor)
    header = json.dumps({**head, "outputs": outputs}, allow_nan=False, separators=(",", ":")).encode()
    if not blobs:
        return header, None
    return b"".join([header, *blobs]), len(header)
