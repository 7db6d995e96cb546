"""Field work over the REST API against a real `satcompass serve` (simulator, compass mounted
next to the radar units, radar stages 3 s apart): who may do what, 422 naming the field, the
bearing service against an independent computation from /heading, a verification, and an
installation survey that sees the simulated radar power up. CSV exports parsed back."""

from __future__ import annotations

import csv
import io
import re
import time
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx
import pytest
from geographiclib.geodesic import Geodesic

from app.geodesy import wrap180, wrap360
from tests.fieldwork_support import near_radar, serving_scenario
from tests.serving import Server, wait_until

SCENARIO = near_radar(
    "fieldwork-api",
    "API tests: parked, compass next to the radar units, quick radar stages",
    radar=(3.0, 6.0),
)

# near_radar: the compass moves 2.5° at power, 3.5° more rotating, 4.6° more radiating
EXPECTED_SHIFTS = [2.5, 6.0, 10.6]
PASSWORD = "fieldwork-viewer-1"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving_scenario(tmp_path_factory, "fieldwork-api", SCENARIO) as s:
        r = s.cli("user", "add", "viewer1", "--role", "viewer", stdin=PASSWORD + "\n")
        assert r.returncode == 0, r.stderr
        yield s


@pytest.fixture(scope="module")
def clients(server: Server) -> Iterator[dict[str, httpx.Client]]:
    out = {
        scope: httpx.Client(
            base_url=server.base,
            headers={"Authorization": f"Bearer {server.token(scope)}"},
            timeout=10.0,
        )
        for scope in ("read", "operate")
    }
    out["anonymous"] = httpx.Client(base_url=server.base, timeout=10.0)
    yield out
    for c in out.values():
        c.close()


def valid_heading(c: httpx.Client, mode: str | None = None) -> dict[str, Any]:
    def get() -> dict[str, Any] | None:
        h: dict[str, Any] = c.get("/api/v1/heading").json()
        ok = h["heading_deg"] is not None and (mode is None or h["mode"] == mode)
        return h if ok else None

    got: dict[str, Any] = wait_until(get, 30.0)
    return got


def settled(c: httpx.Client, hold_s: float = 1.5) -> dict[str, Any]:
    """A satellite-verified heading whose correction has not changed for ``hold_s``."""
    seen: dict[str, Any] = {"cid": None, "since": 0.0}

    def get() -> dict[str, Any] | None:
        h = valid_heading(c, mode="A")
        if h["correction_id"] != seen["cid"]:
            seen.update(cid=h["correction_id"], since=time.monotonic())
            return None
        return h if time.monotonic() - seen["since"] >= hold_s else None

    got: dict[str, Any] = wait_until(get, 40.0)
    return got


def field_of(r: httpx.Response) -> str:
    assert r.status_code == 422, (r.status_code, r.text)
    body = r.json()
    assert body["error"] == "invalid"
    return str(body.get("field"))


# --------------------------------------------------------------------------------------------
# authorisation


ROUTES_READ = ["/api/v1/surveys", "/api/v1/verifications", "/api/v1/surveys.csv"]
ROUTES_OPERATE = [
    ("/api/v1/surveys", {"position": "roof", "duration_s": 1}),
    ("/api/v1/surveys/1/record", {"state": "compass only"}),
    ("/api/v1/surveys/1/finish", None),
    ("/api/v1/verifications", {"target": "t", "azimuth_deg": 1.0}),
    ("/api/v1/verifications/1/entries", {"relative_deg": 1.0}),
    ("/api/v1/verifications/1/entries/1/exclude", {"reason": "x"}),
    ("/api/v1/verifications/1/finish", None),
]


