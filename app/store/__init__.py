"""Persistence for satcompass: one SQLite file (stdlib `sqlite3`); docs/store.md has the
schema, durability and failure modes.

    from app.store import Store, StoreError

The package, one job per module:

- `db.py` — `Db`: the connection(s), transactions (`_tx`, `transaction()`), the audit write,
  migrations, diagnostics and backup, and the one list/count helper (`Page`, `Where`,
  `Db._list`, `Db._count`) every paged list goes through. Its docstring is the theory of
  operation (durability, threads, failure).
- One module per aggregate, each a mixin class over `Db`:
  `corrections.py` (`Corrections`: proposals, the correction in force, operator actions,
  alarms, the audit trail), `accounts.py` (`Accounts`: users, sessions, sign-in unlocks, API
  tokens), `settings.py` (`Settings`: settings and secrets), `deviation.py` (`Deviation`:
  deviation samples), `fieldwork.py` (`FieldWork`: surveys and verifications).
- `store.py` — `Store`, the one object callers hold: `class Store(Corrections, Accounts,
  Settings, Deviation, FieldWork)`.
- `rows.py` (the rows as frozen dataclasses), `schema.py` (migration files), `errors.py`
  (`StoreError` and the translation of SQLite failures).

Why mixins over one `Db` rather than one attribute per aggregate (`store.accounts.add_user`):
every caller keeps calling `store.method(...)` unchanged, and all aggregates share one writer
connection, one lock and one transaction depth, so `with store.transaction():` still joins an
operator action (corrections) and the state change it makes (any aggregate) into one commit.
Attributes would need either a facade re-declaring ~75 methods or every call site changed.
The mixins never call one another: each uses only `Db`'s members and its own, which keeps them
independent modules (a test of the method names asserts no two define the same one).
"""

from app.store.errors import StoreError
from app.store.rows import (
    PROPOSAL_STATUSES,
    Action,
    Alarm,
    AuditEntry,
    CorrectionInForce,
    DeviationSample,
    Proposal,
    ProposalStatus,
    Role,
    Scope,
    Setting,
    Token,
    User,
)
from app.store.schema import MIGRATIONS_DIR, Migration, load_migrations
from app.store.store import DEFAULT_DB_PATH, MAX_PAGE_SIZE, Store

__all__ = [
    "DEFAULT_DB_PATH",
    "MAX_PAGE_SIZE",
    "MIGRATIONS_DIR",
    "PROPOSAL_STATUSES",
    "Action",
    "Alarm",
    "AuditEntry",
    "CorrectionInForce",
    "DeviationSample",
    "Migration",
    "Proposal",
    "ProposalStatus",
    "Role",
    "Scope",
    "Setting",
    "Store",
    "StoreError",
    "Token",
    "User",
    "load_migrations",
]
