"""The database under every aggregate: one SQLite file, its connections, transactions and
migrations, and the shared pieces the aggregate modules build their methods from.

Theory of operation
-------------------
- One file, WAL journal, `synchronous=FULL`: every write is one transaction, and when a write
  method returns, the WAL has been fsynced — the row survives SIGKILL and power loss (given a
  disk that honours flushes). `busy_timeout` bounds every wait for a lock; a write that cannot
  get the lock in time fails with `StoreError(kind="locked")`.
- `Db._tx(op)` is the one way to write: BEGIN IMMEDIATE on the writer connection, COMMIT (and
  the fsync) on the way out, ROLLBACK on any exception. Inside `transaction()` on the same
  thread it joins the open transaction instead, so an operator's action and the state change
  it makes commit together or not at all. `Db._audit(c, ...)` writes the audit row inside the
  caller's transaction: every mutating method writes its row(s) and one audit row in one
  transaction.
- `Db._read(op)` is the one way to read: one `query_only` connection per calling thread (WAL
  readers do not block the writer, nor it them).
- Writes are serialised by one re-entrant lock around the writer connection, so they may come
  from several threads; the intended use from asyncio is one single-thread executor for writes.
  Each call may block up to `busy_timeout_s` (plus an fsync): never on the event loop thread.
- Schema: versioned SQL files in `app/migrations/NNNN_name.sql` (see `schema.py`), applied in
  order at open, each in its own transaction together with its `schema_version` row. A
  database newer than this program is refused (never downgraded).
- Failure: a `sqlite3.Error` never leaves this module's context managers; it becomes a
  `StoreError` with a `kind` and a one-line message naming the file (see `errors.py`).
  `last_error` holds the last storage failure (cleared by the next successful write) for the
  health display.
- Lists: `Page` checks `limit`/`offset` first, a `Where` collects the filters (and checks their
  values), and `Db._list`/`Db._count` run the one query shape every paged list shares (newest
  first by id, keyset paging with `before_id` or offset paging).
- Times are UNIX seconds from the injected `clock` unless a caller passes one.
"""

from __future__ import annotations

import json
import math
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any, Final, Self, TypeVar

from app.store.errors import StoreError, translate
from app.store.schema import (
    MIGRATIONS_DIR,
    SCHEMA_VERSION_DDL,
    current_version,
    load_migrations,
    statements,
)

DEFAULT_DB_PATH: Final = "var/satcompass.db"
MAX_PAGE_SIZE: Final = 1000  # the largest `limit` a list method accepts

T = TypeVar("T")

# --------------------------------------------------------------------------------------------
# argument checks and JSON, shared by the aggregates


def dumps_json(value: Any, what: str) -> str:
    """`value` as compact JSON for a `*_json` column; `invalid` when it is not JSON."""
    try:
        return json.dumps(value, allow_nan=False, separators=(",", ":"), ensure_ascii=False)
    except (TypeError, ValueError) as e:
        raise StoreError(f"{what}: not JSON-serialisable ({e})", "invalid") from None


def finite(name: str, value: float | None, *, required: bool = False) -> float | None:
    """`value` as a float; `invalid` for a non-number, NaN or infinity (or None if required)."""
    if value is None:
        if required:
            raise StoreError(f"{name} is required", "invalid")
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise StoreError(f"{name}={value!r}: not a number", "invalid")
    v = float(value)
    if not math.isfinite(v):
        raise StoreError(f"{name}={value!r}: not a finite number", "invalid")
    return v


def need(name: str, value: str | None) -> str:
    """`value` when it is a non-empty string; else `invalid`."""
    if not isinstance(value, str) or not value.strip():
        raise StoreError(f"{name} must be a non-empty string", "invalid")
    return value


def insert(c: sqlite3.Connection, table: str, values: dict[str, Any]) -> int | None:
    """INSERT one row of `values` (column -> value) into `table`; its id."""
    cols = ", ".join(values)
    marks = ", ".join("?" for _ in values)
    return c.execute(
        f"INSERT INTO {table} ({cols}) VALUES ({marks})", tuple(values.values())
    ).lastrowid


def row(c: sqlite3.Connection, table: str, row_id: int | None) -> sqlite3.Row:
    """The row `row_id` of `table`, read on `c` (a row the caller knows exists)."""
    r: sqlite3.Row = c.execute(f"SELECT * FROM {table} WHERE id = ?", (row_id,)).fetchone()
    return r