def test_who_may_do_what(server: Server, clients: dict[str, httpx.Client]) -> None:
    anon, read = clients["anonymous"], clients["read"]
    for path in ROUTES_READ:
        assert anon.get(path).status_code == 401, path
        assert read.get(path).status_code == 200, path
    for path, body in [*ROUTES_OPERATE, ("/api/v1/bearing", {"relative_deg": 1.0})]:
        r = anon.post(path, json=body)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer", path
    # a read token asks for bearings (fire control) but runs no survey or verification
    valid_heading(read)
    assert read.post("/api/v1/bearing", json={"relative_deg": 10.0}).status_code == 200
    got = read.post("/api/v1/bearing/batch", json={"items": [{"relative_deg": 1.0}]})
    assert got.status_code == 200 and got.json()["count"] == 1
    for path, body in ROUTES_OPERATE:
        r = read.post(path, json=body)
        assert r.status_code == 403 and r.json()["error"] == "forbidden", path
    # a console session: a POST, even a bearing, needs its CSRF token
    with httpx.Client(base_url=server.base, timeout=10.0) as s:
        assert s.post("/login", data={"name": "viewer1", "password": PASSWORD}).status_code == 303
        page = s.get("/").text
        m = re.search(
            r"X-CSRF-Token(?:&#34;|&quot;|\")\s*:\s*(?:&#34;|&quot;|\")([0-9a-f]{64})", page
        )
        assert m
        no_csrf = s.post("/api/v1/bearing", json={"relative_deg": 10.0})
        assert no_csrf.status_code == 403 and no_csrf.json()["error"] == "csrf"
        ok = s.post("/api/v1/bearing", json={"relative_deg": 10.0},
                    headers={"X-CSRF-Token": m.group(1)})  # fmt: skip
        assert ok.status_code == 200
        refused = s.post("/api/v1/surveys", json={"position": "roof"},
                         headers={"X-CSRF-Token": m.group(1)})  # fmt: skip
        assert refused.status_code == 403  # a viewer does not run surveys
        # ... nor in the console: it sees the pages, and every POST is refused
        assert s.get("/survey").status_code == 200 and s.get("/verify").status_code == 200
        assert "Start survey" not in s.get("/survey").text
        for path in ("/survey", "/verify", "/survey/1/record", "/verify/1/entries"):
            form = {"csrf_token": m.group(1), "position": "roof", "target": "t"}
            assert s.post(path, data=form).status_code == 403, path


# --------------------------------------------------------------------------------------------
# the bearing service


def test_bearing_is_heading_plus_relative(clients: dict[str, httpx.Client]) -> None:
    c = clients["read"]
    for relative in (123.4, -30.0, 359.9, 0.0):
        h = valid_heading(c)
        b = c.post("/api/v1/bearing", json={"relative_deg": relative, "time": h["time"]})
        assert b.status_code == 200, b.text
        got = b.json()
        # the heading of that very sample (its ISO time is truncated to the millisecond)
        assert got["heading_source"] == "sample"
        assert got["heading_deg"] == pytest.approx(
            h["heading_deg"], abs=0.0005
        )  # /heading rounded to 0.001°
        assert got["true_deg"] == pytest.approx(wrap360(h["heading_deg"] + relative), abs=0.0005)
        assert 0.0 <= got["true_deg"] < 360.0
        assert (got["mode"], got["correction_id"]) == (h["mode"], h["correction_id"])
        assert got["correction_deg"] == pytest.approx(h["correction_deg"], abs=0.0005)
        assert got["heading_time"] == h["time"] and got["time"] == h["time"]
    # without a time: the heading sent now, and that heading is the one at its own time
    now = c.post("/api/v1/bearing", json={"relative_deg": 200.0}).json()
    assert now["heading_source"] == "latest" and now["time"] is None
    assert now["true_deg"] == pytest.approx(wrap360(now["heading_deg"] + 200.0), abs=1e-9)
    again = c.post("/api/v1/bearing", json={"relative_deg": 200.0, "time": now["heading_time"]})
    assert again.json()["heading_deg"] == pytest.approx(now["heading_deg"], abs=1e-9)
    assert set(now) >= {"true_deg", "heading_deg", "heading_time", "correction_id",
                        "correction_deg", "mode", "uncertainty_deg"}  # fmt: skip


