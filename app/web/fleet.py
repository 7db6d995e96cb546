"""The fleet view's pages (``satcompass fleet``): one row per vehicle, and one vehicle's events.

Thin, like the console's other routers, over the page helpers of app/web/pages.py; what they
show comes from the fleet service (:class:`app.fleet.state.FleetView`, ``app.state.runtime``
of the fleet app, which app/fleet/service.py builds and mounts these routes on). Read only:
viewer and up; signed out goes to the sign-in page.
"""

from __future__ import annotations

import asyncio
from typing import cast

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response

from app.fleet.state import FleetView
from app.web import pages

router = APIRouter(include_in_schema=False)


def _fleet(request: Request) -> FleetView:
    return cast(FleetView, request.app.state.runtime)


@router.get("/")
async def fleet_page(request: Request, me: pages.Viewer) -> Response:
    if me is None:
        return pages.to_login(request)
    svc = _fleet(request)
    return pages.render_page(
        request, "fleet.html", me, "fleet", rows=svc.rows(), health=svc.health()
    )


@router.get("/fleet/rows")
async def fleet_rows(request: Request, me: pages.Viewer) -> Response:
    if me is None:
        return pages.to_login(request)
    svc = _fleet(request)
    _, units = pages.prefs(request)
    html = pages.render_fragment(
        "fragments/fleet_rows.html", rows=svc.rows(), health=svc.health(), units=units
    )
    return HTMLResponse(html, headers={"Cache-Control": "no-store"})


@router.get("/fleet/{vehicle}")
async def vehicle_page(request: Request, me: pages.Viewer, vehicle: str) -> Response:
    if me is None:
        return pages.to_login(request)
    svc = _fleet(request)
    if not svc.knows(vehicle):
        return pages.refusal(request, 404, f"No vehicle {vehicle!r} has been heard from.")
    events = await asyncio.to_thread(svc.recent, vehicle, None, 100)
    return pages.render_page(request, "fleet_vehicle.html", me, "fleet", vehicle=vehicle,
                             events=events)  # fmt: skip