def existing(c: sqlite3.Connection, table: str, row_id: int, what: str) -> sqlite3.Row:
    """The row `row_id` of `table`, read on `c`; `not_found` ("<what> <id> does not exist")
    when there is none."""
    r: sqlite3.Row | None = c.execute(f"SELECT * FROM {table} WHERE id = ?", (row_id,)).fetchone()
    if r is None:
        raise StoreError(f"{what} {row_id} does not exist", "not_found")
    return r


# --------------------------------------------------------------------------------------------
# the list/count helper: paging and the WHERE builder


class Page:
    """`limit` and `offset` of a list call, checked on construction (before the filters, so a
    bad page is what a call with a bad page and a bad filter hears about), and `before_id`."""

    __slots__ = ("before_id", "limit", "offset")

    def __init__(self, limit: int, offset: int = 0, before_id: int | None = None) -> None:
        if not isinstance(limit, int) or not 1 <= limit <= MAX_PAGE_SIZE:
            raise StoreError(f"limit={limit!r}: must be 1..{MAX_PAGE_SIZE}", "invalid")
        if not isinstance(offset, int) or offset < 0:
            raise StoreError(f"offset={offset!r}: must be >= 0", "invalid")
        self.limit = limit
        self.offset = offset
        self.before_id = before_id


class Where:
    """WHERE clause builder for the list and count methods: `add` a clause with its `?`
    arguments; the clauses are joined with AND."""

    def __init__(self) -> None:
        self.parts: list[str] = []
        self.args: list[Any] = []

    def add(self, clause: str, *args: Any) -> Where:
        self.parts.append(clause)
        self.args.extend(args)
        return self

    def equals(self, col: str, value: object) -> Where:
        """`col = value`, unless `value` is None (no filter)."""
        if value is not None:
            self.add(f"{col} = ?", value)
        return self

    def time_range(self, since_t: float | None, until_t: float | None, col: str = "t") -> Where:
        """`since_t <= col < until_t`, each bound only when given."""
        if since_t is not None:
            self.add(f"{col} >= ?", finite("since_t", since_t))
        if until_t is not None:
            self.add(f"{col} < ?", finite("until_t", until_t))
        return self

    def before(self, before_id: int | None) -> Where:
        """Keyset paging: `id < before_id`, when given."""
        if before_id is not None:
            if isinstance(before_id, bool) or not isinstance(before_id, int):
                raise StoreError(f"before_id={before_id!r}: not an id", "invalid")
            self.add("id < ?", before_id)
        return self

    def sql(self) -> str:
        return (" WHERE " + " AND ".join(self.parts)) if self.parts else ""


def db_path(path: str | Path) -> Path:
    """The database file named by `path` (a file path or `sqlite:///path`), absolute."""
    text = str(path)
    if text.startswith("sqlite:///"):
        text = text[len("sqlite:///") :]
    elif "://" in text:
        scheme = text.split("://", 1)[0]
        raise StoreError(
            f"database URL scheme {scheme!r} is not supported: satcompass stores in a SQLite "
            "file; give a file path (or sqlite:///path)",
            "invalid",
        )
    if not text or text == ":memory:":
        raise StoreError("the store needs a file path (not :memory:)", "invalid")
    return Path(text).expanduser().absolute()


# --------------------------------------------------------------------------------------------
# the database


