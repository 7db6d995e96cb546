"""The API reference at `/docs`: a page rendered on the server from the application's own
OpenAPI document, with nothing from outside (no CDN, no script, no inline style), so it shows
under the console's strict Content-Security-Policy and on a vehicle with no network.

Every operation is listed with its method, path, summary, parameters, request body, responses
and the credentials it takes; the schemas they refer to follow, each with its fields. The
streams (`/stream`, `/ws`) are described in words as well, since OpenAPI cannot say it all.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import jinja2
from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse

TEMPLATES_DIR: Final = Path(__file__).resolve().parents[2] / "templates"
METHODS: Final = ("get", "post", "put", "patch", "delete")

_ENV: Final = jinja2.Environment(
    loader=jinja2.FileSystemLoader(str(TEMPLATES_DIR)),
    autoescape=jinja2.select_autoescape(("html",)),
    trim_blocks=True,
    lstrip_blocks=True,
)


def type_of(schema: dict[str, Any] | None) -> str:
    """A short, readable type for a JSON schema: `number`, `Heading`, `array of Action`,
    `string | null`, `"A" | "E" | "M" | "V"`."""
    if not schema:
        return "any"
    if "$ref" in schema:
        return str(schema["$ref"]).rsplit("/", 1)[-1]
    if "enum" in schema:
        return " | ".join(f'"{v}"' if isinstance(v, str) else str(v) for v in schema["enum"])
    if "const" in schema:
        return repr(schema["const"])
    for key in ("anyOf", "oneOf", "allOf"):
        if key in schema:
            return " | ".join(type_of(s) for s in schema[key])
    t = schema.get("type")
    if t == "array":
        return f"array of {type_of(schema.get('items'))}"
    if t == "object" and "additionalProperties" in schema and not schema.get("properties"):
        extra = schema["additionalProperties"]
        return f"map of {type_of(extra if isinstance(extra, dict) else None)}"
    if isinstance(t, list):
        return " | ".join(str(x) for x in t)
    fmt = schema.get("format")
    return f"{t} ({fmt})" if t and fmt else str(t or "object")


def limits_of(schema: dict[str, Any] | None) -> str:
    """The bounds a schema sets, in words (`≥ 1, ≤ 1000`, `length 1–500`)."""
    if not schema:
        return ""
    parts: list[str] = []
    for key, sign in (
        ("minimum", "≥"),
        ("exclusiveMinimum", ">"),
        ("maximum", "≤"),
        ("exclusiveMaximum", "<"),
    ):
        if key in schema:
            parts.append(f"{sign} {schema[key]}")
    if "minLength" in schema or "maxLength" in schema:
        parts.append(f"length {schema.get('minLength', 0)}–{schema.get('maxLength', '∞')}")
    if "minItems" in schema or "maxItems" in schema:
        parts.append(f"items {schema.get('minItems', 0)}–{schema.get('maxItems', '∞')}")
    if "default" in schema:
        parts.append(f"default {schema['default']!r}")
    for sub in schema.get("anyOf", ()):
        inner = limits_of({k: v for k, v in sub.items() if k != "default"})
        if inner:
            parts.append(inner)
    return ", ".join(parts)


def _operations(spec: dict[str, Any]) -> list[dict[str, Any]]:
    global_security = spec.get("security")
    ops: list[dict[str, Any]] = []
    for path, item in spec.get("paths", {}).items():
        for method in METHODS:
            op = item.get(method)
            if op is None:
                continue
            body: dict[str, Any] = (op.get("requestBody") or {}).get("content", {})
            body_schema = next(iter(body.values())).get("schema") if body else None
            responses = []
            for code, resp in op.get("responses", {}).items():
                content: dict[str, Any] = resp.get("content", {})
                media: str | None = next(iter(content), None)
                schema: dict[str, Any] = content[media] if media else {}
                responses.append(
                    {
                        "code": code,
                        "description": resp.get("description", ""),
                        "media": media,
                        "type": type_of(schema.get("schema")) if media else "",
                    }
                )
            security = op.get("security", global_security) or []
            ops.append(
                {
                    "method": method.upper(),
                    "path": path,
                    "anchor": f"{method}-{path}".replace("/", "-").strip("-"),
                    "summary": op.get("summary", ""),
                    "description": op.get("description", ""),
                    "parameters": [
                        {
                            "name": p["name"],
                            "in": p["in"],
                            "required": p.get("required", False),
                            "type": type_of(p.get("schema")),
                            "limits": limits_of(p.get("schema")),
                            "description": p.get("description", ""),
                        }
                        for p in op.get("parameters", [])
                    ],
                    "body": type_of(body_schema) if body_schema else None,
                    "body_required": (op.get("requestBody") or {}).get("required", False),
                    "responses": responses,
                    "security": sorted({name for s in security for name in s}),
                }
            )
    return ops


def _schemas(spec: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for name, schema in sorted(spec.get("components", {}).get("schemas", {}).items()):
        required = set(schema.get("required", ()))
        out.append(
            {
                "name": name,
                "description": schema.get("description", ""),
                "type": type_of(schema) if not schema.get("properties") else "object",
                "fields": [
                    {
                        "name": field,
                        "type": type_of(sub),
                        "limits": limits_of(sub),
                        "required": field in required,
                        "description": sub.get("description", ""),
                    }
                    for field, sub in schema.get("properties", {}).items()
                ],
            }
        )
    return out


def render(spec: dict[str, Any]) -> str:
    """The reference page's HTML for an OpenAPI document."""
    schemes = spec.get("components", {}).get("securitySchemes", {})
    return _ENV.get_template("api_reference.html").render(
        info=spec.get("info", {}),
        openapi=spec.get("openapi", ""),
        operations=_operations(spec),
        schemas=_schemas(spec),
        schemes=sorted(schemes.items()),
    )


def install(application: FastAPI, path: str = "/docs") -> None:
    """Serve the reference at ``path`` (rendered once, on first request)."""
    cache: dict[str, str] = {}

    @application.get(path, include_in_schema=False, response_class=HTMLResponse)
    async def api_reference(request: Request) -> HTMLResponse:
        html = cache.get("html")
        if html is None:
            html = cache["html"] = render(request.app.openapi())
        return HTMLResponse(html)
