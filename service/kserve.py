"""Open Inference Protocol (KServe v2, REST) over the bare networks, for Triton-style clients such as tritonclient.

They send their own [N, C, S, S] FP32 tensor, as JSON or with the binary tensor data extension, and want the raw
q / cos2 / sin2 / width maps back: no decoding, preprocessing or grasp geometry here. Same models, limits and
worker threads as /grasp; errors in the protocol's {"error": "<message>"} shape (service/errors.py).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Request
from fastapi.responses import JSONResponse, Response

from service.body import validate_json
from service.errors import ApiError, invalid, too_large, unsupported
from service.registry import LoadedModel
from service.schemas_v2 import (
    V2Error,
    V2InferRequest,
    V2InferResponse,
    V2Live,
    V2ModelMetadata,
    V2ModelReady,
    V2Ready,
    V2ServerMetadata,
)
from service.tensors import binary_parts, encode_response, fp32_array, split_body

SERVER_NAME = "ugnet-grasp"
EXTENSIONS = ["binary_tensor_data"]
MAX_BATCH = 8
MEDIA_TYPES = ("", "application/json", "application/octet-stream")  # tritonclient sends no Content-Type at all
ERRORS = {status: {"model": V2Error} for status in (400, 401, 404, 408, 413, 415, 422, 503)}
LOOKUP_ERRORS = {404: ERRORS[404], 401: ERRORS[401]}
INFER_BODY = {
    "required": True,
    "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/V2InferRequest"}},
        "application/octet-stream": {
            "schema": {"type": "string", "format": "binary",
                       "description": "JSON header of Inference-Header-Content-Length bytes, then the raw tensors"}
        },
    },
}
INFER_RESPONSES = {
    200: {
        "model": V2InferResponse,
        "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
        "description": "JSON, or with binary outputs a JSON header of Inference-Header-Content-Length bytes "
                       "followed by the raw output tensors",
    },
    **ERRORS,
}
HeaderLength = Annotated[
    int | None, Header(description="binary tensor data extension: bytes of the JSON header at the body's start")
]
router = APIRouter(prefix="/v2", tags=["open inference protocol (v2)"])


def find_model(request: Request, name: str, version: str | None = None) -> LoadedModel:
    model = request.app.state.registry.models.get(name)
    if model is None:
        raise ApiError(404, "unknown_model", f"no model named {name!r}", "name")
    if version is not None and version != model.manifest.version:
        raise ApiError(404, "unknown_version", f"model {name!r} has version {model.manifest.version!r} only",
                       "version")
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


def output_encodings(req: V2InferRequest, names: list[str]) -> dict[str, bool]:
    """{output: send it binary} for the outputs asked for (all when none are): as its `binary_data` parameter says,
    else as the request's `binary_data_output` (which tritonclient sets when it names no outputs)."""
    default = req.parameters is not None and req.parameters.binary_data_output
    if not req.outputs:
        return dict.fromkeys(names, default)
    chosen = {}
    for output in req.outputs:
        asked = output.parameters.binary_data if output.parameters is not None else None
        chosen[output.name] = default if asked is None else asked
    unknown = [n for n in chosen if n not in names]
    if unknown:
        raise invalid(f"unknown outputs {unknown}; the model has {names}", "outputs")
    return chosen


def infer(model: LoadedModel, body: bytes, header_length: int | None, max_pixels: int) -> tuple[bytes, int | None]:
    """Raw body -> (response body, its JSON header length if binary); runs in a worker thread (parsing a
    4 x 304 x 304 JSON tensor takes a while)."""
    header, binary = split_body(body, header_length)
    req = validate_json(V2InferRequest, header)
    parts = binary_parts(req.inputs, binary)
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
    if shape[0] * shape[2] * shape[3] > max_pixels:
        raise too_large(f"{shape[0]} frames of {shape[2]} x {shape[3]} exceed {max_pixels} pixels", "inputs.0.shape")
    batch = fp32_array(tensor, parts[0], "inputs.0")
    encodings = output_encodings(req, list(m.output_names))
    maps = model.infer(batch)
    head = {"model_name": m.name, "model_version": m.version, **({"id": req.id} if req.id is not None else {})}
    return encode_response(head, {n: maps[n] for n in encodings}, encodings)


