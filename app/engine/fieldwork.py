"""Field work's arithmetic: circular statistics, bearings, the survey table, verification entries.

Pure functions of values (no I/O, no clock, no asyncio), used by the field-work service
(app/fieldwork/, docs/fieldwork.md):

* :func:`circular_stats` — mean, standard deviation and largest deviation of headings on the
  circle (a survey state's recording, a verification entry's averaged heading).
* :func:`interpolate_deg` — the angle part of the way along the shorter arc (the heading
  history's interpolation: 359.9° → 0.1° passes through 0°, never through 180°).
* :func:`bearing_answer` — the bearing service's answer: ``true = wrap360(heading + relative)``,
  or ``null`` with mode ``V`` without a valid heading.
* :func:`survey_report` — each equipment state's shift from the baseline, the largest, and the
  recommendation (relocate above the survey's threshold).
* :func:`target_azimuth`, :func:`entry_values`, :func:`distinct_headings`,
  :func:`verification_summary` — a verification entry's true bearing and errors (with the
  corrected heading and with the bare compass), and the summary held against the published
  field result (at most about 0.26°).

The store's rows are read through the small protocols below (the attributes used, nothing
else), so this module imports nothing from the store.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final, Protocol

from app.geodesy import azimuth_and_distance, wrap180, wrap360
from app.isotime import iso

PUBLISHED_MAX_ERROR_DEG: Final = 0.26  # the published field check, corrected heading
PUBLISHED_COMPASS_ERROR_DEG: Final = 1.0  # ... and the compass alone (about 1°)
DISTINCT_HEADING_DEG: Final = 20.0  # entries this far apart count as different headings


class SurveyLike(Protocol):
    """A survey as :func:`survey_report` reads it (app.store.rows.Survey)."""

    @property
    def states(self) -> Sequence[str]: ...
    @property
    def threshold_deg(self) -> float: ...


class ReadingLike(Protocol):
    """One recorded state (app.store.rows.SurveyReading)."""

    @property
    def id(self) -> int: ...
    @property
    def state(self) -> str: ...
    @property
    def samples(self) -> int: ...
    @property
    def mean_deg(self) -> float | None: ...
    @property
    def std_deg(self) -> float | None: ...
    @property
    def max_dev_deg(self) -> float | None: ...
    @property
    def started_at(self) -> float: ...
    @property
    def ended_at(self) -> float: ...
    @property
    def recorded_by(self) -> str: ...


class EntryLike(Protocol):
    """One verification entry (app.store.rows.VerificationEntry)."""

    @property
    def excluded(self) -> bool: ...
    @property
    def error_deg(self) -> float: ...
    @property
    def compass_error_deg(self) -> float: ...
    @property
    def heading_deg(self) -> float: ...


def circular_stats(values: Sequence[float]) -> tuple[float | None, float | None, float | None]:
    """(circular mean in [0, 360), circular standard deviation, largest |value − mean|) in
    degrees; (None, None, None) for no values or values that cancel out."""
    if not values:
        return None, None, None
    s = sum(math.sin(math.radians(v)) for v in values)
    c = sum(math.cos(math.radians(v)) for v in values)
    r = math.hypot(s, c) / len(values)
    if r < 1e-9:
        return None, None, None
    mean = wrap360(math.degrees(math.atan2(s, c)))
    std = math.degrees(math.sqrt(max(0.0, -2.0 * math.log(min(1.0, r)))))
    max_dev = max(abs(wrap180(v - mean)) for v in values)
    return mean, std, max_dev


def interpolate_deg(a_deg: float, b_deg: float, frac: float) -> float:
    """The angle ``frac`` of the way from a to b along the shorter arc, in [0, 360)."""
    return wrap360(a_deg + wrap180(b_deg - a_deg) * frac)


def bearing_answer(
    relative_deg: float,
    *,
    heading_deg: float | None,
    heading_time: float | None,
    correction_id: int | None,
    correction_deg: float | None,
    mode: str,
    uncertainty_deg: float | None,
    requested: float | None,
    source: str,
) -> dict[str, Any]:
    """The bearing service's answer for one relative bearing (true_deg null without a valid
    heading)."""
    valid = heading_deg is not None and mode != "V"
    out: dict[str, Any] = {
        "relative_deg": relative_deg,
        "true_deg": wrap360(heading_deg + relative_deg)
        if valid and heading_deg is not None
        else None,
        "heading_deg": heading_deg if valid else None,
        "heading_time": iso(heading_time),
        "heading_source": source,
        "correction_id": correction_id if valid else None,
        "correction_deg": correction_deg if valid else None,
        "mode": mode if valid else "V",
        "uncertainty_deg": uncertainty_deg if valid else None,
        "time": iso(requested),
    }
    if not valid:
        out["detail"] = "no valid heading: the compass is silent or its heading invalid"
    return out


def survey_report(survey: SurveyLike, readings: Sequence[ReadingLike]) -> dict[str, Any]:
    """The table of one mounting position: each state's statistics (its newest reading) and
    shift from the baseline (the first state), the largest shift, and the recommendation."""
    latest: dict[str, ReadingLike] = {}
    for r in readings:
        latest[r.state] = r  # oldest first: the newest recording of a state counts
    states = survey.states
    baseline = states[0] if states else ""
    base = latest.get(baseline)
    base_mean = base.mean_deg if base is not None else None
    rows: list[dict[str, Any]] = []
    worst: dict[str, Any] | None = None
    for i, state in enumerate(states):
        got = latest.get(state)
        shift = None
        if i > 0 and got is not None and got.mean_deg is not None and base_mean is not None:
            shift = wrap180(got.mean_deg - base_mean)
        row: dict[str, Any] = {
            "state": state,
            "baseline": i == 0,
            "recorded": got is not None and got.mean_deg is not None,
            "reading_id": got.id if got is not None else None,
            "samples": got.samples if got is not None else None,
            "mean_deg": got.mean_deg if got is not None else None,
            "std_deg": got.std_deg if got is not None else None,
            "max_dev_deg": got.max_dev_deg if got is not None else None,
            "started_at": iso(got.started_at) if got is not None else None,
            "ended_at": iso(got.ended_at) if got is not None else None,
            "recorded_by": got.recorded_by if got is not None else None,
            "shift_deg": shift,
            "exceeds": shift is not None and abs(shift) > survey.threshold_deg,
        }
        rows.append(row)
        if shift is not None and (worst is None or abs(shift) > abs(worst["shift_deg"])):
            worst = row
    missing = [row["state"] for row in rows if not row["recorded"]]
    thr = survey.threshold_deg
    max_error = abs(worst["shift_deg"]) if worst is not None else None
    worst_state = worst["state"] if worst is not None else None
    if max_error is not None and max_error > thr:
        verdict = "relocate"
        text = (
            f"Relocate the compass: it moves {max_error:.2f}° when “{worst_state}”, more than "
            f"{thr:g}°."
        )
    elif base_mean is None:
        verdict = "incomplete"
        text = f"Record “{baseline}” first: it is the reference the other states are compared with."
    elif max_error is None:
        verdict = "incomplete"
        text = "Record the other states: " + ", ".join(f"“{m}”" for m in missing) + "."
    elif missing:
        verdict = "incomplete"
        text = (
            f"So far within {thr:g}° (largest shift {max_error:.2f}°, “{worst_state}”); still to "
            "record: " + ", ".join(f"“{m}”" for m in missing) + "."
        )
    else:
        verdict = "keep"
        text = (
            f"Keep this position: the largest shift is {max_error:.2f}° (“{worst_state}”), "
            f"within {thr:g}°."
        )
    return {
        "baseline": baseline,
        "rows": rows,
        "max_error_deg": max_error,
        "worst_state": worst_state,
        "missing": missing,
        "complete": not missing,
        "verdict": verdict,
        "recommendation": text,
    }


def target_azimuth(
    lat_deg: float, lon_deg: float, target_lat: float, target_lon: float
) -> tuple[float, float]:
    """(true azimuth in [0, 360), distance in metres) from a position to a target along the
    WGS84 geodesic (Karney's method, as app.geodesy uses for the sub-satellite point)."""
    return azimuth_and_distance(lat_deg, lon_deg, target_lat, target_lon)


def entry_values(
    heading_deg: float, heading_raw_deg: float, relative_deg: float, known_az_deg: float
) -> dict[str, float]:
    """What one verification entry gives: the true bearing with the corrected heading, its
    error against the known azimuth, and the same with the bare compass."""
    true_deg = wrap360(heading_deg + relative_deg)
    compass_true = wrap360(heading_raw_deg + relative_deg)
    return {
        "true_deg": true_deg,
        "compass_true_deg": compass_true,
        "error_deg": wrap180(true_deg - known_az_deg),
        "compass_error_deg": wrap180(compass_true - known_az_deg),
    }


def _rms(values: Sequence[float]) -> float | None:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else None


def distinct_headings(headings: Sequence[float], apart_deg: float = DISTINCT_HEADING_DEG) -> int:
    """How many clusters of headings at least ``apart_deg`` apart (greedy, round the circle)."""
    clusters: list[float] = []
    for h in sorted(wrap360(x) for x in headings):
        if not clusters or all(abs(wrap180(h - c)) >= apart_deg for c in clusters):
            clusters.append(h)
    return len(clusters)


def verification_summary(entries: Sequence[EntryLike]) -> dict[str, Any]:
    """Largest |error|, rms and mean error of the entries in use, the same for the bare
    compass, and how that compares with the published field result."""
    used = [e for e in entries if not e.excluded]
    errors = [e.error_deg for e in used]
    compass = [e.compass_error_deg for e in used]
    headings = [e.heading_deg for e in used]
    max_abs = max((abs(v) for v in errors), default=None)
    compass_max = max((abs(v) for v in compass), default=None)
    n_headings = distinct_headings(headings)
    if max_abs is None:
        verdict, text = "empty", "No entries yet: measure the target from several headings."
    else:
        within = max_abs <= PUBLISHED_MAX_ERROR_DEG
        verdict = "within" if within else "exceeds"
        text = (
            f"Largest error {max_abs:.2f}° with the corrected heading "
            f"({'within' if within else 'more than'} the published {PUBLISHED_MAX_ERROR_DEG}°), "
            f"{compass_max:.2f}° with the compass alone."
        )
        if n_headings < 3:
            text += (
                f" Measured from {n_headings} heading{'s' if n_headings != 1 else ''}: use at "
                "least three, spread round the circle."
            )
    return {
        "entries": len(entries),
        "used": len(used),
        "excluded": len(entries) - len(used),
        "headings": n_headings,
        "max_abs_error_deg": max_abs,
        "rms_error_deg": _rms(errors),
        "mean_error_deg": (sum(errors) / len(errors)) if errors else None,
        "compass_max_abs_error_deg": compass_max,
        "compass_rms_error_deg": _rms(compass),
        "compass_mean_error_deg": (sum(compass) / len(compass)) if compass else None,
        "published_max_error_deg": PUBLISHED_MAX_ERROR_DEG,
        "published_compass_error_deg": PUBLISHED_COMPASS_ERROR_DEG,
        "within_published": None if max_abs is None else max_abs <= PUBLISHED_MAX_ERROR_DEG,
        "verdict": verdict,
        "summary": text,
    }
