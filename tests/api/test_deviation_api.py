"""The deviation curve against a real `satcompass serve` (uvicorn on 127.0.0.1, simulator-backed,
manual approval), its database seeded with samples of a known curve before the start:

- GET /api/v1/deviation: read for every scope, 401 anonymous; coefficients, quality, samples
  with residuals, the curve every 5°; the estimate the engine applied at start (mode E);
- POST /api/v1/deviation/reset: needs operate, a reason; excludes every sample, is recorded as
  an action, and the curve becomes insufficient;
- the console page /deviation for a viewer (no reset button, POST refused) and an operator
  (button, a confirmation step, then the reset).

The tests run in file order; each relies only on the ones before it (under xdist they may be
spread over two servers, one per worker: each test holds on either)."""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from app.store import Store
from tests.serving import ADMIN_PASSWORD, Server, serve, wait_until

K = (0.9, 1.7, -1.2, 0.6, 0.4)
HEADINGS = [8.0 + 29.0 * i for i in range(12)]
PASSWORDS = {"viewer2": "viewer-password-2", "operator2": "operator-password-2"}


def curve(c: float) -> float:
    r = math.radians(c)
    return (
        K[0]
        + K[1] * math.sin(r)
        + K[2] * math.cos(r)
        + K[3] * math.sin(2 * r)
        + K[4] * math.cos(2 * r)
    )


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp: Path = tmp_path_factory.mktemp("deviation")
    db = tmp / "satcompass.db"
    store = Store(db)
    now = time.time()
    for i, h in enumerate(HEADINGS):
        store.add_deviation_sample(
            t=now - 86400.0 * (30 - i),
            compass_deg=h,
            correction_deg=curve(h) + 0.03 * (-1) ** i,
            deployment_id=str(i),
        )
    # older than the default 365 days: left out of the fit
    store.add_deviation_sample(t=now - 400 * 86400.0, compass_deg=10.0, correction_deg=9.0)
    store.close()
    with serve(tmp, db=db, env={"SATCOMPASS_APPROVAL": "manual"}) as s:
        for name, role in (("viewer2", "viewer"), ("operator2", "operator")):
            r = s.cli("user", "add", name, "--role", role, stdin=PASSWORDS[name] + "\n")
            assert r.returncode == 0, r.stderr
        yield s


@pytest.fixture(scope="module")
def tokens(server: Server) -> dict[str, str]:
    return {scope: server.token(scope) for scope in ("read", "operate", "admin")}


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


class Session:
    def __init__(self, base: str, user: str, password: str) -> None:
        self.client = httpx.Client(base_url=base, timeout=10.0)
        r = self.client.post("/login", data={"name": user, "password": password})
        assert r.status_code == 303, r.text
        page = self.client.get("/deviation").text
        m = re.search(r'name="csrf_token" value="([0-9a-f]{64})"', page)
        assert m, "the page carries the CSRF token"
        self.csrf = m.group(1)


def test_read_needs_credentials_and_gives_the_learned_curve(
    server: Server, tokens: dict[str, str]
) -> None:
    url = server.base + "/api/v1/deviation"
    r = httpx.get(url)
    assert r.status_code == 401 and r.json()["error"] == "unauthorized"
    for scope in ("read", "operate", "admin"):
        assert httpx.get(url, headers=bearer(tokens[scope])).status_code == 200, scope
    d = httpx.get(url, headers=bearer(tokens["read"])).json()
    assert d["quality"] == "good", d["reason"]
    assert d["n"] == 12 and d["quadrants"] == 4 and len(d["samples"]) == 12  # the old one aged out
    got = [d["coefficients"][k] for k in "ABCDE"]
    assert max(abs(a - b) for a, b in zip(got, K, strict=True)) < 0.05
    assert 0.0 < d["rms_deg"] < 0.05 and d["condition"] < 2.0
    assert "true heading − compass heading" in d["sign_convention"]
    for s in d["samples"]:
        assert (
            abs(s["correction_deg"] - s["predicted_deg"] - s["residual_deg"]) < 0.0015
        )  # each rounded to 0.001° (docs/api.md)
        assert abs(s["residual_deg"]) < 0.1
    assert [p["compass_deg"] for p in d["curve"]] == [5.0 * i for i in range(73)]
    assert all(abs(p["correction_deg"] - curve(p["compass_deg"])) < 0.05 for p in d["curve"])
    assert all(0.0 < p["uncertainty_deg"] < 0.1 for p in d["curve"])
    assert (
        len(httpx.get(url + "?step_deg=10", headers=bearer(tokens["read"])).json()["curve"]) == 37
    )
    assert httpx.get(url + "?step_deg=0", headers=bearer(tokens["read"])).status_code == 422


