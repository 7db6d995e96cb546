"""Auth primitives: argon2 passwords, roles/scopes, first-start admin, sessions, CSRF, the
login rate limiter. Real argon2, real itsdangerous, a real SQLite store."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from argon2 import PasswordHasher

from app import auth
from app.store import Store


class Clock:
    def __init__(self, t: float = 1_800_000_000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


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
    [("", "empty"), ("seven77", "too short"), ("new\nline1", "line break"), ("x" * 1025, "long")],
)
def test_password_policy_refuses(password: str, why: str) -> None:
    with pytest.raises(auth.PasswordPolicyError) as e:
        auth.hash_password(password)
    assert why in str(e.value)


def test_password_policy_accepts_eight_characters() -> None:
    auth.check_password_policy("eight888")
    assert len(auth.generate_password()) >= 16
    assert auth.generate_password() != auth.generate_password()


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


def test_session_round_trip_and_tampering(clock: Clock) -> None:
    secret = "k" * 64
    cookie, session = auth.new_session(secret, "kim", clock=clock)
    assert session.user == "kim" and session.issued_at == clock.t
    assert auth.read_session(secret, cookie, clock=clock) == session
    assert auth.read_session("j" * 64, cookie, clock=clock) is None  # other key
    flipped = cookie[:-2] + ("A" if cookie[-2] != "A" else "B") + cookie[-1]
    assert auth.read_session(secret, flipped, clock=clock) is None
    assert auth.read_session(secret, "", clock=clock) is None
    assert auth.read_session(secret, None, clock=clock) is None
    assert auth.read_session(secret, "garbage.value.here", clock=clock) is None
    _, session2 = auth.new_session(secret, "kim", clock=clock)
    assert session2.nonce != session.nonce and session2.csrf != session.csrf


def test_session_expires(clock: Clock) -> None:
    secret = "k" * 64
    cookie, _ = auth.new_session(secret, "kim", clock=clock)
    clock.t += 3600
    assert auth.read_session(secret, cookie, max_age_s=3600, clock=clock) is not None
    clock.t += 2
    assert auth.read_session(secret, cookie, max_age_s=3600, clock=clock) is None
    assert auth.read_session(secret, cookie, max_age_s=7200, clock=clock) is not None


def test_csrf(clock: Clock) -> None:
    secret = "k" * 64
    _, s1 = auth.new_session(secret, "kim", clock=clock)
    _, s2 = auth.new_session(secret, "kim", clock=clock)
    assert s1.csrf == auth.derive_csrf(secret, "kim", s1.nonce)
    assert auth.verify_csrf(secret, s1, s1.csrf)
    assert not auth.verify_csrf(secret, s1, s2.csrf)  # another session's token
    assert not auth.verify_csrf(secret, s1, None)
    assert not auth.verify_csrf(secret, s1, "")
    assert not auth.verify_csrf(secret, s1, s1.csrf[:-1])
    assert not auth.verify_csrf("j" * 64, s1, s1.csrf)  # key changed: old tokens die


def test_session_user_checks_the_store(store: Store, clock: Clock) -> None:
    secret = auth.session_secret(store)
    store.add_user("kim", "operator", "correct horse", by="t")
    store.add_user("boss", "admin", "correct horse", by="t")
    clock.t += 1
    cookie, session = auth.new_session(secret, "kim", clock=clock)
    found = auth.session_user(store, secret, cookie, clock=clock)
    assert found is not None and found[0].name == "kim" and found[1] == session
    store.disable_user("kim", by="boss")
    assert auth.session_user(store, secret, cookie, clock=clock) is None
    store.enable_user("kim", by="boss")
    assert auth.session_user(store, secret, cookie, clock=clock) is not None
    clock.t += 1
    store.set_password("kim", "battery staple", by="kim")  # old sessions end
    assert auth.session_user(store, secret, cookie, clock=clock) is None
    fresh, _ = auth.new_session(secret, "kim", clock=clock)
    assert auth.session_user(store, secret, fresh, clock=clock) is not None
    ghost, _ = auth.new_session(secret, "ghost", clock=clock)
    assert auth.session_user(store, secret, ghost, clock=clock) is None


# --------------------------------------------------------------------------------------------
# login rate limiter


def test_five_failures_in_five_minutes_block_then_back_off(clock: Clock) -> None:
    rl = auth.LoginRateLimiter(clock=clock)
    for _ in range(4):
        assert rl.record_failure("10.0.0.9", "admin") == 0.0
        clock.t += 10
    assert rl.retry_after("10.0.0.9", "admin") == 0.0
    assert rl.record_failure("10.0.0.9", "admin") == 300.0
    clock.t += 100
    assert rl.retry_after("10.0.0.9", "admin") == 200.0
    clock.t += 200
    assert rl.retry_after("10.0.0.9", "admin") == 0.0
    for _ in range(5):  # the next run of failures: the block doubles
        rl.record_failure("10.0.0.9", "admin")
    assert rl.retry_after("10.0.0.9", "admin") == 600.0


def test_failures_spread_beyond_the_window_do_not_block(clock: Clock) -> None:
    rl = auth.LoginRateLimiter(clock=clock)
    for _ in range(20):
        assert rl.record_failure("10.0.0.9", "kim") == 0.0
        clock.t += 76  # any 5 consecutive failures span more than 5 minutes
    assert rl.retry_after("10.0.0.9", "kim") == 0.0


def test_blocks_are_per_address_and_per_user(clock: Clock) -> None:
    rl = auth.LoginRateLimiter(clock=clock)
    for i in range(5):  # one address guessing at many users
        rl.record_failure("10.0.0.9", f"user{i}")
    assert rl.retry_after("10.0.0.9", "someone-else") == 300.0
    assert rl.retry_after("10.0.0.10", "user1") == 0.0
    for i in range(5):  # many addresses guessing at one user
        rl.record_failure(f"10.1.0.{i}", "admin")
    assert rl.retry_after("10.2.0.1", "admin") == 300.0
    assert rl.retry_after("10.2.0.1", "kim") == 0.0


def test_success_clears_the_user_not_the_address(clock: Clock) -> None:
    rl = auth.LoginRateLimiter(clock=clock)
    for _ in range(4):
        rl.record_failure("10.0.0.9", "kim")
    rl.record_success("10.0.0.9", "kim")
    assert rl.record_failure("10.0.0.8", "kim") == 0.0  # kim's count started again
    assert rl.record_failure("10.0.0.9", "lee") == 300.0  # the address's fifth failure


def test_backoff_is_capped_and_forgotten_after_quiet(clock: Clock) -> None:
    rl = auth.LoginRateLimiter(clock=clock, lockout_s=300, max_lockout_s=1200)
    waits = []
    for _ in range(5):
        for _ in range(5):
            rl.record_failure("a", None)
        waits.append(rl.retry_after("a", None))
        clock.t += waits[-1]
    assert waits == [300.0, 600.0, 1200.0, 1200.0, 1200.0]
    clock.t += 1200  # quiet for the longest lockout: back to the base penalty
    for _ in range(5):
        rl.record_failure("a", None)
    assert rl.retry_after("a", None) == 300.0


def test_memory_is_bounded(clock: Clock) -> None:
    rl = auth.LoginRateLimiter(clock=clock, max_keys=100)
    for i in range(1000):
        rl.record_failure(f"10.0.{i // 256}.{i % 256}", None)
        clock.t += 1
    assert len(rl._keys) <= 100
    for _ in range(5):
        rl.record_failure("attacker", None)
    assert rl.retry_after("attacker", None) == 300.0
