"""The operator console: HTML pages, htmx fragments, one SSE stream per page, CSV export.

Thin, like the API: every route validates, asks the runtime or the store, and renders a
template from ``templates/``. No heading math here. Who may do what:

- signed out: only ``/login`` and ``/static/*`` (everything else redirects to the login page);
- viewer: every page, no action buttons, and every POST answers 403;
- operator: accept / reject / override / clear, acknowledge alarms, the simulator's demo controls;
- admin: settings, users and API tokens too.

Every POST needs the session's CSRF token (``X-CSRF-Token`` header — htmx sends it from
``hx-headers`` on ``<body>`` — or the ``csrf_token`` form field). Anything that changes the
heading fire control receives (accept, override, clear) takes two steps: the first POST answers
with a confirmation, the second carries ``confirm=yes``.

Streams: ``/console/stream`` (live page) and ``/console/devices/stream`` (devices page) are the
only EventSource of their page. The live stream sends ``heading`` as JSON (read by
static/console.js, up to 10 Hz) and HTML fragments (``status``, ``proposal``, ``alarms``,
``recent``, ``sim``) that htmx swaps in with ``sse-swap``; a fragment is sent only when its HTML
changed since the last one sent on that connection.

Why one file (for now): the console's pages share one router, its fragment renderers and its
sign-in/CSRF helpers (``_me``, ``_page``, ``_acting``), which the fleet view reuses too. Issue #17
splits it into one router per page group (live, actions, history, devices, settings, admin,
login) over a shared face-security module; until then one file keeps those helpers in one place.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import functools
import hashlib
import io
import json
import math
import re
import time
from collections.abc import AsyncIterator, Iterator, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Final
from urllib.parse import quote, urlencode

import jinja2
from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import (
    FileResponse,
    HTMLResponse,
    RedirectResponse,
    Response,
    StreamingResponse,
)
from markupsafe import Markup
from sse_starlette import EventSourceResponse, ServerSentEvent
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import FormData

from app import auth
from app.api.security import (
    CSRF_FIELD,
    CSRF_HEADER,
    SESSION_COOKIE,
    ApiError,
    Principal,
    RowId,
    bounded_time,
    login_throttle,
    principal_of,
    remote_of,
    same_origin,
    sync_unlocks,
    verify_budget,
    while_alive,
)
from app.config import setting_range_problem
from app.web import plots, rose, views
from app.web.security import SecurityHeadersMiddleware

ROOT: Final = Path(__file__).resolve().parent.parent.parent
TEMPLATES_DIR: Final = ROOT / "templates"
STATIC_DIR: Final = ROOT / "static"

PALETTES: Final = ("day", "dusk", "night")
UNITS: Final = ("deg", "mil")
PAGE_SIZE: Final = 25
MAX_PAGE: Final = 10_000_000 // PAGE_SIZE  # the API's largest offset
PLOT_LIMIT: Final = 1000
CSV_CHUNK: Final = 500
MONITOR_LINES: Final = 40
HEALTH_INTERVAL_S: Final = 1.0
STREAM_PING_S: Final = 15
STREAM_SEND_TIMEOUT_S: Final = 5.0
STREAM_RETRY_MS: Final = 2000
PREF_MAX_AGE_S: Final = 365 * 86400

router = APIRouter(include_in_schema=False)


# --------------------------------------------------------------------------------------------
# templates and static assets


def _asset_version(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:10]
    except OSError:
        return "0"


_ASSET_VERSIONS: dict[str, str] = {}


def static_url(name: str) -> str:
    """``/static/<name>?v=<content hash>`` (cache-busting; the hash is taken once)."""
    v = _ASSET_VERSIONS.get(name)
    if v is None:
        v = _ASSET_VERSIONS[name] = _asset_version(STATIC_DIR / name)
    return f"/static/{quote(name)}?v={v}"


ENV: Final = jinja2.Environment(
    loader=jinja2.FileSystemLoader(str(TEMPLATES_DIR)),
    autoescape=jinja2.select_autoescape(("html", "svg", "xml")),
    trim_blocks=True,
    lstrip_blocks=True,
)
ENV.globals.update(
    static_url=static_url,
    ROSE_TICKS=rose.TICKS,
    ROSE_LABELS=rose.LABELS,
    CSRF_FIELD=CSRF_FIELD,
)
ENV.filters.update(
    deg=views.deg,
    bearing=views.bearing,
    signed=views.signed,
    age=views.age,
    clock=views.clock,
    mode_word=views.mode_word,
    mode_key=views.mode_key,
    alarm_title=views.alarm_title,
    status_word=views.status_word,
    gate_short=views.gate_short,
    reason_words=views.reason_words,
    action_words=views.action_words,
    num=views.num,
    setting_groups=views.setting_groups,
)


def render_fragment(name: str, **ctx: Any) -> str:
    return ENV.get_template(name).render(**ctx)


# --------------------------------------------------------------------------------------------
# who is asking, and their preferences


@dataclass(frozen=True, slots=True)
class Me:
    name: str
    role: str
    csrf: str | None
    session: auth.Session | None

    @property
    def can_operate(self) -> bool:
        return auth.allows(self.role, "operator")

    @property
    def is_admin(self) -> bool:
        return auth.allows(self.role, "admin")

    @property
    def csrf_headers(self) -> str:
        return json.dumps({CSRF_HEADER: self.csrf or ""})


def _me_from(p: Principal | None) -> Me | None:
    if p is None:
        return None
    csrf = p.session.csrf if p.session is not None else None
    return Me(p.name, p.role, csrf, p.session)


def _me(request: Request) -> Me | None:
    """The signed-in user (blocking: reads the store), or None."""
    try:
        return _me_from(principal_of(request))
    except ApiError:  # a malformed or unknown bearer token: treat as signed out
        return None


def _prefs(request: Request) -> tuple[str, str]:
    palette = request.cookies.get("palette", "day")
    units = request.cookies.get("units", "deg")
    return (palette if palette in PALETTES else "day", units if units in UNITS else "deg")


def _rt(request: Request) -> Any:
    return request.app.state.runtime


def _simulating(rt: Any) -> bool:
    return getattr(rt, "simulator", None) is not None


def _is_htmx(request: Request) -> bool:
    return request.headers.get("hx-request") == "true"


def _page(
    request: Request,
    template: str,
    me: Me | None,
    active: str,
    status_code: int = 200,
    **ctx: Any,
) -> HTMLResponse:
    palette, units = _prefs(request)
    rt = _rt(request)
    html = ENV.get_template(template).render(
        me=me,
        active=active,
        palette=palette,
        units=units,
        simulate=_simulating(rt),
        path=request.url.path,
        **ctx,
    )
    return HTMLResponse(html, status_code=status_code, headers={"Cache-Control": "no-store"})


def _to_login(request: Request) -> Response:
    target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    url = "/login?" + urlencode({"next": target})
    if _is_htmx(request):
        return Response(status_code=401, headers={"HX-Redirect": url})
    return RedirectResponse(url, status_code=303)


def _safe_next(value: str | None) -> str:
    """Only a local path (``/...``, not ``//host``) may be a redirect target."""
    if value and value.startswith("/") and not value.startswith("//") and "\\" not in value:
        return value
    return "/"


class _Refused(Exception):
    def __init__(self, response: Response) -> None:
        self.response = response


def _refusal(request: Request, status: int, message: str) -> Response:
    if status == 401:
        return _to_login(request)
    palette, _ = _prefs(request)
    html = render_fragment("fragments/refused.html", status=status, message=message)
    if not _is_htmx(request):
        html = ENV.get_template("refused.html").render(
            me=None,
            active="",
            palette=palette,
            units="deg",
            simulate=False,
            message=message,
            status=status,
            path=request.url.path,
        )
    return HTMLResponse(html, status_code=status)


async def _acting(request: Request, need: str) -> tuple[Me, FormData]:
    """The caller, if they may act at ``need`` with a valid CSRF token; else raise _Refused."""
    me = await run_in_threadpool(_me, request)
    if me is None:
        raise _Refused(_refusal(request, 401, "sign in first"))
    if not auth.allows(me.role, need):
        raise _Refused(
            _refusal(request, 403, f"{me.name} ({me.role}) may not do this; it needs {need}.")
        )
    form = await request.form()
    if me.session is not None:
        submitted = request.headers.get(CSRF_HEADER) or form.get(CSRF_FIELD)
        secret = _rt(request).session_secret
        if not isinstance(submitted, str) or not auth.verify_csrf(secret, me.session, submitted):
            raise _Refused(
                _refusal(request, 403, "The form was out of date (CSRF check). Reload the page.")
            )
    return me, form


def _field(form: FormData, name: str) -> str:
    v = form.get(name)
    return v.strip() if isinstance(v, str) else ""


async def _runtime_call(coro: Any) -> tuple[dict[str, Any] | None, str | None, int]:
    """Await a runtime action: (result, None, 200) or (None, message, 404/409/422)."""
    from app import runtime as runtime_mod

    try:
        result = await coro
    except runtime_mod.Invalid as e:
        return None, _exc_text(e), 422
    except runtime_mod.Conflict as e:
        return None, _exc_text(e), 409
    except runtime_mod.NotFound as e:
        return None, _exc_text(e), 404
    return (result if isinstance(result, dict) else {}), None, 200


def _exc_text(e: Exception) -> str:
    for attr in ("message", "msg"):
        v = getattr(e, attr, None)
        if isinstance(v, str) and v:
            return v
    return str(e) or type(e).__name__


def _flash(message: str, kind: str = "ok") -> str:
    return render_fragment("fragments/flash.html", message=message, kind=kind)


# --------------------------------------------------------------------------------------------
# static files, preferences, sign-in


def install(app: FastAPI) -> None:
    """What the console needs besides its router: the security headers on every response."""
    app.add_middleware(SecurityHeadersMiddleware)


@router.get("/static/{name:path}")
def static_file(name: str) -> Response:
    base = STATIC_DIR.resolve()
    try:
        path = (base / name).resolve()
    except (OSError, ValueError):
        return Response(status_code=404)
    if base not in path.parents or not path.is_file() or path.name.startswith("."):
        return Response(status_code=404)
    if path.suffix in (".md", ".gz") or "LICENSE" in path.name:
        media = "text/plain; charset=utf-8"
    else:
        media = None
    return FileResponse(path, media_type=media, headers={"Cache-Control": "public, max-age=86400"})


@router.get("/favicon.ico")
def favicon() -> Response:
    return RedirectResponse(static_url("favicon.svg"), status_code=301)


@router.get("/console/prefs")
def set_prefs(
    request: Request, palette: str | None = None, units: str | None = None, next: str | None = None
) -> Response:
    """Set the palette / units cookies and go back (the no-script path of the toggles)."""
    resp = RedirectResponse(_safe_next(next), status_code=303)
    if palette in PALETTES:
        resp.set_cookie("palette", palette, max_age=PREF_MAX_AGE_S, samesite="strict", path="/")
    if units in UNITS:
        resp.set_cookie("units", units, max_age=PREF_MAX_AGE_S, samesite="strict", path="/")
    return resp


@router.get("/login")
def login_page(request: Request, next: str | None = None) -> Response:
    me = _me(request)
    if me is not None:
        return RedirectResponse(_safe_next(next), status_code=303)
    return _page(request, "login.html", None, "login", next=_safe_next(next), error=None, name="")


def _login_refused(
    request: Request, status: int, error: str, *, nxt: str, name: str, retry_s: float = 0.0
) -> Response:
    resp = _page(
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
    palette, _ = _prefs(request)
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
    name, password = _field(form, "name"), form.get("password")
    nxt = _safe_next(_field(form, "next"))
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
    rt = _rt(request)
    verdict: bool | None = None
    try:
        user = await budget.run(remote, functools.partial(rt.store.verify_password, name, password))
        verdict = user is not None
    except auth.Busy as b:
        return _login_busy(request, b.retry_after_s)
    finally:
        throttle.finish(key, verdict)
    if user is None:
        return _login_refused(request, 401, "Wrong user name or password.", nxt=nxt, name=name)
    cookie, _session = await run_in_threadpool(
        functools.partial(auth.new_session, rt.store, rt.session_secret, user.name, remote=remote)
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
async def logout(request: Request) -> Response:
    try:
        me, _ = await _acting(request, "viewer")
    except _Refused as r:
        if r.response.status_code == 401:
            return RedirectResponse("/login", status_code=303)
        return r.response
    if me.session is not None:
        await run_in_threadpool(
            functools.partial(
                _rt(request).store.end_session, me.session.nonce, why="logout", by=me.name
            )
        )
    resp = RedirectResponse("/login", status_code=303)
    resp.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="strict")
    return resp


# --------------------------------------------------------------------------------------------
# live page


def _live_fragments(rt: Any, status: dict[str, Any], me: Me, units: str) -> dict[str, str]:
    proposal = status.get("proposal") if isinstance(status.get("proposal"), dict) else None
    alarms = [a for a in (status.get("alarms") or []) if isinstance(a, dict)]
    return {
        "status": render_fragment(
            "fragments/status.html", s=status, units=units, gate_text=views.gate_text(status)
        ),
        "proposal": render_fragment(
            "fragments/proposal.html",
            p=proposal,
            s=status,
            me=me,
            units=units,
            error=None,
            reason="",
        ),
        "alarms": render_fragment(
            "fragments/alarms.html",
            alarms=[a for a in alarms if not a.get("acknowledged")],
            me=me,
        ),
        "sim": render_fragment("fragments/sim_truth.html", sim=status.get("simulate"), units=units)
        if _simulating(rt)
        else "",
    }


def _recent(rt: Any) -> list[dict[str, Any]]:
    try:
        got = rt.actions(limit=6, offset=0, since=None, until=None)
    except Exception:  # the store may be briefly unavailable; the page shows nothing new
        return []
    items = got.get("items") if isinstance(got, dict) else None
    return [i for i in (items or []) if isinstance(i, dict)]


# The console's pages read the runtime's in-memory state (engine, devices, settings), which the
# event loop mutates: their handlers are async, so they run on the loop too, never beside it in a
# worker thread; store reads (the signed-in user, recent actions) go to the thread pool.


@router.get("/")
async def live(request: Request) -> Response:
    me = await run_in_threadpool(_me, request)  # a store read
    if me is None:
        return _to_login(request)
    rt = _rt(request)
    _, units = _prefs(request)
    recent = await run_in_threadpool(_recent, rt)  # a store read
    status = rt.status()
    heading = rt.heading()
    return _page(
        request,
        "index.html",
        me,
        "live",
        h=heading,
        s=status,
        frag=_live_fragments(rt, status, me, units),
        recent=render_fragment("fragments/recent.html", actions=recent),
        override=render_fragment(
            "fragments/override.html", me=me, h=heading, error=None, value="", reason=""
        ),
    )


@router.get("/console/stream")
async def live_stream(request: Request) -> Response:
    me = await run_in_threadpool(_me, request)
    if me is None:
        return Response(status_code=401)
    rt = _rt(request)
    _, units = _prefs(request)

    async def events() -> AsyncIterator[ServerSentEvent]:
        last: dict[str, str] = {}

        def changed(frags: Mapping[str, str]) -> Iterator[ServerSentEvent]:
            for name, html in frags.items():
                if last.get(name) != html:
                    last[name] = html
                    yield ServerSentEvent(data=html, event=name)

        async with rt.subscribe() as sub:
            yield ServerSentEvent(data=_json(rt.heading()), event="heading", retry=STREAM_RETRY_MS)
            for ev in changed(_live_fragments(rt, rt.status(), me, units)):
                yield ev
            async for event, data in sub:
                if event == "heading":
                    yield ServerSentEvent(data=_json(data), event="heading")
                elif event == "status":
                    status = data if "state" in data else rt.status()
                    for ev in changed(_live_fragments(rt, status, me, units)):
                        yield ev
                elif event in ("proposal", "alarm", "correction", "action"):
                    for ev in changed(_live_fragments(rt, rt.status(), me, units)):
                        yield ev
                    if event in ("action", "correction"):
                        recent = await run_in_threadpool(_recent, rt)
                        html = render_fragment("fragments/recent.html", actions=recent)
                        for ev in changed({"recent": html}):
                            yield ev

    return EventSourceResponse(
        _while_signed_in(request, me, events()),
        ping=STREAM_PING_S,
        send_timeout=STREAM_SEND_TIMEOUT_S,
        headers={"Cache-Control": "no-store"},
    )


def _while_signed_in(
    request: Request, me: Me, items: AsyncIterator[ServerSentEvent]
) -> AsyncIterator[ServerSentEvent]:
    """A console stream that ends within seconds of its session ending (logout, password,
    role or disable)."""
    if me.session is None:
        return items
    store, session = _rt(request).store, me.session
    return while_alive(items, lambda: auth.session_alive(store, session))


def _json(data: Any) -> str:
    return json.dumps(data, separators=(",", ":"), default=str)


def _proposal_response(
    request: Request,
    me: Me,
    *,
    message: str | None = None,
    error: str | None = None,
    status_code: int = 200,
    reason: str = "",
) -> Response:
    rt = _rt(request)
    _, units = _prefs(request)
    status = rt.status()
    proposal = status.get("proposal") if isinstance(status.get("proposal"), dict) else None
    html = render_fragment(
        "fragments/proposal.html",
        p=proposal,
        s=status,
        me=me,
        units=units,
        error=error,
        reason=reason,
    )
    if message:
        html += _flash(message)
    if not _is_htmx(request):
        return _page(
            request,
            "action.html",
            me,
            "live",
            status_code=status_code,
            body=Markup(html),
            title="Proposal",
        )
    return HTMLResponse(html, status_code=status_code)


def _confirm_response(
    request: Request,
    me: Me,
    *,
    title: str,
    lines: list[str],
    action: str,
    fields: dict[str, str],
    target: str,
    cancel: str,
) -> Response:
    html = render_fragment(
        "fragments/confirm.html",
        me=me,
        title=title,
        lines=lines,
        action=action,
        fields=fields,
        target=target,
        cancel=cancel,
    )
    if not _is_htmx(request):
        return _page(request, "action.html", me, "live", body=Markup(html), title=title)
    return HTMLResponse(html)


def _current_summary(rt: Any, units: str) -> list[str]:
    h = rt.heading()
    return [
        f"Heading sent now: {views.bearing(h.get('heading_deg'), units)} "
        f"({views.mode_word(h.get('mode'))}), correction {views.signed(h.get('correction_deg'), units)}.",
        f"Compass heading: {views.bearing(h.get('heading_raw_deg'), units)}.",
    ]


@router.get("/console/fragments/proposal")
async def proposal_fragment(request: Request) -> Response:
    me = await run_in_threadpool(_me, request)
    if me is None:
        return _to_login(request)
    return _proposal_response(request, me)


@router.get("/console/fragments/override")
async def override_fragment(request: Request) -> Response:
    me = await run_in_threadpool(_me, request)
    if me is None:
        return _to_login(request)
    rt = _rt(request)
    html = render_fragment(
        "fragments/override.html", me=me, h=rt.heading(), error=None, value="", reason=""
    )
    return HTMLResponse(html)


@router.post("/console/proposals/{proposal_id}/accept")
async def accept(request: Request, proposal_id: RowId) -> Response:
    try:
        me, form = await _acting(request, "operator")
    except _Refused as r:
        return r.response
    rt = _rt(request)
    _, units = _prefs(request)
    if _field(form, "confirm") != "yes":
        status = rt.status()
        p = status.get("proposal") if isinstance(status.get("proposal"), dict) else None
        if p is None or p.get("id") != proposal_id:
            return _proposal_response(
                request,
                me,
                error=f"Correction #{proposal_id} is no longer the open proposal.",
                status_code=409,
            )
        return _confirm_response(
            request,
            me,
            title=f"Apply correction #{proposal_id}?",
            lines=[
                views.heading_after(rt.heading(), p.get("value_deg"), units),
                f"New correction: {views.signed(p.get('value_deg'), units)}.",
                *_current_summary(rt, units),
                "Fire control, the ACU and the radar will receive the corrected heading at once.",
            ],
            action=f"/console/proposals/{proposal_id}/accept",
            fields={},
            target="#proposal-panel",
            cancel="/console/fragments/proposal",
        )
    _, err, code = await _runtime_call(
        rt.accept(proposal_id, me.name, remote_of(request), role=me.role)
    )
    if err:
        return _proposal_response(request, me, error=err, status_code=code)
    return _proposal_response(
        request, me, message=f"Correction #{proposal_id} applied by {me.name}."
    )


@router.post("/console/proposals/{proposal_id}/reject")
async def reject(request: Request, proposal_id: RowId) -> Response:
    try:
        me, form = await _acting(request, "operator")
    except _Refused as r:
        return r.response
    reason = _field(form, "reason")
    if not reason or auth.text_problem(reason):
        return _proposal_response(
            request,
            me,
            error=auth.text_problem(reason) or "Give a reason for rejecting the correction.",
            status_code=422,
        )
    rt = _rt(request)
    _, err, code = await _runtime_call(
        rt.reject(proposal_id, me.name, reason, remote_of(request), role=me.role)
    )
    if err:
        return _proposal_response(request, me, error=err, status_code=code, reason=reason)
    return _proposal_response(
        request, me, message=f"Correction #{proposal_id} rejected by {me.name}."
    )


def _override_response(
    request: Request,
    me: Me,
    *,
    error: dict[str, str] | None = None,
    value: str = "",
    reason: str = "",
    message: str | None = None,
    status_code: int = 200,
) -> Response:
    rt = _rt(request)
    html = render_fragment(
        "fragments/override.html", me=me, h=rt.heading(), error=error, value=value, reason=reason
    )
    if message:
        html += _flash(message)
    if not _is_htmx(request):
        return _page(
            request,
            "action.html",
            me,
            "live",
            status_code=status_code,
            body=Markup(html),
            title="Manual correction",
        )
    return HTMLResponse(html, status_code=status_code)


@router.post("/console/override")
async def override(request: Request) -> Response:
    try:
        me, form = await _acting(request, "operator")
    except _Refused as r:
        return r.response
    text, reason = _field(form, "value_deg"), _field(form, "reason")
    value, value_error = views.parse_heading_value(text)
    errors: dict[str, str] = {}
    if value_error:
        errors["value_deg"] = value_error
    if not reason:
        errors["reason"] = "Give a reason for the manual correction."
    elif why := auth.text_problem(reason):
        errors["reason"] = why[:1].upper() + why[1:] + "."
    if errors:
        return _override_response(
            request, me, error=errors, value=text, reason=reason, status_code=422
        )
    assert value is not None
    rt = _rt(request)
    _, units = _prefs(request)
    if _field(form, "confirm") != "yes":
        return _confirm_response(
            request,
            me,
            title="Set a manual correction?",
            lines=[
                views.heading_after(rt.heading(), value, units),
                f"Manual correction: {views.signed(value, units)} — reason: “{reason}”.",
                *_current_summary(rt, units),
                "The output mode becomes M (manual) and fire control receives the new heading at once.",
            ],
            action="/console/override",
            fields={"value_deg": repr(value), "reason": reason},
            target="#override-panel",
            cancel="/console/fragments/override",
        )
    _, err, code = await _runtime_call(
        rt.override(value, me.name, reason, remote_of(request), role=me.role)
    )
    if err:
        return _override_response(
            request, me, error={"value_deg": err}, value=text, reason=reason, status_code=code
        )
    return _override_response(
        request, me, message=f"Manual correction {views.signed(value, units)} set by {me.name}."
    )


@router.post("/console/clear")
async def clear(request: Request) -> Response:
    try:
        me, form = await _acting(request, "operator")
    except _Refused as r:
        return r.response
    rt = _rt(request)
    _, units = _prefs(request)
    reason = _field(form, "reason") or None
    if reason is not None and (why := auth.text_problem(reason)):
        return _override_response(request, me, error={"reason": why}, status_code=422)
    if _field(form, "confirm") != "yes":
        return _confirm_response(
            request,
            me,
            title="Clear the correction?",
            lines=[
                views.heading_after(rt.heading(), None, units),
                *_current_summary(rt, units),
                "Fire control will receive the uncorrected compass heading until the next "
                "correction.",
            ],
            action="/console/clear",
            fields={"reason": reason or ""},
            target="#override-panel",
            cancel="/console/fragments/override",
        )
    _, err, code = await _runtime_call(rt.clear(me.name, reason, remote_of(request), role=me.role))
    if err:
        return _override_response(request, me, error={"value_deg": err}, status_code=code)
    return _override_response(request, me, message=f"Correction cleared by {me.name}.")


@router.post("/console/alarms/{alarm_id}/ack")
async def ack_alarm(request: Request, alarm_id: str) -> Response:
    try:
        me, _ = await _acting(request, "operator")
    except _Refused as r:
        return r.response
    rt = _rt(request)
    _, err, code = await _runtime_call(
        rt.ack_alarm(alarm_id, me.name, remote_of(request), role=me.role)
    )
    status = rt.status()
    alarms = [a for a in (status.get("alarms") or []) if isinstance(a, dict)]
    html = render_fragment(
        "fragments/alarms.html",
        alarms=[a for a in alarms if not a.get("acknowledged")],
        me=me,
    )
    html += (
        _flash(err, "error")
        if err
        else _flash(f"Alarm “{views.alarm_title(alarm_id)}” acknowledged by {me.name}.")
    )
    if not _is_htmx(request):
        return _page(
            request, "action.html", me, "live", status_code=code, body=Markup(html), title="Alarms"
        )
    return HTMLResponse(html, status_code=code if err else 200)


# --------------------------------------------------------------------------------------------
# simulator demo controls


@router.post("/console/sim/{what}")
async def sim_control(request: Request, what: str) -> Response:
    try:
        me, form = await _acting(request, "operator")
    except _Refused as r:
        return r.response
    rt = _rt(request)
    if not _simulating(rt):
        return _refusal(request, 404, "The demo controls exist only in simulate mode.")
    kwargs: dict[str, Any]
    if what == "drive":
        text = _field(form, "heading_deg")
        heading: float | None = None
        if text:
            try:
                heading = views.decimal(text)
            except ValueError:
                heading = math.nan
            if not math.isfinite(heading) or not 0.0 <= heading < 360.0:
                return _sim_response(
                    request, error="Heading must be in [0, 360) degrees.", status_code=422
                )
        kwargs = {"heading_deg": heading, "distance_m": 2000.0}
        done = f"Driving to a new site{'' if heading is None else f', heading {heading:.1f}°'}."
    elif what == "radar":
        on = _field(form, "on") == "1"
        kwargs, done = {"on": on}, f"Radar {'on' if on else 'off'}."
    elif what == "satellite":
        available = _field(form, "available") == "1"
        kwargs = {"available": available}
        done = "Satellite restored." if available else "Satellite lost."
    else:
        return _refusal(request, 404, f"No demo control {what!r}.")
    got, err, code = await _runtime_call(
        rt.sim_action(what, me.name, remote_of(request), role=me.role, **kwargs)
    )
    if err:
        return _sim_response(request, error=err, status_code=code)
    return _sim_response(request, message=done + views.arrival_words(got))


def _sim_response(
    request: Request,
    *,
    message: str | None = None,
    error: str | None = None,
    status_code: int = 200,
) -> Response:
    html = _flash(error, "error") if error else _flash(message or "done")
    if not _is_htmx(request):
        return (
            RedirectResponse("/", status_code=303)
            if not error
            else HTMLResponse(html, status_code=status_code)
        )
    return HTMLResponse(html, status_code=status_code)


# --------------------------------------------------------------------------------------------
# history


def _parse_when(text: str | None) -> tuple[float | None, str]:
    """``2026-12-12T05:30`` (UTC, as a datetime-local field sends it) -> UNIX seconds; a time
    that does not parse, or lies outside 1970..9999, is no filter."""
    if not text or len(text) > 64:
        return None, ""
    try:
        dt = bounded_time(datetime.fromisoformat(text.strip().replace("Z", "+00:00")))
        if dt.tzinfo is None:
            dt = dt.replace(tzinfo=UTC)
        return dt.timestamp(), dt.astimezone(UTC).strftime("%Y-%m-%dT%H:%M")
    except (ValueError, OverflowError):
        return None, ""


@dataclass(frozen=True, slots=True)
class HistoryQuery:
    kind: str
    status: str | None
    since: float | None
    until: float | None
    since_text: str
    until_text: str
    page: int

    def query(self, **changes: Any) -> str:
        params = {
            "kind": self.kind,
            "status": self.status or "",
            "since": self.since_text,
            "until": self.until_text,
            "page": str(self.page),
        }
        params.update({k: str(v) for k, v in changes.items()})
        return urlencode({k: v for k, v in params.items() if v and not (k == "page" and v == "1")})


def _history_query(request: Request) -> HistoryQuery:
    q = request.query_params
    kind = q.get("kind", "corrections")
    kind = kind if kind in ("corrections", "actions") else "corrections"
    status = q.get("status") or None
    if status not in (None, "proposed", "applied", "rejected", "superseded"):
        status = None
    since, since_text = _parse_when(q.get("since"))
    until, until_text = _parse_when(q.get("until"))
    text = q.get("page", "1")
    # ASCII digits only, and a page SQLite can offset to (beyond the last page shows none)
    ok = text.isascii() and text.isdigit() and len(text) <= 9
    page = min(max(1, int(text)), MAX_PAGE) if ok else 1
    return HistoryQuery(kind, status, since, until, since_text, until_text, page)


def _items(got: Any) -> tuple[list[dict[str, Any]], int]:
    if not isinstance(got, dict):
        return [], 0
    items = [i for i in (got.get("items") or []) if isinstance(i, dict)]
    total = got.get("total")
    return items, int(total) if isinstance(total, int) else len(items)


def _is_manual(c: Mapping[str, Any]) -> bool:
    """An operator's override rather than a measured correction."""
    return c.get("method") in ("manual", "override") or (
        c.get("ref_az_deg") is None and c.get("decided_by") is not None
    )


def _plot_points(items: list[dict[str, Any]]) -> tuple[list[plots.Point], list[plots.Point]]:
    over_time, deviation = [], []
    for c in items:
        t, v = views.epoch(c.get("t")), views.num(c.get("value_deg"))
        if t is None or v is None:
            continue
        status = str(c.get("status") or "proposed")
        if _is_manual(c) and status == "applied":
            status = "manual"
        label = f"#{c.get('id')} {views.clock(c.get('t'))}  {v:+.2f}°  {views.status_word(c.get('status'))}"
        over_time.append(plots.Point(t, v, status, label))
        compass = views.num(c.get("compass_deg"))
        if compass is not None and not _is_manual(c):
            deviation.append(plots.Point(compass, v, status, label + f"  compass {compass:.1f}°"))
    return over_time, deviation


@router.get("/history")
def history(request: Request) -> Response:
    me = _me(request)
    if me is None:
        return _to_login(request)
    rt = _rt(request)
    hq = _history_query(request)
    offset = (hq.page - 1) * PAGE_SIZE
    if hq.kind == "actions":
        items, total = _items(
            rt.actions(limit=PAGE_SIZE, offset=offset, since=hq.since, until=hq.until)
        )
    else:
        items, total = _items(
            rt.corrections(
                limit=PAGE_SIZE, offset=offset, since=hq.since, until=hq.until, status=hq.status
            )
        )
    plot_items, plot_total = _items(
        rt.corrections(limit=PLOT_LIMIT, offset=0, since=hq.since, until=hq.until, status=hq.status)
    )
    over_time, deviation = _plot_points(plot_items)
    pages = max(1, math.ceil(total / PAGE_SIZE))
    return _page(
        request,
        "history.html",
        me,
        "history",
        hq=hq,
        items=items,
        total=total,
        pages=pages,
        plot_time=Markup(plots.correction_over_time(over_time)),
        plot_deviation=Markup(plots.deviation_picture(deviation)),
        plot_count=len(plot_items),
        plot_total=plot_total,
        plot_limit=PLOT_LIMIT,
    )


CORRECTION_COLUMNS: Final = (
    "id",
    "t",
    "time_utc",
    "value_deg",
    "status",
    "reason",
    "ref_az_deg",
    "pointing_az_deg",
    "compass_deg",
    "lat",
    "lon",
    "satellite_name",
    "method",
    "decided_by",
    "decided_at",
    "decision_reason",
    "deployment_id",
)
ACTION_COLUMNS: Final = (
    "id",
    "t",
    "time_utc",
    "author",
    "role",
    "action",
    "target_id",
    "value",
    "reason",
    "remote_addr",
)


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, dict | list):
        return json.dumps(value, separators=(",", ":"))
    text = str(value)
    # spreadsheet formula injection: a cell must not start with = + - @ unless it is a number
    if text[:1] in ("=", "+", "-", "@") and views.num(value) is None:
        return "'" + text
    return text


def _csv_rows(rt: Any, hq: HistoryQuery) -> Iterator[str]:
    columns = ACTION_COLUMNS if hq.kind == "actions" else CORRECTION_COLUMNS
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")
    w.writerow(columns)
    offset = 0
    while True:
        if hq.kind == "actions":
            got = rt.actions(limit=CSV_CHUNK, offset=offset, since=hq.since, until=hq.until)
        else:
            got = rt.corrections(
                limit=CSV_CHUNK, offset=offset, since=hq.since, until=hq.until, status=hq.status
            )
        items, _ = _items(got)
        for item in items:
            row = dict(item)
            row["time_utc"] = item.get("t_iso")  # ISO 8601 UTC, ms and Z (docs/api.md)
            w.writerow([_csv_cell(row.get(c)) for c in columns])
        yield buf.getvalue()
        buf.seek(0)
        buf.truncate()
        if len(items) < CSV_CHUNK:
            return
        offset += CSV_CHUNK


@router.get("/history/{kind}.csv")
def history_csv(request: Request, kind: str) -> Response:
    me = _me(request)
    if me is None:
        return _to_login(request)
    if kind not in ("corrections", "actions"):
        return Response(status_code=404)
    hq = _history_query(request)
    hq = HistoryQuery(kind, hq.status, hq.since, hq.until, hq.since_text, hq.until_text, 1)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return StreamingResponse(
        _csv_rows(_rt(request), hq),
        media_type="text/csv; charset=utf-8",
        headers={
            "Content-Disposition": f'attachment; filename="satcompass-{kind}-{stamp}.csv"',
            "Cache-Control": "no-store",
        },
    )


# --------------------------------------------------------------------------------------------
# devices


_EVENT_NAME: Final = re.compile(r"[^A-Za-z0-9_-]")


def sse_name(source: str) -> str:
    """The SSE event name carrying one source's raw sentences."""
    return "sentence-" + _EVENT_NAME.sub("_", source)


def _sources(status: dict[str, Any]) -> dict[str, dict[str, Any]]:
    got = status.get("sources")
    if not isinstance(got, dict):
        return {}
    return {str(k): v for k, v in got.items() if isinstance(v, dict)}


def _outputs(status: dict[str, Any]) -> dict[str, dict[str, Any]]:
    got = status.get("outputs")
    if not isinstance(got, dict):
        return {}
    return {str(k): v for k, v in got.items() if isinstance(v, dict)}


@router.get("/devices")
async def devices(request: Request) -> Response:
    me = await run_in_threadpool(_me, request)  # a store read
    if me is None:
        return _to_login(request)
    status = _rt(request).status()
    sources = _sources(status)
    return _page(
        request,
        "devices.html",
        me,
        "devices",
        sources=sources,
        health=render_fragment(
            "fragments/sources.html", sources=sources, outputs=_outputs(status), now=time.time()
        ),
        sse_name=sse_name,
        monitor_lines=MONITOR_LINES,
    )


@router.get("/console/devices/stream")
async def devices_stream(request: Request) -> Response:
    me = await run_in_threadpool(_me, request)
    if me is None:
        return Response(status_code=401)
    rt = _rt(request)
    names = list(_sources(rt.status()))

    async def events() -> AsyncIterator[ServerSentEvent]:
        queue: asyncio.Queue[tuple[str, dict[str, Any]]] = asyncio.Queue(maxsize=500)

        async def pump(sub: Any, tag: str | None) -> None:
            async with sub:
                async for event, data in sub:
                    if tag is None and event != "status":
                        continue
                    with contextlib.suppress(asyncio.QueueFull):  # a slow page loses lines
                        queue.put_nowait((tag or event, data))

        tasks = [asyncio.create_task(pump(rt.subscribe(), None))]
        tasks += [asyncio.create_task(pump(rt.monitor(n), n)) for n in names]
        last_health = ""
        next_health = 0.0
        try:
            yield ServerSentEvent(comment="devices", retry=STREAM_RETRY_MS)
            while True:
                try:
                    tag, data = await asyncio.wait_for(queue.get(), HEALTH_INTERVAL_S)
                except TimeoutError:
                    tag, data = "status", {}
                if tag == "status":
                    # the table shows ages, so it is redrawn once a second, not only on change
                    now = time.monotonic()
                    if now < next_health:
                        continue
                    next_health = now + HEALTH_INTERVAL_S
                    status = rt.status()
                    html = render_fragment(
                        "fragments/sources.html",
                        sources=_sources(status),
                        outputs=_outputs(status),
                        now=time.time(),
                    )
                    if html != last_health:
                        last_health = html
                        yield ServerSentEvent(data=html, event="health")
                else:
                    yield ServerSentEvent(
                        data=render_fragment("fragments/sentence.html", line=data),
                        event=sse_name(tag),
                    )
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    return EventSourceResponse(
        _while_signed_in(request, me, events()),
        ping=STREAM_PING_S,
        send_timeout=STREAM_SEND_TIMEOUT_S,
        headers={"Cache-Control": "no-store"},
    )


# --------------------------------------------------------------------------------------------
# settings (admin edits; everyone signed in may look)


def _settings_page(
    request: Request,
    me: Me,
    *,
    errors: dict[str, str] | None = None,
    message: str | None = None,
    status_code: int = 200,
    form: Mapping[str, str] | None = None,
) -> Response:
    rt = _rt(request)
    return _page(
        request,
        "settings.html",
        me,
        "settings",
        status_code=status_code,
        settings=rt.settings(),
        satellites=rt.satellites(),
        errors=errors or {},
        message=message,
        form=form or {},
    )


@router.get("/settings")
async def settings_page(request: Request) -> Response:
    me = await run_in_threadpool(_me, request)  # a store read
    if me is None:
        return _to_login(request)
    return _settings_page(request, me)


@router.post("/settings")
async def settings_post(request: Request) -> Response:
    try:
        me, form = await _acting(request, "admin")
    except _Refused as r:
        return r.response
    rt = _rt(request)
    current = rt.settings()
    changes: dict[str, Any] = {}
    errors: dict[str, str] = {}
    sat = _field(form, "satellite")
    if sat == "custom":
        lon = _field(form, "custom_lon")
        if not lon:
            errors["satellite"] = "Enter the custom satellite's longitude (degrees east)."
        else:
            changes["satellite"] = lon
    elif sat:
        changes["satellite"] = sat
    for key in ("method", "approval"):
        v = _field(form, key)
        if v:
            changes[key] = v
    thresholds: dict[str, Any] = {}
    current_thresholds = current.get("thresholds") if isinstance(current, dict) else None
    for key, old in (current_thresholds or {}).items():
        name = f"threshold.{key}"
        if isinstance(old, bool):
            if name in form or f"{name}.present" in form:
                flag = form.get(name) == "on"
                if flag != old:
                    thresholds[key] = flag
            continue
        if not isinstance(old, int | float):
            continue  # text-valued engine settings are shown, not edited here
        text = _field(form, name)
        if not text:
            continue
        try:
            num = views.decimal(text)
        except ValueError:
            errors[name] = f"“{text}” is not a number (digits, one decimal point or comma)."
            continue
        if not math.isfinite(num):
            errors[name] = "Must be a finite number."
            continue
        value: float = int(num) if isinstance(old, int) and num.is_integer() else num
        if why := setting_range_problem(key, value):
            errors[name] = views.range_words(key, value) or why
            continue
        if value != old:
            thresholds[key] = value
    if thresholds:
        changes["thresholds"] = thresholds
    plain_form = {k: v for k, v in form.items() if isinstance(v, str) and k != CSRF_FIELD}
    if errors:
        return _settings_page(request, me, errors=errors, status_code=422, form=plain_form)
    current_sat = current.get("satellite") if isinstance(current, dict) else None
    if isinstance(current_sat, dict) and changes.get("satellite") == current_sat.get("name"):
        del changes["satellite"]
    for key in ("method", "approval"):
        if isinstance(current, dict) and changes.get(key) == current.get(key):
            del changes[key]
    if not changes:
        return _settings_page(request, me, message="Nothing changed.")
    _, err, code = await _runtime_call(
        rt.put_settings(changes, me.name, remote_of(request), role=me.role)
    )
    if err:
        return _settings_page(request, me, errors={"form": err}, status_code=code, form=plain_form)
    return _settings_page(request, me, message=f"Settings saved by {me.name}.")


# --------------------------------------------------------------------------------------------
# users and API tokens (admin)


def _store_error_text(e: Exception) -> str:
    return str(e) or type(e).__name__


def _users_page(
    request: Request,
    me: Me,
    *,
    error: str | None = None,
    message: str | None = None,
    status_code: int = 200,
    generated: tuple[str, str] | None = None,
) -> Response:
    store = _rt(request).store
    return _page(
        request,
        "users.html",
        me,
        "users",
        status_code=status_code,
        users=store.list_users(),
        roles=auth.ROLES,
        blocks=login_throttle(request.app).blocks(),
        error=error,
        message=message,
        generated=generated,
    )


@router.get("/users")
def users_page(request: Request) -> Response:
    me = _me(request)
    if me is None:
        return _to_login(request)
    if not me.is_admin:
        return _refusal(request, 403, "Only an admin manages users.")
    return _users_page(request, me)


@router.post("/users")
async def users_add(request: Request) -> Response:
    try:
        me, form = await _acting(request, "admin")
    except _Refused as r:
        return r.response
    from app.store import StoreError

    store = _rt(request).store
    name, role, password = _field(form, "name"), _field(form, "role"), form.get("password")
    generated = None
    if not isinstance(password, str) or not password:
        password = auth.generate_password()
        generated = (name, password)
    try:
        await run_in_threadpool(store.add_user, name, role, password, by=me.name)
    except StoreError as e:
        msg = _store_error_text(e)
        return await run_in_threadpool(lambda: _users_page(request, me, error=msg, status_code=422))
    return await run_in_threadpool(
        lambda: _users_page(
            request, me, message=f"User {name} ({role}) added.", generated=generated
        )
    )


@router.post("/users/{name}/{what}")
async def users_change(request: Request, name: str, what: str) -> Response:
    try:
        me, form = await _acting(request, "admin")
    except _Refused as r:
        return r.response
    from app.store import StoreError

    store = _rt(request).store
    generated = None
    try:
        if what == "role":
            role = _field(form, "role")
            await run_in_threadpool(store.set_role, name, role, by=me.name)
            message = f"{name} is now {role}."
        elif what == "disable":
            await run_in_threadpool(store.disable_user, name, by=me.name)
            message = f"{name} disabled."
        elif what == "enable":
            await run_in_threadpool(store.enable_user, name, by=me.name)
            message = f"{name} enabled."
        elif what == "password":
            password = form.get("password")
            if not isinstance(password, str) or not password:
                password = auth.generate_password()
                generated = (name, password)
            await run_in_threadpool(store.set_password, name, password, by=me.name)
            message = f"Password of {name} changed."
        elif what == "unlock":
            remote = _field(form, "remote") or None
            lifted = login_throttle(request.app).unlock(name, remote)
            if remote is None:  # and in any other process serving this database
                await run_in_threadpool(functools.partial(store.record_unlock, name, by=me.name))
            message = f"Sign-in block of {name} lifted ({lifted} address(es))."
        else:
            return _refusal(request, 404, f"No user action {what!r}.")
    except StoreError as e:
        msg = _store_error_text(e)
        return await run_in_threadpool(lambda: _users_page(request, me, error=msg, status_code=422))
    return await run_in_threadpool(
        lambda: _users_page(request, me, message=message, generated=generated)
    )


def _tokens_page(
    request: Request,
    me: Me,
    *,
    error: str | None = None,
    message: str | None = None,
    status_code: int = 200,
    plaintext: str | None = None,
) -> Response:
    store = _rt(request).store
    return _page(
        request,
        "tokens.html",
        me,
        "tokens",
        status_code=status_code,
        tokens=store.list_tokens(),
        scopes=auth.SCOPES,
        error=error,
        message=message,
        plaintext=plaintext,
    )


@router.get("/tokens")
def tokens_page(request: Request) -> Response:
    me = _me(request)
    if me is None:
        return _to_login(request)
    if not me.is_admin:
        return _refusal(request, 403, "Only an admin manages API tokens.")
    return _tokens_page(request, me)


@router.post("/tokens")
async def tokens_add(request: Request) -> Response:
    try:
        me, form = await _acting(request, "admin")
    except _Refused as r:
        return r.response
    from app.store import StoreError

    store = _rt(request).store
    name, scope = _field(form, "name"), _field(form, "scope")
    try:
        token, plaintext = await run_in_threadpool(
            lambda: store.create_token(scope=scope, name=name, by=me.name)
        )
    except StoreError as e:
        msg = _store_error_text(e)
        return await run_in_threadpool(
            lambda: _tokens_page(request, me, error=msg, status_code=422)
        )
    return await run_in_threadpool(
        lambda: _tokens_page(
            request, me, message=f"Token {token.name} ({token.scope}) created.", plaintext=plaintext
        )
    )


@router.post("/tokens/{token_id}/revoke")
async def tokens_revoke(request: Request, token_id: RowId) -> Response:
    try:
        me, _ = await _acting(request, "admin")
    except _Refused as r:
        return r.response
    from app.store import StoreError

    store = _rt(request).store
    try:
        token = await run_in_threadpool(lambda: store.revoke_token(token_id, by=me.name))
    except StoreError as e:
        msg = _store_error_text(e)
        return await run_in_threadpool(
            lambda: _tokens_page(request, me, error=msg, status_code=422)
        )
    return await run_in_threadpool(
        lambda: _tokens_page(request, me, message=f"Token {token.name} revoked.")
    )
