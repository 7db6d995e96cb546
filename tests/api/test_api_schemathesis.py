"""Schemathesis over the whole OpenAPI of a real server, with admin credentials: generated
requests (valid and invalid) to every API operation; not one answer is a 5xx, and every answer
conforms to the document: a declared status, a declared content type, and a body that matches
its declared schema (the error model included)."""

from __future__ import annotations

from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

from tests.serving import serve

CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]

EXAMPLES_PER_OPERATION = 30
STREAMING = {"/api/v1/stream"}  # an endless response; covered by test_api's stream tests


def test_no_server_error_and_every_answer_matches_the_openapi_document(tmp_path: Path) -> None:
    with serve(tmp_path, env={"SATCOMPASS_APPROVAL": "manual"}) as s:
        headers = {"Authorization": f"Bearer {s.token('admin')}"}
        schema = schemathesis.openapi.from_url(s.base + "/openapi.json")
        operations = [r.ok() for r in schema.get_all_operations()]
        api = [
            op for op in operations if op.path.startswith("/api/v1") and op.path not in STREAMING
        ]
        assert len(api) >= 15, [op.path for op in api]
        failures: list[str] = []
        for op in api:

            @settings(
                max_examples=EXAMPLES_PER_OPERATION,
                deadline=None,
                derandomize=True,
                database=None,
                suppress_health_check=list(HealthCheck),
            )
            @given(case=op.as_strategy())
            def run(case: schemathesis.Case) -> None:
                response = case.call(base_url=s.base, headers=headers, timeout=10)
                try:
                    case.validate_response(response, checks=CHECKS)
                except Exception as e:  # schemathesis' failure group: record it, go on
                    failures.append(
                        f"{case.method} {case.formatted_path} {case.query!r} {case.body!r} -> "
                        f"{response.status_code} {response.text[:200]}\n  {str(e)[:600]}"
                    )

            run()
        assert failures == [], "\n".join(failures[:20]) + f"\n{s.log_tail(2000)}"
        # the server is still healthy after all that
        import httpx

        assert httpx.get(s.base + "/api/v1/readyz").status_code == 200


pytestmark = pytest.mark.timeout(300)
