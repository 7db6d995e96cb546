"""The store's side of a truthful restart: an action and the state change it makes commit in one
transaction (or neither does, SIGKILL included); the correction in force comes from the audit
trail (the last apply or clear wins); alarms keep their end; a pending proposal keeps its full
inputs."""

from __future__ import annotations

import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.store import MIGRATIONS_DIR, Store, StoreError, load_migrations
from tests.conftest import ROOT, Clock


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def store(tmp_path: Path, clock: Clock) -> Iterator[Store]:
    s = Store(tmp_path / "restart.db", clock=clock, busy_timeout_s=0.5)
    yield s
    s.close()


def override(s: Store, pid: int, value: float, *, by: str = "kim") -> None:
    """What the runtime writes for an acknowledged override: the row and the action, together."""
    with s.transaction("override"):
        s.add_proposal(proposal_id=pid, t=float(pid), value_deg=value, status="applied",
                       reason="sighted", decided_by=by)  # fmt: skip
        s.record_action(author=by, action="override", value=value, reason="sighted")


# --------------------------------------------------------------------------------------------
# one transaction


def test_writes_inside_a_transaction_commit_together(store: Store) -> None:
    override(store, 7, 2.5)
    assert store.get_proposal(7) is not None
    assert [a.action for a in store.list_actions()] == ["override"]
    whats = [e.what for e in store.list_audit(limit=10)]
    assert whats[:2] == ["action.record", "proposal.add"]


def test_a_failure_inside_a_transaction_leaves_nothing_of_it(store: Store) -> None:
    before = store.count_audit()
    with pytest.raises(RuntimeError), store.transaction("override"):
        store.add_proposal(proposal_id=3, t=1.0, value_deg=1.0, status="applied")
        store.record_action(author="kim", action="override", value=1.0)
        raise RuntimeError("the answer could not be made")
    assert store.get_proposal(3) is None
    assert store.list_actions() == []
    assert store.count_audit() == before
    assert store.correction_in_force() is None


def test_a_refused_write_rolls_the_whole_transaction_back(store: Store) -> None:
    store.add_proposal(proposal_id=5, t=1.0, value_deg=1.0)  # pending
    store.update_proposal(5, status="rejected", by="lee", reason="no")
    with pytest.raises(StoreError) as e, store.transaction("accept"):
        store.record_action(author="kim", action="accept", target_id=5)
        store.update_proposal(5, status="applied", by="kim")  # already rejected: conflict
    assert e.value.kind == "conflict"
    assert store.list_actions() == []  # the accept was not recorded without its change
    assert store.get_proposal(5).status == "rejected"  # type: ignore[union-attr]


def test_other_threads_wait_for_an_open_transaction(store: Store) -> None:
    import threading

    done = threading.Event()
    with store.transaction("slow"):
        store.record_action(author="kim", action="first")
        t = threading.Thread(
            target=lambda: (store.record_action(author="lee", action="second"), done.set())
        )
        t.start()
        assert not done.wait(0.2)  # blocked behind the open transaction, not interleaved in it
    t.join(timeout=30)
    assert done.is_set()
    assert [a.action for a in store.list_actions()] == ["second", "first"]


CHILD = textwrap.dedent(
    """
    import sys
    from app.store import Store

    store = Store(sys.argv[1])
    i = 0
    while True:
        i += 1
        with store.transaction("override"):
            store.add_proposal(proposal_id=i, t=float(i), value_deg=0.01 * (i % 1000),
                               status="applied", reason=f"k{i}")
            a = store.record_action(author="child", action="override", reason=f"k{i}")
        print(i, a.id, flush=True)
    """
)


def test_after_sigkill_every_override_row_has_its_action_and_the_last_acknowledged_is_in_force(
    tmp_path: Path,
) -> None:
    db = tmp_path / "kill.db"
    Store(db).close()
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(db)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    acked: list[int] = []
    try:
        assert child.stdout is not None
        while len(acked) < 200:
            line = child.stdout.readline()
            if not line.endswith("\n"):
                child.wait(timeout=10)
                pytest.fail(f"child ended early: {child.stderr.read() if child.stderr else ''}")
            acked.append(int(line.split()[0]))
        os.kill(child.pid, signal.SIGKILL)
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(timeout=10)

    with Store(db) as s:
        rows = {p.reason for p in s.list_proposals(limit=1000)}
        actions = {a.reason for a in s.list_actions(limit=1000)}
        assert rows == actions  # never one without the other
        assert {f"k{i}" for i in acked} <= rows
        in_force = s.correction_in_force()
        assert in_force is not None
        # the last acknowledged, or the one whose acknowledgement the kill cut off
        assert in_force.proposal.id in (acked[-1], acked[-1] + 1)
        assert in_force.proposal.reason in actions


# --------------------------------------------------------------------------------------------
# the correction in force


def test_nothing_applied_means_nothing_in_force(store: Store) -> None:
    assert store.correction_in_force() is None
    store.add_proposal(proposal_id=1, t=1.0, value_deg=1.0)  # only proposed
    store.add_proposal(proposal_id=2, t=2.0, value_deg=2.0, status="rejected")
    assert store.correction_in_force() is None


def test_a_cleared_override_stays_cleared(store: Store, clock: Clock) -> None:
    override(store, 1, 2.5)
    assert store.correction_in_force().proposal.value_deg == 2.5  # type: ignore[union-attr]
    clock.t += 1
    store.clear_correction(by="kim", reason="back to the compass")
    assert store.correction_in_force() is None
    # the row keeps its history: still the applied override it was
    assert store.get_proposal(1).status == "applied"  # type: ignore[union-attr]
    assert store.last_applied_correction().id == 1  # type: ignore[union-attr]


