"""`StoreError` and the translation of SQLite failures into one-line messages for people."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from app.errors import StoreError  # the class lives in the one error tree

__all__ = ["StoreError", "kind_of", "translate"]


_SQLITE_BUSY, _SQLITE_LOCKED, _SQLITE_NOMEM, _SQLITE_READONLY = 5, 6, 7, 8
_SQLITE_IOERR, _SQLITE_CORRUPT, _SQLITE_FULL, _SQLITE_CANTOPEN = 10, 11, 13, 14
_SQLITE_CONSTRAINT, _SQLITE_NOTADB = 19, 26


def kind_of(e: sqlite3.Error) -> str:
    code = getattr(e, "sqlite_errorcode", None)
    primary = code & 0xFF if isinstance(code, int) else None
    text = str(e).lower()
    if primary in (_SQLITE_BUSY, _SQLITE_LOCKED) or "locked" in text or "busy" in text:
        return "locked"
    if primary == _SQLITE_FULL or "disk is full" in text:
        return "full"
    if primary == _SQLITE_READONLY or "readonly" in text:
        return "readonly"
    if (
        primary in (_SQLITE_CORRUPT, _SQLITE_NOTADB)
        or "malformed" in text
        or "not a database" in text
    ):
        return "corrupt"
    if primary == _SQLITE_CANTOPEN or "unable to open" in text:
        return "cantopen"
    if primary == _SQLITE_IOERR or "i/o error" in text:
        return "io"
    if primary == _SQLITE_NOMEM:
        return "io"
    if primary == _SQLITE_CONSTRAINT or isinstance(e, sqlite3.IntegrityError):
        return "conflict"
    return "error"


def translate(
    op: str, e: sqlite3.Error, path: Path, busy_timeout_s: float, size_limited: bool
) -> StoreError:
    """The `StoreError` for a SQLite failure during `op` on the database at `path`."""
    kind = kind_of(e)
    where = str(path)
    detail = str(e).splitlines()[0] if str(e) else type(e).__name__
    if kind == "locked":
        msg = (
            f"{op}: database {where} is locked by another connection or process "
            f"(waited {busy_timeout_s:g} s)"
        )
    elif kind == "full":
        msg = f"{op}: database or disk is full ({where}); free space on the disk" + (
            " or raise the size limit" if size_limited else ""
        )
    elif kind == "readonly":
        msg = (
            f"{op}: database {where} is read-only (file or directory permissions, "
            "immutable file, or a read-only filesystem)"
        )
    elif kind == "corrupt":
        msg = f"{op}: database {where} is corrupt or not a SQLite database ({detail})"
    elif kind == "cantopen":
        msg = f"{op}: cannot open database {where} (missing directory or no permission)"
    elif kind == "io":
        msg = f"{op}: disk I/O error on database {where} ({detail})"
    elif kind == "conflict":
        msg = f"{op}: {detail}"
    else:
        msg = f"{op}: database {where}: {detail}"
    return StoreError(msg, kind)
