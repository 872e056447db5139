"""Schemathesis over the whole OpenAPI schema, in process: schema-valid and schema-breaking requests to every
operation must never get a 5xx, and every answer must match its declared status, media type and schema. Half the
cases of the /v2 operations name a served model, so their bodies are parsed rather than refused with 404."""

from __future__ import annotations

import hypothesis
import schemathesis
from hypothesis import HealthCheck, given
from schemathesis.checks import not_a_server_error
from schemathesis.generation import GenerationMode
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from bench.reliability.fuzz import aim
from service.app import create_app
from service.settings import Settings

SERVED = [("tiny_depth", "test-1"), ("tiny_rgbd", "test-1")]
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]
EXAMPLES_PER_OPERATION_AND_MODE = 100
MIN_CASES = 500


def test_fuzzing_the_schema_finds_no_5xx_and_no_schema_violation(model_dir):
    app = create_app(Settings(model_dir=model_dir, warmup_runs=0, intra_op_threads=1))
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    cases = 0
    settings = hypothesis.settings(
        max_examples=EXAMPLES_PER_OPERATION_AND_MODE, deadline=None, derandomize=True, database=None,
        suppress_health_check=list(HealthCheck),
    )
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 15
    for operation in operations:
        breakable = len(operation.body) > 0  # a string path parameter has no schema-breaking value
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE) if breakable else (GenerationMode.POSITIVE,):

            @settings
            @given(case=operation.as_strategy(generation_mode=mode))
            def call(case) -> None:
                nonlocal cases
                aim(case, SERVED, cases)
                cases += 1
                case.call_and_validate(checks=CHECKS)

            call()
    assert cases >= MIN_CASES, f"only {cases} generated cases"
