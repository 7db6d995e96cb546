"""The console's site-wide routes: its static files (with a content hash in every URL,
see :func:`app.web.pages.static_url`), the favicon, and the palette / units preferences
(cookies; the no-script path of the toggles). Nobody needs to be signed in for these.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, RedirectResponse, Response

from app.web.pages import PALETTES, PREF_MAX_AGE_S, STATIC_DIR, UNITS, safe_next, static_url

router = APIRouter(include_in_schema=False)


@router.get("/static/{name:path}")
def static_file(name: str) -> Response:
    base = STATIC_DIR.resolve()
    try:
        path = (base / name).resolve()
    except (OSError, ValueError):
        return Response(status_code=404)
    if base not in path.parents or not path.is_file() or path.name.startswith("."):
        return Response(status_code=404)
    if path.suffix in (".md", ".gz") or "LICENSE" in path.name:
        media = "text/plain; charset=utf-8"
    else:
        media = None
    return FileResponse(path, media_type=media, headers={"Cache-Control": "public, max-age=86400"})


@router.get("/favicon.ico")
def favicon() -> Response:
    return RedirectResponse(static_url("favicon.svg"), status_code=301)


@router.get("/console/prefs")
def set_prefs(
    request: Request, palette: str | None = None, units: str | None = None, next: str | None = None
) -> Response:
    """Set the palette / units cookies and go back (the no-script path of the toggles)."""
    resp = RedirectResponse(safe_next(next), status_code=303)
    if palette in PALETTES:
        resp.set_cookie("palette", palette, max_age=PREF_MAX_AGE_S, samesite="strict", path="/")
    if units in UNITS:
        resp.set_cookie("units", units, max_age=PREF_MAX_AGE_S, samesite="strict", path="/")
    return resp
