"""REST API v1 against a real `satcompass serve` (uvicorn on 127.0.0.1, simulator-backed,
manual approval): the authorisation matrix, CSRF, JSON errors naming the field, the proposal
workflow with its audit trail, settings, the streams and the service endpoints."""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import httpx
import pytest

from tests.serving import ADMIN_PASSWORD, Server, serve, wait_until

PASSWORDS = {"viewer1": "viewer-password-1", "operator1": "operator-password-1"}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp: Path = tmp_path_factory.mktemp("api")
    with serve(tmp, env={"SATCOMPASS_APPROVAL": "manual"}) as s:
        for name, role in (("viewer1", "viewer"), ("operator1", "operator")):
            r = s.cli("user", "add", name, "--role", role, stdin=PASSWORDS[name] + "\n")
            assert r.returncode == 0, r.stderr
        yield s


@pytest.fixture(scope="module")
def tokens(server: Server) -> dict[str, str]:
    return {scope: server.token(scope) for scope in ("read", "operate", "admin")}


class Session:
    """A console session: the signed cookie plus the CSRF token the page carries."""

    def __init__(self, base: str, user: str, password: str) -> None:
        self.client = httpx.Client(base_url=base, timeout=10.0)
        r = self.client.post("/login", data={"name": user, "password": password})
        assert r.status_code == 303, r.text
        page = self.client.get("/").text
        m = re.search(
            r"X-CSRF-Token(?:&#34;|&quot;|\")\s*:\s*(?:&#34;|&quot;|\")([0-9a-f]{64})", page
        )
        assert m, "the console page carries the CSRF token"
        self.csrf = m.group(1)


@pytest.fixture(scope="module")
def sessions(server: Server) -> dict[str, Session]:
    return {
        "viewer": Session(server.base, "viewer1", PASSWORDS["viewer1"]),
        "operator": Session(server.base, "operator1", PASSWORDS["operator1"]),
        "admin": Session(server.base, "admin", ADMIN_PASSWORD),
    }


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


# Every route that changes something, with the level it needs and a body that is valid.
CHANGING = [
    ("POST", "/api/v1/corrections/999999/accept", None, "operate"),
    ("POST", "/api/v1/corrections/999999/reject", {"reason": "test"}, "operate"),
    ("POST", "/api/v1/corrections/override", {"value_deg": 0.5, "reason": "matrix"}, "operate"),
    ("POST", "/api/v1/corrections/clear", {"reason": "matrix"}, "operate"),
    ("POST", "/api/v1/alarms/no_such_alarm/ack", None, "operate"),
    ("POST", "/api/v1/sim/radar", {"on": False}, "operate"),
    ("PUT", "/api/v1/settings", {"method": "look"}, "admin"),
]
READING = ["/api/v1/heading", "/api/v1/status", "/api/v1/corrections", "/api/v1/actions",
           "/api/v1/satellites", "/api/v1/sim"]  # fmt: skip
LEVEL = {"viewer": 0, "read": 0, "operator": 1, "operate": 1, "admin": 2}


def test_anonymous_is_401_everywhere_but_service_endpoints(server: Server) -> None:
    for path in [*READING, "/api/v1/settings"]:
        r = httpx.get(server.base + path)
        assert r.status_code == 401, path
        assert r.json()["error"] == "unauthorized"
        assert r.headers["www-authenticate"] == "Bearer"
    for method, path, body, _ in CHANGING:
        r = httpx.request(method, server.base + path, json=body)
        assert r.status_code == 401, path
    r = httpx.get(server.base + "/api/v1/heading", headers={"Authorization": "Bearer nope"})
    assert r.status_code == 401 and "unknown or revoked" in r.json()["detail"]
    for path in ("/api/v1/healthz", "/api/v1/readyz", "/api/v1/metrics"):
        assert httpx.get(server.base + path).status_code == 200, path


