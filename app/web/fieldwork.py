"""The console's field-work pages: the installation survey (``/survey``) and the target
verification (``/verify``). Thin, like the console's other routers, over the page helpers and
the CSRF check of app/web/pages.py; the work itself is app/fieldwork/.

- Every page: viewer and up. Every POST: operator, with the session's CSRF token.
- A survey's or verification's panel (``#survey-panel``, ``#verification-panel``) is an htmx
  fragment: recording a state, entering a bearing, excluding an entry answer with the new
  panel. While a state is being recorded the panel polls itself once a second and stops when
  the reading is stored. Finishing takes two steps (the confirmation box): nothing more can be
  recorded afterwards.
- The pages open the console's live stream (``/console/stream``) for the compass and heading
  readouts and the alarm band — one EventSource per page, as everywhere in the console.
- Without script every form still works: a POST answers with a redirect to the page (or the
  page again, with the error).

Why one file (for now): the survey and the verification pages share their helpers (the angle
formats, the finish flow, the item page/panel/CSV of ``_Kind``); the two halves are each about
300 lines and would split along ``_Kind`` when a third kind of field work comes.
"""

from __future__ import annotations

import math
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from typing import Any, Final, TypeVar

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from markupsafe import Markup
from starlette.datastructures import FormData

from app import geodesy
from app.errors import Conflict, Invalid, NotFound, Unavailable
from app.faces.downloads import csv_download
from app.faces.errors import status_of
from app.faces.security import RowId
from app.fieldwork import DEFAULT_DURATION_S, DEFAULT_STATES, DEFAULT_THRESHOLD_DEG, FieldWork
from app.web import views
from app.web.pages import (
    ENV,
    AsOperator,
    Me,
    Viewer,
    exc_text,
    flash,
    form_field,
    is_htmx,
    prefs,
    refusal,
    render_fragment,
    render_page,
    runtime_of,
    to_login,
)

R = TypeVar("R")

router = APIRouter(include_in_schema=False)

LIST_LIMIT: Final = 100
MILS_PER_DEG: Final = 6400.0 / 360.0


# --------------------------------------------------------------------------------------------
# formatting (template filters) and parsing


def _angle(value: Any, units: str, sign: str) -> str:
    """A small angle with two decimals (`sign`: "+" signed, "" not); mils with one."""
    f = views.num(value)
    if f is None:
        return "—"
    if units == "mil":
        return f"{f * MILS_PER_DEG:{sign}.1f} mil"
    return f"{f:{sign}.2f}°"


def angle2(value: Any, units: str = "deg") -> str:
    """A small signed angle with two decimals (a shift, an error): ``+0.26°`` / ``+5 mil``."""
    return _angle(value, units, "+")


def spread2(value: Any, units: str = "deg") -> str:
    """An unsigned small angle: ``0.27°``."""
    return _angle(value, units, "")


def bearing2(value: Any, units: str = "deg") -> str:
    """A bearing with two decimals: ``041.42°`` (mils: as the console shows them)."""
    f = views.num(value)
    if f is None:
        return "—"
    if units == "mil":
        return views.bearing(f, units)
    return f"{f % 360.0:06.2f}°"


ENV.filters.update(angle2=angle2, spread2=spread2, bearing2=bearing2)


def parse_angle(
    text: str, *, low: float, high: float, what: str
) -> tuple[float | None, str | None]:
    """Degrees typed by an operator (``57.3``, ``57,3°``, ``1019 mil``) in [low, high)."""
    s = text.strip().lower().replace("°", "")
    if not s:
        return None, f"Enter the {what}."
    scale = 1.0
    if s.endswith("mil"):
        s, scale = s[:-3].strip(), 1.0 / MILS_PER_DEG
    try:
        value = views.decimal(s) * scale
    except ValueError:
        return None, f"“{text.strip()}” is not a number of degrees."
    if not math.isfinite(value) or not low <= value < high:
        return None, f"The {what} must be at least {low:g}° and less than {high:g}°."
    return value, None


def _number(text: str, what: str) -> tuple[float | None, str | None]:
    if not text:
        return None, None
    try:
        value = views.decimal(text)
    except ValueError:
        return None, f"“{text}” is not a number ({what})."
    if not math.isfinite(value):
        return None, f"The {what} must be a finite number."
    return value, None


async def _call(coro: Awaitable[R]) -> tuple[R | None, str | None, str | None, int]:
    """Await a field-work call: (result, None, None, 200) or (None, message, field, status)."""
    try:
        result = await coro
    except (Invalid, Conflict, NotFound, Unavailable) as e:
        return None, exc_text(e), e.field, status_of(e)
    return result, None, None, 200


