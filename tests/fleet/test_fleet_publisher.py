"""The vehicle's MQTT publisher against a real mosquitto (authentication on): topics, QoS,
retained messages, payload envelopes, and store-and-forward through broker outages."""

from __future__ import annotations

import signal
import sqlite3
import ssl
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.broker import MOSQUITTO, Broker, Collector, running_broker, vehicle_env
from tests.serving import Server, serve, wait_until

pytestmark = pytest.mark.skipif(not Path(MOSQUITTO).exists(), reason="needs Debian's mosquitto")


def mqtt_env(broker: Broker, vehicle: str = "truck-1") -> dict[str, str]:
    return vehicle_env(broker, vehicle)


@pytest.fixture
def broker() -> Iterator[Broker]:
    yield from running_broker()


def test_a_vehicle_publishes_online_heading_status_and_its_corrections(
    broker: Broker, tmp_path: Path
) -> None:
    with Collector(broker, "satcompass/#") as col, serve(tmp_path, env=mqtt_env(broker)) as srv:
        wait_until(lambda: col.of("online") == ["online"], 30)
        wait_until(lambda: len(col.of("heading")) >= 2, 30)
        h = col.of("heading")[-1]
        assert isinstance(h, dict) and h["schema"] == 1 and h["vehicle"] == "truck-1"
        assert h["kind"] == "heading" and {"heading_deg", "mode", "time"} <= h["data"].keys()
        wait_until(lambda: col.of("status"), 30)
        st = col.of("status")[-1]
        assert (
            isinstance(st, dict)
            and {"mode", "state", "alarms", "last_verified"} <= st["data"].keys()
        )
        # the simulator's first correction, applied automatically: its row as the REST API has it
        c = wait_until(
            lambda: [m for m in col.of("corrections") if m["data"]["status"] == "applied"], 120
        )[0]  # type: ignore[index]
        assert c["id"] == f"truck-1/{c['seq']}" and c["data"]["event"].startswith("proposal.")
        token = srv.token("read")
        rest = httpx.get(f"{srv.base}/api/v1/corrections/{c['data']['id']}",
                         headers={"Authorization": f"Bearer {token}"}, timeout=5).json()  # fmt: skip
        # the REST API rounds to 0.001° (docs/api.md); the MQTT payload is not rounded
        assert rest["value_deg"] == pytest.approx(c["data"]["value_deg"], abs=0.0005)
        health = httpx.get(f"{srv.base}/api/v1/status", headers={"Authorization": f"Bearer {token}"},
                           timeout=5).json()["mqtt"]  # fmt: skip
        assert health["state"] == "up" and health["published"]["corrections"] >= 1
    # the Last Will: the broker says offline for a vehicle that went away
    with Collector(broker, "satcompass/truck-1/online", client_id="late-reader") as late:
        wait_until(lambda: late.of("online") == ["offline"], 30)


# ------------------------------------------------------------------------------------------------
# store and forward

EVENT_KINDS = ("corrections", "alarms", "actions")


def event_ids(db: Path) -> list[int]:
    """The vehicle's own record of every event it must publish: its audit entries."""
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30) as c:
        rows = c.execute(
            "SELECT id FROM audit WHERE what LIKE 'proposal.%' OR what LIKE 'alarm.%'"
            " OR what LIKE 'action.%' ORDER BY id"
        ).fetchall()
    return [int(r[0]) for r in rows]


def operate(srv: Server, token: str, n: int) -> None:
    """n operator actions (override, clear, override, ...), each acknowledged by the server."""
    h = {"Authorization": f"Bearer {token}"}
    for i in range(n):
        if i % 2 == 0:
            r = httpx.post(f"{srv.base}/api/v1/corrections/override", headers=h, timeout=30,
                           json={"value_deg": 1.0 + i / 100, "reason": f"test {i}"})  # fmt: skip
        else:
            r = httpx.post(f"{srv.base}/api/v1/corrections/clear", headers=h, timeout=30,
                           json={"reason": f"test {i}"})  # fmt: skip
        assert r.status_code == 200, r.text


def drained(srv: Server, token: str) -> bool:
    h = httpx.get(f"{srv.base}/api/v1/status", headers={"Authorization": f"Bearer {token}"},
                  timeout=10).json()["mqtt"]  # fmt: skip
    return bool(h["state"] == "up" and h["backlog"] == 0 and h["cursor"] is not None
                and h["cursor"] >= max(event_ids(srv.db), default=0))  # fmt: skip


def in_order(seqs: list[int]) -> bool:
    first: list[int] = []
    for s in seqs:
        if s not in first:
            first.append(s)
    return first == sorted(first)


def test_events_made_while_the_broker_is_down_for_60_s_arrive_in_order_after(
    broker: Broker, tmp_path: Path
) -> None:
    with (
        Collector(broker, "satcompass/#", client_id="outage") as col,
        serve(tmp_path, env=mqtt_env(broker)) as srv,
    ):
        token = srv.token("operate")
        wait_until(lambda: col.of("online") == ["online"], 30)
        broker.stop()
        down_at = time.monotonic()
        operate(srv, token, 20)
        assert httpx.get(f"{srv.base}/api/v1/heading", timeout=10).status_code in (200, 401)
        time.sleep(max(0.0, 60.0 - (time.monotonic() - down_at)))  # the outage the issue names
        broker.start()
        wait_until(lambda: drained(srv, token), 120)
        ids = event_ids(srv.db)
        wait_until(lambda: set(ids) <= set(col.seqs(*EVENT_KINDS)), 60)
        assert in_order([s for s in col.seqs(*EVENT_KINDS) if s in set(ids)])
        actions = [m for m in col.of("actions") if isinstance(m, dict)]
        assert {m["data"]["action"] for m in actions} >= {"override", "clear"}


