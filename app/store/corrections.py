"""Corrections: the proposals the engine makes and what became of them, the correction in
force, the operators' actions, the alarms, and the audit trail they all write to.

Theory of operation
-------------------
- A proposal moves `proposed -> applied | rejected | superseded`, and an applied one may be
  withdrawn (`applied -> superseded`); `update_proposal` makes the move only from a state that
  allows it, in one UPDATE, so two supervisors deciding the same proposal cannot both win
  (`conflict`). A proposal may be stored already decided (auto approval, a gate's rejection),
  and `supersede_pending` keeps one pending proposal at a time.
- The correction in force is read from the audit trail, not from the proposals' statuses: the
  newest audit row that applied a correction or cleared it wins, and a withdrawal cancels the
  apply it names. Since an operator's action and its state change commit together
  (`Db.transaction`), an action never acknowledged is never in force after a restart.
- An operator action (approve, reject, override, ack, ...) is its own row, with who, from
  where and why; the runtime records it in the same transaction as the change it makes.
- Alarms: the engine keeps one alarm per kind, so a new alarm closes an open one of the same
  kind. An alarm is open until acknowledged or cleared; `open_alarms` is what the engine gets
  back after a restart.
- The audit trail is every aggregate's: `Db._audit` writes it, this module reads it. Its id is
  the store's event sequence (`audit_after`: the MQTT publisher's outbox cursor).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final

from app.store.db import Db, Page, Where, dumps_json, existing, finite, insert, need, row
from app.store.errors import StoreError
from app.store.rows import (
    PROPOSAL_STATUSES,
    Action,
    Alarm,
    AuditEntry,
    CorrectionInForce,
    Proposal,
    loads_json,
    to_action,
    to_alarm,
    to_audit,
    to_proposal,
)

# status -> the statuses it may move to; "applied -> superseded" withdraws a correction.
_TRANSITIONS: Final[dict[str, tuple[str, ...]]] = {
    "proposed": ("applied", "rejected", "superseded"),
    "applied": ("superseded",),
    "rejected": (),
    "superseded": (),
}


class Corrections(Db):
    """The proposal, correction, action, alarm and audit methods of `Store`."""

    def add_proposal(
        self,
        *,
        t: float,
        value_deg: float,
        status: str = "proposed",
        reason: str | None = None,
        ref_az_deg: float | None = None,
        pointing_az_deg: float | None = None,
        compass_deg: float | None = None,
        lat: float | None = None,
        lon: float | None = None,
        alt_m: float | None = None,
        satellite_name: str | None = None,
        satellite_lon_deg: float | None = None,
        method: str | None = None,
        results: Sequence[Any] = (),
        inputs: dict[str, Any] | None = None,
        deployment_id: str | None = None,
        decided_by: str | None = None,
        decided_at: float | None = None,
        decision_reason: str | None = None,
        supersede_pending: bool = False,
        proposal_id: int | None = None,
        by: str = "engine",
    ) -> Proposal:
        """Record a proposal with its inputs. A status other than `proposed` records a decision
        made at once (auto approval, a gate's rejection): `decided_by` defaults to `by`,
        `decided_at` to now. `supersede_pending` marks every older `proposed` row superseded in
        the same transaction (one pending proposal at a time). `proposal_id` stores the row
        under the id the engine gave it (`conflict` if taken); by default the next free id.
        `inputs`: the engine's full inputs as JSON (what a pending proposal is restored from)."""
        if status not in PROPOSAL_STATUSES:
            raise StoreError(f"status={status!r}: not one of {PROPOSAL_STATUSES}", "invalid")
        if proposal_id is not None and (
            isinstance(proposal_id, bool) or not isinstance(proposal_id, int) or proposal_id < 1
        ):
            raise StoreError(f"proposal_id={proposal_id!r}: not a positive id", "invalid")
        values: dict[str, Any] = {"id": proposal_id} if proposal_id is not None else {}
        values |= {
            "t": finite("t", t, required=True),
            "value_deg": finite("value_deg", value_deg, required=True),
            "status": status,
            "reason": reason,
            "ref_az_deg": finite("ref_az_deg", ref_az_deg),
            "pointing_az_deg": finite("pointing_az_deg", pointing_az_deg),
            "compass_deg": finite("compass_deg", compass_deg),
            "lat": finite("lat", lat),
            "lon": finite("lon", lon),
            "alt_m": finite("alt_m", alt_m),
            "satellite_name": satellite_name,
            "satellite_lon_deg": finite("satellite_lon_deg", satellite_lon_deg),
            "method": method,
            "results_json": dumps_json(list(results), "results"),
            "inputs_json": None if inputs is None else dumps_json(inputs, "inputs"),
            "deployment_id": deployment_id,
            "decided_by": None,
            "decided_at": None,
            "decision_reason": None,
            "created_at": self._clock(),
        }
        if status != "proposed":
            values["decided_by"] = decided_by or by
            values["decided_at"] = (
                self._clock() if decided_at is None else finite("decided_at", decided_at)
            )
            values["decision_reason"] = decision_reason
        with self._tx("add proposal") as c:
            if (
                proposal_id is not None
                and c.execute("SELECT 1 FROM proposals WHERE id = ?", (proposal_id,)).fetchone()
            ):
                raise StoreError(f"proposal {proposal_id} already exists", "conflict")
            new_id = insert(c, "proposals", values)
            superseded: list[int] = []
            if supersede_pending:
                superseded = [
                    r[0]
                    for r in c.execute(
                        "SELECT id FROM proposals WHERE status = 'proposed' AND id < ?", (new_id,)
                    )
                ]
                c.execute(
                    "UPDATE proposals SET status = 'superseded', decided_by = ?, decided_at = ?,"
                    " decision_reason = ? WHERE status = 'proposed' AND id < ?",
                    (by, self._clock(), f"superseded by proposal {new_id}", new_id),
                )
            self._audit(
                c,
                by,
                "proposal.add",
                new_id,
                {"status": status, "value_deg": values["value_deg"], "superseded": superseded},
            )
            r = row(c, "proposals", new_id)
        return to_proposal(r)

    def update_proposal(
        self,
        proposal_id: int,
        *,
        status: str,
        by: str,
        reason: str | None = None,
        at: float | None = None,
    ) -> Proposal:
        """Decide a proposal: proposed -> applied | rejected | superseded, or withdraw an applied
        one (applied -> superseded). Raises `not_found`, or `conflict` when the proposal is no
        longer in a state that allows it (e.g. a second supervisor deciding the same one)."""
        need("by", by)
        allowed_from = [s for s, targets in _TRANSITIONS.items() if status in targets]
        if not allowed_from:
            raise StoreError(f"status={status!r}: a proposal cannot be moved to it", "invalid")
        when = finite("at", at) if at is not None else self._clock()
        marks = ", ".join("?" for _ in allowed_from)
        with self._tx("update proposal") as c:
            old = existing(c, "proposals", proposal_id, "proposal")
            cur = c.execute(
                "UPDATE proposals SET status = ?, decided_by = ?, decided_at = ?,"
                f" decision_reason = ? WHERE id = ? AND status IN ({marks})",
                (status, by, when, reason, proposal_id, *allowed_from),
            )
            if cur.rowcount != 1:
                raise StoreError(
                    f"proposal {proposal_id} is {old['status']}; it cannot become {status}",
                    "conflict",
                )
            self._audit(
                c,
                by,
                "proposal.update",
                proposal_id,
                {"from": old["status"], "to": status, "reason": reason},
            )
            r = row(c, "proposals", proposal_id)
        return to_proposal(r)

    def get_proposal(self, proposal_id: int) -> Proposal | None:
        return self._get("proposals", proposal_id, to_proposal, "get proposal")

    def list_proposals(
        self,
        *,
        status: str | Sequence[str] | None = None,
        since_t: float | None = None,
        until_t: float | None = None,
        deployment_id: str | None = None,
        limit: int = 100,
        offset: int = 0,
        before_id: int | None = None,
    ) -> list[Proposal]:
        """Newest first (by id). Page with `before_id` (keyset: pass the last id you got) or
        `offset`. `since_t <= t < until_t`."""
        page = Page(limit, offset, before_id)
        w = _proposal_where(status, since_t, until_t, deployment_id)
        return self._list("proposals", to_proposal, w, page)

    def count_proposals(
        self,
        *,
        status: str | Sequence[str] | None = None,
        since_t: float | None = None,
        until_t: float | None = None,
        deployment_id: str | None = None,
    ) -> int:
        return self._count("proposals", _proposal_where(status, since_t, until_t, deployment_id))

    def last_applied_correction(self) -> Proposal | None:
        """The correction in force: the most recently applied proposal not since withdrawn
        (latest `decided_at`, then highest id). Blind to a clear: what the runtime restores on
        restart is `correction_in_force()`."""
        with self._read("last applied correction") as c:
            r = c.execute(
                "SELECT * FROM proposals WHERE status = 'applied'"
                " ORDER BY decided_at DESC, id DESC LIMIT 1"
            ).fetchone()
        return None if r is None else to_proposal(r)

    def correction_in_force(self) -> CorrectionInForce | None:
        """The correction in force by the audit trail, with its provenance: the newest audit
        row that applied a correction (`proposal.add` applied at once, `proposal.update` to
        applied) or cleared it (`correction.clear`) wins; a withdrawal (applied -> superseded)
        cancels the apply it names. None: the last word was a clear, or nothing was ever
        applied. Every row here was committed together with its operator action (see
        `transaction()`), so an action that was never acknowledged is never in force."""
        withdrawn: set[str] = set()
        with self._read("correction in force") as c:
            cur = c.execute(
                "SELECT id, t, who, what, target, detail_json FROM audit"
                " WHERE what = 'correction.clear'"
                " OR (what = 'proposal.add' AND json_extract(detail_json, '$.status') = 'applied')"
                " OR (what = 'proposal.update' AND (json_extract(detail_json, '$.to') = 'applied'"
                "     OR json_extract(detail_json, '$.from') = 'applied'))"
                " ORDER BY id DESC"
            )
            while rows := cur.fetchmany(64):
                for r in rows:
                    if r["what"] == "correction.clear":
                        return None
                    detail = loads_json(r["detail_json"]) or {}
                    target = r["target"]
                    if r["what"] == "proposal.update" and detail.get("to") != "applied":
                        withdrawn.add(str(target))
                        continue
                    if target is None or str(target) in withdrawn:
                        continue
                    p = c.execute("SELECT * FROM proposals WHERE id = ?", (int(target),)).fetchone()
                    if p is None or p["status"] != "applied":
                        continue
                    prop = to_proposal(p)
                    origin: Any = "satellite"
                    if prop.method == "deviation":
                        origin = "estimated"
                    elif prop.method in (None, "manual") and not prop.results:
                        origin = "override"
                    who = prop.decided_by or r["who"]
                    return CorrectionInForce(prop, origin, who, r["t"], r["id"])
        return None

    def clear_correction(self, *, by: str, reason: str | None = None) -> None:
        """Record that the correction in force was cleared (the raw compass from now on): an
        audit row `correction.clear`, which `correction_in_force` stops at."""
        need("by", by)
        with self._tx("clear correction") as c:
            self._audit(c, by, "correction.clear", None, {"reason": reason})

    def pending_proposals(self) -> list[Proposal]:
        """The proposals still waiting for an operator (status `proposed`), newest first."""
        with self._read("pending proposals") as c:
            rows = c.execute(
                "SELECT * FROM proposals WHERE status = 'proposed' ORDER BY id DESC"
            ).fetchall()
        return [to_proposal(r) for r in rows]

    def max_proposal_id(self) -> int:
        """The highest proposal id stored; 0 when there is none (the engine numbers on)."""
        with self._read("max proposal id") as c:
            return int(c.execute("SELECT COALESCE(MAX(id), 0) FROM proposals").fetchone()[0])

    # ---------------------------------------------------------------- operator actions

    def record_action(
        self,
        *,
        author: str,
        action: str,
        role: str | None = None,
        target_id: str | int | None = None,
        value: Any = None,
        reason: str | None = None,
        remote_addr: str | None = None,
        t: float | None = None,
    ) -> Action:
        """Record one operator action (approve, reject, override, ...); durable on return."""
        need("author", author)
        need("action", action)
        when = finite("t", t) if t is not None else self._clock()
        target = None if target_id is None else str(target_id)
        value_json = None if value is None else dumps_json(value, "value")
        with self._tx("record action") as c:
            new_id = c.execute(
                "INSERT INTO actions (t, author, role, action, target_id, value_json, reason,"
                " remote_addr) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (when, author, role, action, target, value_json, reason, remote_addr),
            ).lastrowid
            self._audit(
                c,
                author,
                "action.record",
                new_id,
                {"action": action, "target_id": target, "remote_addr": remote_addr},
            )
            r = row(c, "actions", new_id)
        return to_action(r)

    def get_action(self, action_id: int) -> Action | None:
        return self._get("actions", action_id, to_action, "get action")

    def list_actions(
        self,
        *,
        author: str | None = None,
        action: str | None = None,
        since_t: float | None = None,
        until_t: float | None = None,
        limit: int = 100,
        offset: int = 0,
        before_id: int | None = None,
    ) -> list[Action]:
        """Newest first; same paging as `list_proposals`."""
        page = Page(limit, offset, before_id)
        w = _action_where(author, action, since_t, until_t)
        return self._list("actions", to_action, w, page)

    def count_actions(
        self,
        *,
        author: str | None = None,
        action: str | None = None,
        since_t: float | None = None,
        until_t: float | None = None,
    ) -> int:
        return self._count("actions", _action_where(author, action, since_t, until_t))

    # ---------------------------------------------------------------- alarms

    def add_alarm(self, *, t: float, kind: str, message: str, by: str = "engine") -> Alarm:
        """Record a raised alarm. An open alarm of the same kind is closed in the same
        transaction, as replaced by this one (the engine keeps one alarm per kind)."""
        need("kind", kind)
        when = finite("t", t, required=True)
        with self._tx("add alarm") as c:
            new_id = c.execute(
                "INSERT INTO alarms (t, kind, message) VALUES (?, ?, ?)", (when, kind, message)
            ).lastrowid
            c.execute(
                "UPDATE alarms SET cleared_at = ?, cleared_by = ?, cleared_reason = ?"
                " WHERE kind = ? AND id < ? AND cleared_at IS NULL AND acknowledged_at IS NULL",
                (when, by, f"replaced by alarm {new_id}", kind, new_id),
            )
            self._audit(c, by, "alarm.add", new_id, {"kind": kind, "message": message})
            r = row(c, "alarms", new_id)
        return to_alarm(r)

    def acknowledge_alarm(self, alarm_id: int, *, by: str, at: float | None = None) -> Alarm:
        """Acknowledge an alarm; the first acknowledgement stands (idempotent)."""
        need("by", by)
        when = finite("at", at) if at is not None else self._clock()
        with self._tx("acknowledge alarm") as c:
            r = existing(c, "alarms", alarm_id, "alarm")
            if r["acknowledged_at"] is None:
                c.execute(
                    "UPDATE alarms SET acknowledged_by = ?, acknowledged_at = ? WHERE id = ?",
                    (by, when, alarm_id),
                )
                self._audit(c, by, "alarm.acknowledge", alarm_id, {"kind": r["kind"]})
                r = row(c, "alarms", alarm_id)
        return to_alarm(r)

    def get_alarm(self, alarm_id: int) -> Alarm | None:
        return self._get("alarms", alarm_id, to_alarm, "get alarm")

    def acknowledge_alarms(self, kind: str, *, by: str, at: float | None = None) -> list[int]:
        """Acknowledge every open alarm of `kind` (what an operator's "ack" of the engine's
        alarm `kind` means in the store); the ids acknowledged (none: nothing was open)."""
        need("kind", kind)
        need("by", by)
        when = finite("at", at) if at is not None else self._clock()
        with self._tx("acknowledge alarms") as c:
            ids = [
                int(r[0])
                for r in c.execute(
                    "SELECT id FROM alarms WHERE kind = ? AND acknowledged_at IS NULL"
                    " AND cleared_at IS NULL ORDER BY id",
                    (kind,),
                )
            ]
            for alarm_id in ids:
                c.execute(
                    "UPDATE alarms SET acknowledged_by = ?, acknowledged_at = ? WHERE id = ?",
                    (by, when, alarm_id),
                )
                self._audit(c, by, "alarm.acknowledge", alarm_id, {"kind": kind})
        return ids

    def clear_alarms(
        self, kind: str, *, by: str, reason: str, at: float | None = None
    ) -> list[int]:
        """Close every alarm of `kind` not closed yet (its condition ended, or acknowledged):
        it no longer comes back after a restart. The ids closed."""
        need("kind", kind)
        need("by", by)
        when = finite("at", at) if at is not None else self._clock()
        with self._tx("clear alarms") as c:
            ids = [
                int(r[0])
                for r in c.execute(
                    "SELECT id FROM alarms WHERE kind = ? AND cleared_at IS NULL ORDER BY id",
                    (kind,),
                )
            ]
            if ids:
                c.execute(
                    "UPDATE alarms SET cleared_at = ?, cleared_by = ?, cleared_reason = ?"
                    f" WHERE id IN ({', '.join('?' for _ in ids)})",
                    (when, by, reason, *ids),
                )
                self._audit(c, by, "alarm.clear", kind, {"ids": ids, "reason": reason})
        return ids

    def open_alarms(self) -> list[Alarm]:
        """The alarms neither acknowledged nor cleared, newest first: what the engine gets
        back after a restart."""
        with self._read("open alarms") as c:
            rows = c.execute(
                "SELECT * FROM alarms WHERE acknowledged_at IS NULL AND cleared_at IS NULL"
                " ORDER BY id DESC"
            ).fetchall()
        return [to_alarm(r) for r in rows]

    def list_alarms(
        self,
        *,
        unacknowledged_only: bool = False,
        kind: str | None = None,
        since_t: float | None = None,
        until_t: float | None = None,
        limit: int = 100,
        offset: int = 0,
        before_id: int | None = None,
    ) -> list[Alarm]:
        page = Page(limit, offset, before_id)
        w = Where()
        if unacknowledged_only:
            w.add("acknowledged_at IS NULL")
        w.equals("kind", kind).time_range(since_t, until_t)
        return self._list("alarms", to_alarm, w, page)

    # ---------------------------------------------------------------- audit

    def list_audit(
        self,
        *,
        who: str | None = None,
        what: str | None = None,
        target: str | int | None = None,
        since_t: float | None = None,
        until_t: float | None = None,
        limit: int = 100,
        offset: int = 0,
        before_id: int | None = None,
    ) -> list[AuditEntry]:
        """Newest first. `what` matches exactly (`proposal.update`) or, ending in `.`, as a
        prefix (`proposal.`)."""
        page = Page(limit, offset, before_id)
        w = _audit_where(who, what, target, since_t, until_t)
        return self._list("audit", to_audit, w, page)

    def audit_after(
        self, after_id: int, prefixes: tuple[str, ...], *, limit: int = 100
    ) -> list[AuditEntry]:
        """Oldest first: audit entries with id > ``after_id`` whose ``what`` starts with one of
        ``prefixes`` (e.g. ``("proposal.", "alarm.")``). The audit id is the store's event
        sequence: the MQTT publisher's outbox cursor (app/outputs/mqtt.py)."""
        page = Page(limit)
        w = Where().add("id > ?", int(after_id))
        if prefixes:
            w.add(
                "(" + " OR ".join("substr(what, 1, ?) = ?" for _ in prefixes) + ")",
                *(x for p in prefixes for x in (len(p), p)),
            )
        return self._list("audit", to_audit, w, page, oldest_first=True)

    def max_audit_id(self) -> int:
        with self._read("max audit id") as c:
            return int(c.execute("SELECT COALESCE(MAX(id), 0) FROM audit").fetchone()[0])

    def count_audit(
        self,
        *,
        who: str | None = None,
        what: str | None = None,
        target: str | int | None = None,
        since_t: float | None = None,
        until_t: float | None = None,
    ) -> int:
        return self._count("audit", _audit_where(who, what, target, since_t, until_t))


# --------------------------------------------------------------------------------------------
# the filters of the list and count methods


def _proposal_where(
    status: str | Sequence[str] | None,
    since_t: float | None,
    until_t: float | None,
    deployment_id: str | None,
) -> Where:
    w = Where()
    if status is not None:
        wanted = [status] if isinstance(status, str) else list(status)
        bad = [s for s in wanted if s not in PROPOSAL_STATUSES]
        if bad or not wanted:
            raise StoreError(f"status={status!r}: not in {PROPOSAL_STATUSES}", "invalid")
        w.add(f"status IN ({', '.join('?' for _ in wanted)})", *wanted)
    return w.time_range(since_t, until_t).equals("deployment_id", deployment_id)


def _action_where(
    author: str | None, action: str | None, since_t: float | None, until_t: float | None
) -> Where:
    return Where().equals("author", author).equals("action", action).time_range(since_t, until_t)


def _audit_where(
    who: str | None,
    what: str | None,
    target: str | int | None,
    since_t: float | None,
    until_t: float | None,
) -> Where:
    w = Where().equals("who", who)
    if what is not None:
        if what.endswith("."):
            w.add("substr(what, 1, ?) = ?", len(what), what)
        else:
            w.add("what = ?", what)
    if target is not None:
        w.add("target = ?", str(target))
    return w.time_range(since_t, until_t)