def _fw(request: Request) -> FieldWork | None:
    return runtime_of(request).fieldwork


def _not_running(request: Request) -> Response:
    return refusal(request, 404, "Field work is not available: the runtime is not running.")


def _back(request: Request, url: str, html: str, status_code: int = 200) -> Response:
    """An htmx request gets the fragment; a plain form post is sent back to the page."""
    if is_htmx(request):
        return HTMLResponse(html, status_code=status_code)
    return RedirectResponse(url, status_code=303)


async def _viewing(request: Request, me: Me | None) -> tuple[Me, Any] | Response:
    """(me, field work) for a page, or the answer: to the login page, or not running."""
    if me is None:
        return to_login(request)
    fw = _fw(request)
    if fw is None:
        return _not_running(request)
    return me, fw


async def _operating(
    request: Request, act: tuple[Me, FormData] | Response
) -> tuple[Me, FormData, Any] | Response:
    """(me, form, field work) for an operator's POST, or the refusal / not running."""
    if isinstance(act, Response):
        return act
    me, form = act
    fw = _fw(request)
    if fw is None:
        return _not_running(request)
    return me, form, fw


def _by(request: Request, me: Me) -> dict[str, Any]:
    """Who does it: the audit fields every field-work change takes."""
    return {
        "author": me.name,
        "remote": request.client.host if request.client else None,
        "role": me.role,
    }


def _plain(form: FormData) -> dict[str, str]:
    """The form as typed, to show it again (without the CSRF token)."""
    return {k: v for k, v in form.items() if isinstance(v, str) and k != "csrf_token"}


def _started(request: Request, url: str) -> Response:
    if is_htmx(request):
        return Response(status_code=204, headers={"HX-Redirect": url})
    return RedirectResponse(url, status_code=303)


def _refused_fragment(code: int, err: str | None) -> Response:
    return HTMLResponse(
        render_fragment("fragments/refused.html", status=code, message=err), status_code=code
    )


Panel = Callable[..., str]


@dataclass(frozen=True)
class _Kind:
    """Survey or verification: what the shared routes below differ in."""

    url: str  # "/survey", "/verify"
    tab: str  # the console tab
    noun: str  # "survey", "verification": field-work methods, templates, ids and words
    key: str  # the page template's name for it
    panel: Panel  # renders the #<noun>-panel fragment
    failed: Callable[[str | None], dict[str, Any]]  # panel arguments for a refused finish
    confirm: Callable[[int, dict[str, Any]], tuple[str, list[str]]]  # the finish box


async def _item_csv(request: Request, me: Me | None, kind: _Kind, item_id: int) -> Response:
    seen = await _viewing(request, me)
    if isinstance(seen, Response):
        return seen
    text, err, _, code = await _call(getattr(seen[1], f"{kind.noun}_csv")(item_id))
    if err:
        return refusal(request, code, err)
    return csv_download(str(text), f"{kind.noun}-{item_id}")


async def _item_page(request: Request, me: Me | None, kind: _Kind, item_id: int) -> Response:
    """A survey's or verification's page."""
    seen = await _viewing(request, me)
    if isinstance(seen, Response):
        return seen
    me, fw = seen
    item, err, _, code = await _call(getattr(fw, kind.noun)(item_id))
    if item is None:
        return refusal(request, code, err or "not found")
    return render_page(
        request, f"fieldwork/{kind.noun}.html", me, kind.tab,
        **{kind.key: item}, panel=kind.panel(request, me, item),
    )  # fmt: skip


async def _item_panel(request: Request, me: Me | None, kind: _Kind, item_id: int) -> Response:
    """A survey's or verification's panel fragment (polled, never cached)."""
    seen = await _viewing(request, me)
    if isinstance(seen, Response):
        return seen
    me, fw = seen
    item, err, _, code = await _call(getattr(fw, kind.noun)(item_id))
    if item is None:
        return _refused_fragment(code, err)
    return HTMLResponse(kind.panel(request, me, item), headers={"Cache-Control": "no-store"})


