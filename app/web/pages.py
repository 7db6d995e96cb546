"""What every console page shares: the templates, who is asking, and how a page answers.

The routers (one per page group: :mod:`app.web.site`, :mod:`~app.web.login`,
:mod:`~app.web.live`, :mod:`~app.web.actions`, :mod:`~app.web.history`,
:mod:`~app.web.devices`, :mod:`~app.web.settings`, :mod:`~app.web.admin`,
:mod:`~app.web.fieldwork`, :mod:`~app.web.deviation`) and the fleet view (app/fleet) use only
the public names here. Who may do what:

- signed out: only ``/login`` and ``/static/*`` (everything else redirects to the login page:
  :func:`to_login`);
- viewer: every page, no action buttons, and every POST answers 403;
- operator: accept / reject / override / clear, acknowledge alarms, the simulator's demo
  controls, field work;
- admin: settings, users and API tokens too.

Every POST needs the session's CSRF token (``X-CSRF-Token`` header — htmx sends it from
``hx-headers`` on ``<body>`` — or the ``csrf_token`` form field), checked with the role. The
handlers ask through FastAPI dependencies over app/faces/security.py, as the API does:
``me: Viewer`` (the signed-in user, or None) and ``acting: AsOperator`` (``(me, form)``, or
the refusal to answer with). A refusal (:func:`refusal`) is a fragment for htmx and a page
otherwise.

The console's pages read the runtime's in-memory state (engine, devices, settings), which the
event loop mutates: their handlers are async, so they run on the loop too, never beside it in a
worker thread; store reads (the signed-in user, recent actions) go to the thread pool.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import AsyncIterator, Awaitable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Final, TypeVar
from urllib.parse import quote, urlencode

import jinja2
from fastapi import Depends, FastAPI, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from sse_starlette import ServerSentEvent
from starlette.datastructures import FormData

from app import auth
from app.errors import Conflict, Invalid, NotFound
from app.faces.errors import status_of
from app.faces.security import (
    CSRF_FIELD,
    CSRF_HEADER,
    Principal,
    SignedIn,
    may_act,
    while_alive,
)
from app.runtime.protocol import Service, service_of
from app.web import rose, views
from app.web.security import SecurityHeadersMiddleware

R = TypeVar("R")

ROOT: Final = Path(__file__).resolve().parent.parent.parent
TEMPLATES_DIR: Final = ROOT / "templates"
STATIC_DIR: Final = ROOT / "static"

PALETTES: Final = ("day", "dusk", "night")
UNITS: Final = ("deg", "mil")
STREAM_PING_S: Final = 15
STREAM_SEND_TIMEOUT_S: Final = 5.0
STREAM_RETRY_MS: Final = 2000
PREF_MAX_AGE_S: Final = 365 * 86400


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
    """A template rendered on its own (an htmx fragment, an SSE event's HTML)."""
    return ENV.get_template(name).render(**ctx)


# --------------------------------------------------------------------------------------------
# who is asking, and their preferences


@dataclass(frozen=True, slots=True)
class Me:
    """The signed-in user as the templates see them (name, role, the CSRF token to send)."""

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


def me_from(p: Principal | None) -> Me | None:
    """The caller as the templates see them (None: signed out)."""
    if p is None:
        return None
    csrf = p.session.csrf if p.session is not None else None
    return Me(p.name, p.role, csrf, p.session)


async def console_user(p: SignedIn) -> Me | None:
    """FastAPI dependency: the signed-in user (app/faces/security.py), or None."""
    return me_from(p)


Viewer = Annotated[Me | None, Depends(console_user)]


def prefs(request: Request) -> tuple[str, str]:
    """(palette, units) from the preference cookies; anything unknown is the default."""
    palette = request.cookies.get("palette", "day")
    units = request.cookies.get("units", "deg")
    return (palette if palette in PALETTES else "day", units if units in UNITS else "deg")


def runtime_of(request: Request) -> Service:
    """The runtime this app serves (the fleet view's service, in ``satcompass fleet``)."""
    return service_of(request)


def simulating(rt: Service) -> bool:
    return rt.simulating


def is_htmx(request: Request) -> bool:
    """True for a request htmx made (it wants a fragment, not a page)."""
    return request.headers.get("hx-request") == "true"


def render_page(
    request: Request,
    template: str,
    me: Me | None,
    active: str,
    status_code: int = 200,
    **ctx: Any,
) -> HTMLResponse:
    """A whole page: ``template`` in the console's frame (``active``: the tab), never cached."""
    palette, units = prefs(request)
    rt = runtime_of(request)
    html = ENV.get_template(template).render(
        me=me,
        active=active,
        palette=palette,
        units=units,
        simulate=simulating(rt),
        path=request.url.path,
        **ctx,
    )
    return HTMLResponse(html, status_code=status_code, headers={"Cache-Control": "no-store"})


def to_login(request: Request) -> Response:
    """To the sign-in page, and back here after it (htmx: 401 with ``HX-Redirect``)."""
    target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    url = "/login?" + urlencode({"next": target})
    if is_htmx(request):
        return Response(status_code=401, headers={"HX-Redirect": url})
    return RedirectResponse(url, status_code=303)


def safe_next(value: str | None) -> str:
    """Only a local path (``/...``, not ``//host``) may be a redirect target."""
    if value and value.startswith("/") and not value.startswith("//") and "\\" not in value:
        return value
    return "/"


def refusal(request: Request, status: int, message: str) -> Response:
    """Refused with ``status``: the sign-in page for 401, else the sentence as a fragment (htmx)
    or a page."""
    if status == 401:
        return to_login(request)
    palette, _ = prefs(request)
    html = render_fragment("fragments/refused.html", status=status, message=message)
    if not is_htmx(request):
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


class ActingAs:
    """FastAPI dependency of a console POST at role ``need``: ``(me, form)`` when the caller
    may act (signed in, the role, the CSRF token: :func:`app.faces.security.may_act`), else
    the refusal to answer with (the sign-in page for 401)."""

    def __init__(self, need: str) -> None:
        self.need = need

    async def __call__(self, request: Request, p: SignedIn) -> tuple[Me, FormData] | Response:
        act = await may_act(request, p, self.need)
        if act.refused is not None:
            return refusal(request, *act.refused)
        me = me_from(act.principal)
        assert me is not None and act.form is not None
        return me, act.form


AsViewer = Annotated[tuple[Me, FormData] | Response, Depends(ActingAs("viewer"))]
AsOperator = Annotated[tuple[Me, FormData] | Response, Depends(ActingAs("operator"))]
AsAdmin = Annotated[tuple[Me, FormData] | Response, Depends(ActingAs("admin"))]


def form_field(form: FormData, name: str) -> str:
    """A form field's text, stripped (missing or a file: empty)."""
    v = form.get(name)
    return v.strip() if isinstance(v, str) else ""


async def runtime_call(coro: Awaitable[R]) -> tuple[R | None, str | None, int]:
    """Await a runtime action: (result, None, 200) or (None, message, 404/409/422)."""
    try:
        result = await coro
    except (Invalid, Conflict, NotFound) as e:
        return None, exc_text(e), status_of(e)
    return result, None, 200


def exc_text(e: Exception) -> str:
    """The sentence an error carries, for the operator."""
    for attr in ("message", "msg"):
        v = getattr(e, attr, None)
        if isinstance(v, str) and v:
            return v
    return str(e) or type(e).__name__


def flash(message: str, kind: str = "ok") -> str:
    """A short notice under a panel (``kind``: ``ok`` or ``error``)."""
    return render_fragment("fragments/flash.html", message=message, kind=kind)


def install(app: FastAPI) -> None:
    """What the console needs besides its routers: the security headers on every response."""
    app.add_middleware(SecurityHeadersMiddleware)


def while_signed_in(
    request: Request, me: Me, items: AsyncIterator[ServerSentEvent]
) -> AsyncIterator[ServerSentEvent]:
    """A console stream that ends within seconds of its session ending (logout, password,
    role or disable)."""
    if me.session is None:
        return items
    accounts, session = runtime_of(request).accounts, me.session
    return while_alive(items, lambda: accounts.session_alive(session))
