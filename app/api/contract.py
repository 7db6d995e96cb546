"""The OpenAPI document as the real contract: our answers' models (app/api/models.py), our
error model on every status a route can answer, and the credentials each route takes.

The routes are not touched: the rules below are applied to the document FastAPI builds.
- 200 of the routes in ``ANSWERS``: that model.
- a route behind ``Need(level)``: the bearer and session schemes, 401 and 403, and its level
  in words;
- a route with parameters or a body: 422 in our shape (FastAPI's default shape is replaced);
- a path with an id, and the simulator's controls: 404;
- a route that changes something: 409 and 503; a list read from the store: 503.
"""

from __future__ import annotations

from typing import Any, Final, Literal

from fastapi import FastAPI, routing
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic import BaseModel, TypeAdapter
from pydantic.json_schema import models_json_schema

from app.api import models as m
from app.faces.security import SESSION_COOKIE, Need

REF: Final = "#/components/schemas/{model}"
P: Final = "/api/v1"

ANSWERS: Final[dict[tuple[str, str], Any]] = {
    ("get", f"{P}/heading"): m.Heading,
    ("get", f"{P}/status"): m.Status,
    ("get", f"{P}/corrections"): m.CorrectionList,
    ("get", f"{P}/corrections/{{correction_id}}"): m.Correction,
    ("get", f"{P}/actions"): m.ActionList,
    ("get", f"{P}/satellites"): list[m.SatelliteEntry],
    ("post", f"{P}/corrections/{{correction_id}}/accept"): m.ActionAnswer,
    ("post", f"{P}/corrections/{{correction_id}}/reject"): m.ActionAnswer,
    ("post", f"{P}/corrections/override"): m.ActionAnswer,
    ("post", f"{P}/corrections/clear"): m.ActionAnswer,
    ("post", f"{P}/alarms/{{alarm}}/ack"): m.ActionAnswer,
    ("get", f"{P}/settings"): m.Settings,
    ("put", f"{P}/settings"): m.Settings,
    ("post", f"{P}/bearing"): m.Bearing,
    ("get", f"{P}/healthz"): m.Health,
    ("get", f"{P}/readyz"): m.Ready,
    ("post", f"{P}/bearing/batch"): m.BearingBatch,
    ("get", f"{P}/surveys"): m.SurveyList,
    ("post", f"{P}/surveys"): m.Survey,
    ("get", f"{P}/surveys/{{survey_id}}"): m.Survey,
    ("post", f"{P}/surveys/{{survey_id}}/record"): m.Survey,
    ("post", f"{P}/surveys/{{survey_id}}/finish"): m.Survey,
    ("get", f"{P}/verifications"): m.VerificationList,
    ("post", f"{P}/verifications"): m.Verification,
    ("get", f"{P}/verifications/{{verification_id}}"): m.Verification,
    ("post", f"{P}/verifications/{{verification_id}}/entries"): m.Verification,
    ("post", f"{P}/verifications/{{verification_id}}/entries/{{entry_id}}/exclude"): m.Verification,
    ("post", f"{P}/verifications/{{verification_id}}/finish"): m.Verification,
    ("get", f"{P}/deviation"): m.Deviation,
    ("post", f"{P}/deviation/reset"): m.DeviationReset,
}
READ_POSTS: Final = frozenset({f"{P}/bearing", f"{P}/bearing/batch"})  # change nothing
STORE_READS: Final = frozenset({f"{P}/corrections", f"{P}/actions", f"{P}/readyz"})

SECURITY_SCHEMES: Final = {
    "bearer": {
        "type": "http",
        "scheme": "bearer",
        "description": "An API token (`sct_…`) from `satcompass token create --scope "
        "read|operate|admin`, sent as `Authorization: Bearer <token>`.",
    },
    "session": {
        "type": "apiKey",
        "in": "cookie",
        "name": SESSION_COOKIE,
        "description": "The console's session cookie (POST /login). A request that changes "
        "anything must also send the session's CSRF token in `X-CSRF-Token`.",
    },
}

STREAM_TEXT: Final = (
    "Server-Sent Events (`text/event-stream`). Events `heading` (≤ 10 Hz), `status` (on "
    "change, ≤ 2 Hz), `proposal`, `correction`, `alarm`, `action`; `data` is one JSON object "
    "(`heading` as GET /heading, `status` as GET /status). Discrete events carry `id:`; send "
    "`Last-Event-ID` on reconnect to be sent the ones missed. See docs/api.md. The same events "
    'come over the WebSocket `/api/v1/ws` as text frames `{"event", "data"}`; a socket '
    "without valid credentials is closed with code 1008."
)