async def _finish(
    request: Request, act: tuple[Me, FormData] | Response, kind: _Kind, item_id: int
) -> Response:
    """Finishing in two steps: the confirmation box, then the finish."""
    acting = await _operating(request, act)
    if isinstance(acting, Response):
        return acting
    me, form, fw = acting
    current, err, _, code = await _call(getattr(fw, kind.noun)(item_id))
    if current is None:
        return refusal(request, code, err or "not found")
    url = f"{kind.url}/{item_id}"
    if form_field(form, "confirm") != "yes":
        title, lines = kind.confirm(item_id, current)
        html = render_fragment(
            "fragments/confirm.html",
            me=me,
            title=title,
            lines=lines,
            action=f"{url}/finish",
            fields={},
            target=f"#{kind.noun}-panel",
            cancel=f"{url}/panel",
        )
        if not is_htmx(request):
            what = f"Finish {kind.noun}"
            return render_page(request, "action.html", me, kind.tab, body=Markup(html), title=what)
        return HTMLResponse(html)
    got, err, _, code = await _call(getattr(fw, f"finish_{kind.noun}")(item_id, **_by(request, me)))
    if got is None:
        if not is_htmx(request):
            return refusal(request, code, err or "refused")
        return HTMLResponse(kind.panel(request, me, current, **kind.failed(err)), status_code=code)
    done = f"{kind.noun.capitalize()} #{item_id} finished by {me.name}."
    return _back(request, url, kind.panel(request, me, got, message=done))


# --------------------------------------------------------------------------------------------
# surveys


def _best_survey(items: list[dict[str, Any]]) -> int | None:
    """Of two or more complete surveys, the one with the smallest largest shift."""
    done = [
        s for s in items if s["report"]["complete"] and s["report"]["max_error_deg"] is not None
    ]
    if len(done) < 2:
        return None
    best: int = min(done, key=lambda s: s["report"]["max_error_deg"])["id"]
    return best


async def _surveys_page(
    request: Request,
    me: Me,
    *,
    errors: Mapping[str, str] | None = None,
    form: Mapping[str, str] | None = None,
    status_code: int = 200,
) -> Response:
    fw = _fw(request)
    assert fw is not None  # the routes answered "not running" before
    got, err, _, _ = await _call(fw.surveys(limit=LIST_LIMIT, offset=0))
    items = list((got or {}).get("items") or [])
    return render_page(
        request,
        "fieldwork/surveys.html",
        me,
        "survey",
        status_code=status_code,
        surveys=items,
        total=(got or {}).get("total", 0),
        best=_best_survey(items),
        recording=fw.recording(),
        errors=dict(errors or {}) | ({"list": err} if err else {}),
        form=form or {},
        default_states="\n".join(DEFAULT_STATES),
        default_duration=DEFAULT_DURATION_S,
        default_threshold=DEFAULT_THRESHOLD_DEG,
    )


@router.get("/survey")
async def surveys(request: Request, me: Viewer) -> Response:
    seen = await _viewing(request, me)
    if isinstance(seen, Response):
        return seen
    return await _surveys_page(request, seen[0])


@router.post("/survey")
async def survey_start(request: Request, act: AsOperator) -> Response:
    acting = await _operating(request, act)
    if isinstance(acting, Response):
        return acting
    me, form, fw = acting
    position = form_field(form, "position")
    states_text = form.get("states")
    states = [
        " ".join(line.split())
        for line in (states_text if isinstance(states_text, str) else "").splitlines()
        if line.strip()
    ]
    duration, d_err = _number(form_field(form, "duration_s"), "recording time")
    threshold, t_err = _number(form_field(form, "threshold_deg"), "threshold")
    errors = {k: v for k, v in (("duration_s", d_err), ("threshold_deg", t_err)) if v}
    if not position:
        errors["position"] = "Name the mounting position, e.g. “shelter ceiling centre”."
    plain = _plain(form)
    if errors:
        return await _surveys_page(request, me, errors=errors, form=plain, status_code=422)
    got, err, field, code = await _call(
        fw.start_survey(
            position,
            states=states or None,
            duration_s=duration,
            threshold_deg=threshold,
            note=form_field(form, "note") or None,
            **_by(request, me),
        )
    )
    if got is None:
        errors[field or "form"] = err or "refused"
        return await _surveys_page(request, me, errors=errors, form=plain, status_code=code)
    return _started(request, f"/survey/{got['id']}")


@router.get("/survey.csv")
async def surveys_csv(request: Request, me: Viewer) -> Response:
    seen = await _viewing(request, me)
    if isinstance(seen, Response):
        return seen
    return csv_download(await seen[1].survey_csv(None), "surveys")


@router.get("/survey/{survey_id}.csv")
async def survey_csv(request: Request, me: Viewer, survey_id: RowId) -> Response:
    return await _item_csv(request, me, SURVEY, survey_id)


def _survey_panel(
    request: Request,
    me: Me,
    s: dict[str, Any],
    *,
    message: str | None = None,
    error: str | None = None,
) -> str:
    fw = _fw(request)
    _, units = prefs(request)
    html = render_fragment(
        "fieldwork/survey_panel.html",
        s=s,
        me=me,
        units=units,
        busy=fw.recording() if fw is not None else None,
        error=error,
    )
    if message:
        html += flash(message)
    elif error:
        html += flash(error, "error")
    return html


