"""Settings: named JSON values an operator changes at run time (`put_setting`), and the
named secrets the server keeps for itself (`get_or_create_secret`).

Theory of operation
-------------------
- One table, `settings`, keyed by name; the value is JSON. Every change is audited with the
  old and the new value, in the same transaction.
- Keys starting with `secret.` are reserved for secrets: the setting methods refuse them, the
  listing leaves them out, and the audit records only that a secret was created, never its
  value. A secret is created once: two processes racing to create it both get the first one
  written (INSERT OR IGNORE, then read back).
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from typing import Any, Final, cast

from app.store.db import Db, dumps_json, need
from app.store.errors import StoreError
from app.store.rows import Setting, loads_json

SECRET_PREFIX: Final = "secret."


def _to_setting(r: sqlite3.Row) -> Setting:
    return Setting(r["key"], loads_json(r["value_json"]), r["updated_by"], r["updated_at"])


class Settings(Db):
    """The settings and secrets methods of `Store`."""

    @staticmethod
    def _public_key(key: str) -> str:
        need("key", key)
        if key.startswith(SECRET_PREFIX):
            raise StoreError(
                f"setting {key!r}: keys starting with {SECRET_PREFIX!r} are reserved", "invalid"
            )
        return key

    def get_setting(self, key: str, default: Any = None) -> Any:
        """The JSON value of `key`, or `default` when unset."""
        entry = self.get_setting_entry(key)
        return default if entry is None else entry.value

    def get_setting_entry(self, key: str) -> Setting | None:
        self._public_key(key)
        with self._read("get setting") as c:
            r = c.execute("SELECT * FROM settings WHERE key = ?", (key,)).fetchone()
        return None if r is None else _to_setting(r)

    def put_setting(self, key: str, value: Any, *, by: str) -> Setting:
        """Set `key` to a JSON value (audited with old and new value)."""
        self._public_key(key)
        need("by", by)
        text = dumps_json(value, f"setting {key!r}")
        now = self._clock()
        with self._tx("put setting") as c:
            old = c.execute("SELECT value_json FROM settings WHERE key = ?", (key,)).fetchone()
            c.execute(
                "INSERT INTO settings (key, value_json, updated_by, updated_at) VALUES (?, ?, ?, ?)"
                " ON CONFLICT (key) DO UPDATE SET value_json = excluded.value_json,"
                " updated_by = excluded.updated_by, updated_at = excluded.updated_at",
                (key, text, by, now),
            )
            self._audit(
                c,
                by,
                "setting.put",
                key,
                {"old": None if old is None else loads_json(old[0]), "new": value},
            )
        return Setting(key, loads_json(text), by, now)

    def delete_setting(self, key: str, *, by: str) -> bool:
        """Remove `key`; False when it was not set."""
        self._public_key(key)
        need("by", by)
        with self._tx("delete setting") as c:
            old = c.execute("SELECT value_json FROM settings WHERE key = ?", (key,)).fetchone()
            if old is None:
                return False
            c.execute("DELETE FROM settings WHERE key = ?", (key,))
            self._audit(c, by, "setting.delete", key, {"old": loads_json(old[0])})
        return True

    def list_settings(self) -> list[Setting]:
        """Every setting by key, without the reserved `secret.*` keys."""
        with self._read("list settings") as c:
            rows = c.execute(
                "SELECT * FROM settings WHERE substr(key, 1, ?) != ? ORDER BY key",
                (len(SECRET_PREFIX), SECRET_PREFIX),
            ).fetchall()
        return [_to_setting(r) for r in rows]

    def get_or_create_secret(self, name: str, factory: Callable[[], str]) -> str:
        """A named secret kept as setting `secret.<name>`; created once with `factory()`. Never
        listed, never written to the audit (only that it was created)."""
        need("name", name)
        key = SECRET_PREFIX + name
        with self._read("get secret") as c:
            r = c.execute("SELECT value_json FROM settings WHERE key = ?", (key,)).fetchone()
        if r is not None and isinstance(loads_json(r[0]), str):
            return cast(str, loads_json(r[0]))
        candidate = factory()
        with self._tx("create secret") as c:
            cur = c.execute(
                "INSERT OR IGNORE INTO settings (key, value_json, updated_by, updated_at)"
                " VALUES (?, ?, 'store', ?)",
                (key, dumps_json(candidate, "secret"), self._clock()),
            )
            if cur.rowcount == 1:
                self._audit(c, "store", "secret.create", key)
            stored = c.execute("SELECT value_json FROM settings WHERE key = ?", (key,)).fetchone()
        value = loads_json(stored[0])
        if not isinstance(value, str):
            raise StoreError(f"setting {key!r} is not a string", "corrupt")
        return value