@pytest.mark.parametrize("scope", ["read", "operate", "admin"])
def test_token_scopes_matrix(server: Server, tokens: dict[str, str], scope: str) -> None:
    h = bearer(tokens[scope])
    for path in READING:
        assert httpx.get(server.base + path, headers=h).status_code == 200, path
    r = httpx.get(server.base + "/api/v1/settings", headers=h)
    assert r.status_code == (200 if scope == "admin" else 403)
    for method, path, body, need in CHANGING:
        r = httpx.request(method, server.base + path, json=body, headers=h)
        if LEVEL[scope] < LEVEL[need]:
            assert r.status_code == 403, (scope, path, r.text)
            assert r.json()["error"] == "forbidden"
        else:
            assert r.status_code not in (401, 403), (scope, path, r.text)


@pytest.mark.parametrize("role", ["viewer", "operator", "admin"])
def test_session_roles_matrix_with_csrf(
    server: Server, sessions: dict[str, Session], role: str
) -> None:
    s = sessions[role]
    for path in READING:
        assert s.client.get(path).status_code == 200, path
    for method, path, body, need in CHANGING:
        # without the CSRF token: refused whatever the role
        r = s.client.request(method, path, json=body)
        assert r.status_code == 403, (role, path)
        if LEVEL[role] >= LEVEL[need]:
            assert r.json()["error"] == "csrf"
        # a wrong token is no better
        r = s.client.request(method, path, json=body, headers={"X-CSRF-Token": "0" * 64})
        assert r.status_code == 403
        # with it: allowed exactly when the role suffices
        r = s.client.request(method, path, json=body, headers={"X-CSRF-Token": s.csrf})
        if LEVEL[role] < LEVEL[need]:
            assert r.status_code == 403 and r.json()["error"] == "forbidden", (role, path)
        else:
            assert r.status_code not in (401, 403), (role, path, r.text)


def test_csrf_token_of_another_session_is_refused(sessions: dict[str, Session]) -> None:
    op, admin = sessions["operator"], sessions["admin"]
    r = op.client.post("/api/v1/corrections/clear", json={}, headers={"X-CSRF-Token": admin.csrf})
    assert r.status_code == 403 and r.json()["error"] == "csrf"


@pytest.mark.parametrize(
    ("path", "body", "field"),
    [
        ("/api/v1/corrections/override", {"value_deg": 180.5, "reason": "x"}, "value_deg"),
        ("/api/v1/corrections/override", {"value_deg": -180.0, "reason": "x"}, "value_deg"),
        ("/api/v1/corrections/override", {"value_deg": 1.0}, "reason"),
        ("/api/v1/corrections/override", {"value_deg": 1.0, "reason": "   "}, "reason"),
        ("/api/v1/corrections/override", {"value_deg": "abc", "reason": "x"}, "value_deg"),
        ("/api/v1/corrections/override", {"value_deg": 1, "reason": "x", "extra": 1}, "extra"),
        ("/api/v1/corrections/1/reject", {}, "reason"),
        ("/api/v1/sim/drive", {"heading_deg": 360.0}, "heading_deg"),
    ],
)
def test_invalid_input_is_422_naming_the_field(
    server: Server, tokens: dict[str, str], path: str, body: dict[str, object], field: str
) -> None:
    before = httpx.get(server.base + "/api/v1/heading", headers=bearer(tokens["read"])).json()
    r = httpx.post(server.base + path, json=body, headers=bearer(tokens["operate"]))
    assert r.status_code == 422, r.text
    err = r.json()
    assert err["error"] == "invalid" and err["field"] == field, err
    after = httpx.get(server.base + "/api/v1/heading", headers=bearer(tokens["read"])).json()
    assert after["mode"] == before["mode"] and after["correction_id"] == before["correction_id"]


