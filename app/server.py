"""The ASGI application: FastAPI with the REST API (app/api) and the console (app/web), over
one :class:`app.runtime.Runtime` started and stopped with the server's lifespan."""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import AsyncIterator, Mapping
from pathlib import Path

from fastapi import FastAPI

from app.api import contract as api_contract
from app.api import reference as api_reference
from app.api.deviation import router as deviation_api_router
from app.api.fieldwork import router as fieldwork_api_router
from app.api.routes import router as api_router
from app.config import Config, load_config
from app.faces import errors as face_errors
from app.runtime import Runtime
from app.web.fieldwork import router as fieldwork_web_router

ROOT = Path(__file__).resolve().parent.parent
log = logging.getLogger("satcompass.server")


def create_app(
    simulate: str | None = None,
    config_path: str | None = None,
    db_path: str | None = None,
    *,
    config: Config | None = None,
    env: Mapping[str, str] | None = None,
    sim_speed: float = 1.0,
) -> FastAPI:
    cfg = config if config is not None else load_config(config_path)
    runtime = Runtime(
        cfg,
        db_path=db_path,
        simulate=simulate,
        env=env if env is not None else os.environ,
        sim_speed=sim_speed,
    )

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await runtime.start()
        try:
            yield
        finally:
            await runtime.stop()

    application = FastAPI(
        title="satcompass",
        version="0.1.0",
        summary="Compass heading corrected from a tracked geostationary satellite",
        lifespan=lifespan,
        docs_url=None,  # /docs is our own offline reference (app/api/reference.py)
        redoc_url=None,
    )
    application.state.runtime = runtime

    face_errors.install(application)
    application.include_router(api_router)
    application.include_router(deviation_api_router)
    application.include_router(fieldwork_api_router)
    application.include_router(fieldwork_web_router)
    api_reference.install(application)
    api_contract.install(application)
    _mount_console(application)
    return application


def _mount_console(application: FastAPI) -> None:
    """The operator console (app/web): its routes, static files and security headers."""
    from fastapi.staticfiles import StaticFiles

    try:
        from app.web import (
            actions,
            admin,
            deviation,
            devices,
            history,
            live,
            login,
            pages,
            settings,
            site,
        )
    except ImportError as e:  # the console is part of the product: say loudly what is missing
        log.error("console not available: %s", e)
        return
    # in this order: a request is matched against the routes in the order they were included
    for group in (site, login, live, actions, history, devices, settings, admin, deviation):
        application.include_router(group.router)
    pages.install(application)
    application.mount("/static", StaticFiles(directory=str(ROOT / "static")), name="static")
