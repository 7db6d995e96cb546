"""The ASGI application: FastAPI with the console (web/) and the REST API (api/).

Placeholder until the runtime lands: serves the console's landing page saying what runs.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.templating import Jinja2Templates

ROOT = Path(__file__).resolve().parent.parent
TEMPLATES = Jinja2Templates(directory=str(ROOT / "templates"))


def create_app(
    simulate: str | None = None, config_path: str | None = None, db_path: str | None = None
) -> FastAPI:
    application = FastAPI(title="satcompass", version="0.1.0")

    @application.get("/", response_class=HTMLResponse)
    def index(request: Request) -> HTMLResponse:
        return TEMPLATES.TemplateResponse(
            request, "index.html", {"simulate": simulate, "config_path": config_path}
        )

    @application.get("/api/v1/healthz")
    def healthz() -> JSONResponse:
        return JSONResponse({"status": "ok"})

    return application