def test_settings_validation_names_the_field(server: Server, tokens: dict[str, str]) -> None:
    h = bearer(tokens["admin"])
    r = httpx.put(server.base + "/api/v1/settings", json={"satellite": "Nowhere-1"}, headers=h)
    assert r.status_code == 422 and r.json()["field"] == "satellite"
    r = httpx.put(server.base + "/api/v1/settings", json={"thresholds": {"bogus": 1}}, headers=h)
    assert r.status_code == 422 and r.json()["field"] == "thresholds"
    assert "bogus" in r.json()["detail"]
    r = httpx.put(server.base + "/api/v1/settings", json={"method": "flat"}, headers=h)
    assert r.status_code == 422 and r.json()["field"] == "method"
    r = httpx.put(server.base + "/api/v1/settings", json={}, headers=h)
    assert r.status_code == 422
    ok = httpx.put(
        server.base + "/api/v1/settings", json={"thresholds": {"settle_s": 10}}, headers=h
    )
    assert ok.status_code == 200 and ok.json()["thresholds"]["settle_s"] == 10


def test_unknown_things_are_404(server: Server, tokens: dict[str, str]) -> None:
    h = bearer(tokens["operate"])
    r = httpx.get(server.base + "/api/v1/corrections/987654", headers=h)
    assert r.status_code == 404 and r.json()["error"] == "not_found"
    assert httpx.get(server.base + "/api/v1/nothing-here", headers=h).status_code == 404


def test_manual_proposal_accept_then_conflicts_and_audit(
    server: Server, tokens: dict[str, str]
) -> None:
    """The simulator locks within seconds; in manual mode the correction waits for an operator.
    Accepting it applies it (mode A); accepting or rejecting it again is a conflict."""
    read, op = bearer(tokens["read"]), bearer(tokens["operate"])

    def proposal() -> dict[str, object] | None:
        st = httpx.get(server.base + "/api/v1/status", headers=read).json()
        return st["proposal"]  # type: ignore[no-any-return]

    # the matrix may have left an override in force: clear it so a proposal can be made
    httpx.post(server.base + "/api/v1/corrections/clear", json={"reason": "test start"}, headers=op)
    p = wait_until(proposal, 60.0)
    pid = p["id"]
    row = httpx.get(server.base + f"/api/v1/corrections/{pid}", headers=read).json()
    assert row["status"] == "proposed" and row["ref_az_deg"] is not None
    assert len(row["results"]) == 3 and row["satellite_name"] == "Koreasat 5"
    r = httpx.post(server.base + f"/api/v1/corrections/{pid}/accept", headers=op)
    assert r.status_code == 200, r.text
    assert r.json()["action"]["author"] == "test-operate"
    heading = httpx.get(server.base + "/api/v1/heading", headers=read).json()
    assert heading["correction_id"] == pid and heading["mode"] == "A"
    assert heading["correction_deg"] == pytest.approx(p["value_deg"])
    assert (heading["reason"], heading["reason_text"]) == ("verified", "satellite-verified")
    assert heading["since"].endswith("Z")

    # the corrected heading goes back to the ACU over its own link (the simulated ACU reports
    # the heading it is given): within a second or so it uses the corrected, not the raw one
    def acu_uses_corrected() -> bool:
        sim = httpx.get(server.base + "/api/v1/sim", headers=read).json()
        now = httpx.get(server.base + "/api/v1/heading", headers=read).json()
        return (
            abs(sim["acu_heading_deg"] - now["heading_deg"]) < 0.3
            and abs(sim["acu_heading_deg"] - now["heading_raw_deg"]) > 0.5
        )

    wait_until(acu_uses_corrected, 10.0)
    assert (
        httpx.post(server.base + f"/api/v1/corrections/{pid}/accept", headers=op).status_code == 409
    )
    r = httpx.post(
        server.base + f"/api/v1/corrections/{pid}/reject", json={"reason": "late"}, headers=op
    )
    assert r.status_code == 409 and r.json()["error"] == "conflict"

    def applied_row() -> dict[str, object] | None:
        x = httpx.get(server.base + f"/api/v1/corrections/{pid}", headers=read).json()
        return x if x["status"] == "applied" else None  # type: ignore[no-any-return]

    row = wait_until(applied_row, 5.0)
    assert row["decided_by"] == "test-operate"
    actions = httpx.get(server.base + "/api/v1/actions?limit=20", headers=read).json()["items"]
    mine = [a for a in actions if a["action"] == "accept" and a["target_id"] == str(pid)]
    assert mine and mine[0]["author"] == "test-operate" and mine[0]["remote_addr"] == "127.0.0.1"


