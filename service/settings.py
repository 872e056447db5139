"""All runtime configuration of the grasp service, read once from environment variables (prefix GRASP_).

One pydantic-settings class so that every knob has a name, a type, a default and a line of help in one place;
nothing else in the service reads the environment.
"""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_MODEL_DIR = Path(__file__).resolve().parent / "models"


class Settings(BaseSettings):
    """Environment variables: GRASP_MODEL_DIR, GRASP_INTRA_OP_THREADS, GRASP_API_KEY, ... (field name, upper case)."""

    model_config = SettingsConfigDict(env_prefix="GRASP_", extra="ignore")

    model_dir: Path = Field(DEFAULT_MODEL_DIR, description="folder holding NAME.onnx + NAME.json pairs")
    intra_op_threads: int = Field(
        default_factory=lambda: os.cpu_count() or 1, ge=1, description="onnxruntime threads per inference"
    )
    inference_workers: int = Field(
        1, ge=1, description="inferences run at once; workers x intra-op threads should not exceed the cores"
    )
    allow_spinning: bool = Field(
        False, description="let idle ORT threads spin; off by default: spinning starves the decode and pre/post work"
    )
    warmup_runs: int = Field(2, ge=0, description="session.run calls per model before /readyz turns true")
    max_in_flight: int = Field(
        2, ge=1, description="requests admitted to inference routes, past it 503; inference_workers + 1 keeps "
        "the p99 of admitted requests within 3x the unloaded p99 under overload"
    )
    body_timeout_s: float = Field(10.0, gt=0, description="the whole request body must arrive within this (408)")
    retry_after_s: int = Field(1, ge=1, description="Retry-After sent with every 503")
    max_body_bytes: int = Field(
        32 * 1024 * 1024, ge=1024, description="request body limit (413), counted on the stream"
    )
    max_pixels: int = Field(4096 * 4096, ge=1, description="per-image pixel limit (413), read from the header")
    depth_window_px: int = Field(5, ge=1, description="side of the window whose median depth is the grasp depth")
    api_key: SecretStr | None = Field(None, description="when set, X-API-Key or 'Authorization: Bearer' must match")
    log_level: str = Field("info", description="python logging level name")