async def answer_infer(request: Request, name: str, version: str | None, header_length: int | None) -> Response:
    registry = request.app.state.registry
    if not registry.ready:
        retry = str(request.app.state.settings.retry_after_s)
        raise ApiError(503, "not_ready", "service not ready", None, {"Retry-After": retry})
    model = find_model(request, name, version)
    media = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media not in MEDIA_TYPES:
        raise unsupported(f"content-type {media!r}: send application/json (or none)", "content-type")
    encoding = request.headers.get("content-encoding", "identity").strip().lower()
    if encoding != "identity":
        raise unsupported(f"content-encoding {encoding!r}: send the body uncompressed", "content-encoding")
    body = await request.body()
    max_pixels = request.app.state.settings.max_pixels
    content, json_length = await request.app.state.run_in_worker(infer, model, body, header_length, max_pixels)
    if json_length is None:
        return Response(content, media_type="application/json")
    return Response(content, media_type="application/octet-stream",
                    headers={"Inference-Header-Content-Length": str(json_length)})


@router.get("", response_model=V2ServerMetadata, responses={401: ERRORS[401]})
async def server_metadata(request: Request) -> dict:
    return {"name": SERVER_NAME, "version": request.app.version, "extensions": EXTENSIONS}


@router.get("/health/live", response_model=V2Live)
async def live() -> dict:
    return {"live": True}


@router.get("/health/ready", response_model=V2Ready, responses={503: {"model": V2Ready}})
async def ready(request: Request) -> JSONResponse:
    ok = request.app.state.registry.ready
    return JSONResponse({"ready": ok}, status_code=200 if ok else 503)


@router.get("/models/{name}", response_model=V2ModelMetadata, responses=LOOKUP_ERRORS)
async def model_metadata(name: str, request: Request) -> dict:
    return metadata(find_model(request, name))


@router.get("/models/{name}/versions/{version}", response_model=V2ModelMetadata, responses=LOOKUP_ERRORS)
async def model_version_metadata(name: str, version: str, request: Request) -> dict:
    return metadata(find_model(request, name, version))


def model_readiness(request: Request, name: str, version: str | None) -> JSONResponse:
    """200 when the model can serve now; 503 while the service as a whole is not ready (infer refuses then)."""
    find_model(request, name, version)
    ok = request.app.state.registry.ready
    return JSONResponse({"name": name, "ready": ok}, status_code=200 if ok else 503)


@router.get("/models/{name}/ready", response_model=V2ModelReady,
            responses={**LOOKUP_ERRORS, 503: {"model": V2ModelReady}})
async def model_ready(name: str, request: Request) -> JSONResponse:
    return model_readiness(request, name, None)


@router.get("/models/{name}/versions/{version}/ready", response_model=V2ModelReady,
            responses={**LOOKUP_ERRORS, 503: {"model": V2ModelReady}})
async def model_version_ready(name: str, version: str, request: Request) -> JSONResponse:
    return model_readiness(request, name, version)


@router.post("/models/{name}/infer", responses=INFER_RESPONSES, openapi_extra={"requestBody": INFER_BODY},
             response_model=None)
async def model_infer(name: str, request: Request,
                      inference_header_content_length: HeaderLength = None) -> Response:
    return await answer_infer(request, name, None, inference_header_content_length)


@router.post("/models/{name}/versions/{version}/infer", responses=INFER_RESPONSES,
             openapi_extra={"requestBody": INFER_BODY}, response_model=None)
async def model_version_infer(name: str, version: str, request: Request,
                              inference_header_content_length: HeaderLength = None) -> Response:
    return await answer_infer(request, name, version, inference_header_content_length)
