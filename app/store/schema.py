"""Schema migrations: versioned SQL files `app/migrations/NNNN_name.sql`, applied in order.

Each file runs in one transaction with its `schema_version` row (see `Store._migrate`); the
statements are split here so that no implicit COMMIT cuts a migration in half.
"""

from __future__ import annotations

import re
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from app.store.errors import StoreError

MIGRATIONS_DIR: Final = Path(__file__).resolve().parent.parent / "migrations"
SCHEMA_VERSION_DDL: Final = (
    "CREATE TABLE IF NOT EXISTS schema_version ("
    " version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at REAL NOT NULL)"
)


@dataclass(frozen=True, slots=True)
class Migration:
    version: int
    name: str
    sql: str


_MIGRATION_FILE: Final = re.compile(r"^(\d{4})_([a-z0-9_]+)\.sql$")


def load_migrations(directory: Path = MIGRATIONS_DIR) -> list[Migration]:
    """The migration files of `directory` in order; versions must run 1, 2, 3, ... unbroken."""
    found: list[Migration] = []
    try:
        files = sorted(directory.iterdir())
    except OSError as e:
        raise StoreError(f"cannot read migrations in {directory}: {e}", "schema") from None
    for f in files:
        m = _MIGRATION_FILE.match(f.name)
        if m is None:
            continue
        found.append(Migration(int(m.group(1)), m.group(2), f.read_text(encoding="utf-8")))
    found.sort(key=lambda mig: mig.version)
    for expected, mig in enumerate(found, start=1):
        if mig.version != expected:
            raise StoreError(
                f"migrations in {directory}: expected version {expected}, found {mig.version}",
                "schema",
            )
    return found


def statements(sql: str) -> Iterator[str]:
    """Split a script into complete statements (trigger bodies included) without committing."""
    buf: list[str] = []
    for line in sql.splitlines(keepends=True):
        buf.append(line)
        text = "".join(buf)
        if sqlite3.complete_statement(text):
            if text.strip():
                yield text
            buf = []
    rest = "".join(buf)
    if any(ln.strip() and not ln.strip().startswith("--") for ln in rest.splitlines()):
        raise StoreError(
            f"migration has an unterminated statement: {rest.strip()[:60]!r}", "schema"
        )


def current_version(c: sqlite3.Connection) -> int:
    """The highest applied migration; 0 for an empty database."""
    exists = c.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'schema_version'"
    ).fetchone()
    if exists is None:
        return 0
    row = c.execute("SELECT MAX(version) FROM schema_version").fetchone()
    return int(row[0] or 0)
