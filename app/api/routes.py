"""REST API v1 under /api/v1. Thin: validate, call the runtime, serialise.

Authorisation: `read` for everything that only looks, `operate` for acting on corrections and
alarms (and the simulator's demo controls), `admin` for settings. See app/faces/security.py.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Path, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse, PlainTextResponse
from pydantic import BaseModel, ConfigDict, Field, field_validator
from sse_starlette.sse import EventSourceResponse
from starlette.concurrency import run_in_threadpool

from app import auth
from app.api.wire import wired
from app.broadcast import encoded, ws_text
from app.errors import Invalid, NotFound
from app.faces.security import (
    SESSION_COOKIE,
    Admin,
    Operate,
    Read,
    When,
    principal_of,
    remote_of,
    same_origin,
    session_guard,
    while_alive,
)
from app.runtime.protocol import Service, service_of

router = APIRouter(prefix="/api/v1")


# ids and offsets beyond these are refused with 422 (SQLite integers are 64-bit)
MAX_ID = 2**53
MAX_OFFSET = 10_000_000
CorrectionId = Annotated[int, Path(ge=1, le=MAX_ID)]
Offset = Annotated[int, Query(ge=0, le=MAX_OFFSET)]

STREAM_KEEPALIVE_S = 15.0
STREAM_SEND_TIMEOUT_S = 5.0
STREAM_RETRY_MS = 2000  # SSE `retry:`: a client reconnects after 2 s


def _rt(request: Request) -> Service:
    return service_of(request)


# ------------------------------------------------------------------------------------ bodies


class _Body(BaseModel):
    # strict: a number is a JSON number (not `true`, not "1"); 422 names the field
    model_config = ConfigDict(extra="forbid", strict=True)


def _plain_reason(v: str) -> str:
    if why := auth.text_problem(v):
        raise ValueError(why)
    return v.strip()


class RejectBody(_Body):
    reason: str = Field(min_length=1, max_length=auth.MAX_REASON_LENGTH)

    @field_validator("reason")
    @classmethod
    def _not_blank(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("reason must not be blank")
        return _plain_reason(v)


class OverrideBody(RejectBody):
    value_deg: float

    @field_validator("value_deg")
    @classmethod
    def _in_range(cls, v: float) -> float:
        if not math.isfinite(v) or not -180.0 < v <= 180.0:
            raise ValueError("value_deg must be in (-180, 180]")
        return v


class ClearBody(_Body):
    reason: str | None = Field(default=None, max_length=auth.MAX_REASON_LENGTH)

    @field_validator("reason")
    @classmethod
    def _plain(cls, v: str | None) -> str | None:
        return None if v is None else _plain_reason(v)


class SettingsBody(_Body):
    satellite: str | None = Field(default=None, description="catalog name/id or a longitude")
    method: Literal["look", "geodesic", "vincenty", "sphere"] | None = None
    approval: Literal["auto", "manual"] | None = None
    thresholds: dict[str, float | int | bool] | None = None


class DriveBody(_Body):
    heading_deg: float | None = Field(default=None, ge=0.0, lt=360.0)
    distance_m: float = Field(default=2000.0, ge=0.0, le=200_000.0)  # 0: turn on the spot


class RadarBody(_Body):
    on: bool


class SatelliteBody(_Body):
    available: bool


# ------------------------------------------------------------------------------------ reads


@router.get("/heading", summary="The corrected heading now")
async def get_heading(request: Request, _: Read) -> JSONResponse:
    # the hottest read (fire control polls it): answered as it is, without FastAPI's encoder
    return JSONResponse(wired(_rt(request).heading()))


@router.get("/status", summary="Procedure state, gates, device and output health")
async def get_status(request: Request, _: Read) -> dict[str, Any]:
    return wired(_rt(request).status())


@router.get("/corrections", summary="Proposals and corrections, newest first")
def list_corrections(
    request: Request,
    _: Read,
    limit: Annotated[int, Query(ge=1, le=1000)] = 50,
    offset: Offset = 0,
    since: When | None = None,
    until: When | None = None,
    status: Literal["proposed", "applied", "rejected", "superseded"] | None = None,
) -> dict[str, Any]:
    result = _rt(request).corrections(
        limit=limit,
        offset=offset,
        since=since.timestamp() if since else None,
        until=until.timestamp() if until else None,
        status=status,
    )
    return wired(result)


@router.get("/corrections/{correction_id}", summary="One correction with all its inputs")
def get_correction(request: Request, correction_id: CorrectionId, _: Read) -> dict[str, Any]:
    found = _rt(request).correction(correction_id)
    if found is None:
        raise NotFound(f"no correction {correction_id}")
    return wired(found)


@router.get("/actions", summary="Operator actions (the audit trail), newest first")
def list_actions(
    request: Request,
    _: Read,
    limit: Annotated[int, Query(ge=1, le=1000)] = 50,
    offset: Offset = 0,
    since: When | None = None,
    until: When | None = None,
) -> dict[str, Any]:
    result = _rt(request).actions(
        limit=limit,
        offset=offset,
        since=since.timestamp() if since else None,
        until=until.timestamp() if until else None,
    )
    return wired(result)


@router.get("/satellites", summary="The satellite catalog")
def list_satellites(request: Request, _: Read) -> list[dict[str, Any]]:
    return _rt(request).satellites()


# ------------------------------------------------------------------------------------ actions


@router.post("/corrections/{correction_id}/accept", summary="Accept a proposed correction")
async def accept(request: Request, correction_id: CorrectionId, p: Operate) -> dict[str, Any]:
    result = await _rt(request).accept(correction_id, p.name, remote_of(request), role=p.role)
    return wired(result)


@router.post("/corrections/{correction_id}/reject", summary="Reject a proposed correction")
async def reject(
    request: Request, correction_id: CorrectionId, body: RejectBody, p: Operate
) -> dict[str, Any]:
    result = await _rt(request).reject(
        correction_id, p.name, body.reason, remote_of(request), role=p.role
    )
    return wired(result)


@router.post("/corrections/override", summary="Set a manual correction (output mode M)")
async def override(request: Request, body: OverrideBody, p: Operate) -> dict[str, Any]:
    result = await _rt(request).override(
        body.value_deg, p.name, body.reason, remote_of(request), role=p.role
    )
    return wired(result)


@router.post("/corrections/clear", summary="Clear the correction (heading uncorrected)")
async def clear(request: Request, p: Operate, body: ClearBody | None = None) -> dict[str, Any]:
    result = await _rt(request).clear(
        p.name, (body.reason if body else None), remote_of(request), role=p.role
    )
    return wired(result)


@router.post("/alarms/{alarm}/ack", summary="Acknowledge an alarm (by its key, see /status)")
async def ack_alarm(
    request: Request, alarm: Annotated[str, Path(max_length=64)], p: Operate
) -> dict[str, Any]:
    result = await _rt(request).ack_alarm(alarm, p.name, remote_of(request), role=p.role)
    return wired(result)


@router.get("/settings", summary="Satellite, method, approval mode, thresholds")
async def get_settings(request: Request, _: Admin) -> dict[str, Any]:
    return dict(_rt(request).settings())


@router.put("/settings", summary="Change settings (admin)")
async def put_settings(request: Request, body: SettingsBody, p: Admin) -> dict[str, Any]:
    changes = body.model_dump(exclude_none=True)
    if not changes:
        raise Invalid("no setting given", field="body")
    return dict(await _rt(request).put_settings(changes, p.name, remote_of(request), role=p.role))


# ------------------------------------------------------------------------------------ simulator


@router.get("/sim", summary="Simulator truth (simulate mode only)")
async def sim_status(request: Request, _: Read) -> dict[str, Any]:
    return _rt(request).sim_status()


@router.post("/sim/drive", summary="Drive to a new site and heading (simulate mode only)")
async def sim_drive(request: Request, body: DriveBody, p: Operate) -> dict[str, Any]:
    result = await _rt(request).sim_action(
        "drive",
        p.name,
        remote_of(request),
        role=p.role,
        heading_deg=body.heading_deg,
        distance_m=body.distance_m,
    )
    return dict(result)


@router.post("/sim/radar", summary="Radar power on/off (simulate mode only)")
async def sim_radar(request: Request, body: RadarBody, p: Operate) -> dict[str, Any]:
    result = await _rt(request).sim_action(
        "radar", p.name, remote_of(request), role=p.role, on=body.on
    )
    return dict(result)


@router.post("/sim/satellite", summary="Lose or restore the satellite (simulate mode only)")
async def sim_satellite(request: Request, body: SatelliteBody, p: Operate) -> dict[str, Any]:
    result = await _rt(request).sim_action(
        "satellite", p.name, remote_of(request), role=p.role, available=body.available
    )
    return dict(result)


# ------------------------------------------------------------------------------------ streams


@router.get("/stream", summary="Server-Sent Events: heading (≤10 Hz), status, proposals, alarms")
async def stream(request: Request, p: Read) -> EventSourceResponse:
    runtime = _rt(request)

    last_event_id = request.headers.get("last-event-id")

    async def events() -> AsyncIterator[dict[str, Any]]:
        async with runtime.subscribe() as sub:
            sub.resume(last_event_id)  # the discrete events missed (app/broadcast.py)
            retry: int | None = STREAM_RETRY_MS  # sent once, with the first event
            async for event, data in sub:
                if await request.is_disconnected():
                    break
                # made once for every client; discrete events carry an id for resume
                out: dict[str, Any] = {"event": event, "data": encoded(data)}
                event_id = getattr(data, "event_id", None)
                if event_id is not None:
                    out["id"] = event_id
                if retry is not None:
                    out["retry"], retry = retry, None
                yield out

    alive = session_guard(request, p)  # a session's stream ends within seconds of its end
    items = events() if alive is None else while_alive(events(), alive)
    return EventSourceResponse(
        items, ping=int(STREAM_KEEPALIVE_S), send_timeout=STREAM_SEND_TIMEOUT_S
    )


@router.websocket("/ws")
async def websocket(ws: WebSocket) -> None:
    """The same events as /stream, as JSON text frames {"event": ..., "data": ...}.

    Credentials: `Authorization: Bearer` header, `?token=` (browsers cannot set headers on a
    WebSocket), or the console's session cookie. Closes with 1008 when refused."""
    runtime = service_of(ws)
    accounts = runtime.accounts
    token = ws.query_params.get("token")
    header = ws.headers.get("authorization", "")
    if header.lower().startswith("bearer "):
        token = header[7:].strip()
    allowed = False
    session: auth.Session | None = None
    if token:
        t = accounts.verify_token(token)
        allowed = t is not None and auth.allows(t.scope, "read")
    else:
        cookie = ws.cookies.get(SESSION_COOKIE)
        if cookie and not same_origin(ws.headers):  # cross-site WebSocket hijacking
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await ws.accept()  # then closed with the documented 1008, not an HTTP 403
                await ws.close(code=1008, reason="cross-origin")
            return
        who = accounts.session_user(cookie) if cookie else None
        if who is not None:
            allowed, session = True, who[1]
    if not allowed:
        # accepted first, so the client gets the documented close code 1008 (policy
        # violation), not an HTTP 403 on the handshake
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await ws.accept()
            await ws.close(code=1008, reason="unauthorized")
        return
    await ws.accept()
    recheck_at = time.monotonic() + auth.SESSION_RECHECK_S
    async with runtime.subscribe() as sub:
        receiver = asyncio.create_task(_drain(ws))
        try:
            while not receiver.done():
                item = await sub.next(within_s=auth.SESSION_RECHECK_S)
                if session is not None and time.monotonic() >= recheck_at:
                    if not await run_in_threadpool(accounts.session_alive, session):
                        await ws.close(code=1008, reason="session ended")
                        break
                    recheck_at = time.monotonic() + auth.SESSION_RECHECK_S
                if item is None:
                    if sub.closed:
                        break
                    continue
                event, data = item
                await asyncio.wait_for(ws.send_text(ws_text(event, data)), STREAM_SEND_TIMEOUT_S)
        except (WebSocketDisconnect, TimeoutError, RuntimeError):
            pass
        finally:
            receiver.cancel()
    with contextlib.suppress(RuntimeError, WebSocketDisconnect):  # the client may be gone
        await ws.close()


async def _drain(ws: WebSocket) -> None:
    try:
        while True:
            await ws.receive_text()
    except (WebSocketDisconnect, RuntimeError):
        return


# ------------------------------------------------------------------------------------ service


@router.get("/healthz", summary="Liveness: the process answers")
def healthz() -> dict[str, str]:
    return {"status": "ok"}


@router.get("/readyz", summary="Readiness: the engine runs and the store answers")
async def readyz(request: Request) -> JSONResponse:
    ready, detail = _rt(request).ready()
    return JSONResponse({"ready": ready, **detail}, status_code=200 if ready else 503)


@router.get("/metrics", summary="Prometheus text exposition", response_class=PlainTextResponse)
async def metrics(request: Request) -> PlainTextResponse:
    """Anonymous: the process's counters only (engine, streams, store). With a `read` token or
    a session: also the sources, the outputs and the heading's mode."""
    full = False
    if "authorization" in request.headers or SESSION_COOKIE in request.cookies:
        p = await run_in_threadpool(principal_of, request)  # a bad token is a 401
        full = p is not None and p.can("read")
    return PlainTextResponse(
        _rt(request).metrics_text(full=full), media_type="text/plain; version=0.0.4; charset=utf-8"
    )
