"""`Store`: the one object callers hold, joined from the aggregate modules.

Each aggregate is a mixin over `Db` (db.py: connections, transactions, migrations, the shared
list/count helper); `Store` inherits them all, so `store.add_proposal(...)`,
`store.add_user(...)` and `with store.transaction(): ...` keep working, and two aggregates'
writes can still join one transaction. See the package docstring for why mixins.
"""

from __future__ import annotations

from app.store.accounts import TOKEN_TOUCH_INTERVAL_S, Accounts
from app.store.corrections import Corrections
from app.store.db import DEFAULT_DB_PATH, MAX_PAGE_SIZE
from app.store.deviation import Deviation
from app.store.fieldwork import FieldWork
from app.store.settings import SECRET_PREFIX, Settings

__all__ = ["DEFAULT_DB_PATH", "MAX_PAGE_SIZE", "SECRET_PREFIX", "TOKEN_TOUCH_INTERVAL_S", "Store"]


class Store(Corrections, Accounts, Settings, Deviation, FieldWork):
    """The SQLite store. Open with `Store(path)`; close with `close()` or a `with` block."""
