"""Authentication primitives: passwords, user names, roles and scopes, sessions, CSRF, and the
sign-in throttle and hashing budget.

Everything here is free of web-framework imports; the API and console routes call these
functions and decide what an HTTP response looks like.

- Passwords: argon2id via argon2-cffi's `PasswordHasher` (its defaults, RFC 9106 "low memory":
  t=3, m=64 MiB, p=4). `verify_password` never raises on a bad or malformed hash. The policy
  (in the spirit of NIST SP 800-63B): 12 to 1024 characters, not on the shipped list of common
  passwords (app/common-passwords.txt), not the user name, no composition rules.
- User names are NFKC-normalised and unique under `fold_name` (case, accents and lookalike
  letters and digits folded), so `admin`, `Admin`, `admín` and `adm1n` are one name.
- Roles `viewer < operator < admin` (people) and scopes `read < operate < admin` (API tokens)
  sit on one ladder: `allows(have, need)` compares their levels, so `allows("operator",
  "operate")` and `allows("operate", "operator")` are both true.
- Sessions live in the store (table `sessions`): the cookie carries a random 256-bit id, the
  store keeps its SHA-256 with the user, the issue and expiry times, and the time and reason it
  ended (logout, password change, disable, role change). The CSRF token is an HMAC of the
  session's digest under a secret kept in the store.
- `LoginThrottle`: per (folded name, address), in memory. The attempt is reserved before the
  password is checked (one check at a time per key); the first `FREE_FAILURES` failures cost
  nothing, then each further failure makes the key wait 1, 2, 4, ... up to 60 s. Nothing locks
  an account; a success, 15 quiet minutes, `satcompass user unlock` or the console clear it.
- `VerifyBudget`: every password check (known name or not) goes through one small executor, at
  most `rate_per_s` a second (a token bucket, also per address) with a bounded queue; what does
  not fit is refused at once with a retry time, so a flood cannot take the CPU or the memory
  the heading needs.
- The store imports this module (names, roles, hashing, tokens); this module imports no store.
  The first-start and session functions take any object with the methods `AccountStore` lists
  (`app.store.Store` is one), so there is no import cycle to hold open.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import os
import secrets
import threading
import time
import unicodedata
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Final, Protocol, TypeVar

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError

T = TypeVar("T")

# --------------------------------------------------------------------------------------------
# passwords

MIN_PASSWORD_LENGTH: Final = 12
MAX_PASSWORD_LENGTH: Final = 1024
COMMON_PASSWORDS_FILE: Final = Path(__file__).with_name("common-passwords.txt")

_HASHER: Final = PasswordHasher()
# A fixed hash to verify against when the user does not exist, so that "no such user" costs
# the same time as "wrong password" (no user-name probing by timing).
_DUMMY_HASH: Final = _HASHER.hash(secrets.token_urlsafe(16))


class PasswordPolicyError(ValueError):
    """The password is not acceptable; the message says why, in one line."""


@lru_cache(maxsize=1)
def common_passwords() -> frozenset[str]:
    """The shipped list of common passwords (case-folded), read once."""
    text = COMMON_PASSWORDS_FILE.read_text(encoding="utf-8")
    return frozenset(
        line.strip().casefold()
        for line in text.splitlines()
        if line.strip() and not line.startswith("#")
    )


def check_password_policy(password: str, name: str | None = None) -> None:
    """Raise `PasswordPolicyError` unless the password has 12 to 1024 characters, no line
    break or NUL, is not on the common-password list, and is not the user name (any case).
    No composition rules (NIST SP 800-63B): length and the list are what count."""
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
    folded = password.casefold()
    if folded in common_passwords() or len(set(folded)) <= 2:
        raise PasswordPolicyError("password is too common (it is on the list guessers try first)")
    if name and fold_name(password) == fold_name(name):
        raise PasswordPolicyError("password must not be the user name")


# --------------------------------------------------------------------------------------------
# free text that goes into the audit (reasons)

MAX_REASON_LENGTH: Final = 500
# bidirectional overrides and isolates: they reorder what an auditor reads
_BIDI_CONTROLS: Final = frozenset(
    "\u061c\u200e\u200f\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069"
)


def text_problem(
    text: str, *, what: str = "reason", max_length: int = MAX_REASON_LENGTH
) -> str | None:
    """Why `text` may not go into the audit trail, or None: longer than `max_length`, or a
    control character (NUL, ESC, CR, LF, TAB, ...), a line or paragraph separator, a
    bidirectional override, a surrogate or an unassigned code point."""
    if len(text) > max_length:
        return f"{what} is longer than {max_length} characters ({len(text)})"
    for ch in text:
        cat = unicodedata.category(ch)
        if cat in ("Cc", "Cs", "Co", "Cn", "Zl", "Zp") or ch in _BIDI_CONTROLS:
            return (
                f"{what} contains a control character (U+{ord(ch):04X}); use one line of plain text"
            )
    return None


# --------------------------------------------------------------------------------------------
# user names

MAX_NAME_LENGTH: Final = 64

# Letters and digits that pass for others at a glance (after NFKC, case folding and accent
# stripping): digits for letters, and the Cyrillic and Greek letters that look Latin.
_CONFUSABLE: Final = str.maketrans(
    {
        "0": "o", "1": "l", "i": "l", "|": "l", "!": "l", "3": "e", "4": "a", "@": "a",
        "5": "s", "$": "s", "7": "t", "8": "b", "9": "g",
        "а": "a", "в": "b", "е": "e", "ё": "e", "к": "k", "м": "m", "н": "h", "о": "o",
        "р": "p", "с": "c", "т": "t", "у": "y", "х": "x", "і": "l", "ї": "l", "ј": "j",
        "ѕ": "s", "ԁ": "d", "ӏ": "l", "ԛ": "q", "ԝ": "w",
        "α": "a", "β": "b", "ε": "e", "η": "n", "ι": "l", "κ": "k", "ν": "v", "ο": "o",
        "ρ": "p", "τ": "t", "υ": "u", "χ": "x", "ω": "w",
        "ı": "l", "ł": "l", "ø": "o", "đ": "d", "ß": "ss",
    }
)  # fmt: skip


def normalise_name(name: str) -> str:
    """A user name as it is kept: NFKC. Raises ValueError for an empty name, one with spaces
    or control characters, or one longer than 64 characters."""
    n = unicodedata.normalize("NFKC", name)
    if not n:
        raise ValueError("user name is empty")
    if any(ch.isspace() or not ch.isprintable() for ch in n):
        raise ValueError(f"user name {name!r}: no spaces or control characters")
    if len(n) > MAX_NAME_LENGTH:
        raise ValueError(f"user name is longer than {MAX_NAME_LENGTH} characters")
    return n


def fold_name(name: str) -> str:
    """The key two names must not share: NFKC, case folded, accents dropped, lookalikes
    mapped (``admin``, ``Admin``, ``admín``, ``adm1n`` and Cyrillic ``аdmin`` all fold alike)."""
    n = unicodedata.normalize("NFKD", unicodedata.normalize("NFKC", name).casefold())
    n = "".join(ch for ch in n if not unicodedata.combining(ch))
    n = n.translate(_CONFUSABLE)
    return n.replace("rn", "m").replace("vv", "w")


def hash_password(password: str, *, check_policy: bool = True, name: str | None = None) -> str:
    """argon2id PHC string for `password` (checks the policy first unless told not to: an
    upgrade of an existing hash must not fail on a policy made after it)."""
    if check_policy:
        check_password_policy(password, name)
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
# what the first-start and session functions need of the store (`app.store.Store` has it)


class _Named(Protocol):
    @property
    def name(self) -> str: ...


class _SessionRow(Protocol):
    @property
    def user(self) -> str: ...
    @property
    def created_at(self) -> float: ...


_U = TypeVar("_U", bound=_Named)
_U_co = TypeVar("_U_co", bound=_Named, covariant=True)


class AccountStore(Protocol[_U_co]):
    """The store as the first-start and session functions use it; `_U_co` is its user row."""

    def count_users(self) -> int: ...

    def add_user_unless_taken(
        self, name: str, role: str, password: str, *, by: str
    ) -> _U_co | None: ...

    def get_or_create_secret(self, name: str, factory: Callable[[], str]) -> str: ...

    def create_session(
        self, name: str, sid_sha256: str, *, max_age_s: float, remote: str | None
    ) -> _SessionRow: ...

    def live_session(self, sid_sha256: str) -> tuple[_U_co, _SessionRow] | None: ...


# --------------------------------------------------------------------------------------------
# first start

ADMIN_USER: Final = "admin"
ADMIN_PASSWORD_ENV: Final = "SATCOMPASS_ADMIN_PASSWORD"


def bootstrap_admin(store: AccountStore[_Named], env: Mapping[str, str]) -> str | None:
    """On first start (no users at all) create user `admin` with role admin.

    The password is `env["SATCOMPASS_ADMIN_PASSWORD"]` when set (must pass the policy, else
    `PasswordPolicyError`), otherwise a random one that is returned so the caller prints it
    once. Returns None when users already exist or the password came from the environment.
    There is no default password.
    """
    if store.count_users() > 0:
        return None
    given = env.get(ADMIN_PASSWORD_ENV)
    password = given if given else generate_password()
    check_password_policy(password, ADMIN_USER)
    if store.add_user_unless_taken(ADMIN_USER, "admin", password, by="bootstrap") is None:
        return None  # another process bootstrapped at the same moment
    return None if given else password


# --------------------------------------------------------------------------------------------
# sessions

SESSION_SECRET_NAME: Final = "session"
SESSION_MAX_AGE_S: Final = 12 * 3600
# An open stream (SSE, WebSocket) asks the store this often whether its session still lives.
SESSION_RECHECK_S: Final = 2.0
MAX_SESSION_COOKIE_LENGTH: Final = 128
_CSRF_CONTEXT: Final = b"satcompass.csrf.v2"


def session_secret(store: AccountStore[_Named]) -> str:
    """The CSRF key: generated once (384 random bits) and kept in the store."""
    return store.get_or_create_secret(SESSION_SECRET_NAME, lambda: secrets.token_urlsafe(48))


@dataclass(frozen=True, slots=True)
class Session:
    user: str
    nonce: str  # the SHA-256 of the cookie's session id: what the store keys the session on
    csrf: str
    issued_at: float


def session_digest(session_id: str) -> str:
    """SHA-256 hex of a session id (a fast hash is right: the id is 256 random bits)."""
    return hashlib.sha256(session_id.encode("utf-8")).hexdigest()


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
    store: AccountStore[_Named],
    secret: str,
    user: str,
    *,
    remote: str | None = None,
    max_age_s: float = SESSION_MAX_AGE_S,
) -> tuple[str, Session]:
    """A fresh session for `user`, kept in the store: (cookie value, session)."""
    session_id = secrets.token_urlsafe(32)
    digest = session_digest(session_id)
    rec = store.create_session(user, digest, max_age_s=max_age_s, remote=remote)
    csrf = derive_csrf(secret, rec.user, digest)
    return session_id, Session(rec.user, digest, csrf, rec.created_at)


def session_user(
    store: AccountStore[_U], secret: str, cookie: str | None
) -> tuple[_U, Session] | None:
    """The signed-in user behind a cookie: the session exists in the store, has not ended or
    expired, and its user exists and is enabled."""
    if not cookie or len(cookie) > MAX_SESSION_COOKIE_LENGTH:
        return None
    digest = session_digest(cookie)
    found = store.live_session(digest)
    if found is None:
        return None
    user, rec = found
    return user, Session(user.name, digest, derive_csrf(secret, user.name, digest), rec.created_at)


def session_alive(store: AccountStore[_Named], session: Session) -> bool:
    """Whether a session seen earlier still lives (asked by open streams)."""
    return store.live_session(session.nonce) is not None


# --------------------------------------------------------------------------------------------
# sign-in throttle (per name and address) and the hashing budget (global)

FREE_FAILURES: Final = 3
BACKOFF_BASE_S: Final = 1.0
BACKOFF_MAX_S: Final = 60.0
THROTTLE_FORGET_S: Final = 900.0


@dataclass(slots=True)
class _Attempts:
    name: str
    remote: str
    failures: int = 0
    not_before: float = 0.0
    busy: bool = False
    last: float = 0.0
    first_failure_at: float = 0.0  # wall clock, for the admin's list


@dataclass(frozen=True, slots=True)
class Block:
    """One (name, address) the throttle is slowing down: what the admin page lists."""

    name: str
    remote: str
    failures: int
    wait_s: float
    since: float  # wall-clock time of the first failure of the run


ThrottleKey = tuple[str, str]


class LoginThrottle:
    """Sign-in attempts per (folded user name, remote address), in memory, event-loop only.

    `reserve` is atomic (no await inside): it refuses while another check of the same key is
    running or its backoff has not passed, else marks the key busy and returns it; `finish`
    records the verdict. The first `free_failures` failures cost nothing; failure n beyond
    them makes the key wait `base_s * 2**(n-1)` seconds, at most `max_s`. A success, or
    `forget_s` without an attempt, clears the key. It never refuses for longer than `max_s`,
    so nobody can lock another person out; guessing is slowed to one try a minute per key,
    and the global `VerifyBudget` bounds all keys together.
    """

    def __init__(
        self,
        *,
        free_failures: int = FREE_FAILURES,
        base_s: float = BACKOFF_BASE_S,
        max_s: float = BACKOFF_MAX_S,
        forget_s: float = THROTTLE_FORGET_S,
        max_keys: int = 10_000,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        if free_failures < 0 or base_s <= 0 or max_s < base_s or forget_s <= max_s:
            raise ValueError("login throttle: bad limits")
        self.free_failures = free_failures
        self.base_s = base_s
        self.max_s = max_s
        self.forget_s = forget_s
        self.max_keys = max_keys
        self._clock = clock
        self._wall = wall
        self._keys: dict[ThrottleKey, _Attempts] = {}

    def delay_after(self, failures: int) -> float:
        """Seconds a key waits after its `failures`-th failure in a row."""
        beyond = failures - self.free_failures
        if beyond <= 0:
            return 0.0
        return float(min(self.base_s * 2.0 ** min(beyond - 1, 30), self.max_s))

    def reserve(self, name: str, remote: str | None) -> tuple[ThrottleKey | None, float]:
        """(key, 0.0) when an attempt may go ahead now (the key is then busy until `finish`),
        else (None, seconds to wait)."""
        now = self._clock()
        key = (fold_name(name), remote or "")
        e = self._keys.get(key)
        if e is not None and not e.busy and now - e.last >= self.forget_s:
            del self._keys[key]
            e = None
        if e is None:
            self._prune(now)
            e = self._keys[key] = _Attempts(name, remote or "")
        if e.busy:
            return None, max(1.0, e.not_before - now)
        if now < e.not_before:
            return None, e.not_before - now
        e.busy = True
        e.last = now
        return key, 0.0

    def finish(self, key: ThrottleKey, ok: bool | None) -> float:
        """Record the verdict of a reserved attempt (None: it was never checked, e.g. the
        budget refused it). Returns the key's wait before its next attempt."""
        e = self._keys.get(key)
        if e is None:
            return 0.0
        e.busy = False
        if ok is None:
            return max(0.0, e.not_before - self._clock())
        if ok:
            del self._keys[key]
            return 0.0
        now = self._clock()
        if e.failures == 0:
            e.first_failure_at = self._wall()
        e.failures += 1
        e.last = now
        delay = self.delay_after(e.failures)
        e.not_before = now + delay
        return delay

    def blocks(self) -> list[Block]:
        """Keys being slowed down now (beyond their free failures), longest run first."""
        now = self._clock()
        out = [
            Block(e.name, e.remote, e.failures, max(0.0, e.not_before - now), e.first_failure_at)
            for e in self._keys.values()
            if e.failures > self.free_failures and now - e.last < self.forget_s
        ]
        return sorted(out, key=lambda b: (-b.failures, b.name, b.remote))

    def unlock(self, name: str, remote: str | None = None, *, before: float | None = None) -> int:
        """Forget the failures of `name` (from every address, or only `remote`; only runs that
        began at or before the wall-clock time `before`, if given); how many keys cleared."""
        folded = fold_name(name)
        gone = [
            k
            for k, e in self._keys.items()
            if k[0] == folded
            and (remote is None or k[1] == remote)
            and (before is None or e.first_failure_at <= before)
            and not e.busy
        ]
        for k in gone:
            del self._keys[k]
        return len(gone)

    def _prune(self, now: float) -> None:
        """Bound memory: at `max_keys`, forget idle keys with no failures in backoff, then (if
        still full) the least recently seen half."""
        if len(self._keys) < self.max_keys:
            return
        for k in [
            k
            for k, e in self._keys.items()
            if not e.busy and (e.failures <= self.free_failures or now - e.last >= self.forget_s)
        ]:
            del self._keys[k]
        if len(self._keys) >= self.max_keys:
            idle = sorted(
                (k for k, e in self._keys.items() if not e.busy), key=lambda k: self._keys[k].last
            )
            for k in idle[: len(idle) // 2]:
                del self._keys[k]


class Busy(Exception):
    """The hashing budget is spent: try again after `retry_after_s`."""

    def __init__(self, retry_after_s: float, why: str) -> None:
        super().__init__(why)
        self.retry_after_s = retry_after_s
        self.why = why


@dataclass(slots=True)
class _Bucket:
    tokens: float
    at: float


VERIFY_RATE_PER_S: Final = 5.0
VERIFY_BURST: Final = 10
VERIFY_PER_ADDRESS_RATE_PER_S: Final = 2.0
VERIFY_PER_ADDRESS_BURST: Final = 4
VERIFY_WORKERS: Final = 2
VERIFY_QUEUE: Final = 8
VERIFY_WAIT_S: Final = 10.0


HASHING_NICE: Final = 10


def _lowest_priority() -> None:
    """Run this thread (and the threads argon2 starts from it, which inherit it) at nice 10:
    against the event loop and the outputs (nice 0) hashing gets about a tenth of a contended
    core, so a flood of sign-ins cannot starve the heading, while a sign-in on a busy machine
    still takes seconds, not minutes (nice 19 starved it). Linux keeps a nice value per
    thread; elsewhere this does nothing."""
    with contextlib.suppress(AttributeError, OSError):
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), HASHING_NICE)


