"""The field-work and deviation answers as the API promises them: each has its response model in
/openapi.json (on the status it answers), validates against it, and carries numbers by the
wire rule of /heading (app/api/wire.py: 0.001° for angles, times to the millisecond). A real
`satcompass serve` (simulate mode) on 127.0.0.1."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from app.api import models as m
from tests.serving import Server, serve, wait_until


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serve(tmp_path_factory.mktemp("fieldwork-answers")) as s:
        yield s


def _decimals(v: float) -> int:
    text = repr(v)
    return len(text.split(".")[1]) if "." in text and "e" not in text else 0


def _too_fine(data: Any, key: str = "") -> list[str]:
    """Numbers with more decimals than the wire rule keeps for their key."""
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in _too_fine(v, k)]
    if isinstance(data, list):
        return [p for v in data for p in _too_fine(v, key)]
    if isinstance(data, float):
        limit = 7 if key in ("lat", "lon") or key.endswith(("_lat", "_lon")) else 3
        if key.endswith("_deg") or key.endswith(("_s", "_m")) or key in ("t", "lat", "lon"):
            return [f"{key}={data!r}"] if _decimals(data) > limit else []
        if key.endswith("_at"):
            return [f"{key}={data!r}"] if _decimals(data) > 3 else []
    return []


def test_field_work_and_deviation_answers_have_models_and_wire_rounding(server: Server) -> None:
    c = httpx.Client(
        base_url=server.base + "/api/v1",
        headers={"Authorization": f"Bearer {server.token('operate', 'answers')}"},
        timeout=30.0,
    )
    wait_until(lambda: c.get("/heading").json()["heading_deg"] is not None, 60.0)
    answers: list[tuple[type[m._Model], dict[str, Any]]] = []
    bearing = c.post("/bearing", json={"relative_deg": 12.3456})
    answers.append((m.Bearing, bearing.json()))
    batch = c.post("/bearing/batch", json={"items": [{"relative_deg": 1.1}, {"relative_deg": 2.2}]})
    answers.append((m.BearingBatch, batch.json()))
    survey = c.post("/surveys", json={"position": "roof", "duration_s": 1.0})
    assert survey.status_code == 201, survey.text
    sid = survey.json()["id"]
    assert c.post(f"/surveys/{sid}/record", json={"state": "compass only"}).status_code == 202
    got = wait_until(lambda: (s := c.get(f"/surveys/{sid}").json())["readings"] and s, 30.0)
    answers += [
        (m.Survey, survey.json()),
        (m.Survey, got),
        (m.SurveyList, c.get("/surveys").json()),
    ]
    v = c.post("/verifications", json={"target": "mast", "azimuth_deg": 100.0})
    assert v.status_code == 201, v.text
    vid = v.json()["id"]
    entry = c.post(f"/verifications/{vid}/entries", json={"relative_deg": 33.3333, "average_s": 0})
    assert entry.status_code == 201, entry.text
    answers += [
        (m.Verification, entry.json()),
        (m.VerificationList, c.get("/verifications").json()),
    ]
    answers.append((m.Deviation, c.get("/deviation").json()))
    reset = c.post("/deviation/reset", json={"reason": "compass moved"})
    answers.append((m.DeviationReset, reset.json()))
    for model, data in answers:
        model.model_validate(data)
        assert _too_fine(data) == [], (model.__name__, _too_fine(data)[:5])
    e = entry.json()["entries"][-1]
    assert isinstance(e["t"], float) and e["t_iso"].endswith("Z")  # UNIX with its ISO twin
    reading = got["readings"][0]
    assert isinstance(reading["created_at"], float) and reading["created_at_iso"].endswith("Z")

    spec = httpx.get(server.base + "/openapi.json").json()
    ref = "#/components/schemas/{}"
    for path, method, code, model in [
        ("/api/v1/bearing/batch", "post", "200", "BearingBatch"),
        ("/api/v1/surveys", "post", "201", "Survey"),
        ("/api/v1/surveys/{survey_id}/record", "post", "202", "Survey"),
        ("/api/v1/verifications/{verification_id}/entries", "post", "201", "Verification"),
        ("/api/v1/deviation", "get", "200", "Deviation"),
        ("/api/v1/deviation/reset", "post", "200", "DeviationReset"),
    ]:
        schema = spec["paths"][path][method]["responses"][code]["content"]["application/json"]
        assert schema["schema"] == {"$ref": ref.format(model)}, (path, schema)