def test_the_last_apply_or_clear_wins_whatever_the_times_say(store: Store, clock: Clock) -> None:
    override(store, 1, 1.0)
    store.clear_correction(by="kim")
    clock.t -= 3600  # a clock stepped back: the audit order, not the time, decides
    override(store, 2, 2.0, by="lee")
    got = store.correction_in_force()
    assert got is not None and got.proposal.id == 2
    assert got.origin == "override" and got.applied_by == "lee"
    assert got.provenance()["correction_id"] == 2


def test_an_accepted_proposal_is_in_force_with_its_acceptor(store: Store, clock: Clock) -> None:
    override(store, 1, 1.0)
    store.add_proposal(proposal_id=2, t=5.0, value_deg=-1.5, method="look",
                       results=[{"value_deg": -1.5}], reason="manual approval")  # fmt: skip
    assert store.correction_in_force().proposal.id == 1  # type: ignore[union-attr]
    clock.t += 10
    store.update_proposal(2, status="applied", by="kim")
    got = store.correction_in_force()
    assert got is not None and got.proposal.id == 2
    assert got.origin == "satellite" and got.applied_by == "kim" and got.applied_at == clock.t


def test_an_engine_approval_and_an_estimate_have_their_origin(store: Store) -> None:
    store.add_proposal(proposal_id=1, t=1.0, value_deg=1.2, method="look",
                       results=[{"value_deg": 1.2}], status="applied")  # fmt: skip
    got = store.correction_in_force()
    assert got is not None and got.origin == "satellite" and got.applied_by == "engine"
    store.add_proposal(proposal_id=2, t=2.0, value_deg=1.3, method="deviation", status="applied")
    assert store.correction_in_force().origin == "estimated"  # type: ignore[union-attr]


def test_a_withdrawn_correction_gives_way_to_the_one_before(store: Store) -> None:
    override(store, 1, 1.0)
    override(store, 2, 2.0)
    store.update_proposal(2, status="superseded", by="kim", reason="withdrawn")
    assert store.correction_in_force().proposal.id == 1  # type: ignore[union-attr]


# --------------------------------------------------------------------------------------------
# pending proposals and alarms


def test_a_pending_proposal_keeps_its_full_inputs(store: Store) -> None:
    inputs = {"ref_az_deg": 176.3, "spread_deg": 0.04, "uncertainty_deg": 0.11, "results": []}
    store.add_proposal(proposal_id=4, t=1.0, value_deg=1.0, inputs=inputs)
    store.add_proposal(proposal_id=5, t=2.0, value_deg=1.1)
    assert [p.id for p in store.pending_proposals()] == [5, 4]
    assert store.get_proposal(4).inputs == inputs  # type: ignore[union-attr]
    assert store.get_proposal(5).inputs is None  # type: ignore[union-attr]
    store.update_proposal(5, status="applied", by="kim")
    assert [p.id for p in store.pending_proposals()] == [4]


def test_an_alarm_is_open_until_acknowledged_cleared_or_replaced(store: Store) -> None:
    a = store.add_alarm(t=1.0, kind="correction_too_large", message="3.1° > 1°")
    b = store.add_alarm(t=2.0, kind="no_fix", message="no GPS")
    assert [x.id for x in store.open_alarms()] == [b.id, a.id]
    c = store.add_alarm(t=3.0, kind="correction_too_large", message="3.4° > 1°")
    assert [x.id for x in store.open_alarms()] == [c.id, b.id]  # a was replaced by c
    replaced = store.list_alarms(kind="correction_too_large")[-1]
    assert replaced.id == a.id and replaced.cleared_reason == f"replaced by alarm {c.id}"
    assert store.clear_alarms("no_fix", by="engine", reason="condition ended", at=4.0) == [b.id]
    assert store.acknowledge_alarms("correction_too_large", by="kim", at=5.0) == [c.id]
    assert store.open_alarms() == []
    acked = store.list_alarms(kind="correction_too_large")[0]
    assert acked.acknowledged_by == "kim" and not acked.open
    assert store.acknowledge_alarms("correction_too_large", by="lee") == []  # nothing open


def test_schema_3_closes_every_old_alarm_but_the_newest_of_its_kind(tmp_path: Path) -> None:
    migs = tmp_path / "migs"
    migs.mkdir()
    for f in sorted(MIGRATIONS_DIR.glob("*.sql"))[:2]:
        shutil.copy(f, migs)
    db = tmp_path / "old.db"
    Store(db, migrations_dir=migs).close()  # a schema-2 database, with alarms as it wrote them
    conn = sqlite3.connect(db, isolation_level=None)
    for i, kind in enumerate(["no_fix", "no_fix", "compass_disturbed", "no_fix"]):
        conn.execute("INSERT INTO alarms (t, kind, message) VALUES (?, ?, ?)", (i, kind, kind))
    conn.execute("UPDATE alarms SET acknowledged_by = 'kim', acknowledged_at = 9 WHERE id = 4")
    conn.close()
    with Store(db) as s:
        assert s.schema_version() == len(load_migrations()) >= 3
        # no_fix 1 and 2 closed as replaced by 4 (acknowledged); compass_disturbed 3 stays open
        assert [a.id for a in s.open_alarms()] == [3]
        assert s.list_alarms(kind="no_fix")[-1].cleared_by == "store"
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT inputs_json FROM proposals").fetchall() == []
    conn.close()
