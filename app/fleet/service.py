"""``satcompass fleet``: the subscriber and the read-only fleet page.

The subscriber keeps one persistent MQTT session (a fixed client id, no clean start, QoS 1):
what the vehicles publish while the fleet view is down waits at the broker and arrives when it
is back. Every message goes through :func:`app.fleet.state.parse` into the in-memory
:class:`~app.fleet.state.Fleet` (the page) and, for corrections, alarms and actions, into the
:class:`~app.fleet.history.History` (written off the event loop).

The page is the vehicle console's look (templates/base.html, its palettes and units), behind
the vehicle console's own sign-in (app/web/login.py's login and logout, over this instance's
own users in its own store): one row per vehicle, refreshed every two seconds by htmx. It is
read only: no route changes anything but the signed-in session.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import ssl
import sys
import time
from collections.abc import AsyncIterator, Mapping
from pathlib import Path
from typing import Any

import aiomqtt
from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response

from app import auth
from app.config import Config, MqttConfig
from app.devices.base import Backoff
from app.faces.security import SignedIn
from app.fleet.history import History
from app.fleet.state import EVENT_KINDS, Fleet, parse
from app.outputs.mqtt import client as mqtt_client
from app.runtime.accounts import Accounts
from app.store import Store
from app.web import login, pages, site

log = logging.getLogger("satcompass.fleet")


class FleetService:
    """What the fleet app's routes ask (``app.state.runtime``, as the console's routes do)."""

    simulator = None  # the console's templates ask; a fleet view never simulates
    simulating = False

    def __init__(self, cfg: MqttConfig, db_path: str, env: Mapping[str, str]) -> None:
        self.cfg = cfg
        self.db_path = db_path
        self._env = env
        self.fleet = Fleet(cfg.offline_after_s)
        self.store: Store = None  # type: ignore[assignment]  # set by start()
        self.history: History = None  # type: ignore[assignment]
        self.session_secret = ""
        self.accounts: Accounts = None  # type: ignore[assignment]  # set by start()
        self.state = "connecting"
        self.last_error: str | None = None
        self.received = 0
        self.duplicates = 0
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        self.store = Store(self.db_path)
        password = auth.bootstrap_admin(self.store, self._env)
        if password is not None:
            print(
                f"\n  satcompass fleet: first start - created user 'admin' with password\n"
                f"      {password}\n  (shown once)\n",
                file=sys.stderr,
                flush=True,
            )
        self.session_secret = auth.session_secret(self.store)
        self.accounts = Accounts(self.store, self.session_secret)  # the sign-in's users
        self.history = History(Path(f"{self.db_path}.history.db"))
        self._task = asyncio.get_running_loop().create_task(self._run(), name="fleet-mqtt")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
            self._task = None
        if self.history is not None:
            self.history.close()
        if self.store is not None:
            self.store.close()

    def health(self) -> dict[str, Any]:
        return {
            "broker": f"{self.cfg.host}:{self.cfg.port}",
            "state": self.state,
            "last_error": self.last_error,
            "received": self.received,
            "duplicates": self.duplicates,
            "ignored": self.fleet.ignored,
            "vehicles": len(self.fleet.vehicles),
        }

    def _client(self) -> aiomqtt.Client:
        # a persistent session: what the vehicles publish while this view is down waits for it
        return mqtt_client(
            self.cfg, identifier=self.cfg.client_id or "satcompass-fleet", clean_session=False
        )

    async def _run(self) -> None:
        backoff = Backoff()
        while True:
            self.state = "connecting"
            try:
                async with self._client() as client:
                    await client.subscribe(f"{self.cfg.prefix}/+/+", qos=1)
                    self.state, self.last_error = "up", None
                    backoff.reset()
                    async for m in client.messages:
                        await self._on(str(m.topic), m.payload)
            except asyncio.CancelledError:
                raise
            except (aiomqtt.MqttError, OSError, ssl.SSLError, ValueError) as e:
                self.last_error = str(e) or type(e).__name__
            except Exception as e:  # a defect: logged, and the view carries on
                log.exception("fleet subscriber failed")
                self.last_error = f"internal: {e!r}"
            self.state = "down"
            await asyncio.sleep(backoff.next_delay())

    async def _on(self, topic: str, payload: object) -> None:
        raw = payload if isinstance(payload, bytes) else str(payload).encode()
        m = parse(self.cfg.prefix, topic, raw)
        now = time.time()
        self.received += 1
        if m is not None and m.kind in EVENT_KINDS:
            assert m.seq is not None and isinstance(m.data, dict)
            new = await asyncio.to_thread(
                self.history.add, m.vehicle, m.seq, m.kind, m.id, now, m.data
            )
            if not new:
                self.duplicates += 1
        self.fleet.on_message(m, now)

    def rows(self) -> list[dict[str, Any]]:
        return self.fleet.rows(time.time())


def create_fleet_app(config: Config, db_path: str | None = None,
                     env: Mapping[str, str] | None = None) -> FastAPI:  # fmt: skip
    """The ASGI app of ``satcompass fleet`` (the config's ``[mqtt]`` section is required)."""

    if config.mqtt is None:
        raise ValueError("mqtt: the fleet view needs an [mqtt] section (the broker)")
    svc = FleetService(
        config.mqtt, db_path or config.fleet.db, env if env is not None else os.environ
    )

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await svc.start()
        try:
            yield
        finally:
            await svc.stop()

    app = FastAPI(title="satcompass fleet", version="0.1.0", lifespan=lifespan, docs_url=None,
                  redoc_url=None, openapi_url=None)  # fmt: skip
    app.state.runtime = svc
    pages.install(app)
    # the vehicle console's sign-in, static files and preferences, as they are
    for path, fn, methods in (
        ("/login", login.login_page, ["GET"]),
        ("/login", login.login_post, ["POST"]),
        ("/logout", login.logout, ["POST"]),
        ("/static/{name:path}", site.static_file, ["GET"]),
        ("/favicon.ico", site.favicon, ["GET"]),
        ("/console/prefs", site.set_prefs, ["GET"]),
    ):
        app.add_api_route(path, fn, methods=methods, include_in_schema=False)

    @app.get("/", include_in_schema=False)
    async def fleet_page(request: Request, me: pages.Viewer) -> Response:
        if me is None:
            return pages.to_login(request)
        return pages.render_page(
            request, "fleet.html", me, "fleet", rows=svc.rows(), health=svc.health()
        )

    @app.get("/fleet/rows", include_in_schema=False)
    async def fleet_rows(request: Request, me: pages.Viewer) -> Response:
        if me is None:
            return pages.to_login(request)
        _, units = pages.prefs(request)
        html = pages.render_fragment(
            "fragments/fleet_rows.html", rows=svc.rows(), health=svc.health(), units=units
        )
        return HTMLResponse(html, headers={"Cache-Control": "no-store"})

    @app.get("/fleet/{vehicle}", include_in_schema=False)
    async def vehicle_page(request: Request, me: pages.Viewer, vehicle: str) -> Response:
        if me is None:
            return pages.to_login(request)
        if vehicle not in svc.fleet.vehicles:
            return pages.refusal(request, 404, f"No vehicle {vehicle!r} has been heard from.")
        events = await asyncio.to_thread(svc.history.recent, vehicle, None, 100)
        return pages.render_page(request, "fleet_vehicle.html", me, "fleet", vehicle=vehicle,
                                 events=events)  # fmt: skip

    @app.get("/api/v1/fleet")
    async def fleet_json(request: Request, who: SignedIn) -> Response:
        if who is None:
            return JSONResponse({"error": "unauthorized", "detail": "sign in first"}, 401)
        return JSONResponse(
            {"vehicles": svc.rows(), "subscriber": svc.health()},
            headers={"Cache-Control": "no-store"},
        )

    @app.get("/api/v1/fleet/{vehicle}/events")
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
            return JSONResponse(
                {"error": "invalid", "field": "limit", "detail": "limit: 1..1000"}, 422
            )
        items = await asyncio.to_thread(svc.history.recent, vehicle, kind, limit)
        return JSONResponse({"items": items}, headers={"Cache-Control": "no-store"})

    @app.get("/healthz", include_in_schema=False)
    async def healthz() -> dict[str, str]:
        return {"status": "ok"}

    @app.get("/api/v1/readyz", include_in_schema=False)
    async def readyz() -> dict[str, Any]:
        return {"ready": True, "subscriber": svc.health()}

    return app
