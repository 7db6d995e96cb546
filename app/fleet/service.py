"""``satcompass fleet``: the subscriber, and the composition root of the read-only fleet app.

The subscriber keeps one persistent MQTT session (a fixed client id, no clean start, QoS 1):
what the vehicles publish while the fleet view is down waits at the broker and arrives when it
is back. Every message goes through :func:`app.fleet.state.parse` into the in-memory
:class:`~app.fleet.state.Fleet` (the page) and, for corrections, alarms and actions, into the
:class:`~app.fleet.history.History` (written off the event loop).

:func:`create_fleet_app` wires the app, as app/server.py does the vehicle's: this service (as
``app.state.runtime``, a :class:`~app.fleet.state.FleetView`), the fleet's page routes
(app/web/fleet.py) and JSON routes (app/api/fleet.py), and the vehicle console's own sign-in
(app/web/login.py's login and logout, over this instance's own users in its own store) and
static files. The page is the vehicle console's look (templates/base.html, its palettes and
units): one row per vehicle, refreshed every two seconds by htmx. It is read only: no route
changes anything but the signed-in session.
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
from fastapi import FastAPI

from app import auth
from app.api import fleet as fleet_api
from app.config import Config, MqttConfig
from app.devices.base import Backoff
from app.fleet.history import History
from app.fleet.state import EVENT_KINDS, Fleet, parse
from app.outputs.mqtt import client as mqtt_client
from app.runtime.accounts import Accounts
from app.store import Store
from app.web import fleet as fleet_pages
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

    def knows(self, vehicle: str) -> bool:
        return vehicle in self.fleet.vehicles

    def recent(self, vehicle: str, kind: str | None, limit: int) -> list[dict[str, Any]]:
        return self.history.recent(vehicle, kind, limit)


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

    app.include_router(fleet_pages.router)  # the page and a vehicle's events (app/web/fleet.py)
    app.include_router(fleet_api.router)  # /api/v1/fleet and its events (app/api/fleet.py)

    @app.get("/healthz", include_in_schema=False)
    async def healthz() -> dict[str, str]:
        return {"status": "ok"}

    @app.get("/api/v1/readyz", include_in_schema=False)
    async def readyz() -> dict[str, Any]:
        return {"ready": True, "subscriber": svc.health()}

    return app