def test_an_estimate_is_in_force_at_start_until_the_satellite_verifies(
    server: Server, tokens: dict[str, str]
) -> None:
    """Manual approval: the verified correction waits for an operator, the estimate holds."""
    h = bearer(tokens["read"])

    def estimate() -> dict[str, object] | None:
        e = httpx.get(server.base + "/api/v1/deviation", headers=h).json()["estimate_in_force"]
        return e if isinstance(e, dict) else None

    est = wait_until(estimate, 20.0)
    assert est["source"] == "estimated" and est["estimate"]["samples"] == 12  # type: ignore[index]
    compass = est["estimate"]["compass_deg"]  # type: ignore[index]
    assert abs(est["value_deg"] - curve(compass)) < 0.1  # type: ignore[operator]
    heading = httpx.get(server.base + "/api/v1/heading", headers=h).json()
    assert heading["mode"] == "E" and heading["correction_deg"] == est["value_deg"]
    # recorded in the history as an applied correction of method "deviation"
    row = httpx.get(f"{server.base}/api/v1/corrections/{est['id']}", headers=h).json()
    assert row["status"] == "applied" and row["method"] == "deviation"
    assert abs(row["compass_deg"] - compass) < 1e-9


def test_console_page_for_a_viewer_and_an_operator(server: Server) -> None:
    viewer = Session(server.base, "viewer2", PASSWORDS["viewer2"])
    page = viewer.client.get("/deviation")
    assert page.status_code == 200
    html = page.text
    assert 'aria-current="page">Deviation</a>' in html
    assert html.count("<svg") == 2 and 'class="plot-line"' in html
    assert html.count('class="plot-pt plot-applied"') == 24  # 12 samples, 12 residuals
    assert "good" in html and "+0.9" in html  # quality and A
    assert "deviation-reset-button" not in html
    r = viewer.client.post("/deviation/reset", data={"reason": "x", "csrf_token": viewer.csrf})
    assert r.status_code == 403
    assert httpx.get(server.base + "/deviation", follow_redirects=False).status_code == 303

    op = Session(server.base, "operator2", PASSWORDS["operator2"])
    html = op.client.get("/deviation").text
    assert "deviation-reset-button" in html
    # no reason: refused; a reason: a confirmation first, nothing changed yet
    r = op.client.post("/deviation/reset", data={"reason": " ", "csrf_token": op.csrf})
    assert r.status_code == 422 and "Give a reason" in r.text
    r = op.client.post("/deviation/reset", data={"reason": "test", "csrf_token": op.csrf})
    assert r.status_code == 200 and "Reset the deviation curve?" in r.text
    assert 'name="confirm" value="yes"' in r.text and "All 12 current samples" in r.text
    assert "good" in op.client.get("/deviation").text
    # without the CSRF token: refused
    r = op.client.post("/deviation/reset", data={"reason": "test", "confirm": "yes"})
    assert r.status_code == 403


