"""Sign-in, sessions and their edges against a real `satcompass serve` (uvicorn on 127.0.0.1,
simulator-backed): the throttle reserves an attempt before it checks the password, a flood of
sign-ins is refused at once while the heading keeps answering, wrong passwords slow a name
down without locking it out (and an admin or `satcompass user unlock` lifts it), logout and
user changes end sessions on the server (open streams too), and cross-site Origins are refused.
"""

from __future__ import annotations

import asyncio
import json
import re
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from tests.conftest import ROOT
from tests.serving import ADMIN_PASSWORD, Server, serve, wait_until

PASSWORD = "shelter-password-1"
USERS = ("burst1", "slow1", "slow2", "unlock1", "lift1", "quit1", "quit2", "quit3", "ws1", "ws2")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp: Path = tmp_path_factory.mktemp("security-auth")
    with serve(tmp) as s:
        for name in USERS:
            r = s.cli("user", "add", name, "--role", "operator", stdin=PASSWORD + "\n")
            assert r.returncode == 0, r.stderr
        yield s


def _post_login(client: httpx.Client, name: str, password: str, **headers: str) -> httpx.Response:
    return client.post("/login", data={"name": name, "password": password}, headers=headers)


def sign_in(base: str, name: str, password: str = PASSWORD, timeout_s: float = 60.0) -> Console:
    """A signed-in console client; waits out the hashing budget's 503s and the throttle's
    429s (their Retry-After) rather than failing on a busy machine."""
    client = httpx.Client(base_url=base, timeout=20.0)
    deadline = time.monotonic() + timeout_s
    while True:
        r = _post_login(client, name, password)
        if r.status_code == 303:
            return Console(client)
        assert r.status_code in (429, 503), r.text
        assert time.monotonic() < deadline, f"could not sign in as {name}: {r.status_code}"
        time.sleep(min(5.0, float(r.headers["Retry-After"])))


class Console:
    def __init__(self, client: httpx.Client) -> None:
        self.client = client
        page = client.get("/").text
        m = re.search(
            r"X-CSRF-Token(?:&#34;|&quot;|\")\s*:\s*(?:&#34;|&quot;|\")([0-9a-f]{64})", page
        )
        assert m, "the console page carries the CSRF token"
        self.csrf = m.group(1)
        self.cookie = client.cookies["satcompass_session"]

    def logout(self) -> httpx.Response:
        return self.client.post("/logout", headers={"X-CSRF-Token": self.csrf})


# --------------------------------------------------------------------------------------------
# the throttle and the budget


def test_forty_concurrent_sign_ins_for_one_name_check_only_a_handful(server: Server) -> None:
    passwords = [f"wrong-password-{i:02d}" for i in range(39)] + [PASSWORD]
    barrier = threading.Barrier(len(passwords))

    def attempt(pw: str) -> int:
        with httpx.Client(base_url=server.base, timeout=60.0) as c:
            barrier.wait(30)
            return _post_login(c, "burst1", pw).status_code

    with ThreadPoolExecutor(len(passwords)) as pool:
        codes = list(pool.map(attempt, passwords))
    checked = codes.count(401) + codes.count(303)
    assert set(codes) <= {401, 303, 429, 503}, codes
    # one check at a time per (name, address), three free failures, then a backoff: the burst
    # buys a handful of guesses, not forty
    assert checked <= 6, codes
    assert codes.count(429) + codes.count(503) >= 34, codes


def test_a_sign_in_flood_from_many_addresses_is_refused_at_once_and_the_heading_answers(
    server: Server,
) -> None:
    token = server.token("read", "flood-watch")
    addresses = [f"127.0.{i // 200 + 1}.{i % 200 + 2}" for i in range(30)]
    stop = threading.Event()
    headings: list[int] = []

    def watch() -> None:
        with httpx.Client(
            base_url=server.base, timeout=30.0, headers={"Authorization": f"Bearer {token}"}
        ) as c:
            while not stop.is_set():
                headings.append(c.get("/api/v1/heading").status_code)

    def flood(addr: str) -> list[httpx.Response]:
        transport = httpx.HTTPTransport(local_address=addr)
        with httpx.Client(base_url=server.base, timeout=60.0, transport=transport) as c:
            return [_post_login(c, f"nobody-{addr}-{i}", "some-password-1") for i in range(3)]

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    t0 = time.monotonic()
    with ThreadPoolExecutor(len(addresses)) as pool:
        answers = [r for rs in pool.map(flood, addresses) for r in rs]
    elapsed = time.monotonic() - t0
    stop.set()
    watcher.join(30)
    codes = [r.status_code for r in answers]
    assert set(codes) <= {401, 503}, codes
    busy = [r for r in answers if r.status_code == 503]
    assert all(int(r.headers["Retry-After"]) >= 1 for r in busy)
    # at most the burst (10) plus 5 a second were hashed; the rest were refused unhashed
    assert codes.count(401) <= 10 + 5 * elapsed + 2, (codes.count(401), elapsed)
    assert len(busy) >= 30, codes
    assert headings and set(headings) == {200}, headings


