"""Who is asking: a bearer token (API) or a signed session cookie (console), and whether they
may do what they ask. The one security module of both faces (app/api and app/web), used
through FastAPI dependencies:

- `Authorization: Bearer <token>` → the token's scope (`read`, `operate`, `admin`).
- Session cookie → the user's role (`viewer`, `operator`, `admin`); a request that changes
  anything must also carry the session's CSRF token (header `X-CSRF-Token` or form field
  `csrf_token`). Bearer requests need no CSRF token: browsers never attach them by themselves.

The API asks with :class:`Need` (``Depends(Need("operate"))``), which raises :class:`ApiError`
(401 / 403, answered as JSON). The console's dependencies (app/web/pages.py) are built on
:func:`signed_in` (``SignedIn``) and :func:`may_act`, which never raise: a page answers a
refusal with HTML of its own (a redirect to the sign-in page, a refusal page or fragment), so
they hand the verdict to the page instead.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Annotated, Any, Literal, TypeVar
from urllib.parse import urlsplit

from fastapi import Depends, Path, Request
from pydantic import AfterValidator, Field
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import FormData

from app import auth
from app.errors import ApiError as ApiError  # the console imports it from here
from app.errors import CsrfRefused, Forbidden, Unauthorized
from app.runtime.protocol import service_of, service_of_app

SESSION_COOKIE = "satcompass_session"
CSRF_HEADER = "X-CSRF-Token"
CSRF_FIELD = "csrf_token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

T = TypeVar("T")

# --------------------------------------------------------------------------------------------
# bounded inputs: what reaches SQLite or datetime arithmetic must fit them

# ids in paths (SQLite integers are 64-bit; 2**53 keeps them exact as JSON numbers too)
MAX_ID = 2**53
RowId = Annotated[int, Path(ge=1, le=MAX_ID)]

EARLIEST_TIME = datetime(1970, 1, 1, tzinfo=UTC)
LATEST_TIME = datetime(9999, 1, 1, tzinfo=UTC)


def bounded_time(v: datetime) -> datetime:
    """A time between 1970-01-01 and 9999-01-01 UTC (a time without a zone is UTC); anything
    else is refused (422 naming the field) before arithmetic on it can overflow."""
    aware = v if v.tzinfo is not None else v.replace(tzinfo=UTC)
    try:
        ok = EARLIEST_TIME <= aware <= LATEST_TIME
    except (OverflowError, ValueError):
        ok = False
    if not ok:
        raise ValueError("must be between 1970-01-01 and 9999-01-01 (UTC)")
    return v


# (not strict even in a strict body: a time comes as an ISO 8601 string)
When = Annotated[datetime, Field(strict=False), AfterValidator(bounded_time)]


@dataclass(frozen=True, slots=True)
class Principal:
    name: str
    level: str  # a role or a scope; compared with app.auth.allows
    via: Literal["session", "token"]
    session: auth.Session | None = None

    @property
    def role(self) -> str:
        return auth.role_for_scope(self.level) if self.via == "token" else self.level

    def can(self, need: str) -> bool:
        return auth.allows(self.level, need)


def remote_of(request: Request) -> str | None:
    return request.client.host if request.client else None


def principal_of(request: Request) -> Principal | None:
    """The caller, or None when no (valid) credentials came with the request."""
    if hasattr(request.state, "principal"):
        cached: Principal | None = request.state.principal
        return cached
    accounts = service_of(request).accounts
    found: Principal | None = None
    header = request.headers.get("authorization")
    if header is not None:
        scheme, _, value = header.partition(" ")
        if scheme.lower() != "bearer" or not value.strip():
            raise Unauthorized("Authorization must be 'Bearer <token>'")
        token = accounts.verify_token(value.strip())
        if token is None:
            raise Unauthorized("unknown or revoked token")
        found = Principal(token.name, token.scope, "token")
    else:
        cookie = request.cookies.get(SESSION_COOKIE)
        if cookie:
            who = accounts.session_user(cookie)
            if who is not None:
                user, session = who
                found = Principal(user.name, user.role, "session", session)
    request.state.principal = found
    return found


async def _csrf_submitted(request: Request) -> str | None:
    value = request.headers.get(CSRF_HEADER)
    if value:
        return value
    ctype = request.headers.get("content-type", "")
    if ctype.startswith(("application/x-www-form-urlencoded", "multipart/form-data")):
        form = await request.form()
        v = form.get(CSRF_FIELD)
        return v if isinstance(v, str) else None
    return None


# A verified bearer token is trusted for this long without asking the store again (the hot
# read, GET /heading, is polled by fire control): a revocation takes effect within it.
TOKEN_CACHE_S = 1.0
_TOKEN_CACHE_MAX = 1024


def _cached_token(request: Request) -> Principal | None:
    header = request.headers.get("authorization")
    if header is None:
        return None
    cache: dict[str, tuple[float, Principal]] = getattr(request.app.state, "token_cache", {})
    hit = cache.get(header)
    if hit is not None and time.monotonic() < hit[0]:
        return hit[1]
    return None


def _remember_token(request: Request, p: Principal) -> None:
    state = request.app.state
    cache: dict[str, tuple[float, Principal]] | None = getattr(state, "token_cache", None)
    if cache is None or len(cache) >= _TOKEN_CACHE_MAX:
        cache = state.token_cache = {}
    cache[request.headers["authorization"]] = (time.monotonic() + TOKEN_CACHE_S, p)


async def authorize(request: Request, need: str) -> Principal:
    """The caller if they may act at level ``need``; else 401 (no credentials) / 403."""
    p = _cached_token(request)
    if p is None:
        # in a thread: verifying a token may write its last-used time, which can wait on a lock
        p = await run_in_threadpool(principal_of, request)
        if p is not None and p.via == "token":
            _remember_token(request, p)
    if p is None:
        raise Unauthorized("sign in or send 'Authorization: Bearer <token>'")
    if not p.can(need):
        raise Forbidden(f"{p.via} {p.name!r} ({p.level}) may not {need}")
    if request.method not in SAFE_METHODS and p.via == "session":
        assert p.session is not None
        submitted = await _csrf_submitted(request)
        if not service_of(request).accounts.verify_csrf(p.session, submitted):
            raise CsrfRefused("missing or wrong CSRF token")
    return p


class Need:
    """FastAPI dependency: `principal: Principal = Depends(Need("operate"))`."""

    def __init__(self, level: str) -> None:
        self.level = level

    async def __call__(self, request: Request) -> Principal:
        return await authorize(request, self.level)


# the API's parameters: `def route(request: Request, p: Operate)`
Read = Annotated[Principal, Depends(Need("read"))]
Operate = Annotated[Principal, Depends(Need("operate"))]
Admin = Annotated[Principal, Depends(Need("admin"))]


# --------------------------------------------------------------------------------------------
# the console: who is signed in, and may they act


async def signed_in(request: Request) -> Principal | None:
    """FastAPI dependency of the console: the caller, or None when signed out. A malformed or
    unknown bearer token counts as signed out here (the API answers it 401)."""
    try:
        return await run_in_threadpool(principal_of, request)  # a store read
    except ApiError:
        return None


SignedIn = Annotated[Principal | None, Depends(signed_in)]


@dataclass(frozen=True, slots=True)
class Acting:
    """The verdict on a console POST: the caller and the submitted form, or why not
    (``refused``: an HTTP status and a sentence for the operator)."""

    principal: Principal | None
    form: FormData | None
    refused: tuple[int, str] | None = None


async def may_act(request: Request, p: Principal | None, need: str) -> Acting:
    """May the caller act at role ``need``? Signed in, the role, then (for a session) the CSRF
    token of the header or the form; the form is read only when the role allows."""
    if p is None:
        return Acting(None, None, (401, "sign in first"))
    if not auth.allows(p.role, need):
        return Acting(p, None, (403, f"{p.name} ({p.role}) may not do this; it needs {need}."))
    form = await request.form()
    if p.session is not None:
        submitted = request.headers.get(CSRF_HEADER) or form.get(CSRF_FIELD)
        accounts = service_of(request).accounts
        if not isinstance(submitted, str) or not accounts.verify_csrf(p.session, submitted):
            return Acting(p, form, (403, "The form was out of date (CSRF check). Reload the page."))
    return Acting(p, form)


# --------------------------------------------------------------------------------------------
# origins (login CSRF, cookie-authenticated WebSockets)


def same_origin(headers: Mapping[str, str]) -> bool:
    """False when the browser says the request comes from another site: an ``Origin`` whose
    host and port differ from ``Host`` (or ``null``), or, without Origin,
    ``Sec-Fetch-Site: cross-site``. No Origin at all (curl, scripts) passes."""
    origin = headers.get("origin")
    if origin is None:
        return headers.get("sec-fetch-site", "").lower() != "cross-site"
    if origin.strip().lower() == "null":
        return False
    host = headers.get("host", "").strip().lower()
    try:
        parts = urlsplit(origin.strip())
        netloc = parts.netloc.lower()
    except ValueError:
        return False
    if parts.scheme not in ("http", "https") or not netloc:
        return False
    default = {"http": ":80", "https": ":443"}[parts.scheme]
    return netloc == host or netloc + default == host or netloc == host + default


# --------------------------------------------------------------------------------------------
# sign-in: the throttle and the hashing budget live on the app, one of each per process

UNLOCK_POLL_S = 1.0


def login_throttle(app: Any) -> auth.LoginThrottle:
    st = app.state
    t = getattr(st, "login_throttle", None)
    if not isinstance(t, auth.LoginThrottle):
        t = st.login_throttle = auth.LoginThrottle()
    return t


def verify_budget(app: Any) -> auth.VerifyBudget:
    st = app.state
    b = getattr(st, "verify_budget", None)
    if not isinstance(b, auth.VerifyBudget):
        b = st.verify_budget = auth.VerifyBudget()
    return b


async def sync_unlocks(app: Any, *, force: bool = False) -> bool:
    """Apply the unlock requests written to the store (by `satcompass user unlock` or another
    process) since the last look, at most once a second unless forced. True when one applied."""
    st = app.state
    now = time.monotonic()
    if not force and now - getattr(st, "unlocks_polled_at", -1e9) < UNLOCK_POLL_S:
        return False
    st.unlocks_polled_at = now
    accounts = service_of_app(app).accounts
    throttle = login_throttle(app)
    lifted = False
    while True:
        rows = await run_in_threadpool(accounts.unlocks_after, getattr(st, "unlocks_seen_id", 0))
        for rid, folded, at in rows:
            st.unlocks_seen_id = rid
            lifted = throttle.unlock(folded, before=at) > 0 or lifted
        if len(rows) < 1000:
            return lifted


# --------------------------------------------------------------------------------------------
# open streams end when their session does


async def while_alive(
    items: AsyncIterator[T],
    alive: Callable[[], bool],
    *,
    every_s: float = auth.SESSION_RECHECK_S,
) -> AsyncIterator[T]:
    """Pass `items` through, asking `alive()` (in a thread: it reads the store) every
    `every_s` seconds, also while no item comes; stop as soon as it says no."""
    it = items.__aiter__()
    pending: asyncio.Future[T] | None = None
    next_check = time.monotonic() + every_s
    try:
        while True:
            if pending is None:
                pending = asyncio.ensure_future(it.__anext__())
            timeout = max(0.0, next_check - time.monotonic())
            done, _ = await asyncio.wait({pending}, timeout=timeout)
            if pending in done:
                fut, pending = pending, None
                try:
                    item = fut.result()
                except StopAsyncIteration:
                    return
                yield item
            if time.monotonic() >= next_check:
                if not await run_in_threadpool(alive):
                    return
                next_check = time.monotonic() + every_s
    finally:
        if pending is not None:
            pending.cancel()
            with contextlib.suppress(BaseException):
                await pending
        aclose = getattr(it, "aclose", None)
        if aclose is not None:
            with contextlib.suppress(Exception):
                await aclose()


def session_guard(request: Request, p: Principal | None) -> Callable[[], bool] | None:
    """For a session caller, the check an open stream repeats; None for a token caller."""
    if p is None or p.via != "session" or p.session is None:
        return None
    accounts = service_of(request).accounts
    session = p.session
    return lambda: accounts.session_alive(session)
