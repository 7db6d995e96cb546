"""Every operator action records the role it was done with, and the API's audit trail says the
same as the console's CSV export: a real `satcompass serve` (simulate mode) on 127.0.0.1."""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Iterator

import httpx
import pytest

from tests.serving import ADMIN_PASSWORD, Server, serve, wait_until

OPERATOR_PASSWORD = "operator-password-1"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serve(tmp_path_factory.mktemp("action-roles")) as s:
        r = s.cli("user", "add", "op1", "--role", "operator", stdin=OPERATOR_PASSWORD + "\n")
        assert r.returncode == 0, r.stderr
        yield s


def _console(base: str, name: str, password: str) -> tuple[httpx.Client, str]:
    client = httpx.Client(base_url=base, timeout=30.0)
    r = client.post("/login", data={"name": name, "password": password})
    assert r.status_code == 303, r.text
    m = re.search(
        r"X-CSRF-Token(?:&#34;|&quot;|\")\s*:\s*(?:&#34;|&quot;|\")([0-9a-f]{64})",
        client.get("/").text,
    )
    assert m
    return client, m.group(1)


def test_every_action_names_its_role_in_the_api_and_in_the_csv(server: Server) -> None:
    operate = {"Authorization": f"Bearer {server.token('operate', 'roles-operate')}"}
    admin_token = {"Authorization": f"Bearer {server.token('admin', 'roles-admin')}"}
    api = httpx.Client(base_url=server.base, timeout=30.0)
    assert api.post("/api/v1/sim/radar", json={"on": False}, headers=operate).status_code == 200
    assert api.post("/api/v1/sim/satellite", json={"available": True}, headers=operate).is_success
    assert api.post("/api/v1/sim/drive", json={"distance_m": 0}, headers=operate).is_success
    put = api.put("/api/v1/settings", json={"thresholds": {"settle_s": 12}}, headers=admin_token)
    assert put.status_code == 200, put.text
    op, op_csrf = _console(server.base, "op1", OPERATOR_PASSWORD)
    r = op.post("/console/sim/radar", data={"on": "0", "csrf_token": op_csrf})
    assert r.status_code == 303, r.text  # done: back to the live page
    admin, admin_csrf = _console(server.base, "admin", ADMIN_PASSWORD)
    r = admin.post("/settings", data={"threshold.settle_s": "10", "csrf_token": admin_csrf})
    assert r.status_code == 200 and "Settings saved" in r.text

    want = {
        ("roles-operate", "sim.radar"): "operator",
        ("roles-operate", "sim.satellite"): "operator",
        ("roles-operate", "sim.drive"): "operator",
        ("roles-admin", "settings"): "admin",
        ("op1", "sim.radar"): "operator",
        ("admin", "settings"): "admin",
    }

    def got() -> dict[tuple[str, str], str | None]:
        items = api.get("/api/v1/actions?limit=100", headers=operate).json()["items"]
        return {(a["author"], a["action"]): a["role"] for a in items}

    # the simulator's actions are written behind the answer: wait for them, then compare
    wait_until(lambda: set(want) <= set(got()), 30.0)
    assert {k: got().get(k) for k in want} == want
    items = api.get("/api/v1/actions?limit=100", headers=operate).json()["items"]
    exported = admin.get("/history/actions.csv")
    assert exported.status_code == 200
    rows = {int(r["id"]): r["role"] for r in csv.DictReader(io.StringIO(exported.text))}
    for a in items:
        assert rows[a["id"]] == (a["role"] or ""), a
        assert a["role"] is not None, a


def test_a_refused_setting_is_named_in_words_with_its_unit(server: Server) -> None:
    h = {"Authorization": f"Bearer {server.token('admin', 'roles-range')}"}
    r = httpx.put(
        server.base + "/api/v1/settings", json={"thresholds": {"max_sog_kn": 60}}, headers=h
    )
    assert r.status_code == 422
    assert r.json()["field"] == "thresholds.max_sog_kn"
    assert r.json()["detail"] == (
        "max_sog_kn 60: must be between 0.01 and 50 kn (top speed counted as parked)"
    )
