"""Execution providers: CUDA is asked for when onnxruntime has it (the `gpu` extra), the CPU otherwise, and
/v1/models reports the provider onnxruntime actually runs. Without a GPU, the provider list is what is mocked:
the real onnxruntime then falls back to the CPU, and the service must say so."""

from __future__ import annotations

import onnxruntime as ort
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings

CUDA = "CUDAExecutionProvider"


@pytest.fixture()
def asked(monkeypatch: pytest.MonkeyPatch) -> list[list[str]]:
    """Providers passed to every InferenceSession, with onnxruntime pretending to have CUDA."""
    calls: list[list[str]] = []
    real = ort.InferenceSession

    def session(path, options=None, providers=None, **kwargs):
        calls.append(list(providers or []))
        return real(path, options, providers=providers, **kwargs)

    monkeypatch.setattr(ort, "get_available_providers", lambda: [CUDA, "CPUExecutionProvider"])
    monkeypatch.setattr(ort, "InferenceSession", session)
    return calls


def test_cuda_is_asked_for_first_when_onnxruntime_has_it(model_dir, asked):
    settings = Settings(model_dir=model_dir, warmup_runs=0, intra_op_threads=2)
    with pytest.warns(UserWarning, match=CUDA), TestClient(create_app(settings)) as client:
        models = client.get("/v1/models").json()["models"]
    # per model: the all-cores session asks for CUDA; as this build fell back to the CPU, a 1-thread CPU one follows
    assert asked == [[CUDA, "CPUExecutionProvider"], ["CPUExecutionProvider"]] * len(models)
    assert {m["provider"] for m in models} == {"CPUExecutionProvider"}  # the fallback is reported, not hidden


def test_device_cpu_never_asks_for_cuda(model_dir, asked):
    with TestClient(create_app(Settings(model_dir=model_dir, warmup_runs=0, device="cpu"))) as client:
        assert client.get("/readyz").status_code == 200
    assert asked and all(p == ["CPUExecutionProvider"] for p in asked)