class Db:
    """The SQLite file: connections, transactions, migrations, diagnostics. The aggregates
    (`corrections.py`, `accounts.py`, ...) are mixins over this class; `Store` joins them."""

    def __init__(
        self,
        path: str | Path = DEFAULT_DB_PATH,
        *,
        busy_timeout_s: float = 5.0,
        max_size_bytes: int | None = None,
        clock: Callable[[], float] = time.time,
        migrations_dir: Path = MIGRATIONS_DIR,
    ) -> None:
        self.path = db_path(path)
        self.busy_timeout_s = float(busy_timeout_s)
        self.max_size_bytes = max_size_bytes
        self.last_error: StoreError | None = None
        self._clock = clock
        self._lock = threading.RLock()
        self._local = threading.local()
        self._readers: list[sqlite3.Connection] = []
        self._closed = False
        self._synchronous = "unknown"
        self._tx_depth = 0  # > 0 inside transaction(): writes join it (under self._lock)
        self._migrations = load_migrations(migrations_dir)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise StoreError(
                f"cannot create directory {self.path.parent}: {e}", "cantopen"
            ) from None
        self._writer = self._connect("open")
        try:
            self._configure_writer()
            self._migrate()
        except BaseException:
            self._writer.close()
            raise

    # ---------------------------------------------------------------- connections

    def _connect(self, op: str) -> sqlite3.Connection:
        try:
            conn = sqlite3.connect(
                self.path,
                timeout=self.busy_timeout_s,
                isolation_level=None,  # autocommit; transactions are explicit BEGIN IMMEDIATE
                check_same_thread=False,  # closed from the owning Store; see module docstring
            )
            conn.row_factory = sqlite3.Row
            conn.execute(f"PRAGMA busy_timeout = {int(self.busy_timeout_s * 1000)}")
            conn.execute("PRAGMA foreign_keys = ON")
        except sqlite3.Error as e:
            raise self._error(op, e) from None
        return conn

    def _configure_writer(self) -> None:
        c = self._writer
        try:
            mode = c.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            c.execute("PRAGMA synchronous = FULL")
            sync = int(c.execute("PRAGMA synchronous").fetchone()[0])
            self._synchronous = {0: "off", 1: "normal", 2: "full", 3: "extra"}.get(sync, str(sync))
            c.execute("PRAGMA journal_size_limit = 67108864")
            if self.max_size_bytes is not None:
                page = c.execute("PRAGMA page_size").fetchone()[0]
                pages = max(1, int(self.max_size_bytes) // int(page))
                c.execute(f"PRAGMA max_page_count = {pages}")
        except sqlite3.Error as e:
            raise self._error("open", e) from None
        if str(mode).lower() != "wal":
            raise StoreError(
                f"database {self.path}: cannot use WAL journal (got {mode!r}); "
                "is it on a network or read-only filesystem?",
                "io",
            )

    def _reader(self) -> sqlite3.Connection:
        conn: sqlite3.Connection | None = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._connect("read")
            try:
                conn.execute("PRAGMA query_only = ON")
            except sqlite3.Error as e:
                conn.close()
                raise self._error("read", e) from None
            self._local.conn = conn
            with self._lock:
                self._readers.append(conn)
        return conn

    def _error(self, op: str, e: sqlite3.Error) -> StoreError:
        return translate(op, e, self.path, self.busy_timeout_s, self.max_size_bytes is not None)

    def _check_open(self) -> None:
        if self._closed:
            raise StoreError(f"store {self.path} is closed", "closed")

    @contextmanager
    def _tx(self, op: str) -> Iterator[sqlite3.Connection]:
        """One write transaction on the writer connection; all-or-nothing, then fsync. Inside
        `transaction()` (same thread) it joins the open transaction instead."""
        with self._lock:
            self._check_open()
            c = self._writer
            if self._tx_depth:
                self._tx_depth += 1
                try:
                    yield c
                except sqlite3.Error as e:
                    raise self._error(op, e) from None
                finally:
                    self._tx_depth -= 1
                return
            try:
                c.execute("BEGIN IMMEDIATE")
                self._tx_depth = 1
                try:
                    yield c
                finally:
                    self._tx_depth = 0
                c.execute("COMMIT")
            except sqlite3.Error as e:
                if c.in_transaction:
                    with suppress(sqlite3.Error):
                        c.execute("ROLLBACK")
                err = self._error(op, e)
                if err.kind != "conflict":
                    self.last_error = err
                raise err from None
            except BaseException as e:
                if c.in_transaction:
                    with suppress(sqlite3.Error):
                        c.execute("ROLLBACK")
                if isinstance(e, StoreError) and e.kind not in ("conflict", "invalid", "not_found"):
                    self.last_error = e
                raise
            self.last_error = None

    @contextmanager
    def transaction(self, op: str = "transaction") -> Iterator[None]:
        """Every write method called inside (on this thread) joins one transaction: all of
        them commit together, with one fsync, or none does (the first StoreError, or any
        exception, rolls back the lot). Other threads' writes wait until it ends."""
        with self._tx(op):
            yield

    @contextmanager
    def _read(self, op: str) -> Iterator[sqlite3.Connection]:
        self._check_open()
        try:
            yield self._reader()
        except sqlite3.Error as e:
            raise self._error(op, e) from None

    def _audit(
        self,
        c: sqlite3.Connection,
        who: str,
        what: str,
        target: object = None,
        detail: dict[str, Any] | None = None,
    ) -> None:
        """Write one audit row inside the caller's transaction `c`."""
        c.execute(
            "INSERT INTO audit (t, who, what, target, detail_json) VALUES (?, ?, ?, ?, ?)",
            (
                self._clock(),
                who,
                what,
                None if target is None else str(target),
                dumps_json(detail or {}, "audit detail"),
            ),
        )

    def close(self) -> None:
        """Close every connection (the last one checkpoints the WAL). Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for conn in self._readers:
                with suppress(sqlite3.Error):
                    conn.close()
            self._readers.clear()
            with suppress(sqlite3.Error):
                self._writer.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- generic reads

    def _get(
        self, table: str, row_id: int, to_row: Callable[[sqlite3.Row], T], op: str
    ) -> T | None:
        """The row `row_id` of `table` as `to_row` makes it; None when there is none."""
        with self._read(op) as c:
            r = c.execute(f"SELECT * FROM {table} WHERE id = ?", (row_id,)).fetchone()
        return None if r is None else to_row(r)

    def _list(
        self,
        table: str,
        to_row: Callable[[sqlite3.Row], T],
        where: Where,
        page: Page,
        *,
        oldest_first: bool = False,
    ) -> list[T]:
        """One page of `table`'s rows matching `where`: newest first by id (or oldest first),
        `before_id` (keyset) and `offset` as `page` says."""
        where.before(page.before_id)
        order = "id" if oldest_first else "id DESC"
        with self._read(f"list {table.replace('_', ' ')}") as c:
            rows = c.execute(
                f"SELECT * FROM {table}{where.sql()} ORDER BY {order} LIMIT ? OFFSET ?",
                (*where.args, page.limit, page.offset),
            ).fetchall()
        return [to_row(r) for r in rows]

    def _count(self, table: str, where: Where) -> int:
        """How many rows of `table` match `where`."""
        with self._read(f"count {table.replace('_', ' ')}") as c:
            return int(
                c.execute(f"SELECT COUNT(*) FROM {table}{where.sql()}", where.args).fetchone()[0]
            )

    # ---------------------------------------------------------------- schema and diagnostics

    def _migrate(self) -> None:
        c = self._writer
        latest = len(self._migrations)
        try:
            current = current_version(c)
            if current > latest:
                raise StoreError(
                    f"database {self.path} has schema version {current}, newer than this "
                    f"program's {latest}; upgrade satcompass (a database is never downgraded)",
                    "schema",
                )
            if current == latest:
                return  # nothing to write: a read-only database still opens for reading
            for mig in self._migrations[current:]:
                c.execute("BEGIN IMMEDIATE")
                try:
                    c.execute(SCHEMA_VERSION_DDL)
                    if current_version(c) >= mig.version:  # another process was first
                        c.execute("COMMIT")
                        continue
                    for stmt in statements(mig.sql):
                        c.execute(stmt)
                    now = self._clock()
                    c.execute(
                        "INSERT INTO schema_version (version, name, applied_at) VALUES (?, ?, ?)",
                        (mig.version, mig.name, now),
                    )
                    self._audit(c, "store", "schema.migrate", mig.version, {"name": mig.name})
                    c.execute("COMMIT")
                except BaseException:
                    if c.in_transaction:
                        with suppress(sqlite3.Error):
                            c.execute("ROLLBACK")
                    raise
        except sqlite3.Error as e:
            raise self._error("migrate", e) from None

    def schema_version(self) -> int:
        with self._read("schema_version") as c:
            return current_version(c)

    def info(self) -> dict[str, Any]:
        """Diagnostics for the health page: path, schema, journal/sync modes, sizes, the last
        storage error. Reads only, so it answers even while a write waits on a lock."""
        with self._read("info") as c:
            info = {
                "path": str(self.path),
                "schema_version": current_version(c),
                "journal_mode": str(c.execute("PRAGMA journal_mode").fetchone()[0]),
                "synchronous": self._synchronous,
                "busy_timeout_s": self.busy_timeout_s,
                "page_size": int(c.execute("PRAGMA page_size").fetchone()[0]),
                "page_count": int(c.execute("PRAGMA page_count").fetchone()[0]),
                "max_size_bytes": self.max_size_bytes,
                "sqlite_version": sqlite3.sqlite_version,
                "last_error": None if self.last_error is None else str(self.last_error),
            }
        return info

    def backup(self, dest: str | Path) -> Path:
        """A consistent copy of the whole database at `dest` (SQLite online backup; writers
        keep going meanwhile). Refuses to overwrite an existing file."""
        target = Path(dest).expanduser().absolute()
        if target.exists():
            raise StoreError(f"backup: {target} already exists", "conflict")
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise StoreError(f"backup: cannot create {target.parent}: {e}", "cantopen") from None
        with self._read("backup") as c:
            out = sqlite3.connect(target)
            try:
                c.backup(out)
            finally:
                out.close()
        return target
