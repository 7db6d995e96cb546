"""Persistence for satcompass: one SQLite file (stdlib `sqlite3`). See `app/store/store.py`
for the theory of operation and docs/store.md for the schema, durability and failure modes.

    from app.store import Store, StoreError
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
