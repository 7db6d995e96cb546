"""Field work: the installation survey, the target verification, and the bearing service.

Theory of operation
-------------------
One :class:`FieldWork` object lives in the runtime (``runtime.fieldwork``, made in
``Runtime.start``). Everything here runs on the runtime's event loop; the store is reached
through the runtime's writer thread (writes) or a worker thread (reads), never on the loop.

* **Heading history.** Every corrected heading the engine emits (one per compass sample) goes
  into a ring buffer of the last :data:`HISTORY_S` seconds (:class:`HeadingRing`), through the
  runtime's per-sample ``heading_listeners`` (:meth:`FieldWork.on_heading`, O(1): a deque
  append, and the sample to the recording when one runs). A runtime without that list is
  polled every :data:`POLL_S` for its latest heading instead (it then misses a sample when two
  arrive within one poll: 3-5 % at 10 Hz under request load, measured).
* **Bearing service** (fire control). ``true = wrap360(heading + relative)`` with the heading
  sent now, or — given a time — the heading at that time from the history: the sample itself
  within 1 ms (the precision of an ISO time), else interpolated circularly between the two
  samples around it (a 359.9° → 0.1° pair interpolates through 0°, never through 180°). No
  valid heading is answered with ``true_deg: null`` and mode ``V``; a time outside the history
  is bad input (:class:`app.errors.Invalid` naming ``time``).
* **Installation survey** (where to mount the compass). A survey names one mounting position
  and a list of equipment states; the first is the baseline (default "compass only"). Recording
  a state collects the raw compass heading (true-referenced, uncorrected) for the survey's
  duration and stores its circular mean, circular standard deviation, largest deviation and
  sample count. One recording runs at a time (there is one compass). The report gives each
  state's shift from the baseline (wrap-aware), the largest, and a plain recommendation:
  above the threshold (1° by default) — relocate.
* **Target verification** (the field check). A fixed target, by known true azimuth or by
  position (the WGS84 geodesic azimuth from the vehicle's position at each entry, Karney's
  method as in app/geodesy.py); at several vehicle headings the operator enters the radar's
  relative bearing, and each entry keeps the heading used, the true bearing it gives, the
  error, and the bare compass's error for comparison. The summary (largest |error|, rms, mean)
  is held against the published field result: at most about 0.26°.

Every change is stored (docs/fieldwork.md has the tables) and recorded as an operator action.

Why one file (for now): the survey, the verification and the bearing service share one heading
history and one store mapping. Issue #17 moves the pure statistics into the core and builds the
service against a small protocol (removing the fieldwork ↔ runtime import); one file until then.
"""

from __future__ import annotations

import asyncio
import bisect
import itertools
import logging
import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Final, TypeVar

from app import csvfile
from app.engine import HeadingOutput
from app.errors import (
    Conflict,
    Invalid,
    NotFound,
    StoreError,
    Unavailable,
    from_store,
    is_refusal,
    store_unavailable,
)
from app.geodesy import azimuth_and_distance, wrap180, wrap360
from app.isotime import iso
from app.store.rows import Survey, SurveyReading, Verification, VerificationEntry

if TYPE_CHECKING:
    from app.runtime import Runtime

log = logging.getLogger("satcompass.fieldwork")

T = TypeVar("T")

HISTORY_S: Final = 60.0  # heading history kept for the bearing service
HISTORY_MAX_SAMPLES: Final = 6000  # 100 Hz for 60 s: a bound, whatever the compass rate
POLL_S: Final = 0.02  # how often the runtime's latest heading is looked at
SNAP_S: Final = 0.001  # a time this close to a sample takes the sample (ISO time precision)
FUTURE_SKEW_S: Final = 0.5  # a requested time this far ahead of the clock is still "now"
BATCH_MAX: Final = 500  # items in one /bearing/batch request

DEFAULT_STATES: Final = ("compass only", "radar power on", "antenna rotating", "radiating")
DEFAULT_DURATION_S: Final = 60.0
MIN_DURATION_S: Final = 1.0
MAX_DURATION_S: Final = 3600.0
DEFAULT_THRESHOLD_DEG: Final = 1.0
MAX_STATES: Final = 20
MAX_NAME: Final = 80
MAX_NOTE: Final = 500

