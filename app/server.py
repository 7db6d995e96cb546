"""The ASGI application: FastAPI with the REST API (app/api) and the console (app/web), over
one :class:`app.runtime.Runtime` started and stopped with the server's lifespan."""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import AsyncIterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from app.api import contract as api_contract
from app.api import reference as api_reference
from app.api.deviation import router as deviation_api_router
from app.api.fieldwork import router as fieldwork_api_router
from app.api.routes import router as api_router
from app.config import Config, load_config
from app.faces.security import ApiError
from app.runtime import Runtime, RuntimeError_
from app.web.fieldwork import router as fieldwork_web_router

ROOT = Path(__file__).resolve().parent.parent
log = logging.getLogger("satcompass.server")


def _field_of(loc: Sequence[Any]) -> str:
    parts = [str(p) for p in loc if p not in ("body", "query", "path")]
    return ".".join(parts) if parts else ".".join(str(p) for p in loc)


def _json_body_error(e: Any) -> Any:
    """A body that is not JSON at all names the body (pydantic's location is the byte
    offset, which is no field), and says where the JSON breaks."""
    if e.get("type") == "json_invalid":
        loc = e.get("loc", ())
        where = f" at character {loc[-1]}" if len(loc) > 1 else ""
        return {**e, "loc": ("body",), "msg": f"not valid JSON{where}"}
    return e


def _with_errors(body: dict[str, Any], status: int) -> dict[str, Any]:
    """Every 422 lists its problems in `errors` (docs/api.md), also the ones raised by hand."""
    if status == 422 and "errors" not in body:
        body["errors"] = [{"field": body.get("field") or "body", "message": body["detail"]}]
    return body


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

    @application.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
        headers = {"WWW-Authenticate": "Bearer"} if exc.status_code == 401 else None
        return JSONResponse(
            _with_errors(exc.body(), exc.status_code), status_code=exc.status_code, headers=headers
        )

    @application.exception_handler(RuntimeError_)
    async def _runtime_error(request: Request, exc: RuntimeError_) -> JSONResponse:
        body: dict[str, Any] = {"error": exc.code, "detail": exc.message}
        if exc.field:
            body["field"] = exc.field
        return JSONResponse(_with_errors(body, exc.status), status_code=exc.status)

    @application.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [_json_body_error(e) for e in exc.errors()]
        first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
        field = _field_of(first.get("loc", ()))
        msg = str(first.get("msg", "invalid"))
        return JSONResponse(
            {
                "error": "invalid",
                "detail": f"{field}: {msg}" if field else msg,
                "field": field,
                "errors": [
                    {"field": _field_of(e.get("loc", ())), "message": str(e.get("msg"))}
                    for e in errors
                ],
            },
            status_code=422,
        )

    @application.exception_handler(ClientDisconnect)
    async def _gone(request: Request, exc: ClientDisconnect) -> Response:
        # the client went away mid-body (or the guard cut a stalled body off): nobody to answer,
        # nothing to log as an error
        return Response(status_code=400)

    @application.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "error")
        return JSONResponse(
            {"error": code, "detail": str(exc.detail)},
            status_code=exc.status_code,
            headers=getattr(exc, "headers", None),
        )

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
