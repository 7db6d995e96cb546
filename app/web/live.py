"""The live page (``/``) and its stream (``/console/stream``).

The stream is the page's only EventSource: ``heading`` as JSON (read by
static/console.js, up to 10 Hz) and the HTML fragments ``status``, ``proposal``,
``alarms``, ``recent`` and ``sim`` that htmx swaps in with ``sse-swap``; a fragment is sent
only when its HTML changed since the last one sent on that connection. The stream ends
within seconds of its session ending.
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator, Iterator, Mapping
from typing import Any, cast

from fastapi import APIRouter, Request
from fastapi.responses import Response
from sse_starlette import EventSourceResponse, ServerSentEvent
from starlette.concurrency import run_in_threadpool

from app.runtime.models import Row, Status
from app.runtime.protocol import Service
from app.web import views
from app.web.pages import (
    STREAM_PING_S,
    STREAM_RETRY_MS,
    STREAM_SEND_TIMEOUT_S,
    Me,
    Viewer,
    prefs,
    render_fragment,
    render_page,
    runtime_of,
    simulating,
    to_login,
    while_signed_in,
)

router = APIRouter(include_in_schema=False)


def _live_fragments(rt: Service, status: Status, me: Me, units: str) -> dict[str, str]:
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
        if simulating(rt)
        else "",
    }


def _recent(rt: Service) -> list[Row]:
    try:
        got = rt.actions(limit=6, offset=0, since=None, until=None)
    except Exception:  # the store may be briefly unavailable; the page shows nothing new
        return []
    items = got.get("items") if isinstance(got, dict) else None
    return [i for i in (items or []) if isinstance(i, dict)]


@router.get("/")
async def live(request: Request, me: Viewer) -> Response:
    if me is None:
        return to_login(request)
    rt = runtime_of(request)
    _, units = prefs(request)
    recent = await run_in_threadpool(_recent, rt)  # a store read
    status = rt.status()
    heading = rt.heading()
    return render_page(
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
async def live_stream(request: Request, me: Viewer) -> Response:
    if me is None:
        return Response(status_code=401)
    rt = runtime_of(request)
    _, units = prefs(request)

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
                    status = cast(Status, data) if "state" in data else rt.status()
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
        while_signed_in(request, me, events()),
        ping=STREAM_PING_S,
        send_timeout=STREAM_SEND_TIMEOUT_S,
        headers={"Cache-Control": "no-store"},
    )


def _json(data: Any) -> str:
    return json.dumps(data, separators=(",", ":"), default=str)