PUBLISHED_MAX_ERROR_DEG: Final = 0.26  # the published field check, corrected heading
PUBLISHED_COMPASS_ERROR_DEG: Final = 1.0  # ... and the compass alone (about 1°)
POSITION_MAX_AGE_S: Final = 10.0  # a by-position target needs a GPS fix at most this old
MIN_TARGET_DISTANCE_M: Final = 10.0  # nearer than this the azimuth means nothing
SHORT_TARGET_DISTANCE_M: Final = 2000.0  # nearer: antenna offsets of metres matter (a warning)
DISTINCT_HEADING_DEG: Final = 20.0  # entries this far apart count as different headings
DEFAULT_AVERAGE_S: Final = 1.0  # a verification entry averages the heading over this long
MAX_AVERAGE_S: Final = 10.0


# --------------------------------------------------------------------------------------------
# pure parts: circular statistics, the heading history, the tables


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


@dataclass(frozen=True, slots=True)
class HeadingSample:
    t: float
    heading_deg: float | None  # None: no valid heading (mode V)
    heading_raw_deg: float | None
    correction_deg: float | None
    mode: str
    uncertainty_deg: float | None
    correction_id: int | None

    @classmethod
    def of(cls, h: HeadingOutput) -> HeadingSample:
        return cls(
            h.t, h.heading_deg, h.heading_raw_deg, h.correction_deg, h.mode, h.uncertainty_deg,
            h.correction_id,
        )  # fmt: skip


@dataclass(frozen=True, slots=True)
class HeadingAt:
    """The heading at a requested time: ``source`` is ``sample`` (within 1 ms of one),
    ``interpolated``, ``held`` (after the newest sample, within the compass timeout) or
    ``none`` (no valid heading then: ``sample.heading_deg`` is None)."""

    t: float
    sample: HeadingSample
    source: str


@dataclass(frozen=True, slots=True)
class EntryHeading:
    """The heading a verification entry is computed with."""

    t: float  # the time of the measurement (the window's end)
    heading_deg: float
    heading_raw_deg: float
    average_s: float  # 0: the single heading at t
    samples: int
    mode: str
    correction_deg: float | None
    correction_id: int | None
    uncertainty_deg: float | None


class OutOfHistory(ValueError):
    """The requested time is not covered by the heading history."""


class HeadingRing:
    """The recent headings, oldest first, at most ``span_s`` seconds and ``max_samples``."""

    def __init__(self, span_s: float = HISTORY_S, max_samples: int = HISTORY_MAX_SAMPLES) -> None:
        self.span_s = span_s
        self._t: deque[float] = deque(maxlen=max_samples)
        # the heading events as they came (the runtime's, read-only: no copy per sample), each
        # made a HeadingSample when it is read
        self._s: deque[HeadingSample | HeadingOutput] = deque(maxlen=max_samples)

    def __len__(self) -> int:
        return len(self._t)

    @property
    def oldest_t(self) -> float | None:
        return self._t[0] if self._t else None

    @property
    def newest_t(self) -> float | None:
        return self._t[-1] if self._t else None

    def add(self, s: HeadingSample | HeadingOutput) -> None:
        """Append a sample (or a heading event, kept as it is); one at the newest time replaces
        it (a heading re-sent after an operator action), an older one is dropped (time never
        runs backwards here). O(1), nothing allocated: it runs at every compass sample."""
        t = s.t
        if not -math.inf < t < math.inf:  # math.isfinite, without the call
            return
        ts = self._t
        if ts:
            last = ts[-1]
            if t <= last:
                if t == last:
                    self._s[-1] = s
                return
        ts.append(t)
        self._s.append(s)
        if ts[0] < t - self.span_s:
            horizon = t - self.span_s
            while ts[0] < horizon:
                ts.popleft()
                self._s.popleft()

    def window(self, t0: float, t1: float) -> list[HeadingSample]:
        """The samples with t0 <= t <= t1, oldest first."""
        i = bisect.bisect_left(self._t, t0)
        j = bisect.bisect_right(self._t, t1)
        return [_sample(s) for s in itertools.islice(self._s, i, max(i, j))]

    def at(self, t: float, *, now: float, gap_s: float) -> HeadingAt:
        """The heading at ``t``. Raises :class:`OutOfHistory` for a time before the oldest
        sample or after ``now`` (+ a little clock skew). Samples further apart than ``gap_s``
        (the compass timeout) are not interpolated across: that time had no heading."""
        if not math.isfinite(t):
            raise OutOfHistory("time must be a finite time")
        if t > now + FUTURE_SKEW_S:
            raise OutOfHistory(f"time {iso(t)} is in the future (now {iso(now)})")
        n = len(self._t)
        if n == 0:
            raise OutOfHistory("no heading has been recorded yet")
        if t < self._t[0] - SNAP_S:
            raise OutOfHistory(
                f"time {iso(t)} is older than the heading history "
                f"(the last {self.span_s:g} s: from {iso(self._t[0])})"
            )
        i = bisect.bisect_left(self._t, t)
        if i < n and self._t[i] - t <= SNAP_S:
            return HeadingAt(
                t, _sample(self._s[i]), "sample" if self._s[i].heading_deg is not None else "none"
            )
        if i > 0 and t - self._t[i - 1] <= SNAP_S:
            s = _sample(self._s[i - 1])
            return HeadingAt(t, s, "sample" if s.heading_deg is not None else "none")
        if i >= n:
            newest = _sample(self._s[-1])
            if t - newest.t <= gap_s and newest.heading_deg is not None:
                return HeadingAt(t, newest, "held")
            return HeadingAt(t, _invalid(t), "none")
        a, b = _sample(self._s[i - 1]), _sample(self._s[i])
        if b.t - a.t > gap_s:
            return HeadingAt(t, _invalid(t), "none")
        nearer = a if t - a.t <= b.t - t else b
        if nearer.heading_deg is None:
            return HeadingAt(t, _invalid(t), "none")
        if a.heading_deg is None or b.heading_deg is None:
            return HeadingAt(t, nearer, "held")
        frac = (t - a.t) / (b.t - a.t)
        raw = None
        if a.heading_raw_deg is not None and b.heading_raw_deg is not None:
            raw = interpolate_deg(a.heading_raw_deg, b.heading_raw_deg, frac)
        s = HeadingSample(
            t, interpolate_deg(a.heading_deg, b.heading_deg, frac), raw, nearer.correction_deg,
            nearer.mode, nearer.uncertainty_deg, nearer.correction_id,
        )  # fmt: skip
        return HeadingAt(t, s, "interpolated")