@router.get("/survey/{survey_id}")
async def survey_page(request: Request, me: Viewer, survey_id: RowId) -> Response:
    return await _item_page(request, me, SURVEY, survey_id)


@router.get("/survey/{survey_id}/panel")
async def survey_panel(request: Request, me: Viewer, survey_id: RowId) -> Response:
    return await _item_panel(request, me, SURVEY, survey_id)


@router.post("/survey/{survey_id}/record")
async def survey_record(request: Request, act: AsOperator, survey_id: RowId) -> Response:
    acting = await _operating(request, act)
    if isinstance(acting, Response):
        return acting
    me, form, fw = acting
    state = form_field(form, "state")
    got, err, _, code = await _call(fw.record(survey_id, state, **_by(request, me)))
    if got is None:
        current, _, _, _ = await _call(fw.survey(survey_id))
        if current is None or not is_htmx(request):
            return refusal(request, code, err or "refused")
        return HTMLResponse(_survey_panel(request, me, current, error=err), status_code=code)
    rec = got.get("recording") or {}
    message = f"Recording “{state}” for {views.num(rec.get('duration_s')) or 0:g} s."
    return _back(request, f"/survey/{survey_id}", _survey_panel(request, me, got, message=message))


def _survey_confirm(survey_id: int, current: dict[str, Any]) -> tuple[str, list[str]]:
    rep = current["report"]
    recorded = sum(1 for row in rep["rows"] if row["recorded"])
    return f"Finish survey #{survey_id} ({current['position']})?", [
        f"{recorded} of {len(rep['rows'])} states recorded. {rep['recommendation']}",
        "A finished survey takes no more recordings; it stays in the list and the CSV.",
    ]


@router.post("/survey/{survey_id}/finish")
async def survey_finish(request: Request, act: AsOperator, survey_id: RowId) -> Response:
    return await _finish(request, act, SURVEY, survey_id)


SURVEY: Final = _Kind(
    "/survey", "survey", "survey", "s", _survey_panel, lambda err: {"error": err}, _survey_confirm
)


# --------------------------------------------------------------------------------------------
# verifications


async def _verifications_page(
    request: Request,
    me: Me,
    *,
    errors: Mapping[str, str] | None = None,
    form: Mapping[str, str] | None = None,
    status_code: int = 200,
) -> Response:
    fw = _fw(request)
    assert fw is not None  # the routes answered "not running" before
    got, err, _, _ = await _call(fw.verifications(limit=LIST_LIMIT, offset=0))
    return render_page(
        request,
        "fieldwork/verifications.html",
        me,
        "verify",
        status_code=status_code,
        verifications=list((got or {}).get("items") or []),
        total=(got or {}).get("total", 0),
        errors=dict(errors or {}) | ({"list": err} if err else {}),
        form=form or {},
    )


@router.get("/verify")
async def verifications(request: Request, me: Viewer) -> Response:
    seen = await _viewing(request, me)
    if isinstance(seen, Response):
        return seen
    return await _verifications_page(request, seen[0])


@router.post("/verify")
async def verification_start(request: Request, act: AsOperator) -> Response:
    acting = await _operating(request, act)
    if isinstance(acting, Response):
        return acting
    me, form, fw = acting
    target = form_field(form, "target")
    by = form_field(form, "by") or "azimuth"
    errors: dict[str, str] = {}
    azimuth = lat = lon = None
    if not target:
        errors["target"] = "Name the target, e.g. “Jumunjin lighthouse”."
    if by == "position":
        for key, axis in (("lat", "lat"), ("lon", "lon")):
            text = form_field(form, key)
            try:
                value = geodesy.parse_degrees(text, "lat" if axis == "lat" else "lon")
            except ValueError as e:
                errors[key] = str(e).capitalize() + "."
                continue
            if key == "lat":
                lat = value
            else:
                lon = value
    else:
        azimuth, az_err = parse_angle(
            form_field(form, "azimuth_deg"), low=0.0, high=360.0, what="target's true azimuth"
        )
        if az_err:
            errors["azimuth_deg"] = az_err
    plain = _plain(form)
    if errors:
        return await _verifications_page(request, me, errors=errors, form=plain, status_code=422)
    got, err, field, code = await _call(
        fw.start_verification(
            target,
            azimuth_deg=azimuth,
            lat=lat,
            lon=lon,
            note=form_field(form, "note") or None,
            **_by(request, me),
        )
    )
    if got is None:
        errors[field or "form"] = err or "refused"
        return await _verifications_page(request, me, errors=errors, form=plain, status_code=code)
    return _started(request, f"/verify/{got['id']}")


