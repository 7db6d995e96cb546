"""The SQLite store, on a real file: schema and migrations, every method, and its errors."""

from __future__ import annotations

import shutil
import sqlite3
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.store import MIGRATIONS_DIR, Store, StoreError, load_migrations
from tests.conftest import Clock

TABLES = {
    "schema_version",
    "proposals",
    "actions",
    "settings",
    "users",
    "tokens",
    "deviation_samples",
    "alarms",
    "audit",
}


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return tmp_path / "var" / "satcompass.db"


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def store(db: Path, clock: Clock) -> Iterator[Store]:
    s = Store(db, clock=clock, busy_timeout_s=0.5)
    yield s
    s.close()


def raw(db: Path) -> sqlite3.Connection:
    conn = sqlite3.connect(db, isolation_level=None)
    conn.row_factory = sqlite3.Row
    return conn


def proposal_inputs(**over: object) -> dict[str, object]:
    base: dict[str, object] = {
        "t": 100.0,
        "value_deg": -2.25,
        "reason": "3 results within 0.3°",
        "ref_az_deg": 176.31,
        "pointing_az_deg": 181.02,
        "compass_deg": -2.46,
        "lat": 37.55,
        "lon": 129.11,
        "alt_m": 12.0,
        "satellite_name": "Koreasat 5",
        "satellite_lon_deg": 113.0,
        "method": "look",
        "results": [
            {"value_deg": -2.2, "t": 90.0},
            {"value_deg": -2.3, "t": 95.0},
            {"value_deg": -2.25, "t": 100.0},
        ],
        "deployment_id": "site-7",
    }
    base.update(over)
    return base


# --------------------------------------------------------------------------------------------
# schema and migrations

LATEST = len(load_migrations())  # the schema version this program brings
NEXT = LATEST + 1  # what a new migration file in a test is numbered


