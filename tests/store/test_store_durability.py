"""The store under failure: a writer SIGKILLed mid-stream, a locked database, a full one, a
read-only one. Real processes, real locks, real SQLite errors."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.store import Store, StoreError
from tests.conftest import ROOT

CHILD = textwrap.dedent(
    """
    import sys
    from app.store import Store

    store = Store(sys.argv[1])
    i = 0
    while True:
        if i % 2:
            p = store.add_proposal(t=float(i), value_deg=0.01 * i, status="applied")
            print("P", p.id, flush=True)
        else:
            a = store.record_action(author="child", action="tick", value=i)
            print("A", a.id, flush=True)
        i += 1
    """
)


def test_every_acknowledged_write_survives_sigkill(tmp_path: Path) -> None:
    db = tmp_path / "kill.db"
    Store(db).close()  # schema in place, so the child starts writing at once
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(db)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    acked: dict[str, set[int]] = {"A": set(), "P": set()}
    try:
        assert child.stdout is not None
        while sum(map(len, acked.values())) < 300:
            line = child.stdout.readline()
            if not line.endswith("\n"):  # the child died: show why
                child.wait(timeout=10)
                pytest.fail(f"child ended early: {child.stderr.read() if child.stderr else ''}")
            kind, ident = line.split()
            acked[kind].add(int(ident))
        os.kill(child.pid, signal.SIGKILL)  # mid-stream: it is writing as fast as it can
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL

    with Store(db) as s:
        actions = {a.id for a in s.list_actions(limit=1000)}
        proposals = {p.id for p in s.list_proposals(limit=1000)}
        assert acked["A"] <= actions
        assert acked["P"] <= proposals
        last = s.last_applied_correction()
        assert last is not None and last.id >= max(acked["P"])
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()


# --------------------------------------------------------------------------------------------
# locked


@pytest.fixture
def locked(tmp_path: Path) -> Iterator[tuple[Path, sqlite3.Connection]]:
    db = tmp_path / "locked.db"
    with Store(db) as s:
        s.record_action(author="kim", action="before")
        _, token = s.create_token(scope="read", name="display", by="t")
    (tmp_path / "token").write_text(token)
    other = sqlite3.connect(db, isolation_level=None, check_same_thread=False)
    other.execute("BEGIN EXCLUSIVE")  # another connection holds the write lock
    yield db, other
    other.close()


def test_locked_database_gives_a_clear_error_within_busy_timeout(
    locked: tuple[Path, sqlite3.Connection],
) -> None:
    db, other = locked
    with Store(db, busy_timeout_s=0.5) as s:  # an up-to-date schema opens without a write
        started = time.monotonic()
        with pytest.raises(StoreError) as e:
            s.record_action(author="kim", action="approve", target_id=1)
        waited = time.monotonic() - started
        assert e.value.kind == "locked"
        assert "locked" in str(e.value) and str(db) in str(e.value) and "0.5 s" in str(e.value)
        assert 0.4 <= waited < 30.0  # it waited for the lock, then gave up instead of hanging
        assert s.last_error is e.value
        assert "locked" in s.info()["last_error"]
        # reads go on while the writer is locked out (WAL), and so do API token checks: the
        # last_used_at touch is tried once, not by every request
        assert [a.action for a in s.list_actions()] == ["before"]
        token = (db.parent / "token").read_text()
        assert s.verify_token(token) is not None
        started = time.monotonic()
        for _ in range(20):
            assert s.verify_token(token) is not None
        assert time.monotonic() - started < 0.5 * 20  # not 20 waits for the lock
        other.execute("ROLLBACK")  # the lock is released: the store recovers by itself
        s.record_action(author="kim", action="approve", target_id=1)
        assert s.last_error is None
        assert [a.action for a in s.list_actions()] == ["approve", "before"]


def test_waits_for_a_short_lock_instead_of_failing(
    locked: tuple[Path, sqlite3.Connection],
) -> None:
    db, other = locked
    with Store(db, busy_timeout_s=20.0) as s:
        import threading

        threading.Timer(0.3, lambda: other.execute("ROLLBACK")).start()
        s.record_action(author="kim", action="after the lock")
        assert [a.action for a in s.list_actions()] == ["after the lock", "before"]


# --------------------------------------------------------------------------------------------
# full


def test_full_database_gives_a_clear_error_and_keeps_what_was_written(tmp_path: Path) -> None:
    db = tmp_path / "full.db"
    with Store(db, max_size_bytes=256 * 1024) as s:
        acked = []
        with pytest.raises(StoreError) as e:
            for _ in range(1000):
                acked.append(s.record_action(author="kim", action="note", value="x" * 4000).id)
        assert e.value.kind == "full"
        assert "full" in str(e.value)
        assert 10 < len(acked) < 1000
        # the caller keeps going: reads work, further writes fail the same clear way
        assert {a.id for a in s.list_actions(limit=1000)} == set(acked)
        with pytest.raises(StoreError) as again:
            s.add_proposal(t=1.0, value_deg=1.0, results=["y" * 100_000])
        assert again.value.kind == "full"
        assert s.last_error is again.value
    with Store(db) as s:  # no size limit on reopen: the data is intact and writable
        assert len(s.list_actions(limit=1000)) == len(acked)
        s.record_action(author="kim", action="after")


# --------------------------------------------------------------------------------------------
# read-only


def test_read_only_database_reads_but_refuses_writes_clearly(tmp_path: Path) -> None:
    db = tmp_path / "ro.db"
    with Store(db) as s:
        s.put_setting("talker", "HE", by="kim")
    if os.geteuid() == 0:  # permissions do not stop root: make the file immutable instead
        made = subprocess.run(["chattr", "+i", str(db)], capture_output=True)
        if made.returncode != 0:
            pytest.skip(f"cannot make a read-only file here: {made.stderr.decode().strip()}")
        undo = ["chattr", "-i", str(db)]
    else:
        db.chmod(0o444)
        undo = ["chmod", "644", str(db)]
    try:
        with Store(db, busy_timeout_s=0.5) as s:
            assert s.get_setting("talker") == "HE"
            with pytest.raises(StoreError) as e:
                s.put_setting("talker", "GP", by="kim")
            assert e.value.kind == "readonly"
            assert "read-only" in str(e.value) and str(db) in str(e.value)
            assert s.get_setting("talker") == "HE"
    finally:
        subprocess.run(undo, check=True)
