"""A short schemathesis run over real HTTP (uvicorn in front), covering both /grasp media types, JSON and
multipart, and the Open Inference Protocol's routes with JSON and binary (octet-stream) bodies; the in-process
fuzz in tests/service covers more cases, `python -m bench.reliability fuzz` 2000+."""

from __future__ import annotations

from bench.reliability.fuzz import fuzz


def test_live_fuzz_of_every_operation_and_media_type_finds_no_5xx_or_schema_violation(live):
    result = fuzz(live.url, cases=120, seed=1)
    assert result["cases"] >= 60
    labels = result["cases_by_operation"]
    assert any("multipart/form-data" in label for label in labels)
    assert any(label.startswith("POST /v2/models/{name}/versions/{version}/infer [application/octet-stream")
               for label in labels)
    assert "GET /v2 [-, positive]" in labels
    assert result["server_errors"] == 0 and result["schema_violations"] == 0, result["failures"][:3]
    assert live.alive()