def test_override_sets_manual_mode_and_clear_returns(
    server: Server, tokens: dict[str, str]
) -> None:
    read, op = bearer(tokens["read"]), bearer(tokens["operate"])
    r = httpx.post(server.base + "/api/v1/corrections/override",
                   json={"value_deg": 3.25, "reason": "surveyed by theodolite"}, headers=op)  # fmt: skip
    assert r.status_code == 200
    h = httpx.get(server.base + "/api/v1/heading", headers=read).json()
    assert h["mode"] == "M" and h["correction_deg"] == pytest.approx(3.25)
    assert h["reason"] == "manual" and h["reason_text"].startswith("manual override since ")
    assert h["heading_deg"] == pytest.approx((h["heading_raw_deg"] + 3.25) % 360, abs=0.2)
    r = httpx.post(server.base + "/api/v1/corrections/clear", json={"reason": "done"}, headers=op)
    assert r.status_code == 200
    h = httpx.get(server.base + "/api/v1/heading", headers=read).json()
    assert h["mode"] in ("E", "A") and h["correction_deg"] != pytest.approx(3.25)


def test_corrections_paging_and_filters(server: Server, tokens: dict[str, str]) -> None:
    read = bearer(tokens["read"])
    # run alone, this test may come before the simulator's first proposal
    wait_until(
        lambda: httpx.get(server.base + "/api/v1/corrections", headers=read).json()["total"] >= 1,
        60.0,
    )
    # the live simulator keeps proposing: compare both queries over the same closed time range
    until = datetime.now(UTC).isoformat().replace("+00:00", "Z")
    all_ = httpx.get(
        server.base + "/api/v1/corrections", params={"limit": 1000, "until": until}, headers=read
    ).json()
    assert all_["total"] >= 1 and len(all_["items"]) == all_["total"]
    page = httpx.get(
        server.base + "/api/v1/corrections",
        params={"limit": 1, "offset": 0, "until": until},
        headers=read,
    ).json()
    assert len(page["items"]) == 1 and page["total"] == all_["total"]
    applied = httpx.get(server.base + "/api/v1/corrections?status=applied", headers=read).json()
    assert all(i["status"] == "applied" for i in applied["items"])
    future = httpx.get(server.base + "/api/v1/corrections?since=2100-01-01T00:00:00Z", headers=read)
    assert future.json() == {"items": [], "total": 0}
    bad = httpx.get(server.base + "/api/v1/corrections?limit=0", headers=read)
    assert bad.status_code == 422 and bad.json()["field"] == "limit"


def test_sse_stream_delivers_heading_and_status(server: Server, tokens: dict[str, str]) -> None:
    seen: dict[str, dict[str, object]] = {}
    headings = 0
    with httpx.stream("GET", server.base + "/api/v1/stream", headers=bearer(tokens["read"]),
                      timeout=10.0) as r:  # fmt: skip
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        event = None
        for line in r.iter_lines():
            if line.startswith("event:"):
                event = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and event:
                seen[event] = json.loads(line.split(":", 1)[1])
                headings += event == "heading"
                if headings >= 5 and "status" in seen:
                    break
    assert seen["heading"]["mode"] in "AEMV" and "heading_deg" in seen["heading"]
    assert seen["status"]["window"]["size"] == 10


