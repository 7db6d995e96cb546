"""Authentication primitives: passwords, roles and scopes, sessions, CSRF, login rate limiting.

Everything here is synchronous and free of web-framework imports; the API and console routes
call these functions and decide what an HTTP response looks like.

- Passwords: argon2id via argon2-cffi's `PasswordHasher` (its defaults, RFC 9106 "low memory":
  t=3, m=64 MiB, p=4). `verify_password` never raises on a bad or malformed hash.
- Roles `viewer < operator < admin` (people) and scopes `read < operate < admin` (API tokens)
  sit on one ladder: `allows(have, need)` compares their levels, so `allows("operator",
  "operate")` and `allows("operate", "operator")` are both true.
- Sessions: an itsdangerous `URLSafeTimedSerializer` cookie carrying the user name, a random
  session nonce, the CSRF token and the issue time, signed with a secret generated once and
  kept in the store (`session_secret`). The cookie is signed, not encrypted: it holds no secret
  beyond the CSRF token, which is the double-submit value the page echoes anyway.
- `LoginRateLimiter`: in memory, per remote address and per user name; 5 failures in 5 minutes
  blocks that key for 5 minutes, doubling on each further block up to an hour.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError
from itsdangerous import BadSignature, TimestampSigner, URLSafeTimedSerializer

if TYPE_CHECKING:  # the store imports this module; no import cycle at run time
    from app.store import Store, User

# --------------------------------------------------------------------------------------------
# passwords

MIN_PASSWORD_LENGTH: Final = 8
MAX_PASSWORD_LENGTH: Final = 1024

_HASHER: Final = PasswordHasher()
# A fixed hash to verify against when the user does not exist, so that "no such user" costs
# the same time as "wrong password" (no user-name probing by timing).
_DUMMY_HASH: Final = _HASHER.hash(secrets.token_urlsafe(16))


class PasswordPolicyError(ValueError):
    """The password is not acceptable; the message says why, in one line."""


def check_password_policy(password: str) -> None:
    """Raise `PasswordPolicyError` unless 8 <= len <= 1024 and there is no line break or NUL."""
    if not password:
        raise PasswordPolicyError("password is empty")
    if len(password) < MIN_PASSWORD_LENGTH:
        raise PasswordPolicyError(
            f"password is too short ({len(password)} characters; at least {MIN_PASSWORD_LENGTH})"
        )
    if len(password) > MAX_PASSWORD_LENGTH:
        raise PasswordPolicyError(f"password is too long (at most {MAX_PASSWORD_LENGTH})")
    if any(c in password for c in "\r\n\x00"):
        raise PasswordPolicyError("password contains a line break or NUL character")


def hash_password(password: str, *, check_policy: bool = True) -> str:
    """argon2id PHC string for `password` (checks the policy first unless told not to: an
    upgrade of an existing hash must not fail on a policy made after it)."""
    if check_policy:
        check_password_policy(password)
    return _HASHER.hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    """True when `password` matches; False on mismatch or a malformed hash (never raises)."""
    try:
        return _HASHER.verify(password_hash, password)
    except (VerifyMismatchError, VerificationError, InvalidHashError):
        return False


def burn_verify_time(password: str) -> None:
    """Spend the time of one verification (used when the user name is unknown)."""
    verify_password(_DUMMY_HASH, password)


def needs_rehash(password_hash: str) -> bool:
    """True when the hash was made with other parameters than the current hasher's."""
    try:
        return _HASHER.check_needs_rehash(password_hash)
    except (InvalidHashError, ValueError):
        return True


def generate_password() -> str:
    """A random password (16 URL-safe characters, 96 bits)."""
    return secrets.token_urlsafe(12)


# --------------------------------------------------------------------------------------------
# roles and scopes

ROLES: Final = ("viewer", "operator", "admin")
SCOPES: Final = ("read", "operate", "admin")
_LEVEL: Final[Mapping[str, int]] = {
    "viewer": 1,
    "read": 1,
    "operator": 2,
    "operate": 2,
    "admin": 3,
}


def level(name: str) -> int:
    """1 viewer/read, 2 operator/operate, 3 admin; 0 for anything else."""
    return _LEVEL.get(name, 0)


def allows(have: str, need: str) -> bool:
    """True when a role or scope `have` is at least `need`; unknown names never allow."""
    h, n = level(have), level(need)
    return h > 0 and n > 0 and h >= n


def role_for_scope(scope: str) -> str:
    """The role a token scope stands for (read -> viewer, operate -> operator, admin -> admin)."""
    return {"read": "viewer", "operate": "operator", "admin": "admin"}[scope]


