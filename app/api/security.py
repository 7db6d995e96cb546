"""Who is asking: a bearer token (API) or a signed session cookie (console), and whether they
may do what they ask. Shared by the API and the console routes.

- `Authorization: Bearer <token>` → the token's scope (`read`, `operate`, `admin`).
- Session cookie → the user's role (`viewer`, `operator`, `admin`); a request that changes
  anything must also carry the session's CSRF token (header `X-CSRF-Token` or form field
  `csrf_token`). Bearer requests need no CSRF token: browsers never attach them by themselves.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal

from fastapi import HTTPException, Request
from starlette.concurrency import run_in_threadpool

from app import auth

SESSION_COOKIE = "satcompass_session"
CSRF_HEADER = "X-CSRF-Token"
CSRF_FIELD = "csrf_token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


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


class ApiError(HTTPException):
    """An error answered as JSON: {"error": code, "detail": text, "field"?: name}."""

    def __init__(self, status: int, code: str, detail: str, field: str | None = None) -> None:
        super().__init__(status_code=status, detail=detail)
        self.code = code
        self.field = field

    def body(self) -> dict[str, Any]:
        out: dict[str, Any] = {"error": self.code, "detail": self.detail}
        if self.field is not None:
            out["field"] = self.field
        return out


def remote_of(request: Request) -> str | None:
    return request.client.host if request.client else None


def principal_of(request: Request) -> Principal | None:
    """The caller, or None when no (valid) credentials came with the request."""
    if hasattr(request.state, "principal"):
        cached: Principal | None = request.state.principal
        return cached
    runtime = request.app.state.runtime
    store = runtime.store
    found: Principal | None = None
    header = request.headers.get("authorization")
    if header is not None:
        scheme, _, value = header.partition(" ")
        if scheme.lower() != "bearer" or not value.strip():
            raise ApiError(401, "unauthorized", "Authorization must be 'Bearer <token>'")
        token = store.verify_token(value.strip())
        if token is None:
            raise ApiError(401, "unauthorized", "unknown or revoked token")
        found = Principal(token.name, token.scope, "token")
    else:
        cookie = request.cookies.get(SESSION_COOKIE)
        if cookie:
            who = auth.session_user(store, runtime.session_secret, cookie)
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
        raise ApiError(401, "unauthorized", "sign in or send 'Authorization: Bearer <token>'")
    if not p.can(need):
        raise ApiError(403, "forbidden", f"{p.via} {p.name!r} ({p.level}) may not {need}")
    if request.method not in SAFE_METHODS and p.via == "session":
        assert p.session is not None
        submitted = await _csrf_submitted(request)
        if not auth.verify_csrf(request.app.state.runtime.session_secret, p.session, submitted):
            raise ApiError(403, "csrf", "missing or wrong CSRF token")
    return p


class Need:
    """FastAPI dependency: `principal: Principal = Depends(Need("operate"))`."""

    def __init__(self, level: str) -> None:
        self.level = level

    async def __call__(self, request: Request) -> Principal:
        return await authorize(request, self.level)