def test_bearing_between_samples_lies_between_them(clients: dict[str, httpx.Client]) -> None:
    c = clients["read"]
    h1 = valid_heading(c)
    t1 = datetime.fromisoformat(h1["time"].replace("Z", "+00:00"))
    mid = (t1 - timedelta(milliseconds=50)).isoformat(timespec="milliseconds")
    mid = mid.replace("+00:00", "Z")
    got = c.post("/api/v1/bearing", json={"relative_deg": 0.0, "time": mid}).json()
    assert got["heading_source"] in ("interpolated", "sample")
    assert abs(wrap180(got["heading_deg"] - h1["heading_deg"])) < 2.0  # parked: close by
    assert got["heading_time"] == mid


def test_bearing_batch_one_picture(clients: dict[str, httpx.Client]) -> None:
    c = clients["read"]
    h = valid_heading(c)
    items = [
        {"relative_deg": 0.0, "time": h["time"]},
        {"relative_deg": 90.0},
        {"relative_deg": 359.9, "time": h["time"]},
        {"relative_deg": -180.0, "time": h["time"]},
    ]
    r = c.post("/api/v1/bearing/batch", json={"items": items})
    assert r.status_code == 200, r.text
    got = r.json()["items"]
    assert len(got) == 4
    # /heading and the bearings are rounded to 0.001° (docs/api.md)
    assert got[0]["true_deg"] == pytest.approx(h["heading_deg"], abs=0.0005)
    assert got[1]["true_deg"] == pytest.approx(wrap360(got[1]["heading_deg"] + 90.0))
    assert got[2]["true_deg"] == pytest.approx(wrap360(h["heading_deg"] + 359.9), abs=0.0005)
    assert got[3]["true_deg"] == pytest.approx(wrap360(h["heading_deg"] - 180.0), abs=0.0005)


def test_bearing_bad_input_names_the_field(clients: dict[str, httpx.Client]) -> None:
    c = clients["read"]
    h = valid_heading(c)
    old = (datetime.now(UTC) - timedelta(seconds=120)).isoformat()
    future = (datetime.now(UTC) + timedelta(hours=1)).isoformat()
    cases: list[tuple[dict[str, Any], str]] = [
        ({"relative_deg": 360.0}, "relative_deg"),
        ({"relative_deg": -180.5}, "relative_deg"),
        ({"relative_deg": "north"}, "relative_deg"),
        ({}, "relative_deg"),
        ({"relative_deg": 1.0, "time": "yesterday"}, "time"),
        ({"relative_deg": 1.0, "time": old}, "time"),
        ({"relative_deg": 1.0, "time": future}, "time"),
        ({"relative_deg": 1.0, "unknown": 1}, "unknown"),
    ]
    for body, field in cases:
        assert field_of(c.post("/api/v1/bearing", json=body)) == field, body
    r = c.post("/api/v1/bearing", json={"relative_deg": 1.0, "time": old})
    assert "older than the heading history" in r.json()["detail"]
    batch: list[tuple[Any, str]] = [
        ([{"relative_deg": 1.0}, {"relative_deg": 400.0}], "items.1.relative_deg"),
        ([{"relative_deg": 1.0}, {"relative_deg": 2.0}, {"relative_deg": 3.0, "time": old}],
         "items.2.time"),
        ([{"relative_deg": 1.0}] * 501, "items"),
        ([], "items"),
    ]  # fmt: skip
    for items, field in batch:
        assert field_of(c.post("/api/v1/bearing/batch", json={"items": items})) == field
    assert h["heading_deg"] is not None


# --------------------------------------------------------------------------------------------
# verification


