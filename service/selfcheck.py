"""A model's check on the CPU it is loaded on: reference inputs in, the recorded reference outputs out.

int8 kernels differ between CPUs (VNNI, AMX, plain AVX2 / AVX-512), and some of them can saturate; a variant that
was accurate where it was made may not be where it runs. So a variant ships with `NAME.check.npz` (a few model
inputs and the float32 source's outputs for them) and its manifest records the file's sha256 and a tolerance. At
load time the service runs the inputs and compares: a model beyond its tolerance is not served.
Deviation = the largest |output - reference| of any output map, over the reference map's value spread.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from service.manifest import Manifest, ManifestError, sha256_file

Run = Callable[[np.ndarray], Sequence[np.ndarray]]  # [1, C, S, S] -> the output maps, in output_names order


class CheckFailed(Exception):
    """The model runs, but not close enough to its reference on this CPU."""

    def __init__(self, model: str, reason: str) -> None:
        super().__init__(f"{model}: {reason}")
        self.model, self.reason = model, reason


def deviation(run: Run, inputs: np.ndarray, references: Sequence[np.ndarray]) -> float:
    """Worst normalised output difference over the frames; references[k] holds output k for every frame."""
    worst = 0.0
    for i in range(len(inputs)):
        for got, ref in zip(run(inputs[i : i + 1]), references, strict=True):
            expected = ref[i : i + 1].astype(np.float32)
            spread = max(float(expected.max() - expected.min()), 1e-6)
            worst = max(worst, float(np.abs(got - expected).max()) / spread)
    return worst


def save_reference(path: Path, inputs: np.ndarray, references: Sequence[np.ndarray],
                   output_names: Sequence[str]) -> str:
    """Write the check file (float16 keeps it small; inputs are rounded before the references are computed)."""
    arrays = {"inputs": inputs.astype(np.float16)}
    arrays.update({f"output_{name}": ref.astype(np.float16) for name, ref in zip(output_names, references,
                                                                                   strict=True)})
    np.savez_compressed(path, **arrays)
    return sha256_file(path)


def load_reference(manifest: Manifest, manifest_path: Path) -> tuple[np.ndarray, list[np.ndarray]]:
    """Reference inputs (float32) and outputs from the file the manifest names, after checking its sha256."""
    check: dict[str, Any] = manifest.check
    path = Path(manifest_path).parent / Path(check["file"]).name
    if not path.is_file():
        raise ManifestError(f"{path}: reference check file missing")
    if sha256_file(path) != check["sha256"]:
        raise ManifestError(f"{path}: sha256 does not match the manifest")
    with np.load(path, allow_pickle=False) as data:
        inputs = data["inputs"].astype(np.float32)
        references = [data[f"output_{name}"] for name in manifest.output_names]
    return inputs, references


def verify(manifest: Manifest, manifest_path: Path, run: Run) -> float | None:
    """The deviation on this CPU (None when the manifest records no check); CheckFailed beyond the tolerance."""
    if not manifest.check:
        return None
    inputs, references = load_reference(manifest, manifest_path)
    found = deviation(run, inputs, references)
    tolerance, at_export = float(manifest.check["tolerance"]), float(manifest.check["deviation_at_export"])
    if found > tolerance:
        raise CheckFailed(manifest.name, f"outputs deviate {found:.3f} from the reference on this CPU "
                                         f"(tolerance {tolerance:.3f}; {at_export:.3f} where it was made)")
    return found