# --------------------------------------------------------------------------------------------
# API tokens (generation and hashing; the store keeps the hash)

TOKEN_PREFIX: Final = "sct_"


def generate_token() -> str:
    """A new bearer token: `sct_` + 43 URL-safe characters (256 random bits)."""
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def token_digest(token: str) -> str:
    """SHA-256 hex of the token. A fast hash is right here: the token is 256 random bits, so
    there is nothing to brute-force, and an unsalted digest can be looked up by index."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------------------------
# first start

ADMIN_USER: Final = "admin"
ADMIN_PASSWORD_ENV: Final = "SATCOMPASS_ADMIN_PASSWORD"


def bootstrap_admin(store: Store, env: Mapping[str, str]) -> str | None:
    """On first start (no users at all) create user `admin` with role admin.

    The password is `env["SATCOMPASS_ADMIN_PASSWORD"]` when set (must pass the policy, else
    `PasswordPolicyError`), otherwise a random one that is returned so the caller prints it
    once. Returns None when users already exist or the password came from the environment.
    There is no default password.
    """
    from app.store import StoreError

    if store.count_users() > 0:
        return None
    given = env.get(ADMIN_PASSWORD_ENV)
    password = given if given else generate_password()
    check_password_policy(password)
    try:
        store.add_user(ADMIN_USER, "admin", password, by="bootstrap")
    except StoreError as e:
        if e.kind == "conflict":  # another process bootstrapped at the same moment
            return None
        raise
    return None if given else password


# --------------------------------------------------------------------------------------------
# sessions

SESSION_SECRET_NAME: Final = "session"
SESSION_MAX_AGE_S: Final = 12 * 3600
_SESSION_SALT: Final = "satcompass.session.v1"
_CSRF_CONTEXT: Final = b"satcompass.csrf.v1"


def session_secret(store: Store) -> str:
    """The session signing key: generated once (384 random bits) and kept in the store."""
    return store.get_or_create_secret(SESSION_SECRET_NAME, lambda: secrets.token_urlsafe(48))


@dataclass(frozen=True, slots=True)
class Session:
    user: str
    nonce: str
    csrf: str
    issued_at: float


class _ClockedSigner(TimestampSigner):
    def __init__(self, *args: Any, clock: Callable[[], float] = time.time, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._clock = clock

    def get_timestamp(self) -> int:
        return int(self._clock())


def _serializer(secret: str, clock: Callable[[], float]) -> URLSafeTimedSerializer:
    return URLSafeTimedSerializer(
        secret, salt=_SESSION_SALT, signer=_ClockedSigner, signer_kwargs={"clock": clock}
    )


def derive_csrf(secret: str, user: str, nonce: str) -> str:
    """The CSRF token of one session: HMAC-SHA256(secret, context | user | nonce), hex."""
    msg = _CSRF_CONTEXT + b"\x00" + user.encode("utf-8") + b"\x00" + nonce.encode("ascii")
    return hmac.new(secret.encode("utf-8"), msg, hashlib.sha256).hexdigest()


def verify_csrf(secret: str, session: Session, submitted: str | None) -> bool:
    """True when `submitted` (header or form field) is this session's CSRF token."""
    if not submitted:
        return False
    expected = derive_csrf(secret, session.user, session.nonce)
    return secrets.compare_digest(submitted.encode("utf-8"), expected.encode("utf-8")) and (
        secrets.compare_digest(session.csrf.encode("utf-8"), expected.encode("utf-8"))
    )


def new_session(
    secret: str, user: str, *, clock: Callable[[], float] = time.time
) -> tuple[str, Session]:
    """A fresh session for `user`: (cookie value, session). A new nonce at every login."""
    nonce = secrets.token_urlsafe(18)
    session = Session(user, nonce, derive_csrf(secret, user, nonce), float(clock()))
    payload = {"u": session.user, "n": session.nonce, "c": session.csrf, "i": session.issued_at}
    return _serializer(secret, clock).dumps(payload), session


def read_session(
    secret: str,
    cookie: str | None,
    *,
    max_age_s: float = SESSION_MAX_AGE_S,
    clock: Callable[[], float] = time.time,
) -> Session | None:
    """The session in a cookie, or None when absent, tampered with, malformed or too old."""
    if not cookie:
        return None
    try:
        data = _serializer(secret, clock).loads(cookie, max_age=math.ceil(max_age_s))
    except (BadSignature, ValueError, TypeError):
        return None
    if not isinstance(data, dict):
        return None
    user, nonce, csrf, issued = data.get("u"), data.get("n"), data.get("c"), data.get("i")
    if not (isinstance(user, str) and isinstance(nonce, str) and isinstance(csrf, str)):
        return None
    if not isinstance(issued, int | float) or isinstance(issued, bool):
        return None
    if not clock() - float(issued) <= max_age_s:
        return None
    return Session(user, nonce, csrf, float(issued))


