"""Request and response models of the Open Inference Protocol (KServe v2) under `/v2`: the bare network, with the
protocol's field names so that its clients (NVIDIA's `tritonclient`) work unchanged.

Shape and value checks only; decoding tensors is `tensors.py`'s job and the routes are `kserve.py`'s. The v1 grasp
API's models are `schemas.py`'s.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, Field

from service.schemas import Finite


class V2Error(BaseModel):
    """The Open Inference Protocol's error object: its clients read `error` as a string."""

    error: str


class V2ServerMetadata(BaseModel):
    name: str
    version: str
    extensions: list[str]


class V2Live(BaseModel):
    live: bool


class V2Ready(BaseModel):
    ready: bool


class V2ModelReady(BaseModel):
    name: str
    ready: bool


class V2TensorMeta(BaseModel):
    name: str
    datatype: str
    shape: list[int]


class V2ModelMetadata(BaseModel):
    name: str
    versions: list[str]
    platform: str
    inputs: list[V2TensorMeta]
    outputs: list[V2TensorMeta]


class V2TensorParameters(BaseModel):
    binary_data_size: int | None = Field(
        None, ge=0, description="bytes of this tensor in the binary part of the body (binary tensor data extension)"
    )


class V2Tensor(BaseModel):
    name: str
    shape: Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=1, max_length=8)]
    datatype: str
    parameters: V2TensorParameters | None = None
    data: list[Finite] | None = Field(None, description="flattened row-major values; absent when sent in binary")


class V2OutputParameters(BaseModel):
    binary_data: bool | None = Field(None, description="return this output in the binary part of the response")


class V2RequestedOutput(BaseModel):
    name: str
    parameters: V2OutputParameters | None = None


class V2RequestParameters(BaseModel):
    binary_data_output: bool = Field(False, description="default of `binary_data` for every output")


class V2InferRequest(BaseModel):
    id: str | None = None
    parameters: V2RequestParameters | None = None
    inputs: Annotated[list[V2Tensor], Field(min_length=1, max_length=1)]
    outputs: list[V2RequestedOutput] | None = None


class V2InferResponse(BaseModel):
    model_name: str
    model_version: str
    id: str | None = None
    outputs: list[V2Tensor]
