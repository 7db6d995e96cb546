"""The devices page (``/devices``): every source's and output's health, and a monitor
of each source's raw sentences, fed by one stream (``/console/devices/stream``): the
health table once a second, when it changed, and ``sentence-<source>`` events.
"""

from __future__ import annotations

import asyncio
import contextlib
import re
import time
from collections.abc import AsyncIterator
from typing import Any, Final

from fastapi import APIRouter, Request
from fastapi.responses import Response
from sse_starlette import EventSourceResponse, ServerSentEvent

from app.broadcast import Subscription
from app.runtime.models import Snapshot, Status
from app.web.pages import (
    STREAM_PING_S,
    STREAM_RETRY_MS,
    STREAM_SEND_TIMEOUT_S,
    Viewer,
    render_fragment,
    render_page,
    runtime_of,
    to_login,
    while_signed_in,
)

router = APIRouter(include_in_schema=False)

MONITOR_LINES: Final = 40
HEALTH_INTERVAL_S: Final = 1.0


_EVENT_NAME: Final = re.compile(r"[^A-Za-z0-9_-]")


def sse_name(source: str) -> str:
    """The SSE event name carrying one source's raw sentences."""
    return "sentence-" + _EVENT_NAME.sub("_", source)


def _sources(status: Status) -> dict[str, Snapshot]:
    return dict(status["sources"])


def _outputs(status: Status) -> dict[str, Snapshot]:
    return dict(status["outputs"])


@router.get("/devices")
async def devices(request: Request, me: Viewer) -> Response:
    if me is None:
        return to_login(request)
    status = runtime_of(request).status()
    sources = _sources(status)
    return render_page(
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
async def devices_stream(request: Request, me: Viewer) -> Response:
    if me is None:
        return Response(status_code=401)
    rt = runtime_of(request)
    names = list(_sources(rt.status()))

    async def events() -> AsyncIterator[ServerSentEvent]:
        queue: asyncio.Queue[tuple[str, dict[str, Any]]] = asyncio.Queue(maxsize=500)

        async def pump(sub: Subscription, tag: str | None) -> None:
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
        while_signed_in(request, me, events()),
        ping=STREAM_PING_S,
        send_timeout=STREAM_SEND_TIMEOUT_S,
        headers={"Cache-Control": "no-store"},
    )
