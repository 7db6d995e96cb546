"""The settings page (``/settings``): satellite, method, approval mode and the engine's
thresholds. Everyone signed in may look; only an admin saves (with the CSRF token). A
value out of range is shown next to its field (422) and nothing is saved.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.config import setting_range_problem
from app.faces.security import CSRF_FIELD, remote_of
from app.web import views
from app.web.pages import (
    AsAdmin,
    Me,
    Viewer,
    form_field,
    render_page,
    runtime_call,
    runtime_of,
    to_login,
)

router = APIRouter(include_in_schema=False)


def _settings_page(
    request: Request,
    me: Me,
    *,
    errors: dict[str, str] | None = None,
    message: str | None = None,
    status_code: int = 200,
    form: Mapping[str, str] | None = None,
) -> Response:
    rt = runtime_of(request)
    return render_page(
        request,
        "settings.html",
        me,
        "settings",
        status_code=status_code,
        settings=rt.settings(),
        satellites=rt.satellites(),
        errors=errors or {},
        message=message,
        form=form or {},
    )


@router.get("/settings")
async def settings_page(request: Request, me: Viewer) -> Response:
    if me is None:
        return to_login(request)
    return _settings_page(request, me)


@router.post("/settings")
async def settings_post(request: Request, acting: AsAdmin) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    rt = runtime_of(request)
    current = rt.settings()
    changes: dict[str, Any] = {}
    errors: dict[str, str] = {}
    sat = form_field(form, "satellite")
    if sat == "custom":
        lon = form_field(form, "custom_lon")
        if not lon:
            errors["satellite"] = "Enter the custom satellite's longitude (degrees east)."
        else:
            changes["satellite"] = lon
    elif sat:
        changes["satellite"] = sat
    for key in ("method", "approval"):
        v = form_field(form, key)
        if v:
            changes[key] = v
    thresholds: dict[str, Any] = {}
    current_thresholds = current.get("thresholds") if isinstance(current, dict) else None
    for key, old in (current_thresholds or {}).items():
        name = f"threshold.{key}"
        if isinstance(old, bool):
            if name in form or f"{name}.present" in form:
                flag = form.get(name) == "on"
                if flag != old:
                    thresholds[key] = flag
            continue
        if not isinstance(old, int | float):
            continue  # text-valued engine settings are shown, not edited here
        text = form_field(form, name)
        if not text:
            continue
        try:
            num = views.decimal(text)
        except ValueError:
            errors[name] = f"“{text}” is not a number (digits, one decimal point or comma)."
            continue
        if not math.isfinite(num):
            errors[name] = "Must be a finite number."
            continue
        value: float = int(num) if isinstance(old, int) and num.is_integer() else num
        if why := setting_range_problem(key, value):
            errors[name] = why[:1].upper() + why[1:] + "."
            continue
        if value != old:
            thresholds[key] = value
    if thresholds:
        changes["thresholds"] = thresholds
    plain_form = {k: v for k, v in form.items() if isinstance(v, str) and k != CSRF_FIELD}
    if errors:
        return _settings_page(request, me, errors=errors, status_code=422, form=plain_form)
    current_sat = current.get("satellite") if isinstance(current, dict) else None
    if isinstance(current_sat, dict) and changes.get("satellite") == current_sat.get("name"):
        del changes["satellite"]
    for key in ("method", "approval"):
        if isinstance(current, dict) and changes.get(key) == current.get(key):
            del changes[key]
    if not changes:
        return _settings_page(request, me, message="Nothing changed.")
    _, err, code = await runtime_call(rt.put_settings(changes, me.name, remote_of(request)))
    if err:
        return _settings_page(request, me, errors={"form": err}, status_code=code, form=plain_form)
    return _settings_page(request, me, message=f"Settings saved by {me.name}.")
