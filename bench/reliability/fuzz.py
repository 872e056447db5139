"""Schemathesis over the live server's whole OpenAPI schema: every operation, every request media type (JSON and
multipart for /grasp), schema-valid and schema-breaking data. The bar: no 5xx, no answer that breaks its
declared status, media type or schema.

Runs over real HTTP against `python -m service`, so uvicorn's parsing and the middleware stack are fuzzed too,
which an in-process ASGI test cannot reach. Failures are collected, not raised, so one run reports them all.
Half the cases of the /v2 operations name a served model: a generated name stops at 404 before the body is read.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

import httpx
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

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


def aim(case, served: list[tuple[str, str]], index: int) -> None:
    """Every other case with a model in its path gets a served model's name and version instead of generated ones,
    so the fuzz reaches the body parsers behind the lookup."""
    params = case.path_parameters or {}
    if served and index % 2 == 0 and "name" in params:
        params["name"], version = served[index // 2 % len(served)]
        if "version" in params:
            params["version"] = version


def served_models(url: str) -> list[tuple[str, str]]:
    models = httpx.get(url + "/v1/models", timeout=30).json()["models"]
    return [(m["name"], m["version"]) for m in models]


def plan_label(operation, media_type: str | None, mode: GenerationMode) -> str:
    return f"{operation.method.upper()} {operation.path} [{media_type or '-'}, {mode.value}]"


def fuzz(url: str, cases: int, seed: int = 0, progress: Callable[[int], None] | None = None) -> dict:
    """About `cases` generated requests spread evenly over operations, media types and generation modes."""
    schema = schemathesis.openapi.from_url(url + "/openapi.json")
    operations = [result.ok() for result in schema.get_all_operations()]
    plans = []
    for operation in operations:
        media = [body.media_type for body in operation.body] or [None]
        modes = (GenerationMode.POSITIVE, GenerationMode.NEGATIVE) if operation.body else (GenerationMode.POSITIVE,)
        plans += [(operation, m, mode) for m in media for mode in modes]
    # operations with neither body nor parameters have one distinct request; the budget goes to the others
    rich = [p for p in plans if p[0].body or p[0].path_parameters or p[0].query]
    per_plan = math.ceil((cases - (len(plans) - len(rich))) / max(len(rich), 1))
    served = served_models(url)
    statuses: Counter[str] = Counter()
    by_operation: Counter[str] = Counter()
    failures: list[dict] = []

    def run_plan(operation, media_type: str | None, mode: GenerationMode) -> None:
        label = plan_label(operation, media_type, mode)
        examples = per_plan if (operation.body or operation.path_parameters or operation.query) else 1
        settings = hypothesis.settings(
            max_examples=examples, deadline=None, database=None, suppress_health_check=list(HealthCheck),
            phases=[hypothesis.Phase.generate],
        )
        kwargs = {"media_type": media_type} if media_type else {}

        @hypothesis.seed(seed)
        @settings
        @given(case=operation.as_strategy(generation_mode=mode, **kwargs))
        def call(case) -> None:
            aim(case, served, sum(statuses.values()))
            response = case.call(base_url=url, timeout=60)
            statuses[str(response.status_code)] += 1
            by_operation[label] += 1
            if progress is not None:
                progress(1)
            try:
                case.validate_response(response, checks=CHECKS)
            except Exception as exc:  # schemathesis raises one failure group per case; keep it, go on
                failures.append({"operation": label, "status": response.status_code,
                                 "failure": f"{type(exc).__name__}: {str(exc)[:500]}",
                                 "curl": case.as_curl_command()})

        call()

    for plan in plans:
        run_plan(*plan)
    total = sum(statuses.values())
    return {
        "cases": total,
        "operations": len(operations),
        "plans": len(plans),
        "server_errors": sum(n for s, n in statuses.items() if s.startswith("5") and s != "503"),
        "status_503": statuses.get("503", 0),
        "schema_violations": len(failures),
        "statuses": dict(sorted(statuses.items())),
        "cases_by_operation": dict(sorted(by_operation.items())),
        "failures": failures[:50],
    }
