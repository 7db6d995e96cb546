"""A restart tells the truth: real servers (`satcompass serve`, a real SQLite file) stopped with
SIGTERM or killed with SIGKILL, then started again on the same database.

- The correction in force after a restart is the one the last acknowledged action left: a
  cleared override stays cleared, an action whose request never got its answer is not restored
  unless it committed (and then the audit trail shows it).
- A restored correction is mode E ("restored") until the satellite confirms it (then A);
  /heading and /bearing both use it.
- A proposal waiting for an operator and an alarm nobody acknowledged survive, and accepting
  or acknowledging them after the restart works.

The scenario tests/runtime/restart.toml has a compass and a GPS but an antenna that never locks, so no
satellite result changes what was restored; tests/browser/fast.toml locks within seconds and
makes the proposal. Every wait is on a condition with a generous limit. The engine's side
(restore, restore_proposal, restore_alarm) is tested first, without a server.
"""

from __future__ import annotations

import signal
import sqlite3
import subprocess
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.engine import (
    Accept,
    AckAlarm,
    AlarmCleared,
    AlarmRaised,
    CorrectionApplied,
    CorrectionProposed,
    Engine,
    HeadingOutput,
)
from app.nmea.sentences import HDT
from tests.loggen import Deployment, Scenario, generate, run_engine
from tests.serving import Server, serve, wait_until

NO_LOCK = Path(__file__).with_name("restart.toml")
MANUAL = {"SATCOMPASS_APPROVAL": "manual"}
# the simulated compass is ~1.6° off at this heading: above 0.5° a result is only proposed, with
# the latched alarm correction_too_large
TOO_LARGE = MANUAL | {"SATCOMPASS_ENGINE__MAX_CORRECTION_DEG": "0.5"}
SIGNALS = [pytest.param(signal.SIGTERM, id="sigterm"), pytest.param(signal.SIGKILL, id="sigkill")]


def stop(s: Server, sig: signal.Signals) -> None:
    s.proc.send_signal(sig)
    try:
        s.proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        s.proc.kill()
        s.proc.wait(timeout=10)
        raise AssertionError(f"server did not stop on {sig.name}:\n{s.log_tail()}") from None


def client(s: Server, scope: str) -> httpx.Client:
    return httpx.Client(
        base_url=s.base, headers={"Authorization": f"Bearer {s.token(scope)}"}, timeout=30.0
    )


def heading_with_compass(c: httpx.Client) -> dict[str, Any]:
    """The heading once the simulated compass speaks (mode V until then)."""
    return wait_until(  # type: ignore[no-any-return]
        lambda: (h := c.get("/api/v1/heading").json())["heading_raw_deg"] is not None and h,
        60.0,
    )