def test_wrong_passwords_slow_a_name_down_but_never_lock_it_out(server: Server) -> None:
    with httpx.Client(base_url=server.base, timeout=30.0) as c:
        codes = []
        for i in range(4):  # three free failures; the fourth earns a one-second wait
            r = wait_until(lambda i=i: _ok_or_none(_post_login(c, "slow1", f"wrong-one-{i}x")), 60)
            codes.append(r.status_code)
        assert codes == [401, 401, 401, 401]
        r = _post_login(c, "slow1", PASSWORD)
        assert r.status_code == 429 and 1 <= int(r.headers["Retry-After"]) <= 2, r.text
        assert "Try again in" in r.text
        # someone else at the same computer is not held up
        assert _post_login(c, "slow2", PASSWORD).status_code in (303, 503)
    # and after the wait, the right password signs in
    sign_in(server.base, "slow1", timeout_s=30)


def _ok_or_none(r: httpx.Response) -> httpx.Response | None:
    """A verdict (401/303) or None while the throttle or the budget asks to wait."""
    if r.status_code in (429, 503):
        time.sleep(min(2.0, float(r.headers.get("Retry-After", "1"))))
        return None
    return r


def _fail_until_slowed(c: httpx.Client, name: str, at_least_s: int) -> None:
    i = 0
    while True:
        r = _post_login(c, name, f"wrong-two-{i}x")
        i += 1
        if r.status_code == 429 and int(r.headers["Retry-After"]) >= at_least_s:
            return
        if r.status_code in (429, 503):
            time.sleep(float(r.headers["Retry-After"]))
        assert i < 30, r.status_code


def test_satcompass_user_unlock_lifts_the_throttle_of_a_running_server(server: Server) -> None:
    with httpx.Client(base_url=server.base, timeout=30.0) as c:
        _fail_until_slowed(c, "unlock1", 4)
        assert _post_login(c, "unlock1", PASSWORD).status_code == 429
        r = server.cli("user", "unlock", "unlock1")
        assert r.returncode == 0, r.stderr
        assert "lifted" in r.stdout
        got = wait_until(lambda: _ok_or_none(_post_login(c, "unlock1", PASSWORD)), 3.0)
        assert got.status_code == 303


def test_an_admin_sees_the_sign_in_blocks_and_lifts_one(server: Server) -> None:
    with httpx.Client(base_url=server.base, timeout=30.0) as c:
        _fail_until_slowed(c, "lift1", 4)
    admin = sign_in(server.base, "admin", ADMIN_PASSWORD)
    page = admin.client.get("/users").text
    assert 'id="sign-in-blocks"' in page and "lift1" in page
    refused = admin.client.post("/users/lift1/unlock", data={"remote": "127.0.0.1"})
    assert refused.status_code == 403  # no CSRF token
    r = admin.client.post(
        "/users/lift1/unlock", data={"remote": "127.0.0.1", "csrf_token": admin.csrf}
    )
    assert r.status_code == 200 and "lifted" in r.text
    assert '<th scope="row">lift1</th>' not in r.text.split('id="sign-in-blocks"')[1]
    with httpx.Client(base_url=server.base, timeout=30.0) as c:
        got = wait_until(lambda: _ok_or_none(_post_login(c, "lift1", PASSWORD)), 10.0)
        assert got.status_code == 303


# --------------------------------------------------------------------------------------------
# sessions end on the server


