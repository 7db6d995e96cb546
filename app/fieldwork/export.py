"""Field work as CSV: one row per survey state, one row per verification entry
(docs/fieldwork.md). Text cells that a spreadsheet would read as a formula are
quoted with a leading apostrophe."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final

from app import csvfile


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return repr(value)
    text = str(value)
    # spreadsheet formula injection: a text cell must not start with = + - @ (app/csvfile.py)
    return csvfile.guard(text, number=csvfile.is_number_text(text))


def _csv(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    return csvfile.table(header, rows, _csv_cell)


SURVEY_CSV_COLUMNS: Final = (
    "survey_id", "position", "survey_status", "state", "baseline", "samples", "mean_deg",
    "std_deg", "max_dev_deg", "shift_deg", "exceeds_threshold", "threshold_deg", "duration_s",
    "started_at", "ended_at", "recorded_by", "max_error_deg", "verdict", "recommendation",
)  # fmt: skip

VERIFICATION_CSV_COLUMNS: Final = (
    "verification_id", "target", "entry_id", "time_utc", "relative_deg", "heading_deg",
    "heading_raw_deg", "average_s", "samples", "correction_deg", "correction_id", "mode",
    "uncertainty_deg", "true_deg",
    "known_az_deg", "error_deg", "compass_error_deg", "lat", "lon", "distance_m", "excluded",
    "excluded_reason", "note", "recorded_by",
)  # fmt: skip


def survey_csv_rows(surveys: Sequence[dict[str, Any]]) -> list[list[Any]]:
    out: list[list[Any]] = []
    for s in surveys:
        rep = s["report"]
        for row in rep["rows"]:
            out.append([
                s["id"], s["position"], s["status"], row["state"], row["baseline"],
                row["samples"], row["mean_deg"], row["std_deg"], row["max_dev_deg"],
                row["shift_deg"], row["exceeds"], s["threshold_deg"], s["duration_s"],
                row["started_at"], row["ended_at"], row["recorded_by"], rep["max_error_deg"],
                rep["verdict"], rep["recommendation"],
            ])  # fmt: skip
    return out


def verification_csv_rows(v: dict[str, Any]) -> list[list[Any]]:
    rename = {"entry_id": "id", "time_utc": "t_iso"}
    return [
        [v["id"], v["target"]] + [e[rename.get(col, col)] for col in VERIFICATION_CSV_COLUMNS[2:]]
        for e in v["entries"]
    ]