def test_verification_by_azimuth_and_by_position(clients: dict[str, httpx.Client]) -> None:
    c = clients["operate"]
    stable = settled(c)  # a satellite-verified correction is applied, and stays
    truth = c.get("/api/v1/sim").json()
    true_heading = truth["heading_deg"]
    r = c.post("/api/v1/verifications", json={"target": "lighthouse", "azimuth_deg": 100.0})
    assert r.status_code == 201, r.text
    vid = r.json()["id"]
    relative = wrap360(100.0 - true_heading)  # what a perfect radar would measure
    r = c.post(f"/api/v1/verifications/{vid}/entries", json={"relative_deg": relative})
    assert r.status_code == 201, r.text
    e = r.json()["entries"][-1]
    assert e["known_az_deg"] == 100.0 and e["mode"] == "A"
    assert e["average_s"] == 1.0 and 1 <= e["samples"] <= 13
    if e["correction_id"] == stable["correction_id"]:  # (not refined in the last second)
        assert e["samples"] >= 7  # 1 s of a 10 Hz compass, one correction throughout
    # (answers carry 0.001°, docs/api.md: sums of rounded values agree to that)
    assert e["true_deg"] == pytest.approx(wrap360(e["heading_deg"] + relative), abs=0.001)
    assert e["error_deg"] == pytest.approx(wrap180(e["true_deg"] - 100.0))
    assert e["compass_error_deg"] == pytest.approx(
        wrap180(wrap360(e["heading_raw_deg"] + relative) - 100.0), abs=0.001
    )
    assert abs(e["error_deg"]) < 0.5  # the corrected heading is right to a few tenths
    # a single heading at a given time: exactly that sample's
    h = valid_heading(c)
    r = c.post(
        f"/api/v1/verifications/{vid}/entries",
        json={"relative_deg": relative, "time": h["time"], "average_s": 0},
    )
    e2 = r.json()["entries"][-1]
    assert (e2["samples"], e2["average_s"]) == (1, 0.0)
    assert e2["heading_deg"] == pytest.approx(h["heading_deg"], abs=0.0005)
    # leaving an entry out needs a reason, and changes the summary
    assert field_of(c.post(f"/api/v1/verifications/{vid}/entries/{e2['id']}/exclude",
                           json={})) == "reason"  # fmt: skip
    r = c.post(f"/api/v1/verifications/{vid}/entries/{e2['id']}/exclude", json={"reason": "test"})
    assert r.status_code == 200 and r.json()["summary"]["used"] == 1
    sm = r.json()["summary"]
    assert sm["max_abs_error_deg"] == pytest.approx(abs(e["error_deg"]))
    assert sm["published_max_error_deg"] == 0.26
    # the CSV has every entry with what was computed
    got = c.get(f"/api/v1/verifications/{vid}.csv")
    assert got.status_code == 200 and got.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(got.text)))
    assert [int(row["entry_id"]) for row in rows] == [e["id"], e2["id"]]
    assert float(rows[0]["error_deg"]) == pytest.approx(e["error_deg"], abs=0.001)
    assert rows[1]["excluded"] == "yes"
    # finished: no more entries
    assert c.post(f"/api/v1/verifications/{vid}/finish").status_code == 200
    late = c.post(f"/api/v1/verifications/{vid}/entries", json={"relative_deg": 1.0})
    assert late.status_code == 409
    # a target given by position 8 km away: its azimuth from the GPS position, each entry
    g = Geodesic.WGS84.Direct(truth["lat_deg"], truth["lon_deg"], 123.4, 8000.0)
    r = c.post("/api/v1/verifications",
               json={"target": "buoy", "lat": g["lat2"], "lon": g["lon2"]})  # fmt: skip
    assert r.status_code == 201 and r.json()["by_position"] is True
    pid = r.json()["id"]
    r = c.post(f"/api/v1/verifications/{pid}/entries", json={"relative_deg": 81.4})
    assert r.status_code == 201, r.text
    ep = r.json()["entries"][-1]
    assert ep["known_az_deg"] == pytest.approx(123.4, abs=0.05)  # GPS noise: metres at 8 km
    assert ep["distance_m"] == pytest.approx(8000.0, abs=20.0)
    listed = c.get("/api/v1/verifications").json()
    assert listed["total"] >= 2 and listed["items"][0]["id"] == pid