@pytest.mark.timeout(300)  # two server starts, a SIGKILL and a broker restart
def test_a_publisher_killed_in_the_middle_of_its_queue_loses_nothing(
    broker: Broker, tmp_path: Path
) -> None:
    db = tmp_path / "vehicle.db"
    broker.stop()  # the broker is away while the backlog builds up
    with serve(tmp_path, env=mqtt_env(broker), db=db) as srv:
        operate(srv, srv.token("operate"), 150)
    ids = event_ids(db)
    assert len(ids) >= 150
    broker.start()
    with Collector(broker, "satcompass/#", client_id="kill") as col:
        srv_cm = serve(tmp_path, env=mqtt_env(broker), db=db)
        srv = srv_cm.__enter__()
        try:
            wait_until(lambda: len(col.seqs(*EVENT_KINDS)) >= 5, 60, step_s=0.005)
            srv.proc.send_signal(signal.SIGKILL)  # in the middle of the queue
            srv.proc.wait(30)
        finally:
            srv_cm.__exit__(None, None, None)
        got_before = set(col.seqs(*EVENT_KINDS))
        with serve(tmp_path, env=mqtt_env(broker), db=db) as srv2:
            wait_until(lambda: drained(srv2, srv2.token("read")), 120)
        wait_until(lambda: set(ids) <= set(col.seqs(*EVENT_KINDS)), 60)
    assert got_before < set(ids) or got_before == set(ids)
    assert in_order([s for s in col.seqs(*EVENT_KINDS) if s in set(ids)])
    # at least once: a duplicate carries the same stable id, and a consumer drops it
    seen: dict[int, str] = {}
    for kind in EVENT_KINDS:
        for m in col.of(kind):
            assert isinstance(m, dict)
            assert seen.setdefault(m["seq"], m["id"]) == m["id"] == f"truck-1/{m['seq']}"


def test_a_slow_consumer_holds_up_neither_the_publisher_nor_the_heading(
    broker: Broker, tmp_path: Path
) -> None:
    with (
        Collector(broker, "satcompass/#", client_id="slow", delay_s=0.2) as slow,
        serve(tmp_path, env=mqtt_env(broker)) as srv,
    ):
        token = srv.token("operate")
        hdr = {"Authorization": f"Bearer {token}"}
        wait_until(lambda: drained(srv, token), 60)
        operate(srv, token, 30)
        wait_until(lambda: drained(srv, token), 30)  # the broker took them all at once
        assert len(slow.seqs(*EVENT_KINDS)) < len(event_ids(srv.db))  # the reader is behind
        h = httpx.get(f"{srv.base}/api/v1/heading", headers=hdr, timeout=5).json()
        assert h["age_s"] is not None and h["age_s"] < 2.0
        ids = event_ids(srv.db)
        wait_until(lambda: set(ids) <= set(slow.seqs(*EVENT_KINDS)), 120)  # and catches up


def test_a_wrong_password_is_reported_and_the_heading_goes_on(
    broker: Broker, tmp_path: Path
) -> None:
    env = mqtt_env(broker) | {"SATCOMPASS_MQTT__PASSWORD": "not-the-password"}
    with serve(tmp_path, env=env) as srv:
        hdr = {"Authorization": f"Bearer {srv.token('read')}"}

        def refused() -> dict[str, object] | None:
            m = httpx.get(f"{srv.base}/api/v1/status", headers=hdr, timeout=5).json()["mqtt"]
            return m if m["state"] != "up" and m["last_error"] else None

        m = wait_until(refused, 30)
        assert "authori" in str(m["last_error"]).lower() or "password" in str(m["last_error"])
        wait_until(
            lambda: (
                httpx.get(f"{srv.base}/api/v1/heading", headers=hdr, timeout=5).json()["mode"]
                in ("A", "E")
            ),
            60,
        )


def test_the_publisher_speaks_tls_to_a_broker_it_verifies(tmp_path: Path) -> None:
    b = Broker(tls=True)
    b.start()
    try:
        ctx = ssl.create_default_context(cafile=str(b.ca_file))
        env = mqtt_env(b) | {"SATCOMPASS_MQTT__CA_FILE": str(b.ca_file)}
        with (
            Collector(b, "satcompass/#", client_id="tls", tls_context=ctx) as col,
            serve(tmp_path, env=env),
        ):
            wait_until(lambda: col.of("online") == ["online"] and col.of("heading"), 60)
        # without our CA the broker's certificate is not trusted: no connection
        with serve(tmp_path, env=mqtt_env(b), db=tmp_path / "other.db") as srv:
            hdr = {"Authorization": f"Bearer {srv.token('read')}"}
            m = wait_until(
                lambda: (
                    (
                        x := httpx.get(f"{srv.base}/api/v1/status", headers=hdr, timeout=5).json()[
                            "mqtt"
                        ]
                    )["last_error"]
                    and x
                ),
                30,
            )
            assert m["state"] != "up" and "certificate" in str(m["last_error"]).lower()
    finally:
        b.close()
