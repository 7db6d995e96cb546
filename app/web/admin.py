"""Users and API tokens (``/users``, ``/tokens``): admin only. Adding a user or setting a
password without one generates a password, shown once; a new token's secret is shown
once. Lifting a sign-in block also lifts it in every other process serving the database.
"""

from __future__ import annotations

import functools

from fastapi import APIRouter, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from app import auth
from app.errors import StoreError
from app.faces.security import RowId, login_throttle
from app.web.pages import (
    AsAdmin,
    Me,
    Viewer,
    form_field,
    refusal,
    render_page,
    runtime_of,
    to_login,
)

router = APIRouter(include_in_schema=False)


def _store_error_text(e: Exception) -> str:
    return str(e) or type(e).__name__


def _users_page(
    request: Request,
    me: Me,
    *,
    error: str | None = None,
    message: str | None = None,
    status_code: int = 200,
    generated: tuple[str, str] | None = None,
) -> Response:
    accounts = runtime_of(request).accounts
    return render_page(
        request,
        "users.html",
        me,
        "users",
        status_code=status_code,
        users=accounts.list_users(),
        roles=auth.ROLES,
        blocks=login_throttle(request.app).blocks(),
        error=error,
        message=message,
        generated=generated,
    )


@router.get("/users")
def users_page(request: Request, me: Viewer) -> Response:
    if me is None:
        return to_login(request)
    if not me.is_admin:
        return refusal(request, 403, "Only an admin manages users.")
    return _users_page(request, me)


@router.post("/users")
async def users_add(request: Request, acting: AsAdmin) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    accounts = runtime_of(request).accounts
    name, role, password = form_field(form, "name"), form_field(form, "role"), form.get("password")
    generated = None
    if not isinstance(password, str) or not password:
        password = auth.generate_password()
        generated = (name, password)
    try:
        await run_in_threadpool(accounts.add_user, name, role, password, by=me.name)
    except StoreError as e:
        msg = _store_error_text(e)
        return await run_in_threadpool(lambda: _users_page(request, me, error=msg, status_code=422))
    return await run_in_threadpool(
        lambda: _users_page(
            request, me, message=f"User {name} ({role}) added.", generated=generated
        )
    )


@router.post("/users/{name}/{what}")
async def users_change(request: Request, acting: AsAdmin, name: str, what: str) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    accounts = runtime_of(request).accounts
    generated = None
    try:
        if what == "role":
            role = form_field(form, "role")
            await run_in_threadpool(accounts.set_role, name, role, by=me.name)
            message = f"{name} is now {role}."
        elif what == "disable":
            await run_in_threadpool(accounts.disable_user, name, by=me.name)
            message = f"{name} disabled."
        elif what == "enable":
            await run_in_threadpool(accounts.enable_user, name, by=me.name)
            message = f"{name} enabled."
        elif what == "password":
            password = form.get("password")
            if not isinstance(password, str) or not password:
                password = auth.generate_password()
                generated = (name, password)
            await run_in_threadpool(accounts.set_password, name, password, by=me.name)
            message = f"Password of {name} changed."
        elif what == "unlock":
            remote = form_field(form, "remote") or None
            lifted = login_throttle(request.app).unlock(name, remote)
            if remote is None:  # and in any other process serving this database
                await run_in_threadpool(functools.partial(accounts.record_unlock, name, by=me.name))
            message = f"Sign-in block of {name} lifted ({lifted} address(es))."
        else:
            return refusal(request, 404, f"No user action {what!r}.")
    except StoreError as e:
        msg = _store_error_text(e)
        return await run_in_threadpool(lambda: _users_page(request, me, error=msg, status_code=422))
    return await run_in_threadpool(
        lambda: _users_page(request, me, message=message, generated=generated)
    )


def _tokens_page(
    request: Request,
    me: Me,
    *,
    error: str | None = None,
    message: str | None = None,
    status_code: int = 200,
    plaintext: str | None = None,
) -> Response:
    accounts = runtime_of(request).accounts
    return render_page(
        request,
        "tokens.html",
        me,
        "tokens",
        status_code=status_code,
        tokens=accounts.list_tokens(),
        scopes=auth.SCOPES,
        error=error,
        message=message,
        plaintext=plaintext,
    )


@router.get("/tokens")
def tokens_page(request: Request, me: Viewer) -> Response:
    if me is None:
        return to_login(request)
    if not me.is_admin:
        return refusal(request, 403, "Only an admin manages API tokens.")
    return _tokens_page(request, me)


@router.post("/tokens")
async def tokens_add(request: Request, acting: AsAdmin) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    accounts = runtime_of(request).accounts
    name, scope = form_field(form, "name"), form_field(form, "scope")
    try:
        token, plaintext = await run_in_threadpool(
            lambda: accounts.create_token(scope=scope, name=name, by=me.name)
        )
    except StoreError as e:
        msg = _store_error_text(e)
        return await run_in_threadpool(
            lambda: _tokens_page(request, me, error=msg, status_code=422)
        )
    return await run_in_threadpool(
        lambda: _tokens_page(
            request, me, message=f"Token {token.name} ({token.scope}) created.", plaintext=plaintext
        )
    )


@router.post("/tokens/{token_id}/revoke")
async def tokens_revoke(request: Request, acting: AsAdmin, token_id: RowId) -> Response:
    if isinstance(acting, Response):
        return acting
    me, _ = acting
    accounts = runtime_of(request).accounts
    try:
        token = await run_in_threadpool(lambda: accounts.revoke_token(token_id, by=me.name))
    except StoreError as e:
        msg = _store_error_text(e)
        return await run_in_threadpool(
            lambda: _tokens_page(request, me, error=msg, status_code=422)
        )
    return await run_in_threadpool(
        lambda: _tokens_page(request, me, message=f"Token {token.name} revoked.")
    )
