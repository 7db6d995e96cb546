"""The store package's layout: `Store` is joined from one mixin per aggregate over `Db`, and
the joining must not let one aggregate's method silently replace another's."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import app.auth
from app.store import Store
from app.store.db import Db


def _aggregates() -> list[type]:
    return [cls for cls in Store.__mro__[1:] if cls not in (Db, object)]


def test_the_store_is_joined_from_one_class_per_aggregate_over_the_database() -> None:
    names = {cls.__module__.rsplit(".", 1)[-1] for cls in _aggregates()}
    assert names == {"corrections", "accounts", "settings", "deviation", "fieldwork"}
    assert all(issubclass(cls, Db) for cls in _aggregates())


def test_no_two_aggregates_define_the_same_method_or_attribute() -> None:
    owner: dict[str, str] = {}
    clashes = []
    for cls in _aggregates():
        for name in vars(cls):
            if name.startswith("__"):
                continue
            if name in owner or hasattr(Db, name):
                clashes.append(f"{cls.__name__}.{name} (also {owner.get(name, 'Db')})")
            owner[name] = cls.__name__
    assert clashes == []


def test_auth_imports_no_store_so_the_two_form_no_import_cycle() -> None:
    source = Path(app.auth.__file__)
    names = []
    for node in ast.walk(ast.parse(source.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            names += [f"{node.module}.{alias.name}" for alias in node.names]
    assert [n for n in names if n.startswith("app.store")] == []
    # and at run time: importing auth alone loads no part of the store
    probe = (
        "import sys, app.auth; print(sorted(m for m in sys.modules if m.startswith('app.store')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe],
        cwd=source.parents[1],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    assert out.stdout.strip() == "[]"
