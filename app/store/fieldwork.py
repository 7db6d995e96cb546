"""Field work: installation surveys and target verifications (app/fieldwork/ runs them;
docs/fieldwork.md says what they are for).

Theory of operation
-------------------
- A survey records, for one mounting position, the compass's readings in two or more states
  (`states[0]` the baseline, e.g. engine off, then engine on, wipers on...); a reading is one
  state's recording (samples, mean, spread, largest deviation).
- A verification compares the corrected heading with a fixed target whose true azimuth is
  known, or computed from its position; an entry is one measurement with the values computed
  from it then (kept as computed, not recomputed later). An operator may leave a mistyped
  entry out of the summary, with a reason.
- Both are `open` until finished; a finished one takes no more readings, entries or
  exclusions (`conflict`). The two halves share the helpers at the end of the class: `table`
  is the SQL table, `what` the singular noun in labels, audit actions and messages.
- Surveys and verifications list newest first; readings and entries oldest first.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Sequence
from typing import Any

from app.store.db import (
    MAX_PAGE_SIZE,
    Db,
    Page,
    Where,
    dumps_json,
    existing,
    finite,
    insert,
    need,
    row,
)
from app.store.errors import StoreError
from app.store.rows import (
    Survey,
    SurveyReading,
    Verification,
    VerificationEntry,
    to_survey,
    to_survey_reading,
    to_verification,
    to_verification_entry,
)


class FieldWork(Db):
    """The survey and verification methods of `Store`."""

    def add_survey(
        self,
        *,
        position: str,
        states: Sequence[str],
        duration_s: float,
        threshold_deg: float,
        note: str | None = None,
        by: str,
    ) -> Survey:
        """A new (open) survey of one mounting position; `states[0]` is the baseline."""
        need("by", by)
        need("position", position)
        names = list(states) if isinstance(states, list | tuple) else []
        if len(names) < 2 or not all(isinstance(n, str) and n.strip() for n in names):
            raise StoreError("states: at least two non-empty names", "invalid")
        if len({n.casefold() for n in names}) != len(names):
            raise StoreError("states: names must be unique", "invalid")
        duration = finite("duration_s", duration_s, required=True)
        threshold = finite("threshold_deg", threshold_deg, required=True)
        if duration is None or duration <= 0 or threshold is None or threshold <= 0:
            raise StoreError("duration_s and threshold_deg must be > 0", "invalid")
        values = {
            "position": position,
            "states_json": dumps_json(names, "states"),
            "duration_s": duration,
            "threshold_deg": threshold,
        }
        detail = {"position": position, "states": names, "duration_s": duration}
        return to_survey(self._fw_add("surveys", "survey", values, note, by, detail))

    def get_survey(self, survey_id: int) -> Survey | None:
        return self._get("surveys", survey_id, to_survey, "get survey")

    def list_surveys(
        self, *, status: str | None = None, limit: int = 100, offset: int = 0
    ) -> list[Survey]:
        """Newest first."""
        return self._list(
            "surveys", to_survey, Where().equals("status", status), Page(limit, offset)
        )

    def count_surveys(self, *, status: str | None = None) -> int:
        return self._count("surveys", Where().equals("status", status))

    def finish_survey(self, survey_id: int, *, by: str, at: float | None = None) -> Survey:
        return to_survey(self._fw_finish("surveys", "survey", survey_id, by, at))

    def add_survey_reading(
        self,
        survey_id: int,
        *,
        state: str,
        started_at: float,
        ended_at: float,
        samples: int,
        mean_deg: float | None,
        std_deg: float | None,
        max_dev_deg: float | None,
        by: str,
    ) -> SurveyReading:
        """One state's recording. `state` must be one of the survey's states."""
        need("by", by)
        need("state", state)
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
            raise StoreError(f"samples={samples!r}: must be an integer >= 0", "invalid")
        values = {
            "survey_id": survey_id,
            "state": state,
            "started_at": finite("started_at", started_at, required=True),
            "ended_at": finite("ended_at", ended_at, required=True),
            "samples": samples,
            "mean_deg": finite("mean_deg", mean_deg),
            "std_deg": finite("std_deg", std_deg),
            "max_dev_deg": finite("max_dev_deg", max_dev_deg),
            "recorded_by": by,
            "created_at": self._clock(),
        }
        with self._tx("add survey reading") as c:
            survey = to_survey(self._open_row(c, "surveys", "survey", survey_id))
            if state not in survey.states:
                raise StoreError(
                    f"state {state!r} is not one of survey {survey_id}'s states", "invalid"
                )
            new_id = insert(c, "survey_readings", values)
            self._audit(
                c, by, "survey.reading", survey_id,
                {"reading": new_id, "state": state, "samples": samples,
                 "mean_deg": values["mean_deg"]},
            )  # fmt: skip
            r = row(c, "survey_readings", new_id)
        return to_survey_reading(r)

    def list_survey_readings(self, survey_id: int) -> list[SurveyReading]:
        """Oldest first (a state recorded again appears again; the newest counts)."""
        rows = self._fw_children("survey_readings", "survey_id", survey_id)
        return [to_survey_reading(r) for r in rows]

    def add_verification(
        self,
        *,
        target: str,
        azimuth_deg: float | None = None,
        target_lat: float | None = None,
        target_lon: float | None = None,
        note: str | None = None,
        by: str,
    ) -> Verification:
        """A new (open) verification against a fixed target: either its known true azimuth,
        or its position (`target_lat`, `target_lon`)."""
        need("by", by)
        need("target", target)
        az = finite("azimuth_deg", azimuth_deg)
        lat = finite("target_lat", target_lat)
        lon = finite("target_lon", target_lon)
        if (az is None) == (lat is None or lon is None) or (lat is None) != (lon is None):
            raise StoreError("give either azimuth_deg or both target_lat and target_lon", "invalid")
        if az is not None and not 0.0 <= az < 360.0:
            raise StoreError(f"azimuth_deg={az!r}: must be in [0, 360)", "invalid")
        if lat is not None and lon is not None and not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise StoreError(f"target position {lat!r}, {lon!r}: out of range", "invalid")
        values = {"target": target, "azimuth_deg": az, "target_lat": lat, "target_lon": lon}
        return to_verification(
            self._fw_add("verifications", "verification", values, note, by, dict(values))
        )

    def get_verification(self, verification_id: int) -> Verification | None:
        return self._get("verifications", verification_id, to_verification, "get verification")

    def list_verifications(
        self, *, status: str | None = None, limit: int = 100, offset: int = 0
    ) -> list[Verification]:
        """Newest first."""
        w = Where().equals("status", status)
        return self._list("verifications", to_verification, w, Page(limit, offset))

    def count_verifications(self, *, status: str | None = None) -> int:
        return self._count("verifications", Where().equals("status", status))

    def finish_verification(
        self, verification_id: int, *, by: str, at: float | None = None
    ) -> Verification:
        r = self._fw_finish("verifications", "verification", verification_id, by, at)
        return to_verification(r)

    def add_verification_entry(
        self,
        verification_id: int,
        *,
        t: float,
        relative_deg: float,
        heading_deg: float,
        heading_raw_deg: float,
        average_s: float = 0.0,
        samples: int = 1,
        correction_deg: float | None,
        correction_id: int | None,
        mode: str,
        uncertainty_deg: float | None,
        true_deg: float,
        known_az_deg: float,
        error_deg: float,
        compass_error_deg: float,
        lat: float | None = None,
        lon: float | None = None,
        distance_m: float | None = None,
        note: str | None = None,
        by: str,
    ) -> VerificationEntry:
        """One measurement with the values computed from it (kept as computed then)."""
        need("by", by)
        if mode not in ("A", "E", "M"):
            raise StoreError(f"mode={mode!r}: an entry needs a valid heading (A, E, M)", "invalid")
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise StoreError(f"samples={samples!r}: must be an integer >= 1", "invalid")
        if correction_id is not None and (
            isinstance(correction_id, bool) or not isinstance(correction_id, int)
        ):
            raise StoreError(f"correction_id={correction_id!r}: not an id", "invalid")
        values: dict[str, Any] = {
            "verification_id": verification_id,
            "t": finite("t", t, required=True),
            "relative_deg": finite("relative_deg", relative_deg, required=True),
            "heading_deg": finite("heading_deg", heading_deg, required=True),
            "heading_raw_deg": finite("heading_raw_deg", heading_raw_deg, required=True),
            "average_s": finite("average_s", average_s, required=True),
            "samples": samples,
            "correction_deg": finite("correction_deg", correction_deg),
            "correction_id": correction_id,
            "mode": mode,
            "uncertainty_deg": finite("uncertainty_deg", uncertainty_deg),
            "true_deg": finite("true_deg", true_deg, required=True),
            "known_az_deg": finite("known_az_deg", known_az_deg, required=True),
            "error_deg": finite("error_deg", error_deg, required=True),
            "compass_error_deg": finite("compass_error_deg", compass_error_deg, required=True),
            "lat": finite("lat", lat),
            "lon": finite("lon", lon),
            "distance_m": finite("distance_m", distance_m),
            "note": note,
            "recorded_by": by,
            "created_at": self._clock(),
        }
        with self._tx("add verification entry") as c:
            self._open_row(c, "verifications", "verification", verification_id)
            new_id = insert(c, "verification_entries", values)
            self._audit(
                c, by, "verification.entry", verification_id,
                {"entry": new_id, "relative_deg": values["relative_deg"],
                 "error_deg": values["error_deg"]},
            )  # fmt: skip
            r = row(c, "verification_entries", new_id)
        return to_verification_entry(r)

    def set_verification_entry_excluded(
        self, entry_id: int, excluded: bool, *, by: str, reason: str | None = None
    ) -> VerificationEntry:
        """Leave an entry out of its verification's summary (a mistyped bearing), or put it
        back. Only while the verification is open."""
        need("by", by)
        with self._tx("exclude verification entry") as c:
            r = existing(c, "verification_entries", entry_id, "verification entry")
            self._open_row(c, "verifications", "verification", r["verification_id"])
            c.execute(
                "UPDATE verification_entries SET excluded = ?, excluded_reason = ? WHERE id = ?",
                (int(bool(excluded)), reason if excluded else None, entry_id),
            )
            self._audit(
                c, by, "verification.exclude", r["verification_id"],
                {"entry": entry_id, "excluded": bool(excluded), "reason": reason},
            )  # fmt: skip
            r = row(c, "verification_entries", entry_id)
        return to_verification_entry(r)

    def list_verification_entries(self, verification_id: int) -> list[VerificationEntry]:
        """Oldest first, excluded entries included (marked)."""
        rows = self._fw_children("verification_entries", "verification_id", verification_id)
        return [to_verification_entry(r) for r in rows]

    # The survey and verification halves share these: `table` is the SQL table, `what` the
    # singular noun in labels, audit actions and messages ("survey", "verification").

    def _fw_add(
        self,
        table: str,
        what: str,
        values: dict[str, Any],
        note: str | None,
        by: str,
        detail: dict[str, Any],
    ) -> sqlite3.Row:
        """Insert a new (open) survey/verification row (note, created_by/at added)."""
        full = values | {"note": note, "created_by": by, "created_at": self._clock()}
        with self._tx(f"add {what}") as c:
            new_id = insert(c, table, full)
            self._audit(c, by, f"{what}.add", new_id, detail)
            return row(c, table, new_id)

    def _fw_finish(
        self, table: str, what: str, row_id: int, by: str, at: float | None
    ) -> sqlite3.Row:
        need("by", by)
        when = finite("at", at) if at is not None else self._clock()
        with self._tx(f"finish {what}") as c:
            self._open_row(c, table, what, row_id)
            c.execute(
                f"UPDATE {table} SET status = 'finished', finished_by = ?, finished_at = ?"
                " WHERE id = ?",
                (by, when, row_id),
            )
            self._audit(c, by, f"{what}.finish", row_id)
            return row(c, table, row_id)

    def _fw_children(self, table: str, parent: str, parent_id: int) -> list[sqlite3.Row]:
        """A survey's readings or a verification's entries, oldest first."""
        with self._read(f"list {table.replace('_', ' ')}") as c:
            return c.execute(
                f"SELECT * FROM {table} WHERE {parent} = ? ORDER BY id LIMIT ?",
                (parent_id, 10 * MAX_PAGE_SIZE),
            ).fetchall()

    @staticmethod
    def _open_row(c: sqlite3.Connection, table: str, what: str, row_id: int) -> sqlite3.Row:
        """The row of an open survey/verification (in a write transaction); else raises."""
        r = existing(c, table, row_id, what)
        if r["status"] != "open":
            raise StoreError(f"{what} {row_id} is finished", "conflict")
        return r