def session_user(
    store: Store,
    secret: str,
    cookie: str | None,
    *,
    max_age_s: float = SESSION_MAX_AGE_S,
    clock: Callable[[], float] = time.time,
) -> tuple[User, Session] | None:
    """The signed-in user behind a cookie: valid signature and age, the user exists, is not
    disabled, and the session was issued after the user's last password change."""
    session = read_session(secret, cookie, max_age_s=max_age_s, clock=clock)
    if session is None:
        return None
    user = store.get_user(session.user)
    if user is None or user.disabled or session.issued_at < user.password_changed_at:
        return None
    return user, session


# --------------------------------------------------------------------------------------------
# login rate limiting


@dataclass(slots=True)
class _Key:
    failures: deque[float] = field(default_factory=deque)
    strikes: int = 0
    blocked_until: float = 0.0
    last_seen: float = 0.0


class LoginRateLimiter:
    """Failed-login limiter per remote address and per user name (in memory, one process).

    `max_failures` failures of one key within `window_s` block it for `lockout_s`; every
    further block doubles, up to `max_lockout_s`. A key quiet for `max_lockout_s` after its
    last block starts again from the base lockout. A success clears the user name's record,
    not the address's (so logging in to one's own account does not reset a guessing run
    against others). Not thread-safe by itself: call it from the event loop.
    """

    def __init__(
        self,
        *,
        max_failures: int = 5,
        window_s: float = 300.0,
        lockout_s: float = 300.0,
        max_lockout_s: float = 3600.0,
        max_keys: int = 10_000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if max_failures < 1 or window_s <= 0 or lockout_s <= 0 or max_lockout_s < lockout_s:
            raise ValueError("rate limiter: bad limits")
        self.max_failures = max_failures
        self.window_s = window_s
        self.lockout_s = lockout_s
        self.max_lockout_s = max_lockout_s
        self.max_keys = max_keys
        self._clock = clock
        self._keys: dict[tuple[str, str], _Key] = {}

    @staticmethod
    def _ids(remote: str | None, user: str | None) -> list[tuple[str, str]]:
        ids = []
        if remote:
            ids.append(("addr", remote))
        if user:
            ids.append(("user", user.casefold()))
        return ids

    def retry_after(self, remote: str | None, user: str | None) -> float:
        """Seconds until an attempt from `remote` for `user` is allowed; 0.0 when allowed now."""
        now = self._clock()
        wait = 0.0
        for k in self._ids(remote, user):
            entry = self._keys.get(k)
            if entry is not None:
                wait = max(wait, entry.blocked_until - now)
        return wait

    def record_failure(self, remote: str | None, user: str | None) -> float:
        """Count one failed attempt; returns the new `retry_after`."""
        now = self._clock()
        self._prune(now)
        for k in self._ids(remote, user):
            entry = self._keys.get(k)
            if entry is None:
                entry = self._keys[k] = _Key()
            elif now - max(entry.last_seen, entry.blocked_until) >= self.max_lockout_s:
                entry.strikes = 0  # quiet long enough after its block: back to the base lockout
            entry.last_seen = now
            while entry.failures and entry.failures[0] <= now - self.window_s:
                entry.failures.popleft()
            entry.failures.append(now)
            if len(entry.failures) >= self.max_failures:
                penalty = min(self.lockout_s * 2.0 ** min(entry.strikes, 30), self.max_lockout_s)
                entry.strikes += 1
                entry.blocked_until = max(entry.blocked_until, now + penalty)
                entry.failures.clear()
        return self.retry_after(remote, user)

    def record_success(self, remote: str | None, user: str | None) -> None:
        """A successful login: forget the user name's failures."""
        if user:
            self._keys.pop(("user", user.casefold()), None)

    def _prune(self, now: float) -> None:
        """Bound memory: at `max_keys`, forget keys neither blocked nor failing lately, then
        (if still full) the least recently seen half."""
        if len(self._keys) < self.max_keys:
            return
        for k in [
            k
            for k, e in self._keys.items()
            if e.blocked_until <= now and e.last_seen <= now - self.window_s
        ]:
            del self._keys[k]
        if len(self._keys) >= self.max_keys:
            oldest = sorted(self._keys, key=lambda k: self._keys[k].last_seen)
            for k in oldest[: len(oldest) // 2]:
                del self._keys[k]