def _sample(s: HeadingSample | HeadingOutput) -> HeadingSample:
    return s if isinstance(s, HeadingSample) else HeadingSample.of(s)


def _invalid(t: float) -> HeadingSample:
    return HeadingSample(t, None, None, None, "V", None, None)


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


def survey_report(survey: Survey, readings: Sequence[SurveyReading]) -> dict[str, Any]:
    """The table of one mounting position: each state's statistics (its newest reading) and
    shift from the baseline (the first state), the largest shift, and the recommendation."""
    latest: dict[str, SurveyReading] = {}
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


def verification_summary(entries: Sequence[VerificationEntry]) -> dict[str, Any]:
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


# --------------------------------------------------------------------------------------------
# CSV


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


# --------------------------------------------------------------------------------------------
# the service


@dataclass
class Recording:
    """One state being recorded: the raw compass samples from ``started_at`` to ``ends_at``."""

    survey_id: int
    position: str
    state: str
    started_at: float
    duration_s: float
    author: str
    remote: str | None
    role: str | None
    values: list[float] = field(default_factory=list)
    last_t: float = -math.inf
    task: asyncio.Task[None] | None = None

    @property
    def ends_at(self) -> float:
        return self.started_at + self.duration_s

    def add(self, t: float, raw_deg: float) -> None:
        if t <= self.last_t or not self.started_at <= t <= self.ends_at:
            return  # a heading re-sent at the same time (after an action) is not a new sample
        self.last_t = t
        self.values.append(raw_deg)

    def as_dict(self, now: float) -> dict[str, Any]:
        mean, std, _ = circular_stats(self.values)
        return {
            "survey_id": self.survey_id,
            "position": self.position,
            "state": self.state,
            "started_at": iso(self.started_at),
            "ends_at": iso(self.ends_at),
            "duration_s": self.duration_s,
            "elapsed_s": min(self.duration_s, max(0.0, now - self.started_at)),
            "samples": len(self.values),
            "mean_deg": mean,
            "std_deg": std,
            "by": self.author,
        }


class _Refusal(Exception):
    """A StoreError the store raised on purpose (not_found, conflict, invalid), carried out of
    the writer thread as a value so that it does not count as a storage failure."""

    def __init__(self, error: StoreError) -> None:
        self.error = error


