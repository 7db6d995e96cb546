"""The one error tree (app/errors.py) and its one HTTP table (app/faces/errors.py)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from app import errors
from app.engine import ActionConflict, ActionError, ActionInvalid
from app.faces.errors import HTTP_STATUS, status_of
from app.store import StoreError

ROOT = Path(__file__).resolve().parent.parent


def test_every_error_of_the_faces_answers_with_the_status_of_its_class() -> None:
    assert status_of(errors.Invalid("x", field="value_deg")) == 422
    assert status_of(errors.Conflict("x")) == 409
    assert status_of(errors.NotFound("x")) == 404
    assert status_of(errors.Unavailable("x")) == 503
    assert status_of(errors.Unauthorized("x")) == 401
    assert status_of(errors.Forbidden("x")) == 403
    assert status_of(errors.CsrfRefused("x")) == 403 and errors.CsrfRefused.error == "csrf"


def test_the_engines_refusals_sit_in_the_tree_and_agree_with_the_table() -> None:
    conflict = ActionConflict("proposal_applied", "already applied")
    invalid = ActionInvalid("reason_required", "this action needs a reason")
    assert isinstance(conflict, errors.Conflict) and isinstance(conflict, ActionError)
    assert isinstance(invalid, errors.Invalid) and isinstance(invalid, errors.SatcompassError)
    # the engine keeps its own stable code and the message for people
    assert conflict.code == "proposal_applied" and conflict.message == "already applied"
    # and the faces' one table answers them as 409 and 422
    assert status_of(conflict) == 409 and status_of(invalid) == 422


@pytest.mark.parametrize(
    ("kind", "cls"),
    [
        ("not_found", errors.NotFound),
        ("conflict", errors.Conflict),
        ("invalid", errors.Invalid),
        ("locked", errors.Unavailable),
        ("full", errors.Unavailable),
        ("error", errors.Unavailable),
    ],
)
def test_a_store_error_means_a_refusal_by_its_kind_or_else_a_store_that_is_down(
    kind: str, cls: type[errors.SatcompassError]
) -> None:
    e = StoreError("database x: boom", kind)
    assert isinstance(e, errors.SatcompassError)
    got = errors.from_store(e)
    assert type(got) is cls
    assert got.message == ("store: database x: boom" if cls is errors.Unavailable else str(e))
    assert errors.StoreError not in HTTP_STATUS  # its meaning is the caller's to say


def test_the_error_tree_imports_nothing_but_the_standard_library() -> None:
    tree = ast.parse((ROOT / "app" / "errors.py").read_text())
    imported = {
        (n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
    } | {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert imported <= {"__future__", "typing"}, imported


@pytest.mark.parametrize(
    ("kind", "status", "error"),
    [("locked", 503, "unavailable"), ("not_found", 404, "not_found"), ("invalid", 422, "invalid")],
)
def test_a_store_error_no_caller_translated_gets_the_one_error_shape_not_a_500(
    kind: str, status: int, error: str
) -> None:
    import asyncio

    import httpx
    from fastapi import FastAPI

    from app.faces.errors import install

    app = FastAPI()
    install(app)

    @app.get("/boom")
    async def boom() -> None:
        raise StoreError("database is locked", kind)

    async def main() -> httpx.Response:
        transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
        async with httpx.AsyncClient(transport=transport, base_url="http://satcompass") as c:
            return await c.get("/boom")

    r = asyncio.run(main())
    assert r.status_code == status
    assert r.json()["error"] == error and "database is locked" in r.json()["detail"]
    assert status_of(StoreError("x", kind)) == status
