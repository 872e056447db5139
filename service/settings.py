"""All runtime configuration of the grasp service, read once from environment variables (prefix GRASP_).

One pydantic-settings class so that every knob has a name, a type, a default and a line of help in one place;
nothing else in the service reads the environment.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal, get_args

from pydantic import Field, SecretStr, ValidationInfo, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_MODEL_DIR = Path(__file__).resolve().parent / "models"
ENV_PREFIX = "GRASP_"
VariantPin = Literal["auto", "float32", "int8", "fp16"]  # float32: the sources; int8, fp16: what `model_export` makes
VARIANT_PINS: tuple[str, ...] = get_args(VariantPin)
RGB_MODES = ("rgbd", "grey_depth")  # the modes a depth-only request cannot feed


def env_name(field: str) -> str:
    """The environment variable of a setting, as messages and logs name it (`variant` -> GRASP_VARIANT)."""
    return f"{ENV_PREFIX}{field.upper()}"


def usable_cpus() -> int:
    """CPUs this process may run on (a pinned container or `taskset` sees fewer than the host has)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class Settings(BaseSettings):
    """Environment variables: GRASP_MODEL_DIR, GRASP_INTRA_OP_THREADS, GRASP_API_KEY, ... (field name, upper case).

    Which model answers is decided once, at start-up: GRASP_VARIANT picks float32 sources or their variants for
    every mode (auto: by timing them on this CPU, which can differ between two start-ups of one kind of machine;
    pinned: the same every time), GRASP_DEFAULT_FOR_RGB_DEPTH and GRASP_DEFAULT_FOR_DEPTH the model a request gets
    when it names neither mode nor model. A value outside what a setting takes fails start-up naming the variable.
    """

    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, extra="ignore")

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
        "its mode; 0: none timed, so that with GRASP_VARIANT=auto the sources serve; with GRASP_VARIANT pinned the "
        "timing only informs the log, /v1/models and /metrics"
    )
    variant: VariantPin = Field(
        "auto", description="which models serve each mode: auto: a variant that earns it by the start-up timing "
        "(GRASP_VARIANT_TIMING_RUNS), else its float32 source; float32: the sources, whatever the timing; int8 (or "
        "fp16): that variant wherever one is loaded, passed its load-time check and costs <= 1 point of top-1, "
        "whatever the timing; pin it for the same models after every restart"
    )
    default_for_rgb_depth: str = Field(
        "auto", description="the model answering a request with rgb + depth and no mode or model: auto: the best "
        "ranked (closed-loop success, then held-out top-1) of the models serving rgbd, grey_depth and depth; a mode "
        "(rgbd, grey_depth, depth): the model serving it; or a loaded model's name. A pin nothing loaded fits keeps "
        "/readyz at 503"
    )
    default_for_depth: str = Field(
        "auto", description="the same for depth-only requests: auto or depth (the model serving mode depth), or the "
        "name of a loaded depth model"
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

    @field_validator("variant", mode="before")
    @classmethod
    def _known_variant(cls, value: object) -> object:
        """Checked before the type, so that the error names the variable and lists what it takes."""
        pin = value.strip().lower() if isinstance(value, str) else value
        if pin not in VARIANT_PINS:
            raise ValueError(f"{env_name('variant')} must be one of {', '.join(VARIANT_PINS)}, not {value!r}")
        return pin

    @field_validator("default_for_rgb_depth", "default_for_depth", mode="before")
    @classmethod
    def _fed_default(cls, value: object, info: ValidationInfo) -> object:
        """auto, a mode these channels feed, or a model name (whether it is loaded, the registry checks)."""
        name = env_name(info.field_name)
        pin = value.strip() if isinstance(value, str) else value
        if not isinstance(pin, str) or not pin:
            raise ValueError(f"{name} must be auto, a mode or a model name, not {value!r}")
        if info.field_name == "default_for_depth" and pin in RGB_MODES:
            raise ValueError(f"{name}={pin}: depth-only requests feed only mode depth (or a depth model by name)")
        return pin
