"""Field work: the installation survey, the target verification, and the bearing service.

Theory of operation
-------------------
One :class:`FieldWork` object lives in the runtime (``runtime.fieldwork``), built by the
wiring in ``Runtime.start`` — so that ``satcompass serve`` and ``satcompass replay`` run the same
pipeline — against :class:`FieldWorkHost`: the few things it needs from the runtime; it imports
no runtime. Everything here runs on the runtime's event loop; the store is reached through the
runtime's writer thread (writes) or a worker thread (reads), never on the loop.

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

The parts:

==============================  =============================================================
``app/engine/fieldwork.py``     the arithmetic (pure, in the core): circular statistics,
                                bearings, the survey table, verification entries and summary
``app/fieldwork/history.py``    the heading history (:class:`HeadingRing`), pure, time passed in
``app/fieldwork/export.py``     the CSV exports
``app/fieldwork/service.py``    :class:`FieldWork` and :class:`FieldWorkHost`
==============================  =============================================================

This package's names are the public ones (the API, the console and the tests import them from
``app.fieldwork``).
"""

from app.engine.fieldwork import (
    DISTINCT_HEADING_DEG,
    PUBLISHED_COMPASS_ERROR_DEG,
    PUBLISHED_MAX_ERROR_DEG,
    bearing_answer,
    circular_stats,
    distinct_headings,
    entry_values,
    interpolate_deg,
    survey_report,
    target_azimuth,
    verification_summary,
)
from app.fieldwork.export import (
    SURVEY_CSV_COLUMNS,
    VERIFICATION_CSV_COLUMNS,
    _csv,
    _csv_cell,
    survey_csv_rows,
    verification_csv_rows,
)
from app.fieldwork.history import (
    FUTURE_SKEW_S,
    HISTORY_MAX_SAMPLES,
    HISTORY_S,
    SNAP_S,
    EntryHeading,
    HeadingAt,
    HeadingRing,
    HeadingSample,
    OutOfHistory,
)
from app.fieldwork.service import (
    BATCH_MAX,
    DEFAULT_AVERAGE_S,
    DEFAULT_DURATION_S,
    DEFAULT_STATES,
    DEFAULT_THRESHOLD_DEG,
    MAX_AVERAGE_S,
    MAX_DURATION_S,
    MAX_NAME,
    MAX_NOTE,
    MAX_STATES,
    MIN_DURATION_S,
    MIN_TARGET_DISTANCE_M,
    POLL_S,
    POSITION_MAX_AGE_S,
    SHORT_TARGET_DISTANCE_M,
    FieldWork,
    FieldWorkHost,
    Recording,
)

__all__ = [
    "BATCH_MAX",
    "DEFAULT_AVERAGE_S",
    "DEFAULT_DURATION_S",
    "DEFAULT_STATES",
    "DEFAULT_THRESHOLD_DEG",
    "DISTINCT_HEADING_DEG",
    "FUTURE_SKEW_S",
    "HISTORY_MAX_SAMPLES",
    "HISTORY_S",
    "MAX_AVERAGE_S",
    "MAX_DURATION_S",
    "MAX_NAME",
    "MAX_NOTE",
    "MAX_STATES",
    "MIN_DURATION_S",
    "MIN_TARGET_DISTANCE_M",
    "POLL_S",
    "POSITION_MAX_AGE_S",
    "PUBLISHED_COMPASS_ERROR_DEG",
    "PUBLISHED_MAX_ERROR_DEG",
    "SHORT_TARGET_DISTANCE_M",
    "SNAP_S",
    "SURVEY_CSV_COLUMNS",
    "VERIFICATION_CSV_COLUMNS",
    "EntryHeading",
    "FieldWork",
    "FieldWorkHost",
    "HeadingAt",
    "HeadingRing",
    "HeadingSample",
    "OutOfHistory",
    "Recording",
    "_csv",
    "_csv_cell",
    "bearing_answer",
    "circular_stats",
    "distinct_headings",
    "entry_values",
    "interpolate_deg",
    "survey_csv_rows",
    "survey_report",
    "target_azimuth",
    "verification_csv_rows",
    "verification_summary",
]
