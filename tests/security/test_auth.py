"""Auth primitives: argon2 passwords and the password policy, user-name folding, roles/scopes,
first-start admin, server-side sessions, CSRF, the sign-in throttle and the hashing budget.
Real argon2, a real SQLite store."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from argon2 import PasswordHasher

from app import auth
from app.store import Store
from tests.conftest import Clock


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def store(tmp_path: Path, clock: Clock) -> Iterator[Store]:
    s = Store(tmp_path / "auth.db", clock=clock)
    yield s
    s.close()


# --------------------------------------------------------------------------------------------
# passwords


def test_argon2_hash_and_verify() -> None:
    h = auth.hash_password("correct horse")
    assert h.startswith("$argon2id$v=19$m=65536,t=3,p=4$")
    assert "correct horse" not in h
    assert auth.verify_password(h, "correct horse")
    assert not auth.verify_password(h, "correct horsE")
    assert not auth.verify_password("not a hash", "correct horse")
    assert not auth.verify_password("", "")
    assert auth.hash_password("correct horse") != h  # salted
    assert not auth.needs_rehash(h)
    weak = PasswordHasher(time_cost=1, memory_cost=8, parallelism=1).hash("correct horse")
    assert auth.verify_password(weak, "correct horse")
    assert auth.needs_rehash(weak)


@pytest.mark.parametrize(
    ("password", "why"),
    [
        ("", "empty"),
        ("elevenchars", "too short"),
        ("new\nline12345", "line break"),
        ("x" * 1025, "long"),
        ("passwordpassword", "too common"),
        ("Qwertyuiop123", "too common"),  # the list is compared case-insensitively
        ("administrator1", "too common"),
        ("abababababababab", "too common"),  # two characters repeated
    ],
)
def test_password_policy_refuses(password: str, why: str) -> None:
    with pytest.raises(auth.PasswordPolicyError) as e:
        auth.hash_password(password)
    assert why in str(e.value)


def test_password_policy_takes_twelve_characters_without_composition_rules() -> None:
    auth.check_password_policy("twelve chars")  # lower case and a space: no rule against it
    auth.check_password_policy("correct horse")
    assert len(auth.generate_password()) >= 16
    assert auth.generate_password() != auth.generate_password()
    auth.check_password_policy(auth.generate_password())


def test_password_must_not_be_the_user_name() -> None:
    with pytest.raises(auth.PasswordPolicyError, match="user name"):
        auth.check_password_policy("Supervisor-North", "supervisor-north")


def test_the_common_password_list_ships_with_the_package() -> None:
    words = auth.common_passwords()
    assert len(words) > 1000
    assert all(len(w) >= auth.MIN_PASSWORD_LENGTH for w in words)
    assert "satcompass123" in words


@pytest.mark.parametrize("lookalike", ["Admin", "ADMIN", "admín", "adm1n", "аdmin", "ａｄｍｉｎ"])
def test_lookalike_names_fold_to_one(lookalike: str) -> None:
    assert auth.fold_name(lookalike) == auth.fold_name("admin")


def test_distinct_names_stay_distinct() -> None:
    assert auth.fold_name("kim") != auth.fold_name("lee")
    assert auth.fold_name("operator1") != auth.fold_name("operator2")


def test_the_store_refuses_a_lookalike_of_an_existing_name(store: Store) -> None:
    from app.store import StoreError

    store.add_user("admin", "admin", "correct horse", by="t")
    for name in ("Admin", "admín", "adm1n", "аdmin", "ａｄｍｉｎ"):
        with pytest.raises(StoreError) as e:
            store.add_user(name, "viewer", "correct horse", by="t")
        assert e.value.kind == "conflict", name
    for name in ("Admin ", "ad min", "ad\u0000min"):
        with pytest.raises(StoreError) as e:
            store.add_user(name, "viewer", "correct horse", by="t")
        assert e.value.kind == "invalid", name
    assert [u.name for u in store.list_users()] == ["admin"]


# --------------------------------------------------------------------------------------------
# roles and scopes


@pytest.mark.parametrize(
    ("have", "need", "ok"),
    [
        ("viewer", "viewer", True),
        ("viewer", "operator", False),
        ("operator", "viewer", True),
        ("operator", "admin", False),
        ("admin", "operator", True),
        ("read", "read", True),
        ("read", "operate", False),
        ("operate", "read", True),
        ("admin", "admin", True),
        ("operate", "operator", True),  # one ladder for roles and scopes
        ("operator", "operate", True),
        ("viewer", "operate", False),
        ("root", "viewer", False),  # unknown never allows
        ("admin", "root", False),
        ("", "", False),
    ],
)
def test_allows(have: str, need: str, ok: bool) -> None:
    assert auth.allows(have, need) is ok


def test_role_for_scope() -> None:
    assert [auth.role_for_scope(s) for s in auth.SCOPES] == list(auth.ROLES)


def test_token_digest_is_sha256_and_tokens_are_long_random() -> None:
    import hashlib

    t = auth.generate_token()
    assert t.startswith("sct_") and len(t) == 4 + 43
    assert auth.token_digest(t) == hashlib.sha256(t.encode()).hexdigest()
    assert len({auth.generate_token() for _ in range(100)}) == 100


# --------------------------------------------------------------------------------------------
# first start


def test_bootstrap_admin_with_a_random_password(store: Store) -> None:
    password = auth.bootstrap_admin(store, {})
    assert password is not None and len(password) >= 16
    admin = store.verify_password("admin", password)
    assert admin is not None and admin.role == "admin"
    assert auth.bootstrap_admin(store, {}) is None  # only on first start
    assert store.count_users() == 1


def test_bootstrap_admin_from_the_environment(store: Store) -> None:
    assert auth.bootstrap_admin(store, {"SATCOMPASS_ADMIN_PASSWORD": "from the env"}) is None
    assert store.verify_password("admin", "from the env") is not None


def test_bootstrap_admin_refuses_a_weak_environment_password(store: Store) -> None:
    with pytest.raises(auth.PasswordPolicyError):
        auth.bootstrap_admin(store, {"SATCOMPASS_ADMIN_PASSWORD": "admin"})
    assert store.count_users() == 0


def test_bootstrap_admin_leaves_existing_users_alone(store: Store) -> None:
    store.add_user("kim", "operator", "correct horse", by="t")
    assert auth.bootstrap_admin(store, {}) is None
    assert store.get_user("admin") is None


# --------------------------------------------------------------------------------------------
# sessions and CSRF


def test_session_secret_is_generated_once_and_kept(tmp_path: Path) -> None:
    with Store(tmp_path / "s.db") as s:
        secret = auth.session_secret(s)
        assert len(secret) >= 64
        assert auth.session_secret(s) == secret
    with Store(tmp_path / "s.db") as s:
        assert auth.session_secret(s) == secret
    with Store(tmp_path / "other.db") as s:
        assert auth.session_secret(s) != secret


def test_sessions_live_in_the_store_and_a_cookie_is_a_random_id(store: Store) -> None:
    secret = auth.session_secret(store)
    store.add_user("kim", "operator", "correct horse", by="t")
    cookie, session = auth.new_session(store, secret, "kim", remote="10.0.0.9")
    assert len(cookie) >= 43 and "kim" not in cookie
    found = auth.session_user(store, secret, cookie)
    assert found is not None and found[0].name == "kim" and found[1] == session
    assert auth.session_user(store, secret, cookie[:-1] + "x") is None
    assert auth.session_user(store, secret, "") is None
    assert auth.session_user(store, secret, None) is None
    assert auth.session_user(store, secret, "x" * 10_000) is None
    _, other = auth.new_session(store, secret, "kim")
    assert other.nonce != session.nonce and other.csrf != session.csrf


def test_a_session_expires_after_twelve_hours(store: Store, clock: Clock) -> None:
    secret = auth.session_secret(store)
    store.add_user("kim", "operator", "correct horse", by="t")
    cookie, _ = auth.new_session(store, secret, "kim")
    clock.t += auth.SESSION_MAX_AGE_S - 1
    assert auth.session_user(store, secret, cookie) is not None
    clock.t += 2
    assert auth.session_user(store, secret, cookie) is None


def test_csrf(store: Store) -> None:
    secret = "k" * 64
    store.add_user("kim", "operator", "correct horse", by="t")
    _, s1 = auth.new_session(store, secret, "kim")
    _, s2 = auth.new_session(store, secret, "kim")
    assert s1.csrf == auth.derive_csrf(secret, "kim", s1.nonce)
    assert auth.verify_csrf(secret, s1, s1.csrf)
    assert not auth.verify_csrf(secret, s1, s2.csrf)  # another session's token
    assert not auth.verify_csrf(secret, s1, None)
    assert not auth.verify_csrf(secret, s1, "")
    assert not auth.verify_csrf(secret, s1, s1.csrf[:-1])
    assert not auth.verify_csrf("j" * 64, s1, s1.csrf)  # key changed: old tokens die


def test_sessions_end_on_logout_password_disable_and_role_and_stay_ended(store: Store) -> None:
    secret = auth.session_secret(store)
    store.add_user("kim", "operator", "correct horse", by="t")
    store.add_user("boss", "admin", "correct horse", by="t")

    def live(cookie: str) -> bool:
        return auth.session_user(store, secret, cookie) is not None

    a, sa = auth.new_session(store, secret, "kim")
    b, _ = auth.new_session(store, secret, "kim")
    assert store.end_session(sa.nonce, why="logout", by="kim")
    assert not live(a) and live(b)  # logout ends that session only
    store.disable_user("kim", by="boss")
    assert not live(b)
    store.enable_user("kim", by="boss")
    assert not live(b)  # re-enabling does not revive old sessions
    c, _ = auth.new_session(store, secret, "kim")
    store.set_role("kim", "viewer", by="boss")
    assert not live(c)
    d, _ = auth.new_session(store, secret, "kim")
    store.set_password("kim", "battery staple", by="kim")
    assert not live(d)
    e, _ = auth.new_session(store, secret, "kim")
    assert live(e) and store.count_live_sessions("kim") == 1
    with pytest.raises(Exception):  # noqa: B017 - no session for a user who does not exist
        auth.new_session(store, secret, "ghost")


# --------------------------------------------------------------------------------------------
# sign-in throttle


def test_the_attempt_is_reserved_before_the_check() -> None:
    clock = Clock(0.0)
    th = auth.LoginThrottle(clock=clock)
    key, wait = th.reserve("admin", "10.0.0.9")
    assert key is not None and wait == 0.0
    for _ in range(39):  # concurrent attempts while the first is being checked: refused
        k, w = th.reserve("Admin", "10.0.0.9")
        assert k is None and w >= 1.0
    other, _ = th.reserve("admin", "10.0.0.10")  # another address is another key
    assert other is not None
    th.finish(key, False)
    again, _ = th.reserve("admin", "10.0.0.9")
    assert again is not None


def test_backoff_after_three_free_failures_doubles_to_a_minute_and_never_locks() -> None:
    clock = Clock(0.0)
    th = auth.LoginThrottle(clock=clock)
    waits = []
    for _ in range(12):
        key, wait = th.reserve("admin", "10.0.0.9")
        assert key is not None, wait
        waits.append(th.finish(key, False))
        k, w = th.reserve("admin", "10.0.0.9")
        if waits[-1] > 0:
            assert k is None and w == pytest.approx(waits[-1])
        else:
            assert k is not None
            th.finish(k, None)  # not checked: does not count
        clock.t += waits[-1]
    assert waits == [0, 0, 0, 1, 2, 4, 8, 16, 32, 60, 60, 60]
    key, _ = th.reserve("admin", "10.0.0.9")
    assert key is not None
    th.finish(key, True)  # the right password clears the run
    assert th.blocks() == []


def test_a_quiet_quarter_hour_forgets_the_failures() -> None:
    clock = Clock(0.0)
    th = auth.LoginThrottle(clock=clock)
    for _ in range(6):
        key, _ = th.reserve("kim", "a")
        assert key is not None
        clock.t += th.finish(key, False)
    assert [b.failures for b in th.blocks()] == [6]
    clock.t += auth.THROTTLE_FORGET_S
    assert th.blocks() == []
    key, _ = th.reserve("kim", "a")
    assert key is not None
    assert th.finish(key, False) == 0.0  # a fresh run: the first failure is free


def test_blocks_are_listed_and_lifted_by_name() -> None:
    clock = Clock(0.0)
    th = auth.LoginThrottle(clock=clock, wall=lambda: 1_800_000_000.0)
    for remote in ("10.0.0.1", "10.0.0.2"):
        for _ in range(5):
            key, _ = th.reserve("admin", remote)
            assert key is not None
            th.finish(key, False)
            clock.t += 60
    blocks = th.blocks()
    assert {(b.name, b.remote, b.failures) for b in blocks} == {
        ("admin", "10.0.0.1", 5),
        ("admin", "10.0.0.2", 5),
    }
    assert th.unlock("ADMIN", "10.0.0.1") == 1
    assert [b.remote for b in th.blocks()] == ["10.0.0.2"]
    assert th.unlock("admin", before=1_700_000_000.0) == 0  # the run began after that
    assert th.unlock("admin") == 1 and th.blocks() == []


def test_throttle_memory_is_bounded() -> None:
    clock = Clock(0.0)
    th = auth.LoginThrottle(clock=clock, max_keys=100)
    for i in range(1000):
        key, _ = th.reserve(f"user{i}", f"10.0.{i // 256}.{i % 256}")
        assert key is not None
        th.finish(key, False)
        clock.t += 1
    assert len(th._keys) <= 100


# --------------------------------------------------------------------------------------------
# hashing budget


def test_the_budget_refuses_at_once_beyond_its_rate() -> None:
    clock = Clock(0.0)
    budget = auth.VerifyBudget(
        rate_per_s=2, burst=3, per_address_rate_per_s=100, per_address_burst=100, clock=clock
    )

    async def go() -> list[str]:
        out = []
        for i in range(5):
            try:
                out.append(await budget.run(f"10.0.0.{i}", lambda: "ok"))
            except auth.Busy as b:
                out.append(f"busy {b.why} {b.retry_after_s:.1f}")
        clock.t += 1.0  # two more tokens a second
        for i in range(3):
            try:
                out.append(await budget.run(f"10.0.1.{i}", lambda: "ok"))
            except auth.Busy as b:
                out.append(f"busy {b.why}")
        return out

    assert asyncio.run(go()) == ["ok"] * 3 + ["busy global 0.5"] * 2 + ["ok", "ok", "busy global"]
    budget.close()


def test_one_address_gets_only_its_share_of_the_budget() -> None:
    clock = Clock(0.0)
    budget = auth.VerifyBudget(per_address_rate_per_s=2, per_address_burst=4, clock=clock)

    async def go() -> list[bool]:
        out = []
        for remote in ["10.0.0.9"] * 6 + ["10.0.0.10"]:
            try:
                await budget.run(remote, lambda: None)
                out.append(True)
            except auth.Busy:
                out.append(False)
        return out

    assert asyncio.run(go()) == [True] * 4 + [False, False, True]
    budget.close()


def test_the_budget_queue_is_bounded_and_runs_off_the_event_loop() -> None:
    budget = auth.VerifyBudget(
        rate_per_s=1000, burst=1000, per_address_rate_per_s=1000, per_address_burst=1000,
        workers=2, queue=3,
    )  # fmt: skip
    release = threading.Event()
    loop_thread = []

    def slow() -> str:
        loop_thread.append(threading.current_thread().name)
        release.wait(10)
        return "done"

    async def go() -> tuple[list[str], int]:
        tasks = [asyncio.ensure_future(budget.run("a", slow)) for _ in range(5)]
        await asyncio.sleep(0)
        refused = 0
        for _ in range(3):
            try:
                await budget.run("a", slow)
            except auth.Busy as b:
                refused += b.why == "queue"
        release.set()
        return list(await asyncio.gather(*tasks)), refused

    results, refused = asyncio.run(go())
    assert results == ["done"] * 5 and refused == 3
    assert all(n.startswith("verify") for n in loop_thread)
    assert budget.pending == 0
    budget.close()
