"""/openapi.json of a real server is the contract: typed answers, our error model on every
status a route can answer, and the credentials declared."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.serving import serve

ERROR_REF = {"$ref": "#/components/schemas/Error"}


def _schema(op: dict[str, Any], code: str) -> Any:
    return op["responses"][code]["content"]["application/json"]["schema"]


def test_openapi_declares_models_errors_and_credentials(tmp_path: Path) -> None:
    with serve(tmp_path) as s:
        spec = httpx.get(s.base + "/openapi.json", timeout=10).json()
    paths = spec["paths"]
    schemas = spec["components"]["schemas"]
    assert spec["components"]["securitySchemes"]["bearer"] == {
        "type": "http",
        "scheme": "bearer",
        "description": spec["components"]["securitySchemes"]["bearer"]["description"],
    }
    assert spec["components"]["securitySchemes"]["session"]["in"] == "cookie"
    # typed answers
    assert _schema(paths["/api/v1/heading"]["get"], "200") == {
        "$ref": "#/components/schemas/Heading"
    }
    heading = schemas["Heading"]["properties"]
    assert heading["mode"]["enum"] == ["A", "E", "M", "V"]
    assert {"heading_deg", "uncertainty_deg", "time", "position"} <= set(heading)
    status = schemas["Status"]
    assert {"acu", "compass", "sources", "outputs", "store", "alarms"} <= set(status["required"])
    assert _schema(paths["/api/v1/corrections"]["get"], "200")["$ref"].endswith("CorrectionList")
    assert _schema(paths["/api/v1/actions"]["get"], "200")["$ref"].endswith("ActionList")
    # our error model, never FastAPI's default one
    assert set(schemas["Error"]["required"]) == {"error", "detail"}
    assert "HTTPValidationError" not in schemas
    accept = paths["/api/v1/corrections/{correction_id}/accept"]["post"]
    for code in ("401", "403", "404", "409", "422", "503"):
        assert _schema(accept, code) == ERROR_REF, code
    assert accept["security"] == [{"bearer": []}, {"session": []}]
    assert "operate" in accept["description"]
    # the service endpoints need nothing; everything else names its credentials
    assert "security" not in paths["/api/v1/healthz"]["get"]
    for path, item in paths.items():
        for method, op in item.items():
            if path.startswith("/api/v1") and path not in (
                "/api/v1/healthz",
                "/api/v1/readyz",
                "/api/v1/metrics",
            ):
                assert op.get("security"), f"{method} {path}"
                assert _schema(op, "401") == ERROR_REF
    # the streams are described
    assert "Last-Event-ID" in paths["/api/v1/stream"]["get"]["description"]
    assert "1008" in paths["/api/v1/stream"]["get"]["description"]


pytestmark = pytest.mark.timeout(120)