def test_websocket_needs_credentials_and_streams(server: Server, tokens: dict[str, str]) -> None:
    import asyncio

    import websockets
    from websockets.exceptions import WebSocketException

    async def scenario() -> None:
        url = server.base.replace("http", "ws") + "/api/v1/ws"
        with pytest.raises(WebSocketException):
            async with websockets.connect(url) as ws:
                await asyncio.wait_for(ws.recv(), 2.0)
        async with websockets.connect(url + f"?token={tokens['read']}") as ws:
            kinds = set()
            for _ in range(20):
                msg = json.loads(await asyncio.wait_for(ws.recv(), 5.0))
                kinds.add(msg["event"])
                if {"heading", "status"} <= kinds:
                    break
            assert {"heading", "status"} <= kinds

    asyncio.run(scenario())


def test_metrics_are_prometheus_text(server: Server, tokens: dict[str, str]) -> None:
    r = httpx.get(server.base + "/api/v1/metrics", headers=bearer(tokens["read"]))
    assert r.headers["content-type"].startswith("text/plain")
    text = r.text
    for name in ("satcompass_source_up", "satcompass_engine_sentences_total",
                 "satcompass_stream_clients", "satcompass_heading_mode",
                 "satcompass_source_no_data_total", "satcompass_source_not_decoded_total"):  # fmt: skip
        assert f"# TYPE {name}" in text
    assert re.search(r'satcompass_source_up\{source="sim-compass"\} 1\.0', text)
    assert re.search(r"^satcompass_engine_sentences_total [1-9]", text, re.M)


def test_openapi_documents_the_api(server: Server) -> None:
    spec = httpx.get(server.base + "/openapi.json").json()
    for path in ("/api/v1/heading", "/api/v1/status", "/api/v1/corrections/override",
                 "/api/v1/settings", "/api/v1/stream"):  # fmt: skip
        assert path in spec["paths"]


def test_status_reference_azimuth_follows_the_satellite_setting(
    server: Server, tokens: dict[str, str]
) -> None:
    from app import geodesy

    read, admin = bearer(tokens["read"]), bearer(tokens["admin"])

    def reference_for(sat_lon: float) -> bool:
        st = httpx.get(server.base + "/api/v1/status", headers=read).json()
        pos = st["position"]
        if pos is None or st["reference_az_deg"] is None:
            return False
        want = geodesy.look_angle(pos["lat"], pos["lon"], sat_lon, pos["alt_m"] or 0.0)
        return bool(
            abs(st["reference_az_deg"] - want.azimuth_deg) < 0.01
            and abs(st["expected_elevation_deg"] - want.elevation_deg) < 0.01
        )

    wait_until(lambda: reference_for(113.0), 10.0)
    r = httpx.put(server.base + "/api/v1/settings", json={"satellite": "KS6"}, headers=admin)
    assert r.status_code == 200 and r.json()["satellite"]["lon_deg"] == 116.0
    try:
        wait_until(lambda: reference_for(116.0), 5.0)

        # the simulated ACU still reports KS5: the wrong-satellite gate names both
        def gate() -> str | None:
            b = httpx.get(server.base + "/api/v1/status", headers=read).json()["blocking"]
            return b and b["gate"]  # type: ignore[no-any-return]

        assert wait_until(lambda: gate() == "wrong_satellite", 10.0)
    finally:
        httpx.put(server.base + "/api/v1/settings", json={"satellite": "Koreasat 5"}, headers=admin)


def test_a_revoked_token_is_refused_within_a_second(server: Server) -> None:
    """Verified tokens are cached for TOKEN_CACHE_S (1 s) so the hot read does not ask the
    store each time; a revocation (here by the CLI, another process) still takes effect."""
    token = server.token("read", "soon-revoked")
    h = bearer(token)
    assert httpx.get(server.base + "/api/v1/heading", headers=h).status_code == 200
    listed = server.cli("token", "list", "--json")
    tid = next(t["id"] for t in json.loads(listed.stdout) if t["name"] == "soon-revoked")
    assert server.cli("token", "revoke", str(tid)).returncode == 0
    t0 = time.monotonic()
    wait_until(
        lambda: httpx.get(server.base + "/api/v1/heading", headers=h).status_code == 401, 3.0
    )
    assert time.monotonic() - t0 < 1.5
