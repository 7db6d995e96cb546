"""The operator's actions on the live page: accept / reject a proposed correction, a
manual correction (override), clear, acknowledge an alarm, and the simulator's demo
controls. Every POST needs operator and the session's CSRF token; anything that changes
the heading fire control receives (accept, override, clear) takes two steps: the first
POST answers with a confirmation box, the second carries ``confirm=yes``. An htmx request
gets the panel's fragment back; without script, the same fragment in a page.
"""

from __future__ import annotations

import math
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from markupsafe import Markup

from app import auth
from app.faces.security import RowId, remote_of
from app.runtime.protocol import Service
from app.web import views
from app.web.pages import (
    AsOperator,
    Me,
    Viewer,
    flash,
    form_field,
    is_htmx,
    prefs,
    refusal,
    render_fragment,
    render_page,
    runtime_call,
    runtime_of,
    simulating,
    to_login,
)

router = APIRouter(include_in_schema=False)


def _proposal_response(
    request: Request,
    me: Me,
    *,
    message: str | None = None,
    error: str | None = None,
    status_code: int = 200,
    reason: str = "",
) -> Response:
    rt = runtime_of(request)
    _, units = prefs(request)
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
        html += flash(message)
    if not is_htmx(request):
        return render_page(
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
    if not is_htmx(request):
        return render_page(request, "action.html", me, "live", body=Markup(html), title=title)
    return HTMLResponse(html)


def _current_summary(rt: Service, units: str) -> list[str]:
    h = rt.heading()
    return [
        f"Heading sent now: {views.bearing(h.get('heading_deg'), units)} "
        f"({views.mode_word(h.get('mode'))}), correction {views.signed(h.get('correction_deg'), units)}.",
        f"Compass heading: {views.bearing(h.get('heading_raw_deg'), units)}.",
    ]


@router.get("/console/fragments/proposal")
async def proposal_fragment(request: Request, me: Viewer) -> Response:
    if me is None:
        return to_login(request)
    return _proposal_response(request, me)


@router.get("/console/fragments/override")
async def override_fragment(request: Request, me: Viewer) -> Response:
    if me is None:
        return to_login(request)
    rt = runtime_of(request)
    html = render_fragment(
        "fragments/override.html", me=me, h=rt.heading(), error=None, value="", reason=""
    )
    return HTMLResponse(html)


@router.post("/console/proposals/{proposal_id}/accept")
async def accept(request: Request, acting: AsOperator, proposal_id: RowId) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    rt = runtime_of(request)
    _, units = prefs(request)
    if form_field(form, "confirm") != "yes":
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
                f"New correction: {views.signed(p.get('value_deg'), units)}.",
                *_current_summary(rt, units),
                "Fire control, the ACU and the radar will receive the corrected heading at once.",
            ],
            action=f"/console/proposals/{proposal_id}/accept",
            fields={},
            target="#proposal-panel",
            cancel="/console/fragments/proposal",
        )
    _, err, code = await runtime_call(
        rt.accept(proposal_id, me.name, remote_of(request), role=me.role)
    )
    if err:
        return _proposal_response(request, me, error=err, status_code=code)
    return _proposal_response(
        request, me, message=f"Correction #{proposal_id} applied by {me.name}."
    )


@router.post("/console/proposals/{proposal_id}/reject")
async def reject(request: Request, acting: AsOperator, proposal_id: RowId) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    reason = form_field(form, "reason")
    if not reason or auth.text_problem(reason):
        return _proposal_response(
            request,
            me,
            error=auth.text_problem(reason) or "Give a reason for rejecting the correction.",
            status_code=422,
        )
    rt = runtime_of(request)
    _, err, code = await runtime_call(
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
    rt = runtime_of(request)
    html = render_fragment(
        "fragments/override.html", me=me, h=rt.heading(), error=error, value=value, reason=reason
    )
    if message:
        html += flash(message)
    if not is_htmx(request):
        return render_page(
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
async def override(request: Request, acting: AsOperator) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    text, reason = form_field(form, "value_deg"), form_field(form, "reason")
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
    rt = runtime_of(request)
    _, units = prefs(request)
    if form_field(form, "confirm") != "yes":
        return _confirm_response(
            request,
            me,
            title="Set a manual correction?",
            lines=[
                f"Manual correction: {views.signed(value, units)} — reason: “{reason}”.",
                *_current_summary(rt, units),
                "The output mode becomes M (manual) and fire control receives the new heading at once.",
            ],
            action="/console/override",
            fields={"value_deg": repr(value), "reason": reason},
            target="#override-panel",
            cancel="/console/fragments/override",
        )
    _, err, code = await runtime_call(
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
async def clear(request: Request, acting: AsOperator) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    rt = runtime_of(request)
    _, units = prefs(request)
    reason = form_field(form, "reason") or None
    if reason is not None and (why := auth.text_problem(reason)):
        return _override_response(request, me, error={"reason": why}, status_code=422)
    if form_field(form, "confirm") != "yes":
        return _confirm_response(
            request,
            me,
            title="Clear the correction?",
            lines=[
                *_current_summary(rt, units),
                "Fire control will receive the uncorrected compass heading until the next "
                "correction.",
            ],
            action="/console/clear",
            fields={"reason": reason or ""},
            target="#override-panel",
            cancel="/console/fragments/override",
        )
    _, err, code = await runtime_call(rt.clear(me.name, reason, remote_of(request), role=me.role))
    if err:
        return _override_response(request, me, error={"value_deg": err}, status_code=code)
    return _override_response(request, me, message=f"Correction cleared by {me.name}.")


@router.post("/console/alarms/{alarm_id}/ack")
async def ack_alarm(request: Request, acting: AsOperator, alarm_id: str) -> Response:
    if isinstance(acting, Response):
        return acting
    me, _ = acting
    rt = runtime_of(request)
    _, err, code = await runtime_call(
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
        flash(err, "error")
        if err
        else flash(f"Alarm “{views.alarm_title(alarm_id)}” acknowledged by {me.name}.")
    )
    if not is_htmx(request):
        return render_page(
            request, "action.html", me, "live", status_code=code, body=Markup(html), title="Alarms"
        )
    return HTMLResponse(html, status_code=code if err else 200)


# --------------------------------------------------------------------------------------------
# simulator demo controls (simulate mode only)


@router.post("/console/sim/{what}")
async def sim_control(request: Request, acting: AsOperator, what: str) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    rt = runtime_of(request)
    if not simulating(rt):
        return refusal(request, 404, "The demo controls exist only in simulate mode.")
    kwargs: dict[str, Any]
    if what == "drive":
        text = form_field(form, "heading_deg")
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
        on = form_field(form, "on") == "1"
        kwargs, done = {"on": on}, f"Radar {'on' if on else 'off'}."
    elif what == "satellite":
        available = form_field(form, "available") == "1"
        kwargs = {"available": available}
        done = "Satellite restored." if available else "Satellite lost."
    else:
        return refusal(request, 404, f"No demo control {what!r}.")
    _, err, code = await runtime_call(rt.sim_action(what, me.name, remote_of(request), **kwargs))
    if err:
        return _sim_response(request, error=err, status_code=code)
    return _sim_response(request, message=done)


def _sim_response(
    request: Request,
    *,
    message: str | None = None,
    error: str | None = None,
    status_code: int = 200,
) -> Response:
    html = flash(error, "error") if error else flash(message or "done")
    if not is_htmx(request):
        return (
            RedirectResponse("/", status_code=303)
            if not error
            else HTMLResponse(html, status_code=status_code)
        )
    return HTMLResponse(html, status_code=status_code)