def test_open_creates_directory_and_full_schema(db: Path) -> None:
    assert not db.parent.exists()
    with Store(db) as s:
        assert s.schema_version() == len(load_migrations()) == LATEST >= 2
        info = s.info()
        assert info["journal_mode"] == "wal"
        assert info["synchronous"] == "full"
        assert info["schema_version"] == LATEST
    names = {r[0] for r in raw(db).execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert names >= TABLES


def test_reopen_is_idempotent_and_keeps_data(db: Path) -> None:
    with Store(db) as s:
        s.put_setting("talker", "HE", by="test")
    for _ in range(3):
        with Store(db) as s:
            assert s.schema_version() == LATEST
            assert s.get_setting("talker") == "HE"
    rows = raw(db).execute("SELECT version, name FROM schema_version").fetchall()
    assert [tuple(r) for r in rows] == [(m.version, m.name) for m in load_migrations()]
    assert tuple(rows[0]) == (1, "initial")


def test_new_migration_is_applied_on_reopen(db: Path, tmp_path: Path) -> None:
    migs = tmp_path / "migs"
    shutil.copytree(MIGRATIONS_DIR, migs)
    with Store(db, migrations_dir=migs) as s:
        s.add_alarm(t=1.0, kind="stale", message="compass silent")
    (migs / f"{NEXT:04d}_alarm_severity.sql").write_text(
        "-- second version\nALTER TABLE alarms ADD COLUMN severity TEXT NOT NULL DEFAULT 'warn';\n"
        "CREATE INDEX alarms_by_severity ON alarms (severity);\n"
    )
    with Store(db, migrations_dir=migs) as s:
        assert s.schema_version() == NEXT
        assert len(s.list_alarms()) == 1
    assert raw(db).execute("SELECT severity FROM alarms").fetchone()[0] == "warn"


def test_failed_migration_is_rolled_back_whole(db: Path, tmp_path: Path) -> None:
    migs = tmp_path / "migs"
    shutil.copytree(MIGRATIONS_DIR, migs)
    Store(db, migrations_dir=migs).close()
    (migs / f"{NEXT:04d}_broken.sql").write_text(
        "CREATE TABLE half_done (x INTEGER);\nALTER TABLE no_such_table ADD COLUMN y TEXT;\n"
    )
    with pytest.raises(StoreError) as e:
        Store(db, migrations_dir=migs)
    assert "no_such_table" in str(e.value)
    conn = raw(db)
    assert conn.execute("SELECT MAX(version) FROM schema_version").fetchone()[0] == LATEST
    assert conn.execute("SELECT name FROM sqlite_master WHERE name='half_done'").fetchone() is None


def test_migration_gap_is_refused(tmp_path: Path) -> None:
    migs = tmp_path / "migs"
    shutil.copytree(MIGRATIONS_DIR, migs)
    (migs / f"{NEXT + 1:04d}_later.sql").write_text("CREATE TABLE t3 (x);\n")
    with pytest.raises(StoreError) as e:
        load_migrations(migs)
    assert e.value.kind == "schema"
    assert f"expected version {NEXT}, found {NEXT + 1}" in str(e.value)


def test_database_newer_than_program_is_refused(db: Path) -> None:
    Store(db).close()
    raw(db).execute("INSERT INTO schema_version VALUES (7, 'future', 0)")
    with pytest.raises(StoreError) as e:
        Store(db)
    assert e.value.kind == "schema"
    assert "newer than this program" in str(e.value)


@pytest.mark.parametrize("url", ["postgresql://u@h/db", "mysql://h/db"])
def test_database_urls_other_than_sqlite_are_refused(url: str) -> None:
    with pytest.raises(StoreError) as e:
        Store(url)
    assert e.value.kind == "invalid"
    assert "not supported" in str(e.value)


def test_sqlite_url_is_a_path(tmp_path: Path) -> None:
    with Store(f"sqlite:///{tmp_path / 'u.db'}") as s:
        assert s.path == tmp_path / "u.db"
    assert (tmp_path / "u.db").exists()


def test_not_a_database_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "junk.db"
    bad.write_bytes(b"this is not sqlite at all, just some text " * 200)
    with pytest.raises(StoreError) as e:
        Store(bad)
    assert e.value.kind == "corrupt"
    assert str(bad) in str(e.value)


# --------------------------------------------------------------------------------------------
# proposals


def test_proposal_keeps_every_input(store: Store) -> None:
    p = store.add_proposal(**proposal_inputs())
    got = store.get_proposal(p.id)
    assert got == p
    assert got.status == "proposed" and got.decided_by is None and got.decided_at is None
    assert (got.ref_az_deg, got.pointing_az_deg, got.compass_deg) == (176.31, 181.02, -2.46)
    assert (got.lat, got.lon, got.alt_m) == (37.55, 129.11, 12.0)
    assert (got.satellite_name, got.satellite_lon_deg, got.method) == ("Koreasat 5", 113.0, "look")
    assert [r["value_deg"] for r in got.results] == [-2.2, -2.3, -2.25]
    assert got.deployment_id == "site-7"
    assert store.get_proposal(p.id + 100) is None


def test_proposal_decided_at_insert(store: Store, clock: Clock) -> None:
    p = store.add_proposal(
        **proposal_inputs(status="rejected", reason="vehicle moving"),
    )
    assert p.status == "rejected"
    assert p.decided_by == "engine" and p.decided_at == clock.t
    a = store.add_proposal(
        **proposal_inputs(status="applied", decided_by="auto", decided_at=5.0),
    )
    assert (a.decided_by, a.decided_at) == ("auto", 5.0)


def test_update_proposal_transitions(store: Store, clock: Clock) -> None:
    p = store.add_proposal(t=1.0, value_deg=1.5)
    clock.t += 10
    applied = store.update_proposal(p.id, status="applied", by="kim", reason="looks right")
    assert (applied.status, applied.decided_by, applied.decided_at) == ("applied", "kim", clock.t)
    assert applied.decision_reason == "looks right"
    # a second supervisor deciding the same proposal loses, with a clear message
    with pytest.raises(StoreError) as e:
        store.update_proposal(p.id, status="rejected", by="lee")
    assert e.value.kind == "conflict"
    assert "is applied" in str(e.value)
    assert store.get_proposal(p.id).status == "applied"
    # an applied correction can be withdrawn; a rejected one is final
    assert store.update_proposal(p.id, status="superseded", by="kim").status == "superseded"
    r = store.add_proposal(t=2.0, value_deg=9.0)
    store.update_proposal(r.id, status="rejected", by="kim")
    with pytest.raises(StoreError) as e:
        store.update_proposal(r.id, status="applied", by="kim")
    assert e.value.kind == "conflict"
    with pytest.raises(StoreError) as e:
        store.update_proposal(999, status="applied", by="kim")
    assert e.value.kind == "not_found"
    with pytest.raises(StoreError) as e:
        store.update_proposal(r.id, status="proposed", by="kim")  # nothing moves back
    assert e.value.kind == "invalid"


@pytest.mark.parametrize(
    "bad",
    [
        {"value_deg": float("nan")},
        {"ref_az_deg": float("inf")},
        {"status": "maybe"},
        {"results": [float("nan")]},
        {"results": [object()]},
    ],
)
def test_proposal_bad_input_is_refused_and_nothing_written(
    store: Store, bad: dict[str, object]
) -> None:
    with pytest.raises(StoreError) as e:
        store.add_proposal(**proposal_inputs(**bad))
    assert e.value.kind == "invalid"
    assert store.count_proposals() == 0
    assert store.list_audit(what="proposal.") == []


def test_supersede_pending(store: Store) -> None:
    a = store.add_proposal(t=1.0, value_deg=1.0)
    b = store.add_proposal(t=2.0, value_deg=1.1)
    applied = store.add_proposal(t=2.5, value_deg=1.05, status="applied")
    c = store.add_proposal(t=3.0, value_deg=1.2, supersede_pending=True)
    assert store.get_proposal(a.id).status == "superseded"
    assert store.get_proposal(b.id).status == "superseded"
    assert store.get_proposal(applied.id).status == "applied"
    assert store.get_proposal(c.id).status == "proposed"
    assert store.get_proposal(a.id).decision_reason == f"superseded by proposal {c.id}"
    audit = store.list_audit(what="proposal.add", limit=1)[0]
    assert audit.detail["superseded"] == [a.id, b.id]


def test_list_proposals_paging_filters_and_count(store: Store) -> None:
    for i in range(25):
        store.add_proposal(
            t=float(i),
            value_deg=float(i),
            status="rejected" if i % 5 == 0 else "proposed",
            deployment_id="A" if i < 10 else "B",
        )
    first = store.list_proposals(limit=10)
    assert [p.t for p in first] == [float(i) for i in range(24, 14, -1)]  # newest first
    second = store.list_proposals(limit=10, before_id=first[-1].id)  # keyset
    assert [p.t for p in second] == [float(i) for i in range(14, 4, -1)]
    assert store.list_proposals(limit=10, offset=10) == second  # offset gives the same page
    assert [p.t for p in store.list_proposals(since_t=3.0, until_t=6.0)] == [5.0, 4.0, 3.0]
    rejected = store.list_proposals(status="rejected")
    assert [p.t for p in rejected] == [20.0, 15.0, 10.0, 5.0, 0.0]
    assert store.count_proposals() == 25
    assert store.count_proposals(status=["rejected", "applied"]) == 5
    assert store.count_proposals(deployment_id="A") == 10
    assert store.count_proposals(deployment_id="B", status="rejected", since_t=15.0) == 2
    for bad in (
        {"limit": 0},
        {"limit": 1001},
        {"offset": -1},
        {"status": "nope"},
        {"before_id": "5"},
        {"since_t": float("nan")},
    ):
        with pytest.raises(StoreError) as e:
            store.list_proposals(**bad)
        assert e.value.kind == "invalid"


def test_last_applied_correction(db: Path, clock: Clock) -> None:
    with Store(db, clock=clock) as s:
        assert s.last_applied_correction() is None
        s.add_proposal(t=1.0, value_deg=-3.0, status="applied")
        clock.t += 1
        newer = s.add_proposal(t=2.0, value_deg=-2.0)
        s.add_proposal(t=3.0, value_deg=7.0, status="rejected")
        clock.t += 1
        s.update_proposal(newer.id, status="applied", by="kim")
    with Store(db, clock=clock) as s:  # what the runtime restores after a restart
        last = s.last_applied_correction()
        assert last is not None and (last.id, last.value_deg) == (newer.id, -2.0)
        # the most recent decision wins, even for an older proposal approved late
        late = s.add_proposal(t=0.5, value_deg=-2.5)
        clock.t += 1
        s.update_proposal(late.id, status="applied", by="kim")
        assert s.last_applied_correction().id == late.id
        # withdrawing it falls back to the one before
        s.update_proposal(late.id, status="superseded", by="kim", reason="wrong satellite")
        assert s.last_applied_correction().id == newer.id


# --------------------------------------------------------------------------------------------
# actions, settings, samples, alarms, audit


def test_record_and_list_actions(store: Store, clock: Clock) -> None:
    a = store.record_action(
        author="kim",
        role="operator",
        action="approve",
        target_id=12,
        value={"value_deg": -2.25},
        reason="checked against the pier",
        remote_addr="10.0.0.5",
    )
    assert store.get_action(a.id) == a
    assert (a.t, a.target_id, a.value) == (clock.t, "12", {"value_deg": -2.25})
    assert a.remote_addr == "10.0.0.5"
    store.record_action(author="lee", action="override", value=-1.5, t=5.0)
    assert [x.author for x in store.list_actions()] == ["lee", "kim"]
    assert [x.action for x in store.list_actions(author="kim")] == ["approve"]
    assert [x.value for x in store.list_actions(action="override")] == [-1.5]
    assert [x.t for x in store.list_actions(until_t=6.0)] == [5.0]
    with pytest.raises(StoreError):
        store.record_action(author="", action="approve")
    entry = store.list_audit(what="action.record", limit=1)[0]
    assert (entry.who, entry.target, entry.detail["action"]) == ("lee", str(a.id + 1), "override")


def test_settings(store: Store, clock: Clock) -> None:
    assert store.get_setting("approval", "auto") == "auto"
    s1 = store.put_setting("approval", "manual", by="admin")
    assert (s1.value, s1.updated_by, s1.updated_at) == ("manual", "admin", clock.t)
    store.put_setting("thresholds", {"spread_deg": 0.3, "n": 10}, by="admin")
    store.put_setting("approval", "auto", by="kim")
    assert store.get_setting("approval") == "auto"
    assert store.get_setting_entry("approval").updated_by == "kim"
    assert [(s.key, s.value) for s in store.list_settings()] == [
        ("approval", "auto"),
        ("thresholds", {"spread_deg": 0.3, "n": 10}),
    ]
    changes = store.list_audit(what="setting.put", target="approval")
    assert [(c.who, c.detail["old"], c.detail["new"]) for c in changes] == [
        ("kim", "manual", "auto"),
        ("admin", None, "manual"),
    ]
    assert store.delete_setting("approval", by="kim") is True
    assert store.delete_setting("approval", by="kim") is False
    assert store.get_setting("approval") is None
    with pytest.raises(StoreError) as e:
        store.put_setting("x", float("nan"), by="kim")
    assert e.value.kind == "invalid"


def test_secrets_are_stable_hidden_and_not_audited(db: Path) -> None:
    with Store(db) as s:
        key = s.get_or_create_secret("session", lambda: "first-value")
        assert key == "first-value"
        assert s.get_or_create_secret("session", lambda: "second-value") == "first-value"
        assert s.list_settings() == []
        for bad in (
            lambda: s.put_setting("secret.session", "x", by="a"),
            lambda: s.get_setting("secret.session"),
        ):
            with pytest.raises(StoreError) as e:
                bad()
            assert e.value.kind == "invalid"
        assert all("first-value" not in str(a.detail) for a in s.list_audit())
    with Store(db) as s:
        assert s.get_or_create_secret("session", lambda: "third") == "first-value"


def test_deviation_samples(store: Store) -> None:
    a = store.add_deviation_sample(t=1.0, compass_deg=10.0, correction_deg=-2.0, deployment_id="A")
    b = store.add_deviation_sample(t=2.0, compass_deg=100.0, correction_deg=1.0, deployment_id="B")
    store.add_deviation_sample(t=3.0, compass_deg=190.0, correction_deg=2.0, deployment_id="B")
    assert [x.compass_deg for x in store.list_deviation_samples()] == [190.0, 100.0, 10.0]
    assert [x.id for x in store.list_deviation_samples(deployment_id="A")] == [a.id]
    ex = store.set_deviation_sample_excluded(b.id, True, by="kim", reason="radar was on")
    assert ex.excluded
    assert b.id not in [x.id for x in store.list_deviation_samples()]
    assert b.id in [x.id for x in store.list_deviation_samples(include_excluded=True)]
    store.set_deviation_sample_excluded(b.id, False, by="kim")
    assert len(store.list_deviation_samples(since_t=2.0)) == 2
    with pytest.raises(StoreError) as e:
        store.set_deviation_sample_excluded(999, True, by="kim")
    assert e.value.kind == "not_found"
    with pytest.raises(StoreError):
        store.add_deviation_sample(t=1.0, compass_deg=float("nan"), correction_deg=0.0)


def test_alarms(store: Store, clock: Clock) -> None:
    a = store.add_alarm(t=1.0, kind="lock_lost", message="ACU lost modem lock")
    store.add_alarm(t=2.0, kind="stale", message="compass silent for 5 s")
    assert [x.kind for x in store.list_alarms(unacknowledged_only=True)] == ["stale", "lock_lost"]
    acked = store.acknowledge_alarm(a.id, by="kim")
    assert (acked.acknowledged_by, acked.acknowledged_at) == ("kim", clock.t)
    again = store.acknowledge_alarm(a.id, by="lee")  # the first acknowledgement stands
    assert again.acknowledged_by == "kim"
    assert [x.kind for x in store.list_alarms(unacknowledged_only=True)] == ["stale"]
    assert [x.id for x in store.list_alarms(kind="lock_lost")] == [a.id]
    with pytest.raises(StoreError) as e:
        store.acknowledge_alarm(42, by="kim")
    assert e.value.kind == "not_found"
    assert len(store.list_audit(what="alarm.acknowledge")) == 1


def test_every_change_is_audited_with_who(store: Store, clock: Clock) -> None:
    p = store.add_proposal(t=1.0, value_deg=1.0)
    store.update_proposal(p.id, status="applied", by="kim")
    store.put_setting("k", 1, by="lee")
    store.add_user("op1", "operator", "correct horse", by="admin")
    tok, _ = store.create_token(scope="read", name="fc", by="admin")
    store.revoke_token(tok.id, by="admin")
    clock.t += 100
    store.record_action(author="kim", action="note")
    whats = [a.what for a in store.list_audit(limit=20)]
    assert whats[:7] == [
        "action.record",
        "token.revoke",
        "token.create",
        "user.add",
        "setting.put",
        "proposal.update",
        "proposal.add",
    ]
    assert [a.what for a in store.list_audit(who="admin")] == [
        "token.revoke",
        "token.create",
        "user.add",
    ]
    assert [a.what for a in store.list_audit(what="token.")] == ["token.revoke", "token.create"]
    assert [a.what for a in store.list_audit(since_t=clock.t)] == ["action.record"]
    page1 = store.list_audit(limit=3)
    page2 = store.list_audit(limit=3, before_id=page1[-1].id)
    assert [a.id for a in page2] == [page1[-1].id - 1, page1[-1].id - 2, page1[-1].id - 3]
    assert "correct horse" not in str([a.detail for a in store.list_audit(limit=100)])


# --------------------------------------------------------------------------------------------
# users and tokens


def test_users(store: Store, db: Path, clock: Clock) -> None:
    u = store.add_user("Kim", "operator", "correct horse", by="admin")
    assert (u.name, u.role, u.disabled, u.created_by) == ("Kim", "operator", False, "admin")
    assert store.get_user("kim") == u  # names are case-insensitive
    for args, kind in [
        (("KIM", "viewer", "another pass"), "conflict"),
        (("lee", "superuser", "another pass"), "invalid"),
        (("lee", "viewer", "short"), "invalid"),
        (("lee", "viewer", ""), "invalid"),
        (("two words", "viewer", "another pass"), "invalid"),
    ]:
        with pytest.raises(StoreError) as e:
            store.add_user(*args, by="admin")
        assert e.value.kind == kind, args
    stored = raw(db).execute("SELECT password_hash FROM users").fetchone()[0]
    assert stored.startswith("$argon2id$") and "correct horse" not in stored
    assert store.verify_password("kim", "correct horse") == u
    assert store.verify_password("kim", "wrong horse") is None
    assert store.verify_password("nobody", "correct horse") is None
    assert store.verify_password("kim", "x" * 5000) is None  # refused before hashing
    assert store.set_role("kim", "viewer", by="admin").role == "viewer"
    clock.t += 5
    changed = store.set_password("kim", "battery staple", by="kim")
    assert changed.password_changed_at == clock.t
    assert store.verify_password("kim", "correct horse") is None
    assert store.verify_password("kim", "battery staple") is not None
    assert store.disable_user("kim", by="admin").disabled
    assert store.verify_password("kim", "battery staple") is None  # disabled: refused
    assert not store.enable_user("kim", by="admin").disabled
    assert store.verify_password("kim", "battery staple") is not None
    assert [x.name for x in store.list_users()] == ["Kim"]
    assert store.count_users() == 1
    with pytest.raises(StoreError) as e:
        store.set_role("nobody", "admin", by="admin")
    assert e.value.kind == "not_found"


def test_last_enabled_admin_is_kept(store: Store) -> None:
    store.add_user("root", "admin", "correct horse", by="t")
    for change in (
        lambda: store.set_role("root", "operator", by="t"),
        lambda: store.disable_user("root", by="t"),
    ):
        with pytest.raises(StoreError) as e:
            change()
        assert e.value.kind == "conflict" and "last enabled admin" in str(e.value)
    store.add_user("second", "admin", "correct horse", by="t")
    assert store.disable_user("root", by="t").disabled
    with pytest.raises(StoreError):
        store.set_role("second", "viewer", by="t")


def test_outdated_password_hash_is_upgraded_on_sign_in(store: Store, db: Path) -> None:
    from argon2 import PasswordHasher

    store.add_user("kim", "operator", "correct horse", by="t")
    weak = PasswordHasher(time_cost=1, memory_cost=8, parallelism=1).hash("correct horse")
    raw(db).execute("UPDATE users SET password_hash = ? WHERE name = 'kim'", (weak,))
    assert store.verify_password("kim", "correct horse") is not None
    upgraded = raw(db).execute("SELECT password_hash FROM users").fetchone()[0]
    assert upgraded != weak and ",p=4$" in upgraded and "m=65536" in upgraded
    assert store.list_audit(what="user.rehash")[0].target == "kim"
    assert store.verify_password("kim", "correct horse") is not None


def test_tokens_keep_only_a_hash(store: Store, db: Path, clock: Clock) -> None:
    tok, plaintext = store.create_token(scope="operate", name="fire control", by="admin")
    assert plaintext.startswith("sct_") and len(plaintext) >= 40
    assert (tok.scope, tok.name, tok.revoked, tok.last_used_at) == (
        "operate",
        "fire control",
        False,
        None,
    )
    # the plaintext is nowhere in the database: not in any column, not in the file or its WAL
    conn = raw(db)
    for table in TABLES:
        for row in conn.execute(f"SELECT * FROM {table}"):
            assert all(plaintext not in str(v) for v in tuple(row)), table
    for f in db.parent.iterdir():
        assert plaintext.encode() not in f.read_bytes(), f.name
    import hashlib

    digest = conn.execute("SELECT token_sha256 FROM tokens").fetchone()[0]
    assert digest == hashlib.sha256(plaintext.encode()).hexdigest()

    used = store.verify_token(plaintext)
    assert used is not None and used.id == tok.id and used.last_used_at == clock.t
    first_use = clock.t
    clock.t += 10  # within a minute: last_used_at is not rewritten on every request
    assert store.verify_token(plaintext).last_used_at == first_use
    clock.t += 60
    assert store.verify_token(plaintext).last_used_at == clock.t
    for bad in (None, "", "sct_wrong", plaintext[:-1], plaintext + "x", "Bearer " + plaintext):
        assert store.verify_token(bad) is None
    other, _ = store.create_token(scope="read", name="display", by="admin")
    assert [t.id for t in store.list_tokens()] == [tok.id, other.id]
    revoked = store.revoke_token(tok.id, by="admin")
    assert revoked.revoked and revoked.revoked_by == "admin"
    assert store.verify_token(plaintext) is None
    assert store.revoke_token(tok.id, by="lee").revoked_by == "admin"  # idempotent
    assert [t.id for t in store.list_tokens(include_revoked=False)] == [other.id]
    assert store.get_token(tok.id) == revoked
    with pytest.raises(StoreError) as e:
        store.create_token(scope="root", name="x", by="admin")
    assert e.value.kind == "invalid"
    with pytest.raises(StoreError) as e:
        store.revoke_token(99, by="admin")
    assert e.value.kind == "not_found"


# --------------------------------------------------------------------------------------------
# threads


def test_writes_from_several_threads_and_concurrent_readers(store: Store) -> None:
    errors: list[BaseException] = []
    seen_counts: list[int] = []

    def writer(n: int) -> None:
        try:
            for i in range(25):
                store.record_action(author=f"w{n}", action="note", value=i)
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    def reader() -> None:
        try:
            for _ in range(25):
                seen_counts.append(len(store.list_actions(limit=1000)))
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=writer, args=(n,)) for n in range(4)]
    threads += [threading.Thread(target=reader) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert len(store.list_actions(limit=1000)) == 100
    assert all(0 <= c <= 100 for c in seen_counts)
    for n in range(4):
        assert sorted(a.value for a in store.list_actions(author=f"w{n}")) == list(range(25))


def test_closed_store_raises_store_error(db: Path) -> None:
    s = Store(db)
    s.close()
    s.close()
    for call in (lambda: s.list_proposals(), lambda: s.record_action(author="a", action="b")):
        with pytest.raises(StoreError) as e:
            call()
        assert e.value.kind == "closed"


def test_backup_is_a_working_copy(store: Store, tmp_path: Path) -> None:
    store.add_proposal(t=1.0, value_deg=-1.25, status="applied")
    store.put_setting("talker", "HE", by="kim")
    copy = store.backup(tmp_path / "backups" / "copy.db")
    with Store(copy) as b:
        assert b.last_applied_correction().value_deg == -1.25
        assert b.get_setting("talker") == "HE"
    with pytest.raises(StoreError) as e:
        store.backup(copy)
    assert e.value.kind == "conflict"


def test_use_from_asyncio_with_one_writer_executor(store: Store) -> None:
    """The documented pattern: writes on one single-thread executor, reads on any worker."""
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    async def run() -> list[int]:
        loop = asyncio.get_running_loop()
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="store-writer") as writer:
            writes = [
                loop.run_in_executor(
                    writer, lambda i=i: store.add_proposal(t=float(i), value_deg=0.1 * i).id
                )
                for i in range(20)
            ]
            ids = await asyncio.gather(*writes)
            listed = await loop.run_in_executor(None, lambda: store.list_proposals(limit=50))
        assert sorted(p.id for p in listed) == sorted(ids)
        return ids

    ids = asyncio.run(run())
    assert ids == sorted(ids)  # one writer thread: writes land in submission order