def test_an_accepted_correction_and_its_confirmations_become_samples(
    server: Server, tokens: dict[str, str]
) -> None:
    read, operate = bearer(tokens["read"]), bearer(tokens["operate"])

    def pending() -> int | None:
        p = httpx.get(server.base + "/api/v1/status", headers=read).json()["proposal"]
        return p["id"] if isinstance(p, dict) else None

    pid = wait_until(pending, 20.0)
    r = httpx.post(f"{server.base}/api/v1/corrections/{pid}/accept", headers=operate)
    assert r.status_code == 200, r.text

    def learned() -> dict[str, object] | None:
        d = httpx.get(server.base + "/api/v1/deviation", headers=read).json()
        return d if d["n"] >= 14 else None  # the accepted one, then a confirmation

    d = wait_until(learned, 20.0)
    new = [s for s in d["samples"] if s["proposal_id"] == pid]  # type: ignore[union-attr]
    assert len(new) >= 2  # the applied correction and its confirmations name it
    heading = httpx.get(server.base + "/api/v1/heading", headers=read).json()
    assert heading["mode"] == "A" and heading["correction_id"] == pid
    assert d["estimate_in_force"] is None  # type: ignore[index]
    row = httpx.get(f"{server.base}/api/v1/corrections/{pid}", headers=read).json()
    assert any(abs(s["compass_deg"] - row["compass_deg"]) < 1e-9 for s in new)


def test_reset_needs_operate_and_a_reason_and_excludes_every_sample(
    server: Server, tokens: dict[str, str]
) -> None:
    url = server.base + "/api/v1/deviation/reset"
    assert httpx.post(url, json={"reason": "moved"}).status_code == 401
    r = httpx.post(url, json={"reason": "moved"}, headers=bearer(tokens["read"]))
    assert r.status_code == 403 and r.json()["error"] == "forbidden"
    r = httpx.post(url, json={"reason": "  "}, headers=bearer(tokens["operate"]))
    assert r.status_code == 422 and r.json()["field"] == "reason"
    assert httpx.post(url, json={}, headers=bearer(tokens["operate"])).status_code == 422
    before = httpx.get(server.base + "/api/v1/deviation", headers=bearer(tokens["read"])).json()
    old_ids = {s["id"] for s in before["samples"]}
    assert old_ids
    r = httpx.post(
        url,
        json={"reason": "compass moved to the ceiling centre"},
        headers=bearer(tokens["operate"]),
    )
    assert r.status_code == 200, r.text
    body = r.json()
    # every current sample, the aged one too (and the accepted correction's, when that test
    # ran on this server: under xdist the module's tests may be spread over two servers)
    assert body["excluded"] >= 13
    assert body["action"]["action"] == "deviation_reset"
    assert body["deviation"]["quality"] == "insufficient" and body["deviation"]["samples"] == []
    d = httpx.get(server.base + "/api/v1/deviation", headers=bearer(tokens["read"])).json()
    # (confirmations go on arriving at the parked simulator: new samples, too few for a curve)
    assert d["quality"] == "insufficient" and d["n"] < 5 and d["coefficients"] is None
    assert d["estimate_in_force"] is None
    actions = httpx.get(server.base + "/api/v1/actions", headers=bearer(tokens["read"])).json()
    reset = [a for a in actions["items"] if a["action"] == "deviation_reset"]
    assert reset and reset[0]["reason"] == "compass moved to the ceiling centre"
    assert reset[0]["author"] == "test-operate"
    # the console shows the empty curve and none of the excluded samples (the parked simulator
    # may have added a confirmation or two since: those are new rows, not old ones)
    admin = Session(server.base, "admin", ADMIN_PASSWORD)
    html = admin.client.get("/deviation").text
    assert "insufficient" in html
    table = html[html.index('id="deviation-samples"') :]
    shown = {int(i) for i in re.findall(r"<tr><td>(\d+)</td>", table)}
    assert not shown & old_ids, f"excluded samples still listed: {sorted(shown & old_ids)}"
    assert shown or "No samples yet" in table