def _verification_panel(
    request: Request,
    me: Me,
    v: dict[str, Any],
    *,
    message: str | None = None,
    errors: Mapping[str, str] | None = None,
    value: str = "",
) -> str:
    _, units = prefs(request)
    html = render_fragment(
        "fieldwork/verification_panel.html",
        v=v,
        me=me,
        units=units,
        errors=dict(errors or {}),
        value=value,
    )
    if message:
        html += flash(message)
    return html


@router.get("/verify/{verification_id}.csv")
async def verification_csv(request: Request, me: Viewer, verification_id: RowId) -> Response:
    return await _item_csv(request, me, VERIFY, verification_id)


@router.get("/verify/{verification_id}")
async def verification_page(request: Request, me: Viewer, verification_id: RowId) -> Response:
    return await _item_page(request, me, VERIFY, verification_id)


@router.get("/verify/{verification_id}/panel")
async def verification_panel(request: Request, me: Viewer, verification_id: RowId) -> Response:
    return await _item_panel(request, me, VERIFY, verification_id)


@router.post("/verify/{verification_id}/entries")
async def verification_entry(request: Request, act: AsOperator, verification_id: RowId) -> Response:
    acting = await _operating(request, act)
    if isinstance(acting, Response):
        return acting
    me, form, fw = acting
    text = form_field(form, "relative_deg")
    relative, rel_err = parse_angle(text, low=-180.0, high=360.0, what="radar's relative bearing")
    current, err, _, code = await _call(fw.verification(verification_id))
    if current is None:
        return refusal(request, code, err or "not found")
    if rel_err or relative is None:
        html = _verification_panel(
            request, me, current, errors={"relative_deg": rel_err or "?"}, value=text
        )
        return (
            HTMLResponse(html, status_code=422)
            if is_htmx(request)
            else refusal(request, 422, rel_err or "?")
        )
    got, err, field, code = await _call(
        fw.add_entry(
            verification_id, relative, note=form_field(form, "note") or None, **_by(request, me)
        )
    )
    if got is None:
        if not is_htmx(request):
            return refusal(request, code, err or "refused")
        html = _verification_panel(
            request, me, current, errors={field or "relative_deg": err or "refused"}, value=text
        )
        return HTMLResponse(html, status_code=code)
    entry = got["entries"][-1] if got.get("entries") else {}
    _, units = prefs(request)
    message = (
        f"Entry #{entry.get('id')}: true bearing {bearing2(entry.get('true_deg'), units)}, "
        f"error {angle2(entry.get('error_deg'), units)}."
    )
    return _back(
        request,
        f"/verify/{verification_id}",
        _verification_panel(request, me, got, message=message),
    )


@router.post("/verify/{verification_id}/entries/{entry_id}/exclude")
async def verification_exclude(
    request: Request, act: AsOperator, verification_id: RowId, entry_id: RowId
) -> Response:
    acting = await _operating(request, act)
    if isinstance(acting, Response):
        return acting
    me, form, fw = acting
    excluded = form_field(form, "excluded") != "0"
    reason = form_field(form, "reason") or ("put back" if not excluded else "")
    got, err, _, code = await _call(
        fw.exclude_entry(
            verification_id, entry_id, excluded, reason=reason or None, **_by(request, me)
        )
    )
    if got is None:
        current, _, _, _ = await _call(fw.verification(verification_id))
        if current is None or not is_htmx(request):
            return refusal(request, code, err or "refused")
        html = _verification_panel(request, me, current, errors={f"exclude-{entry_id}": err or ""})
        return HTMLResponse(html, status_code=code)
    word = "left out" if excluded else "put back"
    return _back(
        request,
        f"/verify/{verification_id}",
        _verification_panel(request, me, got, message=f"Entry #{entry_id} {word} by {me.name}."),
    )


def _verification_confirm(verification_id: int, current: dict[str, Any]) -> tuple[str, list[str]]:
    return f"Finish verification #{verification_id} ({current['target']})?", [
        current["summary"]["summary"],
        "A finished verification takes no more entries; it stays in the list and the CSV.",
    ]


@router.post("/verify/{verification_id}/finish")
async def verification_finish(
    request: Request, act: AsOperator, verification_id: RowId
) -> Response:
    return await _finish(request, act, VERIFY, verification_id)


VERIFY: Final = _Kind(
    "/verify", "verify", "verification", "v", _verification_panel,
    lambda err: {"errors": {"form": err or ""}}, _verification_confirm,
)  # fmt: skip