def _api_routes(app: FastAPI) -> list[Any]:
    """Every API route as the OpenAPI document sees it (its full path in ``path_format``)."""
    iterate = getattr(routing, "iter_route_contexts", None)
    if iterate is None:  # a FastAPI without included-router contexts: the routes are flat
        return [r for r in app.routes if isinstance(r, APIRoute)]
    return [c for c in iterate(app.routes) if isinstance(c.original_route, APIRoute)]


def _levels(route: Any) -> list[str]:
    found: list[str] = []
    stack = list(route.dependant.dependencies)
    while stack:
        dep = stack.pop()
        if isinstance(dep.call, Need):
            found.append(dep.call.level)
        stack.extend(dep.dependencies)
    return found


def _error(code: int) -> dict[str, Any]:
    return {
        "description": m.ERROR_DESCRIPTIONS[code],
        "content": {"application/json": {"schema": {"$ref": REF.format(model="Error")}}},
    }


def _schema_of(answer: Any, defs: dict[str, Any]) -> dict[str, Any]:
    if isinstance(answer, type) and issubclass(answer, BaseModel):
        return {"$ref": REF.format(model=answer.__name__)}
    schema = TypeAdapter(answer).json_schema(mode="serialization", ref_template=REF)
    defs.update(schema.pop("$defs", {}))
    return schema


def build(app: FastAPI) -> dict[str, Any]:
    spec = get_openapi(
        title=app.title,
        version=app.version,
        summary=app.summary,
        description=app.description,
        routes=app.routes,
    )
    models: list[tuple[type[BaseModel], Literal["validation", "serialization"]]] = [
        (cls, "serialization") for cls in m.response_models()
    ]
    _, top = models_json_schema(models, ref_template=REF)
    defs: dict[str, Any] = dict(top.get("$defs", {}))
    components = spec.setdefault("components", {})
    schemas = components.setdefault("schemas", {})
    components["securitySchemes"] = SECURITY_SCHEMES
    paths = spec.get("paths", {})
    for route in _api_routes(app):
        if not route.include_in_schema:
            continue
        item = paths.get(route.path_format)
        if item is None:
            continue
        for method in (x.lower() for x in route.methods or ()):
            op = item.get(method)
            if op is None:
                continue
            responses = op.setdefault("responses", {})
            answer = ANSWERS.get((method, route.path_format))
            if answer is not None:
                code = str(getattr(route, "status_code", None) or 200)  # 201, 202 too
                ok = responses.setdefault(code, {"description": "OK"})
                ok["content"] = {"application/json": {"schema": _schema_of(answer, defs)}}
            if route.path_format == f"{P}/stream":
                responses["200"] = {
                    "description": STREAM_TEXT,
                    "content": {"text/event-stream": {"schema": {"type": "string"}}},
                }
                op["description"] = STREAM_TEXT
            if route.path_format == f"{P}/readyz":
                responses["503"] = {
                    "description": "Not ready: the engine is not running or the store failed",
                    "content": {
                        "application/json": {"schema": {"$ref": REF.format(model="Ready")}}
                    },
                }
            levels = _levels(route)
            if levels:
                op["security"] = [{"bearer": []}, {"session": []}]
                need = ", ".join(sorted(set(levels)))
                note = f"Needs `{need}` (token scope or user role, docs/api.md)."
                op["description"] = f"{op.get('description', '')}\n\n{note}".strip()
                responses["401"] = _error(401)
                responses["403"] = _error(403)
            if "422" in responses or op.get("parameters") or op.get("requestBody"):
                responses["422"] = _error(422)
            if "{" in route.path_format or route.path_format.startswith(f"{P}/sim"):
                responses["404"] = _error(404)
            if method != "get" and route.path_format not in READ_POSTS:
                responses["409"] = _error(409)
                responses["503"] = _error(503)
            elif route.path_format in STORE_READS and "503" not in responses:
                responses["503"] = _error(503)
    schemas.update(defs)
    # FastAPI's own validation-error shape is never answered (app/server.py makes ours)
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    return spec


def install(app: FastAPI) -> None:
    """Make ``app.openapi()`` (and /openapi.json) answer :func:`build`'s document."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = build(app)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
