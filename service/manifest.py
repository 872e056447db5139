"""The model manifest: the NAME.json written beside every NAME.onnx.

It is the only contract between training (`model_export`) and serving (`service`): the service reads nothing
else about a model. It records how inputs must be prepared, how outputs are decoded, what data the network was
trained on and the figures it measured, plus the sha256 that ties the manifest to one exact ONNX file.
Dataclasses validated with pydantic on load; no FastAPI, onnxruntime or torch here.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pydantic import TypeAdapter, ValidationError

from service.postprocess import PostprocessConfig
from service.preprocess import PreprocessConfig

MODES: dict[str, int] = {"depth": 1, "grey_depth": 2, "rgbd": 4}
CHANNELS: dict[str, list[str]] = {"depth": ["depth"], "grey_depth": ["grey", "depth"], "rgbd": ["r", "g", "b", "depth"]}
INPUT_NAME = "input"
OUTPUT_NAMES: tuple[str, ...] = ("q", "cos2", "sin2", "width")


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file, read in chunks so large models do not need to fit in memory twice."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


class ManifestError(ValueError):
    """A manifest that cannot be trusted: missing fields, unknown mode, or a checksum that does not match."""


def _validated(config: type, data: Any, section: str) -> Any:
    """A preprocess / postprocess section as its dataclass, its fields' types and rules checked by pydantic."""
    if not isinstance(data, dict):
        raise ManifestError(f"{section} must be an object")
    unknown = sorted(set(data) - set(config.__dataclass_fields__))
    if unknown:
        raise ManifestError(f"unknown {section} fields {unknown}")
    try:
        return TypeAdapter(config).validate_python(data)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        where = ".".join(str(p) for p in (section, *first["loc"]))
        raise ManifestError(f"bad manifest field {where}: {first['msg']}") from exc


@dataclass
class Manifest:
    name: str
    mode: str
    onnx_file: str
    sha256: str
    version: str = "0"
    arch: str = "ugnet_v2"
    channels: list[str] = field(default_factory=list)
    input_name: str = INPUT_NAME
    output_names: list[str] = field(default_factory=lambda: list(OUTPUT_NAMES))
    input_size: int = 304
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    postprocess: PostprocessConfig = field(default_factory=PostprocessConfig)
    parameters: int = 0
    opset: int = 18
    training: dict[str, Any] = field(default_factory=dict)
    evaluation: dict[str, Any] = field(default_factory=dict)
    # {file, sha256, tolerance, deviation_at_export, frames}: the load-time check of `service.selfcheck`
    check: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ManifestError(f"unknown mode {self.mode!r}; expected one of {sorted(MODES)}")
        if not self.channels:
            self.channels = list(CHANNELS[self.mode])
        if len(self.channels) != MODES[self.mode]:
            raise ManifestError(f"mode {self.mode} needs {MODES[self.mode]} channels, manifest lists {self.channels}")
        if self.input_size != self.preprocess.input_size:
            raise ManifestError("input_size and preprocess.input_size disagree")

    @property
    def n_channels(self) -> int:
        return MODES[self.mode]

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["preprocess"] = self.preprocess.to_dict()
        data["postprocess"] = self.postprocess.to_dict()
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Manifest:
        """Every field checked against its type (pydantic) and its section's own rules; a bad manifest is a
        ManifestError naming the field, e.g. `postprocess.quality_knots`."""
        kwargs = dict(data)
        for section, config in (("preprocess", PreprocessConfig), ("postprocess", PostprocessConfig)):
            kwargs[section] = _validated(config, kwargs.get(section, {}), section)
        unknown = sorted(set(kwargs) - set(cls.__dataclass_fields__))
        if unknown:
            raise ManifestError(f"unknown manifest fields {unknown}")
        missing = sorted(k for k in ("name", "mode", "onnx_file", "sha256") if k not in kwargs)
        if missing:
            raise ManifestError(f"manifest lacks {missing}")
        return cls(**kwargs)

    @classmethod
    def load(cls, path: str | Path) -> Manifest:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ManifestError(f"{path}: cannot read manifest: {exc}") from exc
        if not isinstance(data, dict):
            raise ManifestError(f"{path}: manifest must be a JSON object")
        return cls.from_dict(data)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2, sort_keys=False) + "\n")

    def onnx_path(self, manifest_path: str | Path) -> Path:
        """The ONNX file this manifest describes, resolved next to the manifest (never from a request)."""
        return Path(manifest_path).parent / Path(self.onnx_file).name

    def verify(self, manifest_path: str | Path) -> Path:
        """Return the ONNX path after checking that it exists and matches the recorded sha256."""
        onnx = self.onnx_path(manifest_path)
        if not onnx.is_file():
            raise ManifestError(f"{onnx}: model file missing")
        actual = sha256_file(onnx)
        if actual != self.sha256:
            raise ManifestError(f"{onnx}: sha256 {actual[:12]}... does not match manifest {self.sha256[:12]}...")
        return onnx


def is_manifest(path: Path) -> bool:
    """A model folder holds other JSON too (`model_export evaluate` writes its report beside the model): a manifest
    is a JSON file beside an ONNX of its name, or one naming its ONNX file. Anything else is not a model, so it must
    not fail the readiness probe; a manifest that does not parse still does."""
    if path.with_suffix(".onnx").is_file():
        return True
    try:
        return "onnx_file" in json.loads(path.read_text())
    except (OSError, ValueError, TypeError):
        return True  # unreadable: `Manifest.load` reports it as a problem