def test_proposal_under_the_engines_id(store: Store) -> None:
    assert store.max_proposal_id() == 0
    p = store.add_proposal(proposal_id=41, t=1.0, value_deg=0.5)
    assert p.id == 41 and store.get_proposal(41) == p
    assert store.max_proposal_id() == 41
    assert store.add_proposal(t=2.0, value_deg=0.6).id == 42  # numbering goes on from there
    with pytest.raises(StoreError) as e:
        store.add_proposal(proposal_id=41, t=3.0, value_deg=0.7)
    assert e.value.kind == "conflict" and "41 already exists" in str(e.value)
    for bad in (0, -3, True):
        with pytest.raises(StoreError) as e:
            store.add_proposal(proposal_id=bad, t=3.0, value_deg=0.7)
        assert e.value.kind == "invalid"
    assert store.count_proposals() == 2


def test_counts_match_the_lists(store: Store) -> None:
    for i in range(7):
        store.record_action(author="kim" if i % 2 else "lee", action="note", t=float(i))
    assert store.count_actions() == 7
    assert store.count_actions(author="kim") == 3
    assert store.count_actions(since_t=2.0, until_t=5.0) == 3
    assert store.count_actions(action="approve") == 0
    assert store.count_audit(what="action.") == 7
    assert store.count_audit(who="kim") == len(store.list_audit(who="kim")) == 3
