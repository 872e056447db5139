"""HTTP request bodies -> one `GraspInput`, whichever of the two encodings the client used.

application/json carries the images base64-encoded; multipart/form-data carries them raw in parts `depth` and
`rgb` with the rest as JSON in part `request`. Both end in the same dataclass, so the pipeline cannot tell them
apart and the results are the same. Parsing is strict (pydantic on raw bytes, which also bounds nesting depth);
every failure is an ApiError naming the field: 400 for a malformed body, 415 for an unknown media type, 422 for
values the schema refuses.
"""

from __future__ import annotations

import base64
import binascii
from dataclasses import dataclass
from typing import TypeVar

from pydantic import BaseModel, ValidationError
from python_multipart.exceptions import FormParserError
from python_multipart.multipart import MultipartParser, parse_options_header

from service.errors import ApiError, malformed, unsupported, validation_error
from service.schemas import Extrinsics, GraspMeta, GraspRequest, Intrinsics, Options

MULTIPART_PARTS = ("depth", "rgb", "request")
Model = TypeVar("Model", bound=BaseModel)


@dataclass
class ImageBytes:
    data: bytes
    encoding: str | None
    width: int | None
    height: int | None


@dataclass
class GraspInput:
    depth: ImageBytes
    depth_scale: float | None
    rgb: ImageBytes | None
    intrinsics: Intrinsics
    extrinsics: Extrinsics | None
    options: Options
    depth_scale_field: str = "depth.depth_scale"  # where depth_scale was sent, for errors that name it


def validate_json(model: type[Model], raw: bytes, prefix: str = "") -> Model:
    """Raw JSON -> model; bad JSON (or not an object) is 400, schema violations 422, both naming the field."""
    try:
        return model.model_validate_json(raw)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        first = errors[0]
        if first["type"] == "json_invalid" or (first["type"] == "model_type" and not first["loc"]):
            raise malformed(f"body is not a JSON object: {first['msg']}", prefix or "body") from exc
        raise validation_error(errors, prefix) from exc


def b64(text: str, field: str) -> bytes:
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise malformed(f"not valid base64: {exc}", field) from exc


def from_json(body: bytes) -> GraspInput:
    req = validate_json(GraspRequest, body)
    rgb = None
    if req.rgb is not None:
        rgb = ImageBytes(b64(req.rgb.data, "rgb.data"), req.rgb.encoding, req.rgb.width, req.rgb.height)
    d = req.depth
    return GraspInput(
        depth=ImageBytes(b64(d.data, "depth.data"), d.encoding, d.width, d.height),
        depth_scale=d.depth_scale,
        rgb=rgb,
        intrinsics=req.intrinsics,
        extrinsics=req.extrinsics,
        options=req.options,
    )


def split_multipart(body: bytes, content_type: bytes) -> dict[str, bytes]:
    """Named parts of a multipart/form-data body, kept in memory (the body limit already bounds them)."""
    _, params = parse_options_header(content_type)
    boundary = params.get(b"boundary")
    if not boundary:
        raise malformed("multipart/form-data without a boundary", "content-type")
    parts: dict[str, list[bytes]] = {}
    state: dict = {"name": None, "field": b"", "value": b"", "ended": False}

    def on_part_begin() -> None:
        state["name"] = None

    def on_header_field(data: bytes, start: int, end: int) -> None:
        state["field"] += data[start:end]

    def on_header_value(data: bytes, start: int, end: int) -> None:
        state["value"] += data[start:end]

    def on_header_end() -> None:
        if state["field"].lower() == b"content-disposition":
            name = parse_options_header(state["value"])[1].get(b"name")
            state["name"] = name.decode("latin-1") if name is not None else None
        state["field"], state["value"] = b"", b""

    def on_part_data(data: bytes, start: int, end: int) -> None:
        if state["name"] in MULTIPART_PARTS:
            parts.setdefault(state["name"], []).append(data[start:end])

    def on_end() -> None:
        state["ended"] = True

    callbacks = {
        "on_part_begin": on_part_begin, "on_header_field": on_header_field, "on_header_value": on_header_value,
        "on_header_end": on_header_end, "on_part_data": on_part_data, "on_end": on_end,
    }
    try:
        parser = MultipartParser(boundary, callbacks)
        parser.write(body)
        parser.finalize()
    except FormParserError as exc:
        raise malformed(f"malformed multipart body: {exc}", "body") from exc
    if not state["ended"]:
        raise malformed("multipart body ends before its closing boundary", "body")
    return {name: chunks[0] if len(chunks) == 1 else b"".join(chunks) for name, chunks in parts.items()}


def from_multipart(body: bytes, content_type: bytes) -> GraspInput:
    parts = split_multipart(body, content_type)
    for name in ("request", "depth"):
        if name not in parts:
            raise ApiError(422, "missing_part", f"multipart body has no {name!r} part", name)
    meta = validate_json(GraspMeta, parts["request"], "request")
    rgb = ImageBytes(parts["rgb"], meta.rgb_encoding, meta.width, meta.height) if "rgb" in parts else None
    return GraspInput(
        depth=ImageBytes(parts["depth"], meta.encoding, meta.width, meta.height),
        depth_scale=meta.depth_scale,
        rgb=rgb,
        intrinsics=meta.intrinsics,
        extrinsics=meta.extrinsics,
        options=meta.options,
        depth_scale_field="request.depth_scale",
    )


def parse_body(body: bytes, content_type: bytes) -> GraspInput:
    media = content_type.split(b";", 1)[0].strip().lower()
    if media == b"application/json":
        return from_json(body)
    if media == b"multipart/form-data":
        return from_multipart(body, content_type)
    raise unsupported(
        f"content-type {media.decode('latin-1') or '(none)'!r}: send application/json or multipart/form-data",
        "content-type",
    )