def db_count(db: Path, sql: str) -> int:
    """A count straight from the server's SQLite file (read-only, next to the running server)."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30.0)
    try:
        return int(conn.execute(sql).fetchone()[0])
    finally:
        conn.close()


def bearing(c: httpx.Client, relative_deg: float) -> dict[str, Any]:
    r = c.post("/api/v1/bearing", json={"relative_deg": relative_deg})
    assert r.status_code == 200, r.text
    return r.json()  # type: ignore[no-any-return]


# ---------------------------------------------------------------------------------------- engine


def test_engine_a_restored_proposal_waits_and_accepting_it_applies_it() -> None:
    log = generate(Scenario([Deployment(38.2, 128.6, heading_deg=100.0, duration_s=150.0)],
                            deviation=lambda h: 3.0, seed=71))  # fmt: skip
    before = run_engine(log, approval="manual")
    p = before.proposed[0]
    eng = Engine(approval="manual", next_id=p.id + 1)  # the new process: a fresh engine
    events = eng.restore_proposal(p.id, p.t, p.value_deg, p.inputs, p.reason)
    assert not [e for e in events if isinstance(e, CorrectionProposed)]  # stored already
    snap = eng.snapshot()
    assert snap.step == "awaiting_approval" and snap.proposal is not None
    assert snap.proposal["id"] == p.id and snap.proposal["inputs"] == p.inputs.as_dict()
    t = log.records[-1][0]
    events = eng.operator(t, Accept(p.id, "kim"))
    applied = [e for e in events if isinstance(e, CorrectionApplied)]
    assert len(applied) == 1 and applied[0].id == p.id and applied[0].author == "kim"
    out = eng.feed(t + 0.1, "compass", HDT("HC", 100.0))[-1]
    # the accepted correction is in use, but this process has seen no ACU yet: nothing
    # verifies it now, so it is held, not satellite-verified (mode A only with evidence)
    assert isinstance(out, HeadingOutput) and out.mode == "E"
    assert out.correction_deg == p.value_deg
    eng.tick(t + 1.0)
    out = eng.feed(t + 1.1, "compass", HDT("HC", 100.0))[-1]
    assert isinstance(out, HeadingOutput) and out.mode == "E" and out.reason == "held"


def test_engine_a_restored_latched_alarm_stays_until_acknowledged() -> None:
    eng = Engine()
    events = eng.restore_alarm("correction_too_large", 10.0, "3.1° > 1°")
    assert not [e for e in events if isinstance(e, AlarmRaised)]  # stored already
    eng.tick(20.0)
    assert [a["alarm"] for a in eng.snapshot().alarms] == ["correction_too_large"]
    events = eng.operator(30.0, AckAlarm("correction_too_large", "kim"))
    cleared = [e for e in events if isinstance(e, AlarmCleared)]
    assert cleared and cleared[0].reason == "acknowledged"
    assert eng.snapshot().alarms == ()


def test_engine_a_restored_correction_is_mode_e_whatever_it_was() -> None:
    eng = Engine()
    eng.restore(2.5, 100.0, 7)  # an override before the restart (mode M then)
    out = eng.feed(101.0, "compass", HDT("HC", 40.0))[-1]
    assert isinstance(out, HeadingOutput)
    assert out.mode == "E" and out.correction_deg == 2.5 and out.correction_id == 7
    applied = eng.snapshot().applied
    assert applied is not None and applied["source"] == "restored"
    assert applied["stale_reason"] == "restored"


# ---------------------------------------------------------------------------------------- (a)


@pytest.mark.parametrize("sig", SIGNALS)
def test_a_cleared_override_stays_cleared_after_a_restart(
    tmp_path: Path, sig: signal.Signals
) -> None:
    db = tmp_path / "restart.db"
    with serve(tmp_path, db=db, scenario=NO_LOCK, env=MANUAL) as s, client(s, "operate") as c:
        heading_with_compass(c)
        r = c.post("/api/v1/corrections/override", json={"value_deg": 2.5, "reason": "test"})
        assert r.status_code == 200, r.text
        assert r.json()["heading"]["mode"] == "M"
        r = c.post("/api/v1/corrections/clear", json={"reason": "back to the compass"})
        assert r.status_code == 200, r.text
        assert r.json()["heading"]["correction_deg"] is None
        stop(s, sig)

    with serve(tmp_path, db=db, scenario=NO_LOCK, env=MANUAL) as s2, client(s2, "read") as c2:
        h = heading_with_compass(c2)
        assert h["correction_deg"] is None and h["correction_id"] is None
        assert h["heading_deg"] == pytest.approx(h["heading_raw_deg"])
        assert c2.get("/api/v1/status").json()["applied"] is None
        b = bearing(c2, 10.0)
        assert b["correction_deg"] is None
        # the trail still tells the whole story: the override, then the clear
        actions = [a["action"] for a in c2.get("/api/v1/actions").json()["items"]]
        assert actions[:2] == ["clear", "override"]


# ---------------------------------------------------------------------------------------- (d)


@pytest.mark.parametrize("sig", SIGNALS)
def test_a_restored_override_is_mode_e_and_bearing_uses_it(
    tmp_path: Path, sig: signal.Signals
) -> None:
    db = tmp_path / "restart.db"
    with serve(tmp_path, db=db, scenario=NO_LOCK, env=MANUAL) as s, client(s, "operate") as c:
        heading_with_compass(c)
        r = c.post("/api/v1/corrections/override", json={"value_deg": 2.5, "reason": "sight"})
        assert r.status_code == 200, r.text
        cid = r.json()["heading"]["correction_id"]
        stop(s, sig)

    with serve(tmp_path, db=db, scenario=NO_LOCK, env=MANUAL) as s2, client(s2, "read") as c2:
        h = heading_with_compass(c2)
        assert h["mode"] == "E"  # restored: not the operator's M, not verified A
        assert h["correction_deg"] == pytest.approx(2.5)
        assert h["correction_id"] == cid
        assert h["heading_deg"] == pytest.approx((h["heading_raw_deg"] + 2.5) % 360.0, abs=1e-6)
        applied = c2.get("/api/v1/status").json()["applied"]
        assert applied["source"] == "restored" and applied["stale"]
        assert applied["stale_reason"] == "restored"
        prov = applied["restored_from"]
        assert prov["origin"] == "override" and prov["correction_id"] == cid
        b = bearing(c2, 10.0)
        assert b["mode"] == "E" and b["correction_id"] == cid
        assert b["correction_deg"] == pytest.approx(2.5)
        assert b["true_deg"] == pytest.approx((b["heading_deg"] + 10.0) % 360.0, abs=1e-6)


# ---------------------------------------------------------------------------------------- (b)


@dataclass
class Sent:
    reason: str
    action: str  # override | clear
    value: float | None
    status: int | None = None  # None: no answer (the server died under it)
    action_id: int | None = None


@dataclass
class Operator:
    """One client sending overrides (every fifth request a clear, every seventh a refused
    override) until told to stop or the server dies."""

    base: str
    token: str
    n: int
    sent: list[Sent] = field(default_factory=list)

    def run(self, stop_flag: threading.Event) -> None:
        with httpx.Client(
            base_url=self.base, headers={"Authorization": f"Bearer {self.token}"}, timeout=30.0
        ) as c:
            i = 0
            while not stop_flag.is_set():
                i += 1
                reason = f"op{self.n}-{i}"
                if i % 5 == 0:
                    item = Sent(reason, "clear", None)
                    path, body = "/api/v1/corrections/clear", {"reason": reason}
                elif i % 7 == 0:  # refused (422): never recorded, never restored
                    item = Sent(reason, "override", 999.0)
                    path, body = (
                        "/api/v1/corrections/override",
                        {"value_deg": 999.0, "reason": reason},
                    )
                else:
                    value = round(self.n * 10 + (i % 500) * 0.01 + 0.01, 2)
                    item = Sent(reason, "override", value)
                    path, body = (
                        "/api/v1/corrections/override",
                        {"value_deg": value, "reason": reason},
                    )
                self.sent.append(item)
                try:
                    r = c.post(path, json=body)
                except httpx.HTTPError:
                    return  # no answer: never acknowledged
                item.status = r.status_code
                if r.status_code == 200:
                    item.action_id = r.json()["action"]["id"]


def test_after_sigkill_during_concurrent_overrides_the_last_acknowledged_action_is_in_force(
    tmp_path: Path,
) -> None:
    db = tmp_path / "restart.db"
    stop_flag = threading.Event()
    with serve(tmp_path, db=db, scenario=NO_LOCK, env=MANUAL) as s:
        token = s.token("operate")
        ops = [Operator(s.base, token, n) for n in (1, 2, 3)]
        threads = [threading.Thread(target=o.run, args=(stop_flag,)) for o in ops]
        for t in threads:
            t.start()
        acked = lambda: [x for o in ops for x in o.sent if x.status == 200]  # noqa: E731
        wait_until(lambda: len(acked()) >= 60, 120.0, step_s=0.01)
        s.proc.kill()  # mid-stream: some requests are in flight
        s.proc.wait(timeout=10)
        stop_flag.set()
        for t in threads:
            t.join(timeout=60)
    sent = [x for o in ops for x in o.sent]
    ok = {x.reason: x for x in sent if x.status == 200}
    unanswered = {x.reason for x in sent if x.status is None}
    refused = {x.reason for x in sent if x.status not in (None, 200)}
    assert len(ok) >= 60 and refused  # some were refused (422) on purpose

    with serve(tmp_path, db=db, scenario=NO_LOCK, env=MANUAL) as s2, client(s2, "read") as c2:
        items = c2.get("/api/v1/actions", params={"limit": 1000}).json()["items"]
        trail = [a for a in items if (a["reason"] or "").startswith("op")]
        in_trail = {a["reason"] for a in trail}
        # every acknowledged action is there; nothing refused; anything else was in flight at
        # the kill (committed, its answer lost with the process) — at most one per client
        assert set(ok) <= in_trail
        assert not in_trail & refused
        extra = in_trail - set(ok)
        assert extra <= unanswered and len(extra) <= len(ops)
        for a in trail:
            if a["reason"] in ok:
                assert a["id"] == ok[a["reason"]].action_id
        # what is in force is what the last action in the trail left, as the log shows it
        last = max(trail, key=lambda a: a["id"])
        h = heading_with_compass(c2)
        applied = c2.get("/api/v1/status").json()["applied"]
        if last["action"] == "clear":
            assert applied is None and h["correction_deg"] is None
        else:
            assert applied is not None and applied["source"] == "restored"
            assert applied["value_deg"] == pytest.approx(last["value"])
            assert applied["restored_from"]["origin"] == "override"
            assert h["mode"] == "E" and h["correction_deg"] == pytest.approx(last["value"])
        if last["reason"] in ok:  # the usual case: it is the last acknowledged one
            last_ok = max(ok.values(), key=lambda x: x.action_id or 0)
            assert last["reason"] == last_ok.reason
        # the corrections list holds an override row for exactly the overrides in the trail
        corrections = c2.get("/api/v1/corrections", params={"limit": 1000}).json()["items"]
        rows = {p["reason"] for p in corrections if (p["reason"] or "").startswith("op")}
        assert rows == {a["reason"] for a in trail if a["action"] == "override"}


# ---------------------------------------------------------------------------------------- (c)


def pending_and_alarm(c: httpx.Client) -> dict[str, Any] | None:
    st = c.get("/api/v1/status").json()
    alarms = {a["alarm"]: a for a in st["alarms"]}
    if st["proposal"] is None or "correction_too_large" not in alarms:
        return None
    return st  # type: ignore[no-any-return]


def stored(db: Path) -> None:
    """Wait until the store holds the pending proposal and the alarm: the engine's own rows are
    written behind it (nobody waits for an acknowledgement), so a kill right after they show
    in /status may come before they are in the file."""
    wait_until(
        lambda: (
            db_count(db, "SELECT COUNT(*) FROM proposals WHERE status = 'proposed'")
            and db_count(db, "SELECT COUNT(*) FROM alarms WHERE kind = 'correction_too_large'")
        ),
        60.0,
    )


@pytest.mark.parametrize("sig", SIGNALS)
def test_a_pending_proposal_and_an_unacknowledged_alarm_survive_a_restart(
    tmp_path: Path, sig: signal.Signals
) -> None:
    db = tmp_path / "restart.db"
    with serve(tmp_path, db=db, env=TOO_LARGE) as s, client(s, "read") as c:
        wait_until(lambda: pending_and_alarm(c), 120.0)
        stored(db)
        proposal = c.get("/api/v1/status").json()["proposal"]
        stop(s, sig)

    # no devices after the restart: whatever is there came from the store
    with serve(tmp_path, db=db, scenario=None, env=TOO_LARGE) as s2, client(s2, "operate") as c2:
        st = c2.get("/api/v1/status").json()
        assert st["state"] == "awaiting_approval"
        p = st["proposal"]
        assert p is not None and p["id"] >= proposal["id"]
        if p["id"] == proposal["id"]:  # (a newer one may have come between the read and the stop)
            assert p["value_deg"] == pytest.approx(proposal["value_deg"])
            assert p["reason"] == proposal["reason"]
            assert p["inputs"] == proposal["inputs"]
        pending = c2.get("/api/v1/corrections", params={"status": "proposed"}).json()["items"]
        assert max(r["id"] for r in pending) == p["id"]
        alarms = {a["alarm"]: a for a in st["alarms"]}
        assert set(alarms) == {"correction_too_large"}
        assert alarms["correction_too_large"]["acknowledged"] is False
        assert alarms["correction_too_large"]["latched"] is True
        # accepting the restored proposal works, and clears its alarm
        r = c2.post(f"/api/v1/corrections/{p['id']}/accept")
        assert r.status_code == 200, r.text
        after = r.json()["status"]
        assert after["applied"]["id"] == p["id"] and after["applied"]["source"] == "satellite"
        assert after["proposal"] is None and after["alarms"] == []
        row = c2.get(f"/api/v1/corrections/{p['id']}").json()
        assert row["status"] == "applied"
        stop(s2, sig)

    # and that acceptance is what the next restart restores; the alarm stays acknowledged
    with serve(tmp_path, db=db, scenario=None, env=TOO_LARGE) as s3, client(s3, "read") as c3:
        st = c3.get("/api/v1/status").json()
        assert st["proposal"] is None and st["alarms"] == []
        assert st["applied"]["id"] == p["id"] and st["applied"]["source"] == "restored"
        assert st["applied"]["restored_from"]["origin"] == "satellite"
        assert st["applied"]["restored_from"]["applied_by"] != "engine"


def test_an_alarm_acknowledged_after_a_restart_stays_acknowledged(tmp_path: Path) -> None:
    db = tmp_path / "restart.db"
    with serve(tmp_path, db=db, env=TOO_LARGE) as s, client(s, "read") as c:
        wait_until(lambda: pending_and_alarm(c), 120.0)
        stored(db)
        stop(s, signal.SIGKILL)
    with serve(tmp_path, db=db, scenario=None, env=TOO_LARGE) as s2, client(s2, "operate") as c2:
        st = c2.get("/api/v1/status").json()
        assert [a["alarm"] for a in st["alarms"]] == ["correction_too_large"]
        assert st["proposal"] is not None
        r = c2.post("/api/v1/alarms/correction_too_large/ack")
        assert r.status_code == 200, r.text
        assert r.json()["status"]["alarms"] == []
        stop(s2, signal.SIGKILL)
    with serve(tmp_path, db=db, scenario=None, env=TOO_LARGE) as s3, client(s3, "read") as c3:
        st = c3.get("/api/v1/status").json()
        assert st["alarms"] == []
        assert st["proposal"] is not None  # the proposal still waits: only the alarm was acked


# ---------------------------------------------------------------------------------------- (e)


def test_a_restored_correction_is_mode_e_until_the_satellite_confirms_it(tmp_path: Path) -> None:
    db = tmp_path / "restart.db"
    auto = {"SATCOMPASS_APPROVAL": "auto"}
    with serve(tmp_path, db=db, env=auto) as s, client(s, "read") as c:
        verified = wait_until(
            lambda: (h := c.get("/api/v1/heading").json())["mode"] == "A" and h, 120.0
        )
        stop(s, signal.SIGKILL)

    with serve(tmp_path, db=db, env=auto) as s2, client(s2, "read") as c2:
        # restored at start, before any device is read: the antenna needs seconds to lock and
        # three windows to give a result
        applied = c2.get("/api/v1/status").json()["applied"]
        assert applied["id"] == verified["correction_id"]
        assert applied["source"] == "restored" and applied["stale_reason"] == "restored"
        assert applied["restored_from"]["origin"] == "satellite"
        assert applied["restored_from"]["applied_by"] == "engine"
        # then the satellite confirms it: verified again, the same correction
        h = wait_until(lambda: (h := c2.get("/api/v1/heading").json())["mode"] == "A" and h, 120.0)
        assert h["correction_deg"] == pytest.approx(verified["correction_deg"], abs=0.5)
