"""The fleet instance's own record of every vehicle event (SQLite, one file).

One row per (vehicle, seq): a vehicle's publisher delivers at least once, so a message that
arrives twice (a PUBACK lost with the link, a publisher restarted mid-queue) is dropped by the
primary key. Rows are the payloads as received (the vehicle's REST rows), with when they came.
"""

from __future__ import annotations

import json
import sqlite3
import threading
from pathlib import Path
from typing import Any

_SCHEMA = """
CREATE TABLE IF NOT EXISTS events (
    vehicle     TEXT    NOT NULL,
    seq         INTEGER NOT NULL,
    kind        TEXT    NOT NULL CHECK (kind IN ('corrections', 'alarms', 'actions')),
    id          TEXT,
    received_at REAL    NOT NULL,
    data_json   TEXT    NOT NULL,
    PRIMARY KEY (vehicle, seq)
);
CREATE INDEX IF NOT EXISTS events_by_vehicle ON events (vehicle, kind, seq);
"""


class History:
    def __init__(self, path: str | Path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        self._c = sqlite3.connect(p, check_same_thread=False, timeout=30)
        self._lock = threading.Lock()
        with self._lock:
            self._c.execute("PRAGMA journal_mode=WAL")
            self._c.execute("PRAGMA synchronous=NORMAL")
            self._c.executescript(_SCHEMA)

    def add(self, vehicle: str, seq: int, kind: str, mid: str | None, t: float,
            data: dict[str, Any]) -> bool:  # fmt: skip
        """True if new, False for a duplicate (same vehicle and seq)."""
        with self._lock, self._c:
            cur = self._c.execute(
                "INSERT OR IGNORE INTO events (vehicle, seq, kind, id, received_at, data_json)"
                " VALUES (?, ?, ?, ?, ?, ?)",
                (vehicle, seq, kind, mid, t, json.dumps(data, separators=(",", ":"))),
            )
            return cur.rowcount == 1

    def recent(
        self, vehicle: str, kind: str | None = None, limit: int = 50
    ) -> list[dict[str, Any]]:
        q = "SELECT seq, kind, id, received_at, data_json FROM events WHERE vehicle = ?"
        args: list[Any] = [vehicle]
        if kind is not None:
            q += " AND kind = ?"
            args.append(kind)
        q += " ORDER BY seq DESC LIMIT ?"
        args.append(max(1, min(int(limit), 1000)))
        with self._lock:
            rows = self._c.execute(q, args).fetchall()
        return [
            {"seq": r[0], "kind": r[1], "id": r[2], "received_at": r[3], "data": json.loads(r[4])}
            for r in rows
        ]

    def close(self) -> None:
        with self._lock:
            self._c.close()
