"""Open Inference Protocol (KServe v2, REST + JSON tensors) over the bare networks.

For Triton-style tooling that sends its own [N, C, S, S] FP32 tensor and wants the raw q / cos2 / sin2 / width
maps back: no decoding, preprocessing or grasp geometry here. Same models, limits and worker threads as /grasp.
"""

from __future__ import annotations

import math

import numpy as np
from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from service.body import validate_json
from service.errors import ApiError, invalid, unsupported
from service.registry import LoadedModel
from service.schemas import ErrorResponse, V2InferRequest, V2InferResponse, V2Live, V2ModelMetadata, V2Ready

MAX_BATCH = 8
ERRORS = {status: {"model": ErrorResponse} for status in (400, 401, 404, 413, 415, 422, 503)}
router = APIRouter(prefix="/v2", tags=["open inference protocol (v2)"])


def find_model(request: Request, name: str) -> LoadedModel:
    model = request.app.state.registry.models.get(name)
    if model is None:
        raise ApiError(404, "unknown_model", f"no model named {name!r}", "name")
    return model


def metadata(model: LoadedModel) -> dict:
    m = model.manifest
    size = m.input_size
    return {
        "name": m.name,
        "versions": [m.version],
        "platform": "onnxruntime_onnx",
        "inputs": [{"name": m.input_name, "datatype": "FP32", "shape": [-1, m.n_channels, size, size]}],
        "outputs": [{"name": n, "datatype": "FP32", "shape": [-1, 1, size, size]} for n in m.output_names],
    }


def infer(model: LoadedModel, body: bytes) -> dict:
    """Raw JSON body -> OIP response; runs in a worker thread (parsing a 4 x 304 x 304 tensor takes a while)."""
    req = validate_json(V2InferRequest, body)
    m = model.manifest
    tensor = req.inputs[0]
    if tensor.name != m.input_name:
        raise invalid(f"input is named {m.input_name!r}, not {tensor.name!r}", "inputs.0.name")
    if tensor.datatype != "FP32":
        raise invalid(f"datatype must be FP32, not {tensor.datatype!r}", "inputs.0.datatype", "wrong_dtype")
    expected = [m.n_channels, m.input_size, m.input_size]
    shape = tensor.shape
    if len(shape) != 4 or shape[1:] != expected or not 1 <= shape[0] <= MAX_BATCH:
        raise invalid(f"shape must be [1..{MAX_BATCH}, {', '.join(map(str, expected))}], got {shape}",
                      "inputs.0.shape", "wrong_shape")
    if len(tensor.data) != math.prod(shape):
        raise invalid(f"shape {shape} needs {math.prod(shape)} values, got {len(tensor.data)}", "inputs.0.data",
                      "wrong_shape")
    wanted = [o.name for o in req.outputs] if req.outputs else list(m.output_names)
    unknown = [n for n in wanted if n not in m.output_names]
    if unknown:
        raise invalid(f"unknown outputs {unknown}; the model has {list(m.output_names)}", "outputs")
    maps = model.infer(np.asarray(tensor.data, np.float32).reshape(shape))
    outputs = [
        {"name": n, "datatype": "FP32", "shape": list(maps[n].shape), "data": maps[n].ravel().tolist()} for n in wanted
    ]
    return {"model_name": m.name, "model_version": m.version, "id": req.id, "outputs": outputs}


@router.get("/health/live", response_model=V2Live)
async def live() -> dict:
    return {"live": True}


@router.get("/health/ready", response_model=V2Ready, responses={503: {"model": V2Ready}})
async def ready(request: Request) -> JSONResponse:
    ok = request.app.state.registry.ready
    return JSONResponse({"ready": ok}, status_code=200 if ok else 503)


@router.get("/models/{name}", response_model=V2ModelMetadata, responses={404: ERRORS[404], 401: ERRORS[401]})
async def model_metadata(name: str, request: Request) -> dict:
    return metadata(find_model(request, name))


@router.get("/models/{name}/ready", response_model=V2Ready, responses={404: ERRORS[404], 401: ERRORS[401]})
async def model_ready(name: str, request: Request) -> dict:
    find_model(request, name)
    return {"ready": True}


@router.post(
    "/models/{name}/infer",
    responses={200: {"model": V2InferResponse}, **ERRORS},
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/V2InferRequest"}}},
        }
    },
    response_model=None,
)
async def model_infer(name: str, request: Request) -> JSONResponse:
    registry = request.app.state.registry
    if not registry.ready:
        raise ApiError(503, "not_ready", "service not ready", None, {"Retry-After": "1"})
    model = find_model(request, name)
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type != "application/json":
        raise unsupported("send the tensors as application/json", "content-type")
    body = await request.body()
    result = await request.app.state.run_in_worker(infer, model, body)
    return JSONResponse(result)
