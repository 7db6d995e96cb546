"""The faces' error handler: the one place an error of app/errors.py's tree becomes an HTTP
status, and every error is answered as ``{"error", "detail", "field"?, "errors"?}``.

:data:`HTTP_STATUS` is the table (looked up along the exception's class hierarchy, so an
engine's ``ActionConflict`` answers as its ``Conflict``); :func:`status_of` reads it for the
HTML face, which renders its own pages; :func:`install` puts the JSON handlers on the app.
A ``StoreError`` is not in the table (its meaning is the caller's to say, app/errors.py); one
that no caller translated still gets the one error shape, never a 500: it answers as
:func:`app.errors.from_store` reads it (a refusal as 404, 409 or 422; a failing store 503).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from app.errors import (
    Conflict,
    Forbidden,
    Invalid,
    NotFound,
    SatcompassError,
    StoreError,
    Unauthorized,
    Unavailable,
    from_store,
)

HTTP_STATUS: Mapping[type[SatcompassError], int] = {
    Invalid: 422,
    Conflict: 409,
    NotFound: 404,
    Unavailable: 503,
    Unauthorized: 401,
    Forbidden: 403,
}


def status_of(exc: SatcompassError) -> int:
    """The HTTP status of an error of the tree (its nearest class in :data:`HTTP_STATUS`; a
    ``StoreError`` as :func:`app.errors.from_store` reads it); 400 for one the table does not
    name."""
    if isinstance(exc, StoreError):
        exc = from_store(exc)
    for cls in type(exc).__mro__:
        status = HTTP_STATUS.get(cls)
        if status is not None:
            return status
    return 400


def error_body(exc: SatcompassError) -> dict[str, Any]:
    body: dict[str, Any] = {"error": exc.error, "detail": exc.message}
    if exc.field:
        body["field"] = exc.field
    return body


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


async def _tree_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, SatcompassError)
    if isinstance(exc, StoreError):  # not translated on its way: read as from_store reads it
        exc = from_store(exc)
    status = status_of(exc)
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    return JSONResponse(_with_errors(error_body(exc), status), status_code=status, headers=headers)


async def _invalid_request(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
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
                {"field": _field_of(e.get("loc", ())), "message": str(e.get("msg"))} for e in errors
            ],
        },
        status_code=422,
    )


async def _gone(request: Request, exc: Exception) -> Response:
    # the client went away mid-body (or the guard cut a stalled body off): nobody to answer,
    # nothing to log as an error
    return Response(status_code=400)


async def _http(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "error")
    return JSONResponse(
        {"error": code, "detail": str(exc.detail)},
        status_code=exc.status_code,
        headers=getattr(exc, "headers", None),
    )


def install(application: FastAPI) -> None:
    """The error handlers of both faces: one per class of the table, and the framework's."""
    for cls in (*HTTP_STATUS, StoreError):
        application.add_exception_handler(cls, _tree_error)
    application.add_exception_handler(RequestValidationError, _invalid_request)
    application.add_exception_handler(ClientDisconnect, _gone)
    application.add_exception_handler(StarletteHTTPException, _http)