def test_verification_bad_input(clients: dict[str, httpx.Client]) -> None:
    c = clients["operate"]
    old = (datetime.now(UTC) - timedelta(seconds=120)).isoformat()
    for body, field in [
        ({"target": "t", "azimuth_deg": 10.0, "lat": 1.0, "lon": 2.0}, "azimuth_deg"),
        ({"target": "t", "lat": 37.0}, "lon"),
        ({"target": "t"}, "azimuth_deg"),
        ({"target": "t", "azimuth_deg": 360.0}, "azimuth_deg"),
        ({"target": "t", "lat": 91.0, "lon": 0.0}, "lat"),
        ({"target": "", "azimuth_deg": 1.0}, "target"),
    ]:
        assert field_of(c.post("/api/v1/verifications", json=body)) == field, body
    vid = c.post("/api/v1/verifications", json={"target": "t", "azimuth_deg": 1.0}).json()["id"]
    for body, field in [
        ({"relative_deg": 360.0}, "relative_deg"),
        ({"relative_deg": 1.0, "time": old}, "time"),
        ({"relative_deg": 1.0, "average_s": 11}, "average_s"),
    ]:
        assert field_of(c.post(f"/api/v1/verifications/{vid}/entries", json=body)) == field
    assert c.get("/api/v1/verifications/999999").status_code == 404
    assert (
        c.post("/api/v1/verifications/999999/entries", json={"relative_deg": 1}).status_code == 404
    )
    assert c.get("/api/v1/verifications/0").status_code == 422


# --------------------------------------------------------------------------------------------
# installation survey (last: it powers the simulated radar up)


def test_survey_bad_input(clients: dict[str, httpx.Client]) -> None:
    c = clients["operate"]
    for body, field in [
        ({}, "position"),
        ({"position": "roof", "states": ["only one"]}, "states"),
        ({"position": "roof", "states": ["a", "A"]}, "states"),
        ({"position": "roof", "duration_s": 0.5}, "duration_s"),
        ({"position": "roof", "threshold_deg": 0}, "threshold_deg"),
        ({"position": "roof", "colour": "red"}, "colour"),
    ]:
        assert field_of(c.post("/api/v1/surveys", json=body)) == field, body
    sid = c.post("/api/v1/surveys", json={"position": "roof", "duration_s": 1}).json()["id"]
    assert field_of(c.post(f"/api/v1/surveys/{sid}/record", json={"state": "dancing"})) == "state"
    assert field_of(c.post(f"/api/v1/surveys/{sid}/record", json={})) == "state"
    assert c.post("/api/v1/surveys/999999/record", json={"state": "x"}).status_code == 404
    assert c.get("/api/v1/surveys/999999").status_code == 404
    assert c.post(f"/api/v1/surveys/{sid}/finish").status_code == 200
    late = c.post(f"/api/v1/surveys/{sid}/record", json={"state": "compass only"})
    assert late.status_code == 409 and late.json()["error"] == "conflict"


def _record(c: httpx.Client, sid: int, state: str) -> None:
    r = c.post(f"/api/v1/surveys/{sid}/record", json={"state": state})
    assert r.status_code == 202, r.text
    assert r.json()["recording"]["state"] == state

    def done() -> bool:
        s = c.get(f"/api/v1/surveys/{sid}").json()
        return s["recording"] is None and any(
            row["state"] == state and row["recorded"] for row in s["report"]["rows"]
        )

    wait_until(done, 10.0)


def _stage(c: httpx.Client, stage: str) -> None:
    wait_until(lambda: stage in c.get("/api/v1/sim").json()["radar"], 10.0)