def test_logout_ends_the_session_for_pages_overrides_and_the_api(server: Server) -> None:
    me = sign_in(server.base, "quit1")
    old_cookie, csrf = me.cookie, me.csrf
    assert me.client.get("/api/v1/heading").status_code == 200
    assert me.logout().status_code == 303
    with httpx.Client(base_url=server.base, timeout=20.0) as c:
        c.cookies.set("satcompass_session", old_cookie)
        assert c.get("/api/v1/heading").status_code == 401
        assert c.get("/", follow_redirects=False).status_code == 303
        r = c.post(
            "/api/v1/corrections/override",
            json={"value_deg": 1.0, "reason": "after logout"},
            headers={"X-CSRF-Token": csrf},
        )
        assert r.status_code == 401


def test_disabling_ends_sessions_and_enabling_does_not_revive_them(server: Server) -> None:
    me = sign_in(server.base, "quit2")
    assert server.cli("user", "disable", "quit2").returncode == 0
    assert me.client.get("/api/v1/heading").status_code == 401
    assert server.cli("user", "enable", "quit2").returncode == 0
    assert me.client.get("/api/v1/heading").status_code == 401
    again = sign_in(server.base, "quit2")
    assert again.client.get("/api/v1/heading").status_code == 200
    assert server.cli("user", "role", "quit2", "viewer").returncode == 0
    assert again.client.get("/api/v1/heading").status_code == 401


def _stream_ends(
    client: httpx.Client, path: str, opened: threading.Event, end: threading.Event
) -> bool:
    """Read an SSE stream; True when the server ends it after `end` is set."""
    with client.stream("GET", path, timeout=httpx.Timeout(30.0)) as r:
        assert r.status_code == 200
        for _ in r.iter_bytes():
            opened.set()
    return end.is_set()


@pytest.mark.parametrize("path", ["/api/v1/stream", "/console/stream"])
def test_an_open_stream_ends_within_seconds_of_logout(server: Server, path: str) -> None:
    me = sign_in(server.base, "quit3")
    opened, end = threading.Event(), threading.Event()
    with ThreadPoolExecutor(1) as pool:
        fut = pool.submit(_stream_ends, me.client, path, opened, end)
        assert opened.wait(30.0) and not fut.done()
        end.set()
        with httpx.Client(base_url=server.base, timeout=20.0) as other:
            other.cookies.set("satcompass_session", me.cookie)
            assert other.post("/logout", headers={"X-CSRF-Token": me.csrf}).status_code == 303
        assert fut.result(timeout=20.0) is True


def test_a_websocket_of_a_disabled_user_closes_with_1008(server: Server) -> None:
    import websockets
    from websockets.exceptions import ConnectionClosed

    me = sign_in(server.base, "ws1")
    url = server.base.replace("http", "ws") + "/api/v1/ws"

    async def scenario() -> int | None:
        async with websockets.connect(
            url, additional_headers={"Cookie": f"satcompass_session={me.cookie}"}
        ) as ws:
            await asyncio.wait_for(ws.recv(), 10.0)
            r = await asyncio.to_thread(server.cli, "user", "disable", "ws1")
            assert r.returncode == 0, r.stderr
            try:
                async with asyncio.timeout(20.0):
                    while True:
                        await ws.recv()
            except ConnectionClosed as e:
                return e.rcvd.code if e.rcvd else None
        return None

    assert asyncio.run(scenario()) == 1008


# --------------------------------------------------------------------------------------------
# origins and caching


def test_a_cross_site_websocket_with_the_session_cookie_is_refused(server: Server) -> None:
    import websockets
    from websockets.exceptions import InvalidStatus, WebSocketException

    me = sign_in(server.base, "ws2")
    url = server.base.replace("http", "ws") + "/api/v1/ws"
    cookie = {"Cookie": f"satcompass_session={me.cookie}"}

    async def scenario() -> None:
        with pytest.raises((InvalidStatus, WebSocketException)):
            async with websockets.connect(
                url, additional_headers=cookie, origin="http://evil.example"
            ) as ws:
                await asyncio.wait_for(ws.recv(), 5.0)
        async with websockets.connect(url, additional_headers=cookie, origin=server.base) as ws:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 10.0))
            assert "event" in msg

    asyncio.run(scenario())


