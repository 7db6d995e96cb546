"""The fleet view's JSON (``satcompass fleet``): ``/api/v1/fleet`` and a vehicle's events.

Over the fleet service (:class:`app.fleet.state.FleetView`, ``app.state.runtime`` of the fleet
app, which app/fleet/service.py builds and mounts this router on). Signed in (a session or a
token), any role; errors in the API's one shape.
"""

from __future__ import annotations

import asyncio
from typing import cast

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response

from app.faces.security import SignedIn
from app.fleet.state import EVENT_KINDS, FleetView

router = APIRouter(prefix="/api/v1")


def _fleet(request: Request) -> FleetView:
    return cast(FleetView, request.app.state.runtime)


@router.get("/fleet")
async def fleet_json(request: Request, who: SignedIn) -> Response:
    if who is None:
        return JSONResponse({"error": "unauthorized", "detail": "sign in first"}, 401)
    svc = _fleet(request)
    return JSONResponse(
        {"vehicles": svc.rows(), "subscriber": svc.health()},
        headers={"Cache-Control": "no-store"},
    )


@router.get("/fleet/{vehicle}/events")
async def fleet_events(request: Request, who: SignedIn, vehicle: str,
                       kind: str | None = None, limit: int = 50) -> Response:  # fmt: skip
    if who is None:
        return JSONResponse({"error": "unauthorized", "detail": "sign in first"}, 401)
    if kind is not None and kind not in EVENT_KINDS:
        return JSONResponse(
            {"error": "invalid", "field": "kind",
             "detail": f"kind: one of {', '.join(sorted(EVENT_KINDS))}"}, 422,
        )  # fmt: skip
    if not 1 <= limit <= 1000:
        return JSONResponse({"error": "invalid", "field": "limit", "detail": "limit: 1..1000"}, 422)
    items = await asyncio.to_thread(_fleet(request).recent, vehicle, kind, limit)
    return JSONResponse({"items": items}, headers={"Cache-Control": "no-store"})
