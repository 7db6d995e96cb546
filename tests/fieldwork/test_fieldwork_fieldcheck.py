"""The published field check, end to end on a real server: a fixed target at a known true
azimuth measured from three vehicle headings (30°, 150°, 270°, turning at the same site),
each after the heading is satellite-verified again. The corrected heading's errors must be a
few tenths of a degree, and smaller than the bare compass's (the simulated compass deviates by
about 1.5°, 2.3° and −0.8° at those headings). About 30 s: the vehicle has to turn twice."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from app.geodesy import wrap180
from tests.fieldwork_support import scenario, serving_scenario
from tests.serving import Server, wait_until

STAY_S = 10  # per heading; the heading is satellite-verified about 5 s after the vehicle stops
HEADINGS = (30.0, 150.0, 270.0)
KNOWN_AZ = 100.0

SCENARIO = scenario(
    "fieldwork-check",
    "the field check: one site, three headings",
    [
        {"heading_deg": HEADINGS[0], "stay_s": STAY_S},
        {"heading_deg": HEADINGS[1], "drive_s": 3, "stay_s": STAY_S},
        {"heading_deg": HEADINGS[2], "drive_s": 3, "stay_s": math.inf},
    ],
)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving_scenario(tmp_path_factory, "fieldcheck", SCENARIO) as s:
        yield s


def test_field_check_from_three_headings(server: Server) -> None:
    c = httpx.Client(
        base_url=server.base,
        headers={"Authorization": f"Bearer {server.token('operate')}"},
        timeout=10.0,
    )
    vid = c.post("/api/v1/verifications", json={"target": "lighthouse", "azimuth_deg": KNOWN_AZ})
    assert vid.status_code == 201, vid.text
    v_id = vid.json()["id"]
    used: set[int] = set()
    entries: list[dict[str, Any]] = []
    for i, heading in enumerate(HEADINGS):

        def verified_here(i: int = i) -> dict[str, Any] | None:
            truth = c.get("/api/v1/sim").json()
            h = c.get("/api/v1/heading").json()
            fresh = h["mode"] == "A" and h["correction_id"] not in used
            return {"truth": truth, "h": h} if truth["deployment"] == i and fresh else None

        got = wait_until(verified_here, STAY_S + 8.0)
        time.sleep(1.0)  # a second of headings with this correction to average
        truth = c.get("/api/v1/sim").json()
        assert truth["deployment"] == i and truth["heading_deg"] == pytest.approx(heading)
        relative = (KNOWN_AZ - truth["heading_deg"]) % 360.0  # what a perfect radar measures
        r = c.post(f"/api/v1/verifications/{v_id}/entries", json={"relative_deg": relative})
        assert r.status_code == 201, r.text
        entries.append(r.json()["entries"][-1])
        used.add(got["h"]["correction_id"])
    v = c.get(f"/api/v1/verifications/{v_id}").json()
    assert [e["id"] for e in v["entries"]] == [e["id"] for e in entries]
    errors = [e["error_deg"] for e in entries]
    compass = [e["compass_error_deg"] for e in entries]
    for e, heading in zip(entries, HEADINGS, strict=True):
        assert abs(wrap180(e["heading_deg"] - heading)) < 0.5, e
        assert e["mode"] == "A"
        assert e["true_deg"] == pytest.approx(
            (e["heading_deg"] + e["relative_deg"]) % 360.0, abs=0.001
        )  # each figure carries 0.001° (docs/api.md)
    assert max(abs(x) for x in errors) < 0.5, errors
    sm = v["summary"]
    assert sm["headings"] == 3 and sm["used"] == 3
    assert sm["max_abs_error_deg"] == pytest.approx(max(abs(x) for x in errors), abs=0.001)
    assert sm["rms_error_deg"] == pytest.approx(
        math.sqrt(sum(x * x for x in errors) / 3), abs=0.001
    )
    assert sm["compass_max_abs_error_deg"] == pytest.approx(max(abs(x) for x in compass), abs=0.001)
    # the correction beats the bare compass
    assert sm["max_abs_error_deg"] < sm["compass_max_abs_error_deg"]
    assert sm["compass_max_abs_error_deg"] > 1.0
    assert sm["within_published"] == (sm["max_abs_error_deg"] <= 0.26)
    assert "at least three" not in sm["summary"]
    print(f"field check: errors {errors}, compass {compass}")  # figures for docs/fieldwork.md
    c.close()
