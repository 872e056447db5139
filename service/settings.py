"""All runtime configuration of the grasp service, read once from environment variables (prefix GRASP_).

One pydantic-settings class so that every knob has a name, a type, a default and a line of help in one place;
nothing else in the service reads the environment.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_MODEL_DIR = Path(__file__).resolve().parent / "models"


def usable_cpus() -> int:
    """CPUs this process may run on (a pinned container or `taskset` sees fewer than the host has)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class Settings(BaseSettings):
    """Environment variables: GRASP_MODEL_DIR, GRASP_INTRA_OP_THREADS, GRASP_API_KEY, ... (field name, upper case)."""

    model_config = SettingsConfigDict(env_prefix="GRASP_", extra="ignore")

    model_dir: Path = Field(DEFAULT_MODEL_DIR, description="folder holding NAME.onnx + NAME.json pairs")
    intra_op_threads: int = Field(
        default_factory=usable_cpus, ge=1,
        description="cores for inference: a lone request's inference uses them all, concurrent ones one each",
    )
    device: Literal["auto", "cpu", "cuda"] = Field(
        "auto", description="auto: CUDA when onnxruntime has it (the `gpu` extra), else the CPU"
    )
    allow_spinning: bool = Field(
        False, description="let idle ORT threads spin; off by default: spinning starves the decode and pre/post work"
    )
    warmup_runs: int = Field(2, ge=0, description="session.run calls per model before /readyz turns true")
    variant_timing_runs: int = Field(
        5, ge=0, description="timed rounds of each variant (int8) and its source at start-up: a variant with at "
        "least 1.5x the throughput on this CPU with every core busy, no slower alone, at <= 1 point of top-1, serves "
        "its mode; 0: sources always serve"
    )
    max_in_flight: int = Field(
        4, ge=1, description="requests processed at once on inference routes; two per core lets decoding overlap "
        "the inferences"
    )
    max_queue: int = Field(4, ge=0, description="requests waiting for a free slot; past it 503 at once")
    max_queue_delay_ms: float = Field(
        500.0, ge=0, description="longest wait in the queue; a request still waiting then gets 503"
    )
    body_timeout_s: float = Field(10.0, gt=0, description="the whole request body must arrive within this (408)")
    retry_after_s: int = Field(1, ge=1, description="Retry-After sent with every 503")
    max_body_bytes: int = Field(
        32 * 1024 * 1024, ge=1024, description="request body limit (413), counted on the stream"
    )
    max_pixels: int = Field(4096 * 4096, ge=1, description="per-image pixel limit (413), read from the header")
    max_depth_m: float = Field(
        10.0, gt=0, description="a frame whose every depth reading lies beyond this is refused (422): wrong scale"
    )
    max_translation_m: float = Field(
        10.0, gt=0, description="extrinsics placing the camera farther than this from the base are refused (422)"
    )
    depth_window_px: int = Field(5, ge=1, description="side of the window whose median depth is the grasp depth")
    api_key: SecretStr | None = Field(None, description="when set, X-API-Key or 'Authorization: Bearer' must match")
    log_level: str = Field("info", description="python logging level name")