class FieldWork:
    def __init__(self, runtime: Runtime) -> None:
        self._rt = runtime
        self.ring = HeadingRing()
        self._last: HeadingOutput | None = None
        self._recording: Recording | None = None
        self.last_recording_error: str | None = None
        # every heading through the runtime's per-sample listeners when it has them (exact at
        # any rate); else the latest one every POLL_S
        listeners = getattr(runtime, "heading_listeners", None)
        self.hooked = isinstance(listeners, list)
        if isinstance(listeners, list):
            listeners.append(self.on_heading)
        self._feeder = asyncio.get_running_loop().create_task(self._feed(), name="fieldwork-feed")
        # the runtime cancels and awaits its tasks on stop: ours end with it
        runtime._tasks.append(self._feeder)

    # ------------------------------------------------------------------------ heading feed

    def on_heading(self, h: HeadingOutput) -> None:
        """Take one heading event (O(1)); the same object twice is taken once."""
        if h is self._last:
            return
        self._last = h
        self.ring.add(h)  # kept as it is (no copy): a HeadingSample when it is read
        rec = self._recording
        if rec is not None and h.heading_raw_deg is not None:
            rec.add(h.t, h.heading_raw_deg)

    async def _feed(self) -> None:
        try:
            if self.hooked:
                await asyncio.Event().wait()  # nothing to poll: this task ends with the runtime
            while True:
                await asyncio.sleep(POLL_S)
                h = self._rt._heading
                if h is not None and h is not self._last:
                    self.on_heading(h)
        finally:
            rec = self._recording
            if rec is not None and rec.task is not None:
                rec.task.cancel()

    def _now(self) -> float:
        return self._rt._clock()

    @property
    def _gap_s(self) -> float:
        return float(self._rt.engine.config.compass_timeout_s)

    # ------------------------------------------------------------------------ store access

    async def _write(self, fn: Callable[[], T]) -> T:
        def run() -> T | _Refusal:
            try:
                return fn()
            except StoreError as e:
                if is_refusal(e):
                    return _Refusal(e)
                raise

        try:
            got = await asyncio.wrap_future(self._rt._writer.submit(run))
        except StoreError as e:
            raise store_unavailable(e) from None
        if isinstance(got, _Refusal):
            raise from_store(got.error) from None
        return got

    async def _read(self, fn: Callable[[], T]) -> T:
        try:
            return await asyncio.to_thread(fn)
        except StoreError as e:
            raise from_store(e) from None

    def _action(
        self, author: str, action: str, target: int | None, value: Any, remote: str | None,
        role: str | None, reason: str | None = None,
    ) -> None:  # fmt: skip
        """Record an operator action (called in the writer thread, after the row it is about)."""
        self._rt.store.record_action(
            author=author, action=action, role=role, target_id=target, value=value,
            reason=reason, remote_addr=remote, t=self._now(),
        )  # fmt: skip

    # ------------------------------------------------------------------------ bearing service

    def _sync(self) -> None:
        """Take the runtime's latest heading now rather than at the next feed period."""
        h = self._rt._heading
        if h is not None and h is not self._last:
            self.on_heading(h)

    def bearing(
        self,
        relative_deg: float,
        at: float | None = None,
        *,
        field_name: str = "time",
        current: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        """The true bearing of a radar bearing ``relative_deg`` (clockwise from the bow), with
        the heading sent now (``current``: the runtime's heading() already taken) or, given
        ``at`` (UNIX seconds), the heading at that time."""
        if not math.isfinite(relative_deg) or not -180.0 <= relative_deg < 360.0:
            raise Invalid("relative_deg must be in [-180, 360)", field="relative_deg")
        self._sync()
        if at is None:
            h = current if current is not None else self._rt.heading()
            return bearing_answer(
                relative_deg,
                heading_deg=h.get("heading_deg"),
                heading_time=self._latest_t(),
                correction_id=h.get("correction_id"),
                correction_deg=h.get("correction_deg"),
                mode=str(h.get("mode") or "V"),
                uncertainty_deg=h.get("uncertainty_deg"),
                requested=None,
                source="latest",
            )
        try:
            got = self.ring.at(at, now=self._now(), gap_s=self._gap_s)
        except OutOfHistory as e:
            raise Invalid(str(e), field=field_name) from None
        s = got.sample
        return bearing_answer(
            relative_deg,
            heading_deg=s.heading_deg,
            heading_time=s.t if got.source in ("sample", "held") else at,
            correction_id=s.correction_id,
            correction_deg=s.correction_deg,
            mode=s.mode,
            uncertainty_deg=s.uncertainty_deg,
            requested=at,
            source=got.source,
        )

    def bearings(self, items: Sequence[tuple[float, float | None]]) -> list[dict[str, Any]]:
        """Many bearings against one picture of the heading (nothing runs in between)."""
        if len(items) > BATCH_MAX:
            raise Invalid(f"at most {BATCH_MAX} items", field="items")
        for i, (rel, _) in enumerate(items):
            if not math.isfinite(rel) or not -180.0 <= rel < 360.0:
                raise Invalid(
                    "relative_deg must be in [-180, 360)", field=f"items.{i}.relative_deg"
                )
        current = self._rt.heading()
        return [
            self.bearing(rel, at, field_name=f"items.{i}.time", current=current)
            for i, (rel, at) in enumerate(items)
        ]

    def heading_over(self, at: float | None, average_s: float) -> EntryHeading:
        """The heading for a measurement made at ``at`` (None: now): the circular mean of the
        valid headings of the ``average_s`` seconds up to then that share the newest one's
        correction and mode (parked, the compass's sample noise averages out; a correction
        changing inside the window is not blended across), or for 0 the heading at that
        instant. Raises Invalid (naming ``time``) or Conflict (no valid heading then)."""
        self._sync()  # the history is up to date to the very last sample
        now = self._now()
        if at is None:
            current = self._rt.heading()  # the compass-timeout rule, as /heading answers
            t_end = self.ring.newest_t
            if current.get("heading_deg") is None or current.get("mode") == "V" or t_end is None:
                raise Conflict("no valid heading now (the compass is silent or invalid)")
        else:
            try:
                single = self.ring.at(at, now=now, gap_s=self._gap_s)
            except OutOfHistory as e:
                raise Invalid(str(e), field="time") from None
            if single.source == "none":
                raise Conflict(f"no valid heading at {iso(at)}")
            t_end = at
        samples = [
            s for s in self.ring.window(t_end - average_s, t_end) if s.heading_deg is not None
        ]
        if average_s > 0 and samples:
            last = samples[-1]
            same = [
                s for s in samples if (s.correction_id, s.mode) == (last.correction_id, last.mode)
            ]
            heading, _, _ = circular_stats(
                [s.heading_deg for s in same if s.heading_deg is not None]
            )
            raws = [s.heading_raw_deg for s in same if s.heading_raw_deg is not None]
            raw, _, _ = circular_stats(raws)
            if heading is not None and raw is not None and len(raws) == len(same):
                return EntryHeading(
                    t_end, heading, raw, average_s, len(same), last.mode, last.correction_deg,
                    last.correction_id, last.uncertainty_deg,
                )  # fmt: skip
        one = self.ring.at(t_end, now=now, gap_s=self._gap_s).sample
        if one.heading_deg is None or one.heading_raw_deg is None:
            raise Conflict("no valid heading to measure with (the compass is silent or invalid)")
        return EntryHeading(
            t_end, one.heading_deg, one.heading_raw_deg, 0.0, 1, one.mode, one.correction_deg,
            one.correction_id, one.uncertainty_deg,
        )  # fmt: skip

    def _latest_t(self) -> float | None:
        h = self._rt._heading
        return None if h is None else float(h.t)

    # ------------------------------------------------------------------------ surveys

    def recording(self) -> dict[str, Any] | None:
        rec = self._recording
        return None if rec is None else rec.as_dict(self._now())

    async def start_survey(
        self,
        position: str,
        *,
        states: Sequence[str] | None = None,
        duration_s: float | None = None,
        threshold_deg: float | None = None,
        note: str | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        position = _name(position, "position")
        names = [_name(s, "states") for s in (states if states is not None else DEFAULT_STATES)]
        if not 2 <= len(names) <= MAX_STATES:
            raise Invalid(f"states: give 2 to {MAX_STATES} states", field="states")
        if len({n.casefold() for n in names}) != len(names):
            raise Invalid("states: each state once", field="states")
        duration = DEFAULT_DURATION_S if duration_s is None else duration_s
        if not math.isfinite(duration) or not MIN_DURATION_S <= duration <= MAX_DURATION_S:
            raise Invalid(
                f"duration_s must be in [{MIN_DURATION_S:g}, {MAX_DURATION_S:g}]",
                field="duration_s",
            )
        threshold = DEFAULT_THRESHOLD_DEG if threshold_deg is None else threshold_deg
        if not math.isfinite(threshold) or not 0.0 < threshold <= 45.0:
            raise Invalid("threshold_deg must be in (0, 45]", field="threshold_deg")
        note = _note(note)
        store = self._rt.store

        def write() -> Survey:
            s = store.add_survey(
                position=position, states=names, duration_s=duration, threshold_deg=threshold,
                note=note, by=author,
            )  # fmt: skip
            self._action(author, "survey.start", s.id, {"position": position, "states": names,
                         "duration_s": duration, "threshold_deg": threshold}, remote, role)  # fmt: skip
            return s

        survey = await self._write(write)
        return self._survey_dict(survey, [])

    async def record(
        self,
        survey_id: int,
        state: str,
        *,
        duration_s: float | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        """Start recording ``state`` now for the survey's duration (or ``duration_s``). Returns
        at once; the reading is stored when the time is up."""
        survey = await self._get_survey(survey_id)
        if survey.status != "open":
            raise Conflict(f"survey {survey_id} is finished")
        if state not in survey.states:
            raise Invalid(
                f"state {state!r} is not one of this survey's states: {', '.join(survey.states)}",
                field="state",
            )
        duration = survey.duration_s if duration_s is None else duration_s
        if not math.isfinite(duration) or not MIN_DURATION_S <= duration <= MAX_DURATION_S:
            raise Invalid(
                f"duration_s must be in [{MIN_DURATION_S:g}, {MAX_DURATION_S:g}]",
                field="duration_s",
            )
        busy = self._recording
        if busy is not None:
            raise Conflict(
                f"“{busy.state}” of survey {busy.survey_id} ({busy.position}) is being recorded "
                "until " + str(iso(busy.ends_at))
            )
        rec = Recording(
            survey_id, survey.position, state, self._now(), duration, author, remote, role
        )
        self._recording = rec
        self.last_recording_error = None
        rec.task = asyncio.get_running_loop().create_task(
            self._finish_recording(rec), name=f"survey-{survey_id}-record"
        )
        return await self.survey(survey_id)

    async def _finish_recording(self, rec: Recording) -> None:
        try:
            # the end of the window, plus two feed periods for its last samples to come in
            await asyncio.sleep(max(0.0, rec.ends_at - self._now()) + 2 * POLL_S)
            mean, std, max_dev = circular_stats(rec.values)
            store = self._rt.store

            def write() -> SurveyReading:
                r = store.add_survey_reading(
                    rec.survey_id, state=rec.state, started_at=rec.started_at,
                    ended_at=rec.ends_at, samples=len(rec.values), mean_deg=mean, std_deg=std,
                    max_dev_deg=max_dev, by=rec.author,
                )  # fmt: skip
                self._action(rec.author, "survey.record", rec.survey_id,
                             {"state": rec.state, "samples": len(rec.values), "mean_deg": mean,
                              "std_deg": std}, rec.remote, rec.role)  # fmt: skip
                return r

            try:
                await self._write(write)
            except (Unavailable, Conflict, NotFound, Invalid) as e:
                self.last_recording_error = (
                    f"“{rec.state}” of survey {rec.survey_id} was not saved: {e.message}"
                )
                log.error("survey %d: %s", rec.survey_id, self.last_recording_error)
        finally:
            if self._recording is rec:
                self._recording = None

    async def finish_survey(
        self, survey_id: int, *, author: str, remote: str | None = None, role: str | None = None
    ) -> dict[str, Any]:
        rec = self._recording
        if rec is not None and rec.survey_id == survey_id:
            raise Conflict(f"“{rec.state}” is still being recorded")
        store = self._rt.store

        def write() -> Survey:
            s = store.finish_survey(survey_id, by=author)
            self._action(author, "survey.finish", survey_id, None, remote, role)
            return s

        await self._write(write)
        return await self.survey(survey_id)

    async def _get_survey(self, survey_id: int) -> Survey:
        s = await self._read(lambda: self._rt.store.get_survey(survey_id))
        if s is None:
            raise NotFound(f"no survey {survey_id}")
        return s

    async def survey(self, survey_id: int) -> dict[str, Any]:
        store = self._rt.store

        def read() -> tuple[Survey | None, list[SurveyReading]]:
            s = store.get_survey(survey_id)
            return s, (store.list_survey_readings(survey_id) if s is not None else [])

        s, readings = await self._read(read)
        if s is None:
            raise NotFound(f"no survey {survey_id}")
        return self._survey_dict(s, readings)

    async def surveys(self, *, limit: int = 50, offset: int = 0) -> dict[str, Any]:
        store = self._rt.store

        def read() -> tuple[list[tuple[Survey, list[SurveyReading]]], int]:
            items = store.list_surveys(limit=limit, offset=offset)
            return [(s, store.list_survey_readings(s.id)) for s in items], store.count_surveys()

        items, total = await self._read(read)
        return {"items": [self._survey_dict(s, r) for s, r in items], "total": total}

    def _survey_dict(self, s: Survey, readings: Sequence[SurveyReading]) -> dict[str, Any]:
        rec = self._recording
        d = asdict(s)
        d["created_at_iso"] = iso(s.created_at)
        d["finished_at_iso"] = iso(s.finished_at)
        d["report"] = survey_report(s, readings)
        d["readings"] = [
            asdict(r) | {"started_at_iso": iso(r.started_at), "ended_at_iso": iso(r.ended_at)}
            for r in readings
        ]
        d["recording"] = (
            rec.as_dict(self._now()) if rec is not None and rec.survey_id == s.id else None
        )
        d["last_recording_error"] = self.last_recording_error
        return d

    async def survey_csv(self, survey_id: int | None = None) -> str:
        """One row per state (its newest reading) of one survey, or of every survey."""
        if survey_id is not None:
            surveys = [await self.survey(survey_id)]
        else:
            surveys, offset = [], 0
            while True:
                got = await self.surveys(limit=1000, offset=offset)
                surveys += got["items"]
                offset += 1000
                if offset >= got["total"]:
                    break
        return _csv(SURVEY_CSV_COLUMNS, survey_csv_rows(surveys))

    # ------------------------------------------------------------------------ verifications

    async def start_verification(
        self,
        target: str,
        *,
        azimuth_deg: float | None = None,
        lat: float | None = None,
        lon: float | None = None,
        note: str | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        target = _name(target, "target")
        if azimuth_deg is not None:
            if lat is not None or lon is not None:
                raise Invalid("give the target's azimuth_deg or its lat/lon, not both",
                              field="azimuth_deg")  # fmt: skip
            if not math.isfinite(azimuth_deg) or not 0.0 <= azimuth_deg < 360.0:
                raise Invalid("azimuth_deg must be in [0, 360)", field="azimuth_deg")
        else:
            if lat is None or lon is None:
                raise Invalid(
                    "give the target's known true azimuth (azimuth_deg) or its position "
                    "(lat and lon)",
                    field="lat" if lon is not None else "lon" if lat is not None else "azimuth_deg",
                )
            if not math.isfinite(lat) or not -90.0 <= lat <= 90.0:
                raise Invalid("lat must be in [-90, 90]", field="lat")
            if not math.isfinite(lon) or not -180.0 <= lon <= 180.0:
                raise Invalid("lon must be in [-180, 180]", field="lon")
        note = _note(note)
        store = self._rt.store

        def write() -> Verification:
            v = store.add_verification(
                target=target, azimuth_deg=azimuth_deg, target_lat=lat, target_lon=lon,
                note=note, by=author,
            )  # fmt: skip
            self._action(author, "verification.start", v.id,
                         {"target": target, "azimuth_deg": azimuth_deg, "lat": lat, "lon": lon},
                         remote, role)  # fmt: skip
            return v

        v = await self._write(write)
        return self._verification_dict(v, [])

    async def add_entry(
        self,
        verification_id: int,
        relative_deg: float,
        *,
        at: float | None = None,
        average_s: float = DEFAULT_AVERAGE_S,
        note: str | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        """Measure the target now (or at ``at``, from the heading history): the radar's
        relative bearing ``relative_deg`` with the heading then, averaged over the
        ``average_s`` seconds before (see :meth:`heading_over`)."""
        if not math.isfinite(relative_deg) or not -180.0 <= relative_deg < 360.0:
            raise Invalid("relative_deg must be in [-180, 360)", field="relative_deg")
        if not math.isfinite(average_s) or not 0.0 <= average_s <= MAX_AVERAGE_S:
            raise Invalid(f"average_s must be in [0, {MAX_AVERAGE_S:g}]", field="average_s")
        note = _note(note)
        v = await self._get_verification(verification_id)
        if v.status != "open":
            raise Conflict(f"verification {verification_id} is finished")
        got = self.heading_over(at, average_s)
        heading, raw, t = got.heading_deg, got.heading_raw_deg, got.t
        mode, corr, cid, unc = got.mode, got.correction_deg, got.correction_id, got.uncertainty_deg
        lat = lon = distance = None
        if v.azimuth_deg is not None:
            known = v.azimuth_deg
        else:
            assert v.target_lat is not None and v.target_lon is not None
            pos = self._rt.heading().get("position")
            if (
                not isinstance(pos, dict)
                or pos.get("lat") is None
                or (pos.get("age_s") is not None and pos["age_s"] > POSITION_MAX_AGE_S)
            ):
                raise Conflict(
                    "no current GPS position to compute the target's azimuth from "
                    f"(needs a fix at most {POSITION_MAX_AGE_S:g} s old)"
                )
            lat, lon = float(pos["lat"]), float(pos["lon"])
            known, distance = target_azimuth(lat, lon, v.target_lat, v.target_lon)
            if distance < MIN_TARGET_DISTANCE_M:
                raise Conflict(
                    f"the target is {distance:.0f} m away: too close for its azimuth to mean "
                    "anything"
                )
        vals = entry_values(float(heading), float(raw), relative_deg, known)
        store = self._rt.store

        def write() -> VerificationEntry:
            e = store.add_verification_entry(
                verification_id, t=float(t), relative_deg=relative_deg, heading_deg=float(heading),
                heading_raw_deg=float(raw), average_s=got.average_s, samples=got.samples,
                correction_deg=corr, correction_id=cid,
                mode=str(mode), uncertainty_deg=unc, true_deg=vals["true_deg"],
                known_az_deg=known, error_deg=vals["error_deg"],
                compass_error_deg=vals["compass_error_deg"], lat=lat, lon=lon,
                distance_m=distance, note=note, by=author,
            )  # fmt: skip
            self._action(author, "verification.entry", verification_id,
                         {"entry": e.id, "relative_deg": relative_deg,
                          "error_deg": vals["error_deg"]}, remote, role)  # fmt: skip
            return e

        await self._write(write)
        return await self.verification(verification_id)

    async def exclude_entry(
        self,
        verification_id: int,
        entry_id: int,
        excluded: bool,
        *,
        reason: str | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        reason = _note(reason, "reason")
        if excluded and not reason:
            raise Invalid("give a reason for leaving the entry out", field="reason")
        store = self._rt.store

        def write() -> VerificationEntry:
            entries = store.list_verification_entries(verification_id)
            if not any(e.id == entry_id for e in entries):
                raise StoreError(
                    f"verification {verification_id} has no entry {entry_id}", "not_found"
                )
            e = store.set_verification_entry_excluded(entry_id, excluded, by=author, reason=reason)
            self._action(author, "verification.exclude", verification_id,
                         {"entry": entry_id, "excluded": excluded}, remote, role, reason)  # fmt: skip
            return e

        await self._write(write)
        return await self.verification(verification_id)

    async def finish_verification(
        self,
        verification_id: int,
        *,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        store = self._rt.store

        def write() -> Verification:
            v = store.finish_verification(verification_id, by=author)
            self._action(author, "verification.finish", verification_id, None, remote, role)
            return v

        await self._write(write)
        return await self.verification(verification_id)

    async def _get_verification(self, verification_id: int) -> Verification:
        v = await self._read(lambda: self._rt.store.get_verification(verification_id))
        if v is None:
            raise NotFound(f"no verification {verification_id}")
        return v

    async def verification(self, verification_id: int) -> dict[str, Any]:
        store = self._rt.store

        def read() -> tuple[Verification | None, list[VerificationEntry]]:
            v = store.get_verification(verification_id)
            return v, (store.list_verification_entries(verification_id) if v is not None else [])

        v, entries = await self._read(read)
        if v is None:
            raise NotFound(f"no verification {verification_id}")
        return self._verification_dict(v, entries)

    async def verifications(self, *, limit: int = 50, offset: int = 0) -> dict[str, Any]:
        store = self._rt.store

        def read() -> tuple[list[tuple[Verification, list[VerificationEntry]]], int]:
            items = store.list_verifications(limit=limit, offset=offset)
            return (
                [(v, store.list_verification_entries(v.id)) for v in items],
                store.count_verifications(),
            )

        items, total = await self._read(read)
        return {"items": [self._verification_dict(v, e) for v, e in items], "total": total}

    def _verification_dict(
        self, v: Verification, entries: Sequence[VerificationEntry]
    ) -> dict[str, Any]:
        d = asdict(v)
        d["by_position"] = v.azimuth_deg is None
        d["created_at_iso"] = iso(v.created_at)
        d["finished_at_iso"] = iso(v.finished_at)
        d["entries"] = [
            asdict(e)
            | {
                "t_iso": iso(e.t),
                "created_at_iso": iso(e.created_at),
                "short_range": e.distance_m is not None and e.distance_m < SHORT_TARGET_DISTANCE_M,
            }
            for e in entries
        ]
        d["summary"] = verification_summary(entries)
        return d

    async def verification_csv(self, verification_id: int) -> str:
        v = await self.verification(verification_id)
        return _csv(VERIFICATION_CSV_COLUMNS, verification_csv_rows(v))


def _name(value: Any, field_name: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise Invalid(f"{field_name}: a name is needed", field=field_name)
    text = " ".join(value.split())
    if len(text) > MAX_NAME:
        raise Invalid(f"{field_name}: at most {MAX_NAME} characters", field=field_name)
    return text


def _note(value: str | None, field_name: str = "note") -> str | None:
    if value is None:
        return None
    text = value.strip()
    if len(text) > MAX_NOTE:
        raise Invalid(f"{field_name}: at most {MAX_NOTE} characters", field=field_name)
    return text or None