class VerifyBudget:
    """Every password verification runs here: in its own `workers` threads at a low CPU
    priority (never the event loop, never the thread pool the other routes use), at most
    `rate_per_s` a second overall and `per_address_rate_per_s` per address (token buckets of `burst` / `per_address_burst`),
    with at most `queue` waiting behind the running ones. Over any limit, `run` raises `Busy`
    at once (no waiting in line); a verification without a verdict after `wait_s` (the
    machine too busy to give the low-priority threads a turn) raises `Busy` then."""

    def __init__(
        self,
        *,
        rate_per_s: float = VERIFY_RATE_PER_S,
        burst: int = VERIFY_BURST,
        per_address_rate_per_s: float = VERIFY_PER_ADDRESS_RATE_PER_S,
        per_address_burst: int = VERIFY_PER_ADDRESS_BURST,
        workers: int = VERIFY_WORKERS,
        queue: int = VERIFY_QUEUE,
        wait_s: float = VERIFY_WAIT_S,
        max_addresses: int = 10_000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if min(rate_per_s, per_address_rate_per_s) <= 0 or min(burst, per_address_burst) < 1:
            raise ValueError("verify budget: bad rates")
        if workers < 1 or queue < 0:
            raise ValueError("verify budget: bad workers or queue")
        self.rate_per_s = rate_per_s
        self.burst = burst
        self.per_address_rate_per_s = per_address_rate_per_s
        self.per_address_burst = per_address_burst
        self.workers = workers
        self.queue = queue
        self.wait_s = wait_s
        self.max_addresses = max_addresses
        self._clock = clock
        self._global = _Bucket(float(burst), clock())
        self._per_address: dict[str, _Bucket] = {}
        self._executor = ThreadPoolExecutor(
            max_workers=workers, thread_name_prefix="verify", initializer=_lowest_priority
        )
        self._lock = threading.Lock()
        self._pending = 0  # submitted and not yet finished (running or queued)

    @property
    def pending(self) -> int:
        with self._lock:
            return self._pending

    @staticmethod
    def _fill(b: _Bucket, rate: float, cap: int, now: float) -> None:
        b.tokens = min(float(cap), b.tokens + (now - b.at) * rate)
        b.at = now

    def _take(self, remote: str) -> None:
        now = self._clock()
        self._fill(self._global, self.rate_per_s, self.burst, now)
        mine = self._per_address.get(remote)
        if mine is None:
            if len(self._per_address) >= self.max_addresses:
                full = [a for a, b in self._per_address.items() if now - b.at > 60.0]
                for a in full or list(self._per_address)[: self.max_addresses // 2]:
                    del self._per_address[a]
            mine = self._per_address[remote] = _Bucket(float(self.per_address_burst), now)
        self._fill(mine, self.per_address_rate_per_s, self.per_address_burst, now)
        if mine.tokens < 1.0:
            raise Busy((1.0 - mine.tokens) / self.per_address_rate_per_s, "address")
        if self._global.tokens < 1.0:
            raise Busy((1.0 - self._global.tokens) / self.rate_per_s, "global")
        mine.tokens -= 1.0
        self._global.tokens -= 1.0

    def busy_for(self, remote: str | None) -> float:
        """Seconds until `run` could take a verification from `remote` (0.0: it could now);
        takes nothing. Lets a caller refuse before it even reads the request body."""
        with self._lock:
            if self._pending >= self.workers + self.queue:
                return 1.0
        now = self._clock()
        g = min(float(self.burst), self._global.tokens + (now - self._global.at) * self.rate_per_s)
        wait = 0.0 if g >= 1.0 else (1.0 - g) / self.rate_per_s
        mine = self._per_address.get(remote or "")
        if mine is not None:
            m = min(
                float(self.per_address_burst),
                mine.tokens + (now - mine.at) * self.per_address_rate_per_s,
            )
            if m < 1.0:
                wait = max(wait, (1.0 - m) / self.per_address_rate_per_s)
        return wait

    async def run(self, remote: str | None, fn: Callable[[], T]) -> T:
        """`fn()` in the budget's threads, or `Busy` at once when over a limit."""
        with self._lock:
            full = self._pending >= self.workers + self.queue
        if full:
            raise Busy(1.0, "queue")
        self._take(remote or "")
        with self._lock:
            self._pending += 1
        job = self._executor.submit(fn)
        job.add_done_callback(self._done)  # also when cancelled before it ran
        try:
            result = await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(job)), self.wait_s)
        except TimeoutError:
            # starved (the hashing threads run at a low priority): answer now; a job not
            # yet started is dropped, a running one finishes and keeps its queue place till then
            job.cancel()
            raise Busy(1.0, "slow") from None
        return result

    def _done(self, _job: object) -> None:
        with self._lock:
            self._pending -= 1

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