def test_the_login_form_refuses_a_post_from_another_site(server: Server) -> None:
    with httpx.Client(base_url=server.base, timeout=20.0) as c:
        r = _post_login(c, "admin", ADMIN_PASSWORD, Origin="http://evil.example")
        assert r.status_code == 403 and "another site" in r.text
        assert "satcompass_session" not in c.cookies
        r = _post_login(c, "admin", ADMIN_PASSWORD, **{"Sec-Fetch-Site": "cross-site"})
        assert r.status_code == 403


def test_api_answers_are_not_cached(server: Server) -> None:
    token = server.token("read", "cache-check")
    for path in ("/api/v1/heading", "/api/v1/status", "/api/v1/corrections", "/api/v1/healthz"):
        r = httpx.get(server.base + path, headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 200 and r.headers["cache-control"] == "no-store", path


# --------------------------------------------------------------------------------------------
# input: numbers, times, ids, reasons, settings, metrics

HUGE = str(2**70)


@pytest.fixture(scope="module")
def admin(server: Server) -> Console:
    return sign_in(server.base, "admin", ADMIN_PASSWORD)


@pytest.fixture(scope="module")
def operate(server: Server) -> dict[str, str]:
    return {"Authorization": f"Bearer {server.token('operate', 'input-checks')}"}


@pytest.mark.parametrize("text", ["1_0", "１８０", "٣", "1e2", "inf", "nan", "0x10", "1.2.3"])
def test_the_console_takes_only_ascii_decimal_numbers(admin: Console, text: str) -> None:
    r = admin.client.post(
        "/console/override",
        data={"value_deg": text, "reason": "typed", "csrf_token": admin.csrf},
    )
    assert r.status_code == 422, r.text
    assert "not a number" in r.text


@pytest.mark.parametrize("text", ["2,5", "-1.5", "+3", "12"])
def test_the_console_still_takes_a_decimal_comma_and_a_sign(admin: Console, text: str) -> None:
    r = admin.client.post(
        "/console/override",
        data={"value_deg": text, "reason": "typed", "csrf_token": admin.csrf},
    )
    assert r.status_code == 200 and "Manual correction" in r.text  # the confirmation step


@pytest.mark.parametrize("value", [True, "1", None, [1]])
def test_api_angles_are_json_numbers_only(
    server: Server, operate: dict[str, str], value: object
) -> None:
    r = httpx.post(
        server.base + "/api/v1/corrections/override",
        json={"value_deg": value, "reason": "strict"},
        headers=operate,
    )
    assert r.status_code == 422 and r.json()["field"] == "value_deg", r.text


def test_an_integer_angle_is_still_a_number(server: Server, operate: dict[str, str]) -> None:
    # valid value, invalid reason: the value passed validation, the reason named
    r = httpx.post(
        server.base + "/api/v1/corrections/override",
        json={"value_deg": 1, "reason": "bad\x00reason"},
        headers=operate,
    )
    assert r.status_code == 422 and r.json()["field"] == "reason", r.text


@pytest.mark.parametrize(
    ("query", "field"),
    [
        ("since=0001-01-01T00:00:00", "since"),
        ("since=0001-01-01T00:00:00%2B14:00", "since"),
        ("until=10000-01-01T00:00:00", "until"),
        ("until=9999-12-31T23:59:59-12:00", "until"),
        (f"offset={HUGE}", "offset"),
    ],
)
def test_extreme_times_and_offsets_in_the_api_are_422(
    server: Server, operate: dict[str, str], query: str, field: str
) -> None:
    for path in ("/api/v1/corrections", "/api/v1/actions"):
        r = httpx.get(f"{server.base}{path}?{query}", headers=operate)
        assert r.status_code == 422 and r.json()["field"] == field, (path, r.text)


@pytest.mark.parametrize("when", ["0001-01-01T00:00:00+05:00", "10000-01-01T00:00:00"])
def test_extreme_bearing_times_are_422(server: Server, operate: dict[str, str], when: str) -> None:
    r = httpx.post(
        server.base + "/api/v1/bearing",
        json={"relative_deg": 10.0, "time": when},
        headers=operate,
    )
    assert r.status_code == 422 and r.json()["field"] == "time", r.text


def test_extreme_ids_pages_and_times_on_console_routes_are_not_500(admin: Console) -> None:
    c, csrf = admin.client, {"csrf_token": admin.csrf}
    for method, path in [
        ("POST", f"/console/proposals/{HUGE}/accept"),
        ("POST", f"/console/proposals/{HUGE}/reject"),
        ("POST", f"/tokens/{HUGE}/revoke"),
        ("GET", f"/survey/{HUGE}"),
        ("GET", f"/verify/{HUGE}"),
        ("GET", f"/survey/{HUGE}.csv"),
    ]:
        r = c.request(method, path, data=csrf if method == "POST" else None)
        assert r.status_code in (404, 422), (path, r.status_code)
    for query in (
        f"page={HUGE}",
        "page=１２",
        "page=" + "9" * 5000,
        "since=0001-01-01T00:00%2B05:00",
        "until=9999-12-31T23:59-12:00",
    ):
        r = c.get(f"/history?{query}")
        assert r.status_code == 200, (query, r.status_code)


@pytest.mark.parametrize(
    "reason", ["x" * 501, "nul\x00here", "esc\x1b[31mred", "two\r\nlines", "tab\there", "rlo\u202e"]
)
def test_reasons_have_one_limit_and_no_control_characters(
    server: Server, admin: Console, operate: dict[str, str], reason: str
) -> None:
    api = httpx.post(
        server.base + "/api/v1/corrections/override",
        json={"value_deg": 1.0, "reason": reason},
        headers=operate,
    )
    assert api.status_code == 422 and api.json()["field"] == "reason", api.text
    clear = httpx.post(
        server.base + "/api/v1/corrections/clear", json={"reason": reason}, headers=operate
    )
    assert clear.status_code == 422 and clear.json()["field"] == "reason", clear.text
    for path, data in [
        ("/console/override", {"value_deg": "1.0", "reason": reason, "confirm": "yes"}),
        ("/console/clear", {"reason": reason, "confirm": "yes"}),
    ]:
        r = admin.client.post(path, data={**data, "csrf_token": admin.csrf})
        assert r.status_code == 422, (path, r.status_code)
        assert "reason" in r.text.lower()


def test_absurd_settings_are_refused_with_the_setting_named(server: Server, admin: Console) -> None:
    h = {"Authorization": f"Bearer {server.token('admin', 'settings-bounds')}"}
    for key, value in [
        ("window_samples", 1_000_000_000),
        ("window_tolerance_deg", 0),
        ("result_tolerance_deg", -0.3),
        ("max_correction_age_s", 10**12),
    ]:
        r = httpx.put(
            server.base + "/api/v1/settings", json={"thresholds": {key: value}}, headers=h
        )
        assert r.status_code == 422, r.text
        assert r.json()["field"] == f"thresholds.{key}" and "between" in r.json()["detail"]
    r = admin.client.post(
        "/settings",
        data={"threshold.window_samples": "1000000000", "csrf_token": admin.csrf},
    )
    assert r.status_code == 422 and "between 2 and 1000" in r.text
    assert (
        httpx.get(server.base + "/api/v1/settings", headers=h).json()["thresholds"][
            "window_samples"
        ]
        == 10
    )


def test_anonymous_metrics_name_no_source_and_no_mode(server: Server) -> None:
    anonymous = httpx.get(server.base + "/api/v1/metrics")
    assert anonymous.status_code == 200
    text = anonymous.text
    assert "satcompass_engine_sentences_total" in text
    assert "sim-compass" not in text and "satcompass_heading_mode" not in text
    assert 'source="' not in text and 'output="' not in text
    token = server.token("read", "metrics-read")
    full = httpx.get(server.base + "/api/v1/metrics", headers={"Authorization": f"Bearer {token}"})
    assert 'source="sim-compass"' in full.text and "satcompass_heading_mode" in full.text
    bad = httpx.get(server.base + "/api/v1/metrics", headers={"Authorization": "Bearer nope"})
    assert bad.status_code == 401


def test_every_run_time_range_holds_its_default_and_is_documented() -> None:
    from dataclasses import fields

    from app.config import SETTING_RANGES
    from app.engine.core import EngineConfig

    defaults = EngineConfig()
    names = {f.name for f in fields(EngineConfig)}
    doc = (ROOT / "docs" / "configuration.md").read_text()
    for key, (low, high) in SETTING_RANGES.items():
        assert key in names, key
        assert low <= getattr(defaults, key) <= high, key
        assert f"| `{key}` |" in doc, key
