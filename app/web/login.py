"""Signing in and out of the console (``/login``, ``/logout``).

The sign-in form is refused when it was posted from another site (login CSRF), while the
password-hashing budget is spent (503 with ``Retry-After``, a page rendered once per
palette), and after too many failures for a name from one address (429). A good
password gets a signed session cookie (``HttpOnly``, ``SameSite=Strict``).
"""

from __future__ import annotations

import functools
import math

from fastapi import APIRouter, Request
from fastapi.responses import RedirectResponse, Response
from starlette.concurrency import run_in_threadpool

from app import auth
from app.faces.security import (
    SESSION_COOKIE,
    login_throttle,
    remote_of,
    same_origin,
    sync_unlocks,
    verify_budget,
)
from app.web.pages import (
    ENV,
    AsViewer,
    Viewer,
    form_field,
    prefs,
    render_page,
    runtime_of,
    safe_next,
)

router = APIRouter(include_in_schema=False)


@router.get("/login")
def login_page(request: Request, me: Viewer, next: str | None = None) -> Response:
    if me is not None:
        return RedirectResponse(safe_next(next), status_code=303)
    return render_page(
        request, "login.html", None, "login", next=safe_next(next), error=None, name=""
    )


def _login_refused(
    request: Request, status: int, error: str, *, nxt: str, name: str, retry_s: float = 0.0
) -> Response:
    resp = render_page(
        request, "login.html", None, "login", status_code=status, next=nxt, error=error, name=name
    )
    if retry_s > 0:
        resp.headers["Retry-After"] = str(max(1, math.ceil(retry_s)))
    return resp


@functools.lru_cache(maxsize=8)
def _busy_page(palette: str, seconds: int) -> bytes:
    """The "busy" sign-in page, rendered once per palette and wait: under a flood it is most
    of what the server answers, so it must cost next to nothing."""
    error = f"The server is busy checking sign-ins. Try again in {seconds} s."
    return (
        ENV.get_template("login.html")
        .render(me=None, active="login", palette=palette, units="deg", simulate=False,
                path="/login", next="/", error=error, name="")
        .encode("utf-8")
    )  # fmt: skip


def _login_busy(request: Request, retry_s: float) -> Response:
    seconds = min(60, max(1, math.ceil(retry_s)))
    palette, _ = prefs(request)
    return Response(
        _busy_page(palette, seconds),
        status_code=503,
        media_type="text/html",
        headers={"Retry-After": str(seconds), "Cache-Control": "no-store"},
    )


@router.post("/login")
async def login_post(request: Request) -> Response:
    if not same_origin(request.headers):  # login CSRF: a form posted from another site
        return _login_refused(
            request, 403, "This sign-in form came from another site.", nxt="/", name=""
        )
    remote = remote_of(request)
    budget = verify_budget(request.app)
    busy = budget.busy_for(remote)
    if busy > 0:  # refused before the form is parsed (the body is read: keep-alive holds)
        await request.body()
        return _login_busy(request, busy)
    form = await request.form()
    name, password = form_field(form, "name"), form.get("password")
    nxt = safe_next(form_field(form, "next"))
    password = password if isinstance(password, str) else ""
    if not name or not password:
        return _login_refused(
            request, 401, "Enter your user name and password.", nxt=nxt, name=name
        )
    throttle = login_throttle(request.app)
    key, wait = throttle.reserve(name, remote)
    if key is None and await sync_unlocks(request.app):
        key, wait = throttle.reserve(name, remote)
    if key is None:
        msg = (
            f"Too many failed sign-ins for {name} from this computer. "
            f"Try again in {max(1, math.ceil(wait))} s."
        )
        return _login_refused(request, 429, msg, nxt=nxt, name=name, retry_s=wait)
    rt = runtime_of(request)
    verdict: bool | None = None
    try:
        user = await budget.run(
            remote, functools.partial(rt.accounts.verify_password, name, password)
        )
        verdict = user is not None
    except auth.Busy as b:
        return _login_busy(request, b.retry_after_s)
    finally:
        throttle.finish(key, verdict)
    if user is None:
        return _login_refused(request, 401, "Wrong user name or password.", nxt=nxt, name=name)
    cookie, _session = await run_in_threadpool(
        functools.partial(rt.accounts.new_session, user.name, remote=remote)
    )
    resp = RedirectResponse(nxt, status_code=303)
    resp.set_cookie(
        SESSION_COOKIE,
        cookie,
        max_age=auth.SESSION_MAX_AGE_S,
        httponly=True,
        samesite="strict",
        path="/",
    )
    return resp


@router.post("/logout")
async def logout(request: Request, acting: AsViewer) -> Response:
    if isinstance(acting, Response):
        if acting.status_code == 401:
            return RedirectResponse("/login", status_code=303)
        return acting
    me, _ = acting
    if me.session is not None:
        await run_in_threadpool(
            functools.partial(
                runtime_of(request).accounts.end_session,
                me.session.nonce,
                why="logout",
                by=me.name,
            )
        )
    resp = RedirectResponse("/login", status_code=303)
    resp.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="strict")
    return resp