def test_survey_sees_the_radar_power_up(clients: dict[str, httpx.Client]) -> None:
    c = clients["operate"]
    valid_heading(c)
    r = c.post("/api/v1/surveys", json={"position": "next to the radar units", "duration_s": 2})
    assert r.status_code == 201, r.text
    s = r.json()
    sid = s["id"]
    assert s["states"] == ["compass only", "radar power on", "antenna rotating", "radiating"]
    assert s["report"]["verdict"] == "incomplete"
    r = c.post(f"/api/v1/surveys/{sid}/record", json={"state": "compass only"})
    assert r.status_code == 202 and r.json()["recording"]["duration_s"] == 2.0
    # one compass, one recording at a time; a survey being recorded is not finished
    busy = c.post(f"/api/v1/surveys/{sid}/record", json={"state": "radiating"})
    assert busy.status_code == 409 and "being recorded" in busy.json()["detail"]
    assert c.post(f"/api/v1/surveys/{sid}/finish").status_code == 409
    wait_until(lambda: c.get(f"/api/v1/surveys/{sid}").json()["recording"] is None, 10.0)
    try:
        assert c.post("/api/v1/sim/radar", json={"on": True}).status_code == 200
        t_on = time.monotonic()
        _stage(c, "power")
        _record(c, sid, "radar power on")
        _stage(c, "rotating")
        _record(c, sid, "antenna rotating")
        _stage(c, "radiating")
        _record(c, sid, "radiating")
        assert time.monotonic() - t_on < 20.0
    finally:
        c.post("/api/v1/sim/radar", json={"on": False})
    s = c.get(f"/api/v1/surveys/{sid}").json()
    rows = s["report"]["rows"]
    for row in rows:
        assert 15 <= row["samples"] <= 25, row  # 2 s of a 10 Hz compass
        assert row["std_deg"] < 1.0
    shifts = [row["shift_deg"] for row in rows[1:]]
    print("survey:", [(r["state"], r["samples"], r["std_deg"], r["shift_deg"]) for r in rows])
    assert shifts == pytest.approx(EXPECTED_SHIFTS, abs=0.4), shifts
    for row in rows[1:]:  # the report's shift is the wrap-aware difference of the means
        assert row["shift_deg"] == pytest.approx(
            wrap180(row["mean_deg"] - rows[0]["mean_deg"]), abs=0.002
        )  # each figure carries 0.001°
    rep = s["report"]
    assert rep["max_error_deg"] == pytest.approx(10.6, abs=0.4)
    assert rep["worst_state"] == "radiating" and rep["verdict"] == "relocate"
    assert rep["recommendation"].startswith("Relocate the compass")
    assert c.post(f"/api/v1/surveys/{sid}/finish").json()["status"] == "finished"
    # CSV: one row per state with the same figures
    got = c.get(f"/api/v1/surveys/{sid}.csv")
    assert got.status_code == 200 and got.headers["content-type"].startswith("text/csv")
    assert "attachment" in got.headers["content-disposition"]
    table = list(csv.DictReader(io.StringIO(got.text)))
    assert [row["state"] for row in table] == s["states"]
    assert [float(row["shift_deg"]) for row in table[1:]] == pytest.approx(shifts, abs=0.001)
    assert {row["verdict"] for row in table} == {"relocate"}
    everything = list(csv.DictReader(io.StringIO(c.get("/api/v1/surveys.csv").text)))
    assert sum(1 for row in everything if int(row["survey_id"]) == sid) == 4
    listed = c.get("/api/v1/surveys", params={"limit": 1}).json()
    assert listed["items"][0]["id"] == sid and listed["total"] >= 1  # other tests may add more
    # every step is an operator action
    actions = c.get("/api/v1/actions", params={"limit": 50}).json()["items"]
    mine = [a["action"] for a in actions if a["target_id"] == str(sid)]
    assert mine.count("survey.record") == 4 and "survey.start" in mine and "survey.finish" in mine
