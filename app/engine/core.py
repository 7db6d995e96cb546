"""The correction engine: the published procedure, the safety gates, and the correction's life.

Theory of operation
===================

Events go in (a compass heading, a GPS fix, an ACU status, an operator action, a clock tick),
each with its time; events come out (a heading output, a state change, a correction proposed /
applied / confirmed / rejected, an alarm). No I/O, no clock: time is whatever the caller passes.

1. Compass. Every compass sentence becomes a *true* heading: HDT/THS as they are; HDG/HDM are
   magnetic and get the variation from the sentence, else the GPS RMC, else the World Magnetic
   Model (:mod:`app.engine.magnetic`), the choice held while a window is open. Each compass
   sample emits a :class:`HeadingOutput` (raw, corrected = raw + correction, mode, uncertainty).

2. The procedure (published; thresholds in :class:`EngineConfig`):
     pointing window   ``window_samples`` (10) consecutive ACU samples that pass every gate, all
                       within ``window_tolerance_deg`` (±0.3°) of their circular mean; if not,
                       the oldest sample drops out and the window slides on. A sample that fails
                       a gate empties the window; a codec-rejected sentence is not a sample.
     one result        pointing = window mean; compass = circular mean of the compass over the
                       same time span; reference azimuth (``method``) at the mean position;
                       result = wrap180(reference − pointing − compass). Windows never overlap.
     a correction      ``results_required`` (3) results all within ``result_tolerance_deg``
                       (±0.3°) of their mean: the correction is that mean (else the oldest
                       result drops out). Results are then cleared: each correction comes from
                       its own results.
   Beyond it (each can be set back to the published behaviour, docs/engine.md): a full window
   whose spread fails only by one isolated sample drops it and refills instead of sliding
   (``max_pointing_spikes``); a window straddling a compass step gives no result
   (``compass_step_deg``, split-half test); a result apart from the ones held (beyond their
   standard errors) waits for the next one, and if that confirms a step the results from
   before it drop out (``result_step_deg``): no correction averages across a change of the
   compass error.

3. Safety gates. Each is a named key (:data:`GATES`), counted, and shown as the blocking gate.
   Sample gates (checked in this order on each ACU status): moving_* / settling,
   acu_not_tracking, acu_not_locked, wrong_satellite, no_pointing, no_fix, fix_stale,
   elevation_mismatch, no_compass / no_variation; then acu_gap restarts a window across a pause. Motion is also watched on every GPS fix (speed over ground,
   drift from the position where the vehicle stopped) and over each window's compass samples
   (spread); any motion empties the window and the results, and no window starts before
   ``settle_s`` without motion. A correction larger than ``max_correction_deg`` is only proposed,
   with an alarm, never applied automatically.

4. The correction's life (the decision table :data:`DECISIONS` below), on each new correction:
     within follow_threshold of applied-> confirm (the applied one is verified again: mode A);
                                          auto approval and more than refine_threshold
                                          (0.1°) off -> the new one replaces it (refined)
     too large                         -> propose + alarm correction_too_large
     override in force                 -> propose (the operator decides)
     nothing applied in this deployment-> apply (auto) / propose (manual); an estimated
                                          correction (item 6) counts as nothing applied
     otherwise                         -> alarm compass_disturbed, and apply (auto) / propose
   Operators accept / reject proposals (with a reason), override (value + reason: mode M),
   clear (back to the uncorrected compass). Refused actions raise :class:`ActionConflict` (409)
   or :class:`ActionInvalid` (422).

5. Staleness (mode E). The applied correction goes stale when the vehicle moves (a new
   deployment: windows, results and proposals are dropped and calibration starts afresh), when
   the compass jumps while the vehicle stands (spread in a window), when one new result differs
   from it by more than follow_threshold + result_tolerance (0.8°) or a new correction differs
   by more than follow_threshold and waits for approval, when it is older than ``max_correction_age_s`` since last verified, or when it was
   restored after a restart. A confirmation makes it fresh again.

6. The learned deviation (:mod:`app.engine.deviation`). The caller hands the engine the curve
   fitted to past satellite-verified corrections (:meth:`Engine.set_deviation`). When a
   deployment begins (the engine starts, or the vehicle stops after a move; also after a
   compass jump at the same site) and nothing measured is in force for it, the engine applies
   the curve's correction at the current compass heading at once, as an *estimated* correction
   (source ``estimated``, mode E, uncertainty from the fit), once the vehicle has stood for
   3 s, and only from a curve of quality good. An estimate counts as "nothing applied in this
   deployment" in the decision table: the first satellite-verified correction replaces it.
   An override, a restored correction or a measured one of this deployment is never replaced
   by an estimate; after Clear none is made until the next deployment.

7. Attitude (:mod:`app.engine.attitude`). Pitch and roll arrive as XDR sentences (names
   PTCH/PITCH and ROLL, degrees, bow up and starboard down positive). While both are fresh
   (``attitude_max_age_s``), every ACU sample's azimuth relative to the bow is rotated into
   the local-level frame before it enters the window (the antenna's level elevation is the
   satellite's look-angle elevation), and the elevation gate compares the ACU's elevation with
   the deck elevation that implies. A window holds samples of one kind only: attitude
   appearing or going stale restarts it (counter ``attitude_changed``). Each result records
   the window's mean pitch, roll and the azimuth shift. Without attitude the vehicle is taken
   as level.

8. Evidence (:mod:`app.engine.evidence`, which owns its state): which sensor moved. A pointing
   jump with the compass holding is never applied (alarm pointing_jump, no verification until
   a fresh acquisition); a compass step ends mode A when any step test sees it; a gated ACU
   sample, a silent ACU, a changed identity or a weak signal is a loss of evidence: the
   verified correction is held (E) for ``hold_s``, then stale. A refined or disturbed
   correction is checked against the evidence before it is applied.

Output mode: V when the last compass sample gave no valid true heading (or the compass has
been silent for ``compass_timeout_s``); M under an override; A with a fresh satellite-verified
correction and no loss of evidence; E otherwise (a held, stale or estimated correction, or
none: the raw compass is an estimate). Each output carries its reason key (evidence.REASONS).

Why one file (for now): the engine's parts (compass, motion and deployment, pointing window,
results, the correction's life) still share the Engine's state; the evidence model and the
protection level have moved out (app/engine/evidence.py, app/engine/protection.py). Splitting
the rest into parts that own their state, with the decision table as data, is #13 item 5 and
#17; it waits for those so the integrity behaviour is not changed in the same commits.
"""

from __future__ import annotations

import datetime as _dt
import math
import statistics
from bisect import bisect_left
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields, replace
from operator import itemgetter
from typing import Any, Final, Literal, get_args

from app import geodesy
from app.engine import attitude as _attitude
from app.engine import evidence as _evidence
from app.engine import protection as _protection
from app.engine.deviation import DeviationCurve, FitLimits
from app.engine.events import (
    Accept,
    AckAlarm,
    ActionConflict,
    ActionInvalid,
    AlarmCleared,
    AlarmRaised,
    Approval,
    Clear,
    CorrectionApplied,
    CorrectionConfirmed,
    CorrectionInputs,
    CorrectionProposed,
    CorrectionRejected,
    CorrectionSource,
    DeviationEstimate,
    Event,
    HeadingOutput,
    Mode,
    OperatorAction,
    OperatorActionEvent,
    Override,
    Reject,
    Result,
    Role,
    StateChanged,
)
from app.engine.magnetic import (
    Date,
    MagneticModel,
    VariationSelector,
    date_of_unix,
    parse_date,
)
from app.geodesy import Method
from app.nmea.sentences import (
    GGA,
    GLL,
    GNS,
    HDG,
    HDM,
    HDT,
    PSATS,
    RMC,
    THS,
    VTG,
    XDR,
    ParseResult,
    Rejected,
    Unknown,
)
from app.satellites import DEFAULT_SATELLITE, Satellite, is_other_satellite

# --------------------------------------------------------------------------------------------
# Thresholds

# integer settings: (lowest, highest) allowed
_SCATTER_RESULTS: Final = 21  # windows (results) the step tests' scatter is taken over

_INT_FIELDS: Final[dict[str, tuple[int, int]]] = {
    "window_samples": (2, 2**31),
    "results_required": (1, 2**31),
    "max_pointing_spikes": (0, 2**31),
    "deviation_min_samples": (5, 2**31),
    "deviation_min_quadrants": (1, 4),
    "deviation_min_headings": (5, 36),
    "protection_max_results": (1, 2**31),
    "resume_samples": (1, 2**31),
}


@dataclass(frozen=True, slots=True)
class EngineConfig:
    """Every threshold of the procedure and the gates; defaults are the published values."""

    # the published procedure
    window_samples: int = 10
    window_tolerance_deg: float = 0.3
    results_required: int = 3
    result_tolerance_deg: float = 0.3
    # safety gates
    fix_max_age_s: float = 5.0
    max_sog_kn: float = 1.0
    max_drift_m: float = 30.0
    max_compass_spread_deg: float = 2.0
    settle_s: float = 10.0
    max_elevation_error_deg: float = 1.0
    max_correction_deg: float = 25.0
    # continuous monitoring and staleness
    follow_threshold_deg: float = 0.5
    # auto approval: a confirming correction further than this from the applied one replaces it
    # quietly (a refinement, no alarm): the newest three agreeing results are the best estimate
    refine_threshold_deg: float = 0.1
    # a window whose compass means of the first and second half differ by more than this (or
    # than 4 standard errors, if larger) straddles a compass step: discarded, not a result
    compass_step_deg: float = 0.15
    # a full window whose spread fails only because of this many isolated samples (each beyond
    # the tolerance from the mean of the others, which are within it) drops them and waits for
    # the next samples instead of sliding on; 0: the published behaviour (the window slides)
    max_pointing_spikes: int = 1
    # a result further than this (or 4 standard errors of the difference, if larger) from one
    # held before it is a suspect step; when the next result agrees with it and not with those
    # before, the error changed between them: the older ones drop out
    result_step_deg: float = 0.15
    max_correction_age_s: float = 3600.0
    compass_timeout_s: float = 2.0
    acu_gap_s: float = 5.0
    # magnetic variation
    variation_hold_s: float = 300.0
    wmm_date: str | None = None  # "YYYY-MM-DD" for logs whose times are not UNIX time
    # uncertainty model (see docs/engine.md)
    pointing_uncertainty_deg: float = 0.1
    stale_uncertainty_deg: float = 1.0
    uncorrected_uncertainty_deg: float = 5.0
    override_uncertainty_deg: float = 1.0
    # the learned deviation curve (app/engine/deviation.py; the caller fits, the engine uses)
    deviation_max_age_days: float = 365.0  # older samples are left out of the fit
    deviation_min_samples: int = 5
    deviation_min_quadrants: int = 3
    deviation_max_condition: float = 10.0  # of the fit's design matrix
    deviation_max_rms_deg: float = 0.5  # residual standard error of a good curve
    # attitude (XDR pitch/roll): older than this, the vehicle is taken as level
    attitude_max_age_s: float = 2.0
    # the protection level (99 %, app/engine/protection.py, docs/engine.md "Protection level")
    assumed_tilt_deg: float = 0.2  # unknown tilt without attitude: error ≤ this × tan(el)
    attitude_accuracy_deg: float = 0.05  # the attitude source's own error, × tan(el)
    max_level_elevation_deg: float = 75.0  # above, without attitude: no satellite verification
    max_protection_deg: float = 0.6  # a wider correction is not applied / confirmed: measure on
    protection_max_results: int = 30  # results a correction may be taken over while measuring on
    deviation_min_headings: int = 8  # distinct 10° headings of a good deviation curve
    # the evidence model (app/engine/evidence.py, docs/engine.md "Evidence model")
    hold_s: float = 60.0  # after a loss of evidence a verified correction is held this long
    pointing_jump_deg: float = 0.5  # an ACU sample this far from the site's pointing: jumped
    pointing_step_deg: float = 0.25  # a new correction's pointing this far from the applied's
    compass_jump_deg: float = 0.25  # floor of the fast compass test (and of a correction's)
    compass_fast_s: float = 2.0  # span of the fast compass test
    signal_drop: float = 3.0  # a lock this far below the deployment's signal level: suspect
    # after a brief loss (app/engine/evidence.py RESUMABLE), this many ACU samples in a row in
    # line with the site's pointing (window_tolerance_deg), the compass unmoved: verified again
    resume_samples: int = 3

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "wmm_date":
                if v is not None:
                    if not isinstance(v, str):
                        raise ValueError("wmm_date: must be a date YYYY-MM-DD or None")
                    try:
                        parse_date(v)
                    except ValueError:
                        raise ValueError(f"wmm_date {v!r}: not a date YYYY-MM-DD") from None
                continue
            if f.name in _INT_FIELDS:
                low, high = _INT_FIELDS[f.name]
                if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
                    bound = f">= {low}" if high > 10**6 else f"in {low}..{high}"
                    raise ValueError(f"{f.name} {v!r}: must be an integer {bound}")
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{f.name} {v!r}: must be a finite number")
            if f.name in ("settle_s", "assumed_tilt_deg", "attitude_accuracy_deg"):
                if v < 0.0:
                    raise ValueError(f"{f.name} {v!r}: must be >= 0")
            elif v <= 0.0:
                raise ValueError(f"{f.name} {v!r}: must be > 0")
        if self.refine_threshold_deg > self.follow_threshold_deg:
            raise ValueError(
                f"refine_threshold_deg {self.refine_threshold_deg!r}: must not exceed "
                f"follow_threshold_deg ({self.follow_threshold_deg!r})"
            )
        for name in ("window_tolerance_deg", "result_tolerance_deg", "follow_threshold_deg"):
            if getattr(self, name) >= 90.0:
                raise ValueError(f"{name} {getattr(self, name)!r}: must be below 90")
        if self.max_correction_deg > 180.0:
            raise ValueError(f"max_correction_deg {self.max_correction_deg!r}: must be <= 180")
        if self.max_compass_spread_deg >= 180.0:
            raise ValueError(
                f"max_compass_spread_deg {self.max_compass_spread_deg!r}: must be below 180"
            )
        if self.max_level_elevation_deg > 90.0:
            raise ValueError(
                f"max_level_elevation_deg {self.max_level_elevation_deg!r}: must be <= 90"
            )
        if self.protection_max_results < self.results_required:
            raise ValueError(
                f"protection_max_results {self.protection_max_results!r}: must be >= "
                f"results_required ({self.results_required!r})"
            )
        if self.deviation_max_condition < 1.0:
            raise ValueError(
                f"deviation_max_condition {self.deviation_max_condition!r}: must be >= 1"
            )

    def evidence_limits(self) -> _evidence.EvidenceLimits:
        """The thresholds of the evidence model, for :class:`app.engine.evidence.Evidence`."""
        return _evidence.EvidenceLimits(
            hold_s=self.hold_s,
            pointing_jump_deg=self.pointing_jump_deg,
            pointing_step_deg=self.pointing_step_deg,
            compass_jump_deg=self.compass_jump_deg,
            compass_fast_s=self.compass_fast_s,
            signal_drop=self.signal_drop,
            max_drift_m=self.max_drift_m,
            resume_samples=self.resume_samples,
            resume_tolerance_deg=self.window_tolerance_deg,
        )

    def deviation_limits(self) -> FitLimits:
        """The thresholds of a good deviation curve, for :func:`app.engine.deviation.fit`."""
        return FitLimits(
            min_samples=self.deviation_min_samples,
            min_quadrants=self.deviation_min_quadrants,
            max_condition=self.deviation_max_condition,
            max_rms_deg=self.deviation_max_rms_deg,
            min_headings=self.deviation_min_headings,
        )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> EngineConfig:
        """Build from a mapping (e.g. a TOML ``[engine]`` table). ValueError naming an unknown
        key or a bad value. Integers are accepted where a float is expected."""
        known = {f.name: f for f in fields(cls)}
        for key in values:
            if key not in known:
                raise ValueError(f"unknown engine setting {key!r}")
        kwargs: dict[str, Any] = {}
        for key, v in values.items():
            if known[key].type == "float" and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)
            elif key == "wmm_date" and type(v) is _dt.date:  # a TOML date
                v = v.isoformat()
            kwargs[key] = v
        return cls(**kwargs)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# --------------------------------------------------------------------------------------------
# Gates and alarms: keys and plain-language reasons

GATES: Final[dict[str, str]] = {
    "acu_silent": "no status from the satellite antenna controller (ACU)",
    "acu_not_tracking": "the satellite antenna is not tracking",
    "acu_not_locked": "the antenna is tracking but the tuner/modem has no lock",
    "wrong_satellite": "the antenna is on another satellite than the configured one",
    "no_pointing": "the ACU status carries no antenna azimuth",
    "no_fix": "no valid GPS position fix",
    "fix_stale": "the GPS fix is older than {fix_max_age_s:g} s",
    "moving_sog": "the vehicle is moving (speed over ground above {max_sog_kn:g} kn)",
    "moving_drift": "the vehicle is moving (position drifted more than {max_drift_m:g} m)",
    "moving_compass": "the heading is changing (compass spread in the window above "
    "{max_compass_spread_deg:g}°)",
    "settling": "waiting for {settle_s:g} s without motion before a window may start",
    "elevation_mismatch": "the antenna elevation differs from the satellite's expected elevation "
    "by more than {max_elevation_error_deg:g}°",
    "no_compass": "no valid compass heading",
    "no_variation": "a magnetic compass heading with no variation (none in the sentence, no "
    "RMC, no position or date for the magnetic model)",
    "acu_gap": "the ACU status stream paused longer than {acu_gap_s:g} s",
    "reference_failed": "the reference azimuth could not be computed at this position",
    "pointing_spread": "the pointing samples spread beyond ±{window_tolerance_deg:g}°: the "
    "window slides on",
    "pointing_spike": "an isolated pointing sample lay beyond ±{window_tolerance_deg:g}° of "
    "the others' mean: dropped from the window, which waits for the next sample",
    "result_step": "the results stepped by more than {result_step_deg:g}° (or 4 standard "
    "errors), confirmed by the next result: the results from before the step are dropped",
    "result_spread": "the results spread beyond ±{result_tolerance_deg:g}°: the oldest result "
    "is dropped",
    "correction_too_large": "the correction exceeds ±{max_correction_deg:g}°: only proposed",
    "compass_step": "the compass shifted inside the window (more than {compass_step_deg:g}° "
    "between its halves): the window restarts",
    "attitude_changed": "the vehicle attitude (pitch/roll) appeared or went stale: the "
    "pointing window restarts",
    "attitude_invalid": "the reported pitch/roll cannot place the antenna at the satellite's "
    "elevation",
    "elevation_too_high": "satellite too high for a level assumption: elevation above "
    "{max_level_elevation_deg:g}°; an attitude source is needed",
    "protection_wide": "the correction's protection level is wider than "
    "{max_protection_deg:g}°: not applied, measuring on",
    "pointing_jump": "the antenna pointing jumped while the compass held: waiting for a fresh "
    "acquisition (the ACU searches and locks again) and a window in line with this site's "
    "pointing",
    "weak_signal": "the antenna's signal is more than {signal_drop:g} below this deployment's "
    "level: no result from it",
    "compass_jump": "the compass heading stepped (fast compass test, {compass_fast_s:g} s "
    "against the last window): not verified until the next correction",
    "identity_changed": "the ACU reports a changed satellite identity: the window restarts",
    "moving_turned": "the vehicle turned in place (compass and pointing moved together)",
}
# the same with the measured values, when the engine has them
_GATE_DETAILS: Final[dict[str, str]] = {
    "elevation_too_high": "satellite too high for a level assumption: elevation "
    "{elevation_deg:.1f}° above {max_level_elevation_deg:g}°; an attitude source is needed",
    "protection_wide": "the correction's protection level ±{protection_deg:.2f}° is wider than "
    "{max_protection_deg:g}°: not applied, measuring on",
}

ALARMS: Final[dict[str, str]] = {
    "compass_disturbed": "the compass error changed by more than {follow_threshold_deg:g}° "
    "while the vehicle stood",
    "correction_too_large": "a measured correction exceeds ±{max_correction_deg:g}°",
    "wrong_satellite": "the antenna tracks another satellite than the configured one",
    "elevation_mismatch": "the antenna elevation does not match the configured satellite",
    "no_fix": "the antenna tracks but there is no valid GPS fix",
    "compass_lost": "no valid compass heading",
    "pointing_jump": "the antenna re-pointed: not applied",
    "weak_signal": "the antenna's signal is well below this deployment's level",
    "satellite_lost": "no satellite evidence for more than {hold_s:g} s: the held correction is "
    "no longer satellite-verified",
}
LATCHED_ALARMS: Final = frozenset({"compass_disturbed", "correction_too_large", "pointing_jump"})

MOVING_GATES: Final = frozenset({"moving_sog", "moving_drift", "moving_compass", "moving_turned"})

STALE_REASONS: Final[dict[str, str]] = {
    "moved": "the vehicle moved since the correction was measured",
    "compass_jump": "the compass heading jumped while the vehicle stood",
    "disagrees": "new results disagree with the applied correction",
    "aged": "the correction was last verified more than {max_correction_age_s:g} s ago",
    "restored": "restored after a restart, not yet confirmed by the satellite",
    "estimated": "estimated from the learned deviation curve, not yet verified by the satellite",
    "lost": "the satellite evidence was lost more than {hold_s:g} s ago",
    "repointed": "the antenna re-pointed: waiting for a fresh acquisition",
}


def gate_text(key: str, config: EngineConfig, values: Mapping[str, Any] | None = None) -> str:
    if values and key in _GATE_DETAILS:
        try:
            return _GATE_DETAILS[key].format(**config.as_dict(), **values)
        except (KeyError, ValueError):
            pass
    return GATES.get(key, key).format(**config.as_dict())


def _alarm_text(key: str, config: EngineConfig) -> str:
    return ALARMS.get(key, key).format(**config.as_dict())


def _stale_text(key: str, config: EngineConfig) -> str:
    return STALE_REASONS.get(key, key).format(**config.as_dict())


# --------------------------------------------------------------------------------------------
# Procedure steps (derived from the state, first match wins) and the decision table

Step = Literal["moving", "settling", "awaiting_approval", "waiting", "monitoring", "measuring"]
STEPS: Final[tuple[tuple[Step, str], ...]] = (
    ("moving", "the vehicle is moving: no measurement"),
    ("settling", "the vehicle stopped: waiting before the first window"),
    ("awaiting_approval", "a correction waits for an operator"),
    ("waiting", "a gate blocks the pointing window"),
    ("monitoring", "a verified correction is in use; measuring continues"),
    ("measuring", "filling pointing windows and collecting results"),
)

Decision = Literal["confirm", "propose_too_large", "propose_override", "fresh", "disturbed"]
# (condition, decision, what happens); evaluated top to bottom by Engine._decide.
DECISIONS: Final[tuple[tuple[str, Decision, str], ...]] = (
    (
        "|c - applied| <= follow_threshold_deg, same deployment, not an override",
        "confirm",
        "applied correction verified: mode A; with auto approval and |c - applied| > "
        "refine_threshold_deg, c replaces it (refined, no alarm)",
    ),
    ("|c| > max_correction_deg", "propose_too_large", "propose; alarm correction_too_large"),
    ("an override is in force", "propose_override", "propose"),
    (
        "nothing applied in this deployment (an estimate from the deviation curve counts as "
        "nothing)",
        "fresh",
        "apply (auto) / propose (manual)",
    ),
    (
        "otherwise (and the evidence says the compass moved; a pointing move is rejected: "
        "app/engine/evidence.py)",
        "disturbed",
        "alarm compass_disturbed; apply (auto) / propose (manual)",
    ),
)

_METHOD_UNCERTAINTY_DEG: Final[dict[str, float]] = {
    # systematic error of the reference azimuth as a pointing azimuth (docs/geodesy.md): the
    # look angle is the geometry itself; the geodesic/sphere azimuths to the sub-satellite
    # point differ from it by up to ~0.1° at mid latitudes.
    "look": 0.01,
    "geodesic": 0.1,
    "vincenty": 0.1,
    "sphere": 0.1,
}

_M_PER_DEG_LAT = 111_132.0
_M_PER_DEG_LON_EQ = 111_320.0
_INF = math.inf
_MOVING_HOLD_S = 3.0  # motion evidence this recent: the step shows "moving", not "settling"


# --------------------------------------------------------------------------------------------
# Internal records


@dataclass(slots=True)
class _Applied:
    id: int
    value_deg: float
    source: CorrectionSource
    t_applied: float
    t_verified: float
    deployment: int
    stale: str | None  # key of STALE_REASONS, None while fresh
    uncertainty_deg: float  # of the correction itself
    inputs: CorrectionInputs | None
    estimate: DeviationEstimate | None = None
    bias_deg: float = 0.0  # the bias bound inside uncertainty_deg (app/engine/protection.py)


@dataclass(slots=True)
class _Proposal:
    id: int
    t: float
    value_deg: float
    inputs: CorrectionInputs
    reason: str
    deployment: int


@dataclass(slots=True)
class _Alarm:
    key: str
    t: float
    message: str
    acknowledged: bool = False
    acknowledged_by: str | None = None


@dataclass(frozen=True, slots=True)
class EngineState:
    """Everything the console shows, as of the last event fed."""

    t: float | None
    heading_raw_deg: float | None
    heading_deg: float | None
    correction_deg: float | None
    correction_id: int | None
    mode: Mode
    uncertainty_deg: float | None
    step: str
    step_text: str
    gate: str | None
    gate_text: str | None
    window_fill: int
    window_size: int
    results: tuple[float, ...]
    results_required: int
    gate_counts: dict[str, int]
    applied: dict[str, Any] | None
    proposal: dict[str, Any] | None
    alarms: tuple[dict[str, Any], ...]
    position: dict[str, Any] | None
    acu: dict[str, Any] | None
    compass: dict[str, Any]
    satellite: dict[str, object]
    method: str
    approval: str
    deployment: int
    counts: dict[str, int]
    rejected_by_reason: dict[str, int]
    last_result: Result | None
    deviation: dict[str, Any] | None = None  # the curve in use (summary), None: none given
    attitude: dict[str, Any] | None = None  # last pitch/roll and whether they are fresh
    # the output's reason (app/engine/evidence.py REASONS), its words and since when
    reason: str = "raw"
    reason_text: str = ""
    since_t: float | None = None
    evidence: dict[str, Any] | None = None  # the evidence model's baseline and loss

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Result):
                v = {g.name: getattr(v, g.name) for g in fields(v)}
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out


def _scatter(diffs: deque[float]) -> float:
    """The standard deviation of a difference, from the last |differences| at this site (their
    median / 0.6745, robust to a few real steps among them); 0.0 before there are 3."""
    return statistics.median(diffs) / 0.6745 if len(diffs) >= 3 else 0.0


_first = itemgetter(0)
_second = itemgetter(1)


def _circ_mean_spread(values: list[float]) -> tuple[float, float]:
    """(circular mean in [0, 360), largest deviation from it); values must not cancel out."""
    rs = list(map(math.radians, values))
    return _mean_spread_of(values, sum(map(math.sin, rs)), sum(map(math.cos, rs)))


def _mean_spread_of(values: list[float], s: float, c: float) -> tuple[float, float]:
    """(circular mean, largest deviation from it) of ``values`` given their sums of sines and
    cosines."""
    if math.hypot(s, c) < 1e-9 * len(values):
        return 0.0, 180.0
    m = _wrap360(math.degrees(math.atan2(s, c)))
    spread = max(abs((v - m + 180.0) % 360.0 - 180.0) for v in values)
    return m, spread


def _circ_halves(
    samples: deque[tuple[float, float]], arc: _Arc
) -> tuple[float, float, tuple[float, int, int] | None]:
    """Circular mean and spread of the headings of ``samples`` ((t, heading), t ascending), and,
    when each half of the time span holds at least 4 samples, (|difference of the two halves'
    circular means|, samples in the first half, in the second). One pass of sines and cosines
    serves both. ``arc`` holds the same headings: its lowest and highest deviation give the
    spread without another pass (exact for the small arcs a window admits)."""
    values = list(map(_second, samples))
    rs = list(map(math.radians, values))
    sins = list(map(math.sin, rs))
    coss = list(map(math.cos, rs))
    s, c = sum(sins), sum(coss)
    n = len(values)
    if arc.n == n and n and math.hypot(s, c) >= 1e-9 * n and arc.hi - arc.lo < 90.0:
        mean = _wrap360(math.degrees(math.atan2(s, c)))
        off = _wrap180(mean - arc.anchor)
        spread = max(arc.hi - off, off - arc.lo)
    else:
        mean, spread = _mean_spread_of(values, s, c)
    if n < 8:
        return mean, spread, None
    # first sample of the second half
    k = bisect_left(samples, (samples[0][0] + samples[-1][0]) / 2.0, key=_first)
    if k < 4 or n - k < 4:
        return mean, spread, None
    s1, c1 = sum(sins[:k]), sum(coss[:k])
    s2, c2 = s - s1, c - c1
    if math.hypot(s1, c1) < 1e-9 * k or math.hypot(s2, c2) < 1e-9 * (n - k):
        return mean, spread, (180.0, k, n - k)
    diff = abs(_wrap180(math.degrees(math.atan2(s1, c1) - math.atan2(s2, c2))))
    return mean, spread, (diff, k, n - k)


class _Arc:
    """Angles that lie in a small arc, with O(1) running statistics.

    Each angle is kept as its deviation from the first one, unwrapped (359.9° and 0.1° are 0.2°
    apart). Mean and spread (largest deviation from the mean) come from running sums and the
    running lowest and highest deviation: O(1) per sample, for the per-sample gates. The
    result of a window uses the exact circular mean and spread of its samples instead.
    """

    __slots__ = ("anchor", "hi", "lo", "n", "sd", "sd2")

    def __init__(self) -> None:
        self.anchor = 0.0
        self.n = 0
        self.sd = self.sd2 = self.lo = self.hi = 0.0

    def clear(self) -> None:
        self.n = 0

    def add(self, a: float) -> None:
        if self.n == 0:
            self.anchor = a
            self.n = 1
            self.sd = self.sd2 = self.lo = self.hi = 0.0
            return
        d = a - self.anchor
        if d > 180.0:
            d -= 360.0
        elif d < -180.0:
            d += 360.0
        self.n += 1
        self.sd += d
        self.sd2 += d * d
        if d < self.lo:
            self.lo = d
        elif d > self.hi:
            self.hi = d

    def rebuild(self, angles: Iterable[float]) -> None:
        self.n = 0
        for a in angles:
            self.add(a)

    def mean(self) -> float:
        """The first angle plus the mean deviation: within 1e-4° of the circular mean while the
        deviations stay within the gates (±2°); the results themselves use the exact
        circular mean (:func:`_circ_mean_spread`), computed once per window."""
        return _wrap360(self.anchor + self.sd / self.n)

    def spread(self) -> float:
        m = self.sd / self.n
        return max(self.hi - m, m - self.lo)

    def rms(self) -> float:
        """Standard deviation about the mean (n - 1 in the denominator)."""
        n = self.n
        if n < 2:
            return 0.0
        m = self.sd / n
        return math.sqrt(max(0.0, self.sd2 - n * m * m) / (n - 1))


def _wrap360(a: float) -> float:
    r = a % 360.0
    return 0.0 if r >= 360.0 else r  # -1e-17 % 360 is exactly 360.0 in floating point


def _wrap180(a: float) -> float:
    r = (a + 180.0) % 360.0 - 180.0
    return 180.0 if r == -180.0 else r


# --------------------------------------------------------------------------------------------
# The engine


class Engine:
    """The correction engine. Drive it with :meth:`feed`, :meth:`operator` and :meth:`tick`;
    read it with :meth:`snapshot`. Every call returns the events it caused, in order."""

    def __init__(
        self,
        config: EngineConfig | None = None,
        satellite: Satellite = DEFAULT_SATELLITE,
        method: Method = "look",
        approval: Approval = "auto",
        *,
        next_id: int = 1,
        magnetic: MagneticModel | None = None,
        emit_headings: bool = True,
    ) -> None:
        self.config = config if config is not None else EngineConfig()
        if not isinstance(self.config, EngineConfig):
            raise TypeError("config must be an EngineConfig")
        self._check_method(method)
        self._check_approval(approval)
        self.satellite = satellite
        self.method: Method = method
        self.approval: Approval = approval
        self._next_id = int(next_id)
        # False: compass samples update the state but return no HeadingOutput (batch replays
        # that only want corrections and the final state)
        self._emit_headings = emit_headings
        self._magnetic = magnetic if magnetic is not None else MagneticModel()
        self._variation = VariationSelector(self._magnetic, self.config.variation_hold_s)
        self._wmm_date: Date | None = (
            parse_date(self.config.wmm_date) if self.config.wmm_date else None
        )

        # counters
        self._counts: dict[str, int] = {"rejected": 0, "unknown": 0, "ignored": 0, "windows": 0}
        self._role_counts: dict[str, int] = {"compass": 0, "gps": 0, "acu": 0}
        self._rejected_by_reason: dict[str, int] = {}
        self._gate_counts: dict[str, int] = {}

        # compass
        self._heading_raw: float | None = None
        self._compass_t: float | None = None  # last valid compass sample
        self._compass_seen_t: float | None = None  # last compass sentence, valid or not
        self._compass_kind: str | None = None
        self._compass_invalid: str | None = None  # gate key when the last sample was invalid
        self._compass_lost = False
        self._day_key = -1.0
        self._day_date: Date | None = None
        self._cq: deque[tuple[float, float]] = deque()  # compass (t, true heading) in the span
        self._carc = _Arc()  # statistics of the compass samples in _cq

        # gps
        self._fix: tuple[float, float, float, float] | None = None  # (t, lat, lon, alt_m)
        self._alt_m: float = 0.0
        self._sog: tuple[float, float] | None = None  # (t, kn)
        self._rmc_date: Date | None = None
        self._fixq: deque[tuple[float, float, float, float]] = deque()
        self._anchor: tuple[float, float, float] | None = None  # lat, lon, m per ° lon
        self._last_motion_t: float | None = None
        self._last_motion_gate: str | None = None
        self._deployment = 0
        self._moving = False  # between motion evidence and the end of settling
        self._relocating = False  # this motion was seen by the GPS (the deployment ended)

        # acu
        self._acu: PSATS | None = None
        self._acu_t: float | None = None
        # (t, pointing, el, (level az, pitch, roll, shift) or None)
        self._win: deque[
            tuple[float, float, float | None, tuple[float, float, float, float] | None]
        ] = deque()
        self._parc = _Arc()  # statistics of the pointing samples in _win
        # times of the isolated pointing spikes dropped from the open window (those after its
        # first sample count against max_pointing_spikes: a window that slid past one may
        # drop another)
        self._win_spikes: list[float] = []
        self._elev_cache: tuple[float, float, float, float] | None = None
        self._identity_cache: dict[tuple[str | None, float | None], str | None] = {}

        # procedure
        self._results: list[Result] = []
        self._step_suspect: Result | None = None  # a held result apart from those before it
        # |difference| of consecutive results since the vehicle last moved (the last few)
        self._result_diffs: deque[float] = deque(maxlen=_SCATTER_RESULTS)
        self._scatter_prev: Result | None = None  # the last result since the vehicle moved
        # |difference| of the compass means of each window's halves since the vehicle moved
        self._half_diffs: deque[float] = deque(maxlen=_SCATTER_RESULTS)
        self._last_result: Result | None = None
        self._gate: str | None = "acu_silent"  # no ACU status yet
        self._last_gate: str | None = self._gate
        self._applied: _Applied | None = None
        self._proposal: _Proposal | None = None
        self._decided: dict[int, str] = {}  # proposal id -> "applied" | "rejected"
        self._alarms: dict[str, _Alarm] = {}
        self._t: float | None = None
        self._compass_noise_deg = 0.0  # rms of compass samples about their mean, last window
        # per result (by its t_start): the window's compass samples and pointing standard
        # error, for the protection level (app/engine/protection.py)
        self._noise: dict[float, tuple[_protection.WindowStats, float]] = {}
        self._gate_values: dict[str, float] | None = None  # measured values for gate_text
        self._out_key: tuple[Any, ...] | None = None  # what _refresh_output last computed from
        self._ages_at = math.inf  # when the applied correction goes stale by age

        # the learned deviation curve, and whether this deployment still wants an estimate
        self._deviation: DeviationCurve | None = None
        self._estimate_due = True

        # attitude: last (t, degrees) of each; the level conversion of the last ACU sample
        self._pitch: tuple[float, float] | None = None
        self._roll: tuple[float, float] | None = None
        self._level: tuple[float, float, float, float] | None = None  # az, pitch, roll, shift
        self._win_level = False  # the open window's samples are level-frame azimuths

        # the evidence model: the site's baseline, losses, the output's reason
        self._ev = _evidence.Evidence(self.config.evidence_limits())

        # derived output state
        self._out: tuple[float | None, Mode, float | None, int | None] = (None, "E", None, None)
        self._step: Step = "measuring"
        self._mode: Mode = "V"
        self._refresh_output()
        self._mode = self._out[1] if self._heading_raw is not None else "V"
        self._set_reason(0.0)

        self._handlers: dict[str, dict[type, Callable[[float, Any], list[Event]]]] = {
            "compass": {
                HDT: self._on_hdt,
                THS: self._on_ths,
                HDG: self._on_hdg,
                HDM: self._on_hdm,
            },
            "gps": {
                GGA: self._on_gga,
                RMC: self._on_rmc,
                GNS: self._on_gns,
                GLL: self._on_gll,
                VTG: self._on_vtg,
            },
            "acu": {PSATS: self._on_psats, XDR: self._on_xdr},
        }
        self._handlers["compass"][XDR] = self._on_xdr

    # ----------------------------------------------------------------------------------------
    # public API

    def feed(self, t: float, role: Role, sentence: ParseResult) -> list[Event]:
        """One sentence from a source of the given role, received at time ``t``."""
        if not -_INF < t < _INF:  # NaN or infinite: no time, no sample
            self._counts["ignored"] += 1
            return []
        self._t = t
        try:
            handler = self._handlers[role][type(sentence)]
        except KeyError:
            return self._not_a_sample(role, sentence)
        self._role_counts[role] += 1
        return handler(t, sentence)

    def _not_a_sample(self, role: str, sentence: object) -> list[Event]:
        counts = self._counts
        if isinstance(sentence, Rejected):
            counts["rejected"] += 1
            r = sentence.reason
            self._rejected_by_reason[r] = self._rejected_by_reason.get(r, 0) + 1
        elif isinstance(sentence, Unknown):
            counts["unknown"] += 1
        else:
            counts["ignored"] += 1  # a type this role does not send, or an unknown role
        return []

    def tick(self, t: float) -> list[Event]:
        """Clock tick: compass timeout, ACU silence, correction age, end of settling."""
        self._t = t
        events: list[Event] = []
        cfg = self.config
        if (
            not self._compass_lost
            and self._compass_seen_t is not None
            and t - self._compass_seen_t > cfg.compass_timeout_s
        ):
            self._compass_lost = True
            self._heading_raw = None
            self._raise(t, "compass_lost", events)
        if self._win and self._acu_t is not None and t - self._acu_t > cfg.acu_gap_s:
            self._restart_window()
            self._block(t, "acu_silent")
            self._ev.lose(t, "acu_silent")
        elif self._gate is None and (self._acu_t is None or t - self._acu_t > cfg.acu_gap_s):
            self._gate = "acu_silent"
            self._ev.lose(t, "acu_silent")
        self._check_age(t)
        self._update(t, events)
        return events

    def operator(self, t: float, action: OperatorAction) -> list[Event]:
        """Carry out an operator action; raises ActionConflict (409) / ActionInvalid (422)."""
        author = getattr(action, "author", None)
        if not isinstance(author, str) or not author.strip():
            raise ActionInvalid("author_required", "an operator action needs an author")
        self._t = t
        events: list[Event] = []
        if isinstance(action, Accept):
            p = self._pending(action.proposal_id)
            events.append(OperatorActionEvent(t, "accept", author, action.reason, proposal_id=p.id))
            self._proposal = None
            self._decided[p.id] = "applied"
            for key in ("correction_too_large", "compass_disturbed"):
                if key in self._alarms:  # its numbers were this proposal's
                    self._clear_alarm(t, key, "proposal accepted", author, events)
            self._apply(t, p.id, p.value_deg, "satellite", author, action.reason, p.inputs, events)
        elif isinstance(action, Reject):
            reason = self._need_reason(action.reason)
            p = self._pending(action.proposal_id)
            events.append(OperatorActionEvent(t, "reject", author, reason, proposal_id=p.id))
            self._proposal = None
            self._decided[p.id] = "rejected"
            events.append(CorrectionRejected(t, p.id, p.value_deg, author, reason, p.inputs))
            a = self._applied
            if "compass_disturbed" in self._alarms and p.reason == "compass_disturbed":
                kept = f"{a.value_deg:+.2f}° stays in use" if a is not None else "no correction"
                self._raise(
                    t,
                    "compass_disturbed",
                    events,
                    detail=f"{p.value_deg:+.2f}° measured, proposal {p.id} rejected by {author}: "
                    f"{kept} (not verified)",
                )
        elif isinstance(action, Override):
            reason = self._need_reason(action.reason)
            v = action.value_deg
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not math.isfinite(v)
                or not -180.0 < v <= 180.0
            ):
                raise ActionInvalid(
                    "override_out_of_range", f"override {v!r}: must lie in (-180, 180]"
                )
            events.append(OperatorActionEvent(t, "override", author, reason, value_deg=float(v)))
            self._apply(t, self._new_id(), float(v), "override", author, reason, None, events)
        elif isinstance(action, Clear):
            events.append(OperatorActionEvent(t, "clear", author, action.reason))
            self._applied = None
            self._estimate_due = False  # the operator wants the raw compass: no estimate now
            self._ev.reset()  # and a fresh look at this site (ends a pointing-jump block)
        elif isinstance(action, AckAlarm):
            alarm = self._alarms.get(action.alarm)
            if alarm is None:
                raise ActionConflict("no_such_alarm", f"no active alarm {action.alarm!r}")
            events.append(OperatorActionEvent(t, "ack_alarm", author, None, alarm=alarm.key))
            if alarm.key in LATCHED_ALARMS:
                self._clear_alarm(t, alarm.key, "acknowledged", author, events)
            else:
                alarm.acknowledged = True
                alarm.acknowledged_by = author
        else:
            raise ActionInvalid("unknown_action", f"unknown operator action {action!r}")
        self._update(t, events)
        return events

    def heading_now(
        self,
    ) -> tuple[float | None, float | None, float | None, str, float | None, int | None]:
        """``(heading_raw_deg, heading_deg, correction_deg, mode, uncertainty_deg,
        correction_id)`` as :meth:`snapshot` gives them, without building the rest."""
        corr, mode, unc, cid = self._out
        raw = self._heading_raw
        if self._compass_lost or raw is None:
            return None, None, corr, "V", None, cid
        return raw, raw if corr is None else _wrap360(raw + corr), corr, mode, unc, cid

    def snapshot(self) -> EngineState:
        cfg = self.config
        corr, mode, unc, cid = self._out
        raw = self._heading_raw
        if self._compass_lost or raw is None:
            mode, heading, unc = "V", None, None
        else:
            heading = raw if corr is None else _wrap360(raw + corr)
        step = self._step
        a = self._applied
        applied: dict[str, Any] | None = None
        if a is not None:
            applied = {
                "id": a.id,
                "value_deg": a.value_deg,
                "source": a.source,
                "t_applied": a.t_applied,
                "t_verified": a.t_verified,
                "stale": a.stale is not None,
                "stale_reason": a.stale,
                "stale_text": _stale_text(a.stale, cfg) if a.stale else None,
                "uncertainty_deg": a.uncertainty_deg,
                "inputs": a.inputs.as_dict() if a.inputs is not None else None,
                "estimate": a.estimate.as_dict() if a.estimate is not None else None,
            }
        p = self._proposal
        proposal = (
            {
                "id": p.id,
                "t": p.t,
                "value_deg": p.value_deg,
                "reason": p.reason,
                "inputs": p.inputs.as_dict(),
            }
            if p is not None
            else None
        )
        fix = self._fix
        position = None
        if fix is not None:
            position = {
                "t": fix[0],
                "lat": fix[1],
                "lon": fix[2],
                "alt_m": fix[3],
                "sog_kn": self._sog[1] if self._sog is not None else None,
            }
        acu = None
        if self._acu is not None:
            s = self._acu
            acu = {
                "t": self._acu_t,
                "mode": s.mode,
                "locked": s.locked,
                "sat_id": s.sat_id,
                "sat_lon_deg": s.sat_lon_deg,
                "pointing_deg": s.pointing_rel_deg,
                "elevation_deg": s.el_deg,
                "signal": s.signal,
            }
        var = self._variation.current
        return EngineState(
            t=self._t,
            heading_raw_deg=raw if not self._compass_lost else None,
            heading_deg=heading,
            correction_deg=corr,
            correction_id=cid,
            mode=mode,
            uncertainty_deg=unc,
            step=step,
            step_text=dict(STEPS)[step],
            gate=self._gate,
            gate_text=gate_text(self._gate, cfg, self._gate_values) if self._gate else None,
            window_fill=len(self._win),
            window_size=cfg.window_samples,
            results=tuple(r.value_deg for r in self._results),
            results_required=cfg.results_required,
            gate_counts=dict(self._gate_counts),
            applied=applied,
            proposal=proposal,
            alarms=tuple(
                {
                    "alarm": al.key,
                    "t": al.t,
                    "message": al.message,
                    "latched": al.key in LATCHED_ALARMS,
                    "acknowledged": al.acknowledged,
                    "acknowledged_by": al.acknowledged_by,
                }
                for al in self._alarms.values()
            ),
            position=position,
            acu=acu,
            compass={
                "kind": self._compass_kind,
                "t": self._compass_t,
                "variation_deg": var.value_deg if var is not None else None,
                "variation_source": var.source if var is not None else None,
                "variation_uncertainty_deg": var.uncertainty_deg if var is not None else None,
                "invalid_reason": self._compass_invalid,
            },
            satellite=self.satellite.as_dict(),
            method=self.method,
            approval=self.approval,
            deployment=self._deployment,
            counts={
                "sentences": sum(self._counts[k] for k in ("rejected", "unknown", "ignored"))
                + sum(self._role_counts.values()),
                **self._counts,
                **self._role_counts,
                "results": self._counts["windows"],
            },
            rejected_by_reason=dict(self._rejected_by_reason),
            last_result=self._last_result,
            deviation=self._deviation.as_dict() if self._deviation is not None else None,
            attitude=self._attitude_dict(),
            reason="invalid" if mode == "V" else self._ev.reason,
            reason_text=(
                _evidence.reason_text("invalid", None) if mode == "V" else self._reason_words()
            ),
            since_t=self._ev.since_t,
            evidence=self._evidence_dict(),
        )

    def _evidence_dict(self) -> dict[str, Any]:
        ev = self._ev
        loss = ev.loss
        return {
            "pointing_deg": ev.pointing,
            "compass_deg": ev.compass,
            "signal_level": ev.signal_level,
            "blocked": ev.blocked,
            "fresh_acquisition": ev.fresh,
            "loss": {"key": loss.key, "t": loss.t, "lift": loss.lift} if loss else None,
            "resumes": ev.resumes,
            "compass_cusum_steps": ev.cusum_alarms,
            "undetected_step_deg": ev.undetected_deg,
        }

    def reason_text(self, key: str, since_t: float | None) -> str:
        """Plain words for a heading output's reason: the engine's own (with its cause) when
        it is the current one, else the key's generic words."""
        ev = self._ev
        if key == ev.reason and since_t == ev.since_t:
            return self._reason_words()
        return _evidence.reason_text(key, since_t)

    def _reason_words(self) -> str:
        """The current reason in words, its cause formatted only now (not on every update)."""
        ev = self._ev
        detail = ev.detail
        if ev.reason == "held" and detail is not None:
            detail = _evidence.LOSS_TEXT.get(detail, detail)
        elif ev.reason == "stale" and detail is not None:
            detail = _stale_text(detail, self.config)
        return _evidence.reason_text(ev.reason, ev.since_t, detail)

    def _attitude_dict(self) -> dict[str, Any] | None:
        p, r = self._pitch, self._roll
        if p is None and r is None:
            return None
        t = self._t if self._t is not None else 0.0
        return {
            "pitch_deg": p[1] if p is not None else None,
            "roll_deg": r[1] if r is not None else None,
            "t_pitch": p[0] if p is not None else None,
            "t_roll": r[0] if r is not None else None,
            "fresh": self._attitude_at(t) is not None,
        }

    def set_deviation(self, curve: DeviationCurve | None) -> list[Event]:
        """The learned deviation curve to estimate corrections from (None: none). Only a curve
        of quality good is used. An estimate in force is re-evaluated at once: withdrawn when
        the new curve is not good, replaced when the new one predicts more than 0.05° else."""
        if curve is not None and not isinstance(curve, DeviationCurve):
            raise TypeError("curve must be a DeviationCurve or None")
        self._deviation = curve
        events: list[Event] = []
        a = self._applied
        estimate_in_force = (
            a is not None and a.source == "estimated" and a.deployment == self._deployment
        )
        if estimate_in_force and (curve is None or not curve.good):
            self._applied = None  # the curve it came from is gone: back to the raw compass
        if a is None or estimate_in_force or a.deployment != self._deployment:
            self._estimate_due = True
        t = self._t if self._t is not None else 0.0
        self._update(t, events)
        return events

    # ----------------------------------------------------------------------------------------
    # attitude

    def _on_xdr(self, t: float, s: XDR) -> list[Event]:
        pitch, roll = _attitude.attitude_of(s)
        if pitch is None and roll is None:
            return []  # an XDR of other transducers
        if pitch is not None:
            self._pitch = (t, pitch)
        if roll is not None:
            self._roll = (t, roll)
        return []

    def _attitude_at(self, t: float) -> tuple[float, float] | None:
        """(pitch, roll) when both are fresh at t, else None (the vehicle taken as level)."""
        p, r = self._pitch, self._roll
        if p is None or r is None:
            return None
        age = self.config.attitude_max_age_s
        if t - p[0] > age or t - r[0] > age or p[0] > t + age or r[0] > t + age:
            return None
        return p[1], r[1]

    def set_config(self, config: EngineConfig) -> list[Event]:
        if not isinstance(config, EngineConfig):
            raise TypeError("config must be an EngineConfig")
        self.config = config
        self._ev.set_limits(config.evidence_limits())
        self._variation.hold_s = config.variation_hold_s
        self._wmm_date = parse_date(config.wmm_date) if config.wmm_date else None
        return self._settings_changed()

    def set_satellite(self, satellite: Satellite) -> list[Event]:
        self.satellite = satellite
        return self._settings_changed()

    def set_method(self, method: Method) -> list[Event]:
        self._check_method(method)
        self.method = method
        return self._settings_changed()

    def set_approval(self, approval: Approval) -> list[Event]:
        self._check_approval(approval)
        self.approval = approval
        return self._settings_changed()

    def restore(self, value_deg: float, t_applied: float, correction_id: int) -> list[Event]:
        """Restore the last applied correction after a restart: in use but stale (mode E) until
        new results confirm it (or replace it)."""
        if not (math.isfinite(value_deg) and -180.0 < value_deg <= 180.0):
            raise ValueError(f"value_deg {value_deg!r}: must lie in (-180, 180]")
        self._applied = _Applied(
            id=int(correction_id),
            value_deg=float(value_deg),
            source="restored",
            t_applied=float(t_applied),
            t_verified=float(t_applied),
            deployment=self._deployment,
            stale="restored",
            uncertainty_deg=_protection.one_sigma_level(self.config.stale_uncertainty_deg),
            inputs=None,
        )
        self._next_id = max(self._next_id, int(correction_id) + 1)
        events: list[Event] = []
        self._update(self._t if self._t is not None else float(t_applied), events)
        return events

    def restore_proposal(
        self, proposal_id: int, t: float, value_deg: float, inputs: CorrectionInputs, reason: str
    ) -> list[Event]:
        """Restore the proposal that waited for an operator before a restart: pending again
        (accept / reject as before), in this deployment. No CorrectionProposed: it was
        announced and stored already."""
        if not (math.isfinite(value_deg) and -180.0 < value_deg <= 180.0):
            raise ValueError(f"value_deg {value_deg!r}: must lie in (-180, 180]")
        pid = int(proposal_id)
        self._proposal = _Proposal(
            pid, float(t), float(value_deg), inputs, reason, self._deployment
        )
        self._decided.pop(pid, None)
        self._next_id = max(self._next_id, pid + 1)
        events: list[Event] = []
        self._update(self._t if self._t is not None else float(t), events)
        return events

    def restore_alarm(self, key: str, t: float, message: str) -> list[Event]:
        """Restore an alarm that was neither acknowledged nor cleared before a restart: active
        again, unacknowledged (a latched one until an operator acknowledges it, the others
        until their condition is seen to end). No AlarmRaised: it was raised and stored
        already."""
        if not isinstance(key, str) or not key:
            raise ValueError("an alarm needs a key")
        self._alarms[key] = _Alarm(key, float(t), str(message))
        events: list[Event] = []
        self._update(self._t if self._t is not None else float(t), events)
        return events

    # ----------------------------------------------------------------------------------------
    # compass

    def _on_hdt(self, t: float, s: HDT) -> list[Event]:
        self._compass_kind = "HDT"
        return self._compass(t, s.heading_deg)

    def _on_ths(self, t: float, s: THS) -> list[Event]:
        self._compass_kind = "THS"
        if s.mode == "V" or s.heading_deg is None:
            return self._compass_bad(t, "no_compass")
        return self._compass(t, s.heading_deg)

    def _on_hdg(self, t: float, s: HDG) -> list[Event]:
        self._compass_kind = "HDG"
        dev = s.deviation_deg
        mag = s.heading_deg + dev if dev and -_INF < dev < _INF else s.heading_deg
        var = s.variation_deg
        if var is not None and not -180.0 <= var <= 180.0:  # also NaN
            var = None
        sel = self._variation
        cur = sel.current
        if cur is not None:
            # fast path: the choice cannot change (a window holds it, or the sentence repeats
            # the variation in use)
            if var is not None:
                sel.sentence = (t, var)
                if self._win or (cur.source == "sentence" and cur.value_deg == var):
                    return self._compass(t, mag + cur.value_deg)
            elif self._win:
                return self._compass(t, mag + cur.value_deg)
            elif cur.source == "sentence":
                # no field this time: the sentence's last one stays in use within its hold
                # (what the selector would answer, without the call)
                last = sel.sentence
                if last is not None and t - last[0] <= sel.hold_s and cur.value_deg == last[1]:
                    return self._compass(t, mag + cur.value_deg)
        return self._magnetic_heading(t, mag, var)

    def _on_hdm(self, t: float, s: HDM) -> list[Event]:
        self._compass_kind = "HDM"
        cur = self._variation.current
        if cur is not None and self._win:
            return self._compass(t, s.heading_deg + cur.value_deg)
        return self._magnetic_heading(t, s.heading_deg, None)

    def _magnetic_heading(self, t: float, mag: float, sentence_var: float | None) -> list[Event]:
        v = self._variation.select(
            t, sentence_var, bool(self._win), self._fix_position, lambda: self._date(t)
        )
        if v is None:
            return self._compass_bad(t, "no_variation")
        return self._compass(t, mag + v.value_deg)

    def _fix_position(self) -> tuple[float, float, float] | None:
        fix = self._fix
        return (fix[1], fix[2], fix[3]) if fix is not None else None

    def _date(self, t: float) -> Date | None:
        day = t // 86400.0
        if day == self._day_key:
            d = self._day_date
        else:
            d = date_of_unix(t)
            self._day_key, self._day_date = day, d
        if d is not None:
            return d
        return self._rmc_date if self._rmc_date is not None else self._wmm_date

    def _compass_bad(self, t: float, gate: str) -> list[Event]:
        self._compass_seen_t = t
        self._compass_invalid = gate
        self._heading_raw = None
        events: list[Event] = []
        if not self._compass_lost:
            self._compass_lost = True
            self._raise(t, "compass_lost", events, detail=gate_text(gate, self.config))
            self._update(t, events)
        if self._emit_headings:
            corr, _, _, cid = self._out
            events.append(
                HeadingOutput(
                    t,
                    None,
                    None,
                    corr,
                    "V",
                    None,
                    cid,
                    self._step,
                    self._last_gate,
                    len(self._win),
                    len(self._results),
                    "invalid",
                    self._ev.since_t if self._ev.reason == "invalid" else t,
                )
            )
        return events

    def _compass(self, t: float, heading: float) -> list[Event]:
        if not 0.0 <= heading < 360.0:
            if not math.isfinite(heading):
                return self._compass_bad(t, "no_compass")
            heading = _wrap360(heading)
        self._compass_t = self._compass_seen_t = t
        self._heading_raw = heading
        if self._ev.ref is not None:
            self._ev.add_compass(heading)
        cq = self._cq
        if self._win:
            cq.append((t, heading))
            self._carc.add(heading)
        else:  # only the latest sample matters until a window starts (it rebuilds _carc)
            cq.clear()
            cq.append((t, heading))
        events: list[Event] | None = None
        if t >= self._ev.next_t:  # the fast compass test, against the last window
            jump = self._ev.check_compass(t, self._carc, cq[0][0] if self._win else None)
            if jump is not None:
                events = []
                self._compass_jumped(t, jump, events)
        if self._compass_lost:
            events = events if events is not None else []
            self._compass_lost = False
            self._compass_invalid = None
            self._clear_alarm(t, "compass_lost", "compass heading back", None, events)
            self._update(t, events)
        if t > self._ages_at:
            events = events if events is not None else []
            self._check_age(t)
            self._update(t, events)
        if not self._emit_headings:
            return events if events is not None else []
        corr, mode, unc, cid = self._out
        if corr is None:
            h = heading
        else:
            h = heading + corr
            if h >= 360.0:
                h -= 360.0
            elif h < 0.0:
                h += 360.0
                if h >= 360.0:  # a tiny negative sum rounds to exactly 360.0
                    h = 0.0
        out = HeadingOutput(
            t,
            heading,
            h,
            corr,
            mode,
            unc,
            cid,
            self._step,
            self._last_gate,
            len(self._win),
            len(self._results),
            self._ev.reason,
            self._ev.since_t,
        )
        if events is None:
            return [out]
        events.append(out)
        return events

    # ----------------------------------------------------------------------------------------
    # gps

    def _height(self, alt_m: float | None, geoid_sep_m: float | None) -> None:
        """Ellipsoidal height = altitude above MSL + geoid separation (each when finite)."""
        if alt_m is not None and -_INF < alt_m < _INF:
            sep = geoid_sep_m if geoid_sep_m is not None and -_INF < geoid_sep_m < _INF else 0.0
            self._alt_m = alt_m + sep

    def _on_gga(self, t: float, s: GGA) -> list[Event]:
        self._height(s.alt_m, s.geoid_sep_m)
        if s.quality <= 0 or s.lat_deg is None or s.lon_deg is None:
            return self._gps_update(t)
        return self._on_fix(t, s.lat_deg, s.lon_deg)

    def _on_rmc(self, t: float, s: RMC) -> list[Event]:
        if s.date is not None:
            self._rmc_date = s.date
        if s.variation_deg is not None and -180.0 <= s.variation_deg <= 180.0:
            self._variation.seen_rmc(t, s.variation_deg)
        if not s.valid:
            return self._gps_update(t)
        events: list[Event] = []
        if s.sog_kn is not None and -_INF < s.sog_kn < _INF:
            self._sog = (t, s.sog_kn)
            if s.sog_kn > self.config.max_sog_kn:
                self._motion(t, "moving_sog", events)
        if s.lat_deg is not None and s.lon_deg is not None:
            events.extend(self._on_fix(t, s.lat_deg, s.lon_deg))
        else:
            self._update(t, events)
        return events

    def _on_gns(self, t: float, s: GNS) -> list[Event]:
        self._height(s.alt_m, s.geoid_sep_m)
        if not s.valid or s.lat_deg is None or s.lon_deg is None:
            return self._gps_update(t)
        return self._on_fix(t, s.lat_deg, s.lon_deg)

    def _on_gll(self, t: float, s: GLL) -> list[Event]:
        if not s.valid or s.lat_deg is None or s.lon_deg is None:
            return self._gps_update(t)
        return self._on_fix(t, s.lat_deg, s.lon_deg)

    def _on_vtg(self, t: float, s: VTG) -> list[Event]:
        events: list[Event] = []
        sog = (
            s.sog_kn
            if s.sog_kn is not None
            else (s.sog_kmh / 1.852 if s.sog_kmh is not None else None)
        )
        if sog is not None and -_INF < sog < _INF:
            self._sog = (t, sog)
            if sog > self.config.max_sog_kn:
                self._motion(t, "moving_sog", events)
        self._update(t, events)
        return events

    def _gps_update(self, t: float) -> list[Event]:
        events: list[Event] = []
        self._update(t, events)
        return events

    def _on_fix(self, t: float, lat: float, lon: float) -> list[Event]:
        events: list[Event] = []
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 360.0):
            return events
        alt = self._alt_m
        self._fix = (t, lat, lon, alt)
        if self._win:
            self._fixq.append((t, lat, lon, alt))
        anchor = self._anchor
        if anchor is None:
            self._anchor = (lat, lon, math.cos(math.radians(lat)) * _M_PER_DEG_LON_EQ)
        else:
            dy = (lat - anchor[0]) * _M_PER_DEG_LAT
            dlon = lon - anchor[1]
            if dlon > 180.0:
                dlon -= 360.0
            elif dlon < -180.0:
                dlon += 360.0
            dx = dlon * anchor[2]
            if dx * dx + dy * dy > self.config.max_drift_m**2:
                self._anchor = (lat, lon, math.cos(math.radians(lat)) * _M_PER_DEG_LON_EQ)
                self._motion(t, "moving_drift", events)
        if self._gate == "no_fix" or self._gate == "fix_stale":
            self._alarm_off(t, "no_fix", events)
        if events or self._moving:  # otherwise a fix changes no derived state
            self._update(t, events)
        return events

    def _settled(self) -> None:
        """The vehicle has stood ``settle_s`` since the last motion evidence. Drift is measured
        from here on: the drift check's last point may be up to ``max_drift_m`` behind the
        stop (it moves on only after each drift), and GPS noise there would look like one."""
        self._moving = False
        self._relocating = False
        self._anchor = None  # the next fix, where the vehicle stands

    def _motion(self, t: float, gate: str, events: list[Event]) -> None:
        """Evidence that the vehicle moves (or, for moving_compass, that the heading changed)."""
        self._count(gate)
        first = not self._moving
        self._moving = True
        self._last_motion_t = t
        self._estimate_due = True  # a new heading (or site): a new estimate once it stands
        self._restart_window()
        self._results.clear()
        self._result_diffs.clear()
        self._half_diffs.clear()
        self._scatter_prev = None
        if first or self._gate not in MOVING_GATES:
            self._gate = gate
            self._last_motion_gate = gate
        a = self._applied
        if gate == "moving_compass":
            # the heading changed but the GPS saw no move (yet): the same site, the applied
            # correction stays (stale) and is compared with the next one
            if first and a is not None and a.source != "override" and a.stale is None:
                a.stale = "compass_jump"
            self._ev.compass_changed()
            return
        if self._relocating:
            return  # this motion already ended the deployment
        self._ev.reset()
        # the GPS saw the vehicle move: a new deployment, calibrate afresh
        self._relocating = True
        self._deployment += 1
        self._anchor = None
        self._variation.reset()
        if a is not None and a.source != "override":
            a.stale = "moved"
        p = self._proposal
        if p is not None:
            self._proposal = None
            self._decided[p.id] = "rejected"
            events.append(
                CorrectionRejected(
                    t, p.id, p.value_deg, "engine", "withdrawn: vehicle moved", p.inputs
                )
            )

    # ----------------------------------------------------------------------------------------
    # acu

    def _on_psats(self, t: float, s: PSATS) -> list[Event]:
        events: list[Event] = []
        el, slon = s.el_deg, s.sat_lon_deg
        if (el is not None and not -90.0 <= el <= 90.0) or (
            slon is not None and not -_INF < slon < _INF
        ):  # a non-finite or impossible field is no field
            s = replace(
                s,
                el_deg=el if el is not None and -90.0 <= el <= 90.0 else None,
                sat_lon_deg=slon if slon is not None and -_INF < slon < _INF else None,
            )
        prev_t = self._acu_t
        self._acu = s
        self._acu_t = t
        if self._ev.blocked is not None:
            self._ev.acu_status(s.mode == "T" and s.locked)
        gate = self._acu_gate(t, s, events)
        if gate is not None:
            self._count(gate)
            self._restart_window()
            self._gate = gate
            if gate not in MOVING_GATES and gate != "settling":
                self._ev.lose(t, gate)  # a verified correction is held from here
            self._update(t, events)
            return events
        pointing = s.pointing_rel_deg
        assert pointing is not None  # checked by the gate
        level = self._level
        gate = self._evidence_sample(t, s, pointing % 360.0 if level is None else level[0], events)
        if gate is not None:
            self._update(t, events)
            return events
        win = self._win
        if win and prev_t is not None and t - prev_t > self.config.acu_gap_s:
            self._count("acu_gap")
            self._restart_window()
        if win and (level is not None) != self._win_level:
            self._count("attitude_changed")  # one window, one frame
            self._restart_window()
        if not win:
            self._start_window(t)
            self._win_level = level is not None
        self._gate = None
        p = pointing % 360.0 if level is None else level[0]
        win.append((t, p, s.el_deg, level))
        if len(win) > self.config.window_samples:
            win.popleft()
            self._parc.rebuild(w[1] for w in win)
            self._trim_span(win[0][0])
        else:
            self._parc.add(p)
        if not self._compass_spread_ok(t, events):
            self._update(t, events)
            return events
        if len(win) == self.config.window_samples:
            self._window_full(t, events)
        self._update(t, events)
        return events

    def _acu_gate(self, t: float, s: PSATS, events: list[Event]) -> str | None:
        cfg = self.config
        if self._moving:
            lm = self._last_motion_t
            if lm is not None and t - lm < cfg.settle_s:
                self._alarms_off(t, events)
                if t - lm <= _MOVING_HOLD_S and self._last_motion_gate is not None:
                    return self._last_motion_gate
                return "settling"
            self._settled()
        if s.mode != "T":
            self._alarms_off(t, events)
            return "acu_not_tracking"
        if not s.locked:
            self._alarms_off(t, events)
            return "acu_not_locked"
        key = (s.sat_id, s.sat_lon_deg)
        try:
            other = self._identity_cache[key]
        except KeyError:
            other = is_other_satellite(self.satellite, s.sat_id, s.sat_lon_deg)
            if len(self._identity_cache) > 64:
                self._identity_cache.clear()
            self._identity_cache[key] = other
        if other is not None:
            self._raise(t, "wrong_satellite", events, detail=other)
            return "wrong_satellite"
        if self._alarms:
            self._alarm_off(t, "wrong_satellite", events)
        pointing = s.pointing_rel_deg
        if pointing is None or not math.isfinite(pointing):
            return "no_pointing"
        fix = self._fix
        if fix is None:
            self._raise(t, "no_fix", events)
            return "no_fix"
        if t - fix[0] > cfg.fix_max_age_s:
            self._raise(t, "no_fix", events)
            return "fix_stale"
        if self._alarms:
            self._alarm_off(t, "no_fix", events)
        att = self._attitude_at(t)
        self._level = None
        deck_el: float | None = None
        sat_el = self._expected_elevation(fix)
        if att is None and sat_el > cfg.max_level_elevation_deg:
            # tilt × tan(el) unbounded enough that a level assumption verifies nothing
            self._gate_values = {"elevation_deg": sat_el}
            return "elevation_too_high"
        if att is not None:
            lp = _attitude.level_pointing(pointing % 360.0, sat_el, att[0], att[1])
            if lp is None:
                return "attitude_invalid"
            deck_el = lp[1]
            self._level = (lp[0], att[0], att[1], _wrap180(lp[0] - pointing))
        if s.el_deg is not None:
            # with attitude, the ACU's elevation (above the deck) against the deck elevation
            # that the satellite's look-angle elevation implies at this azimuth
            expected = sat_el if deck_el is None else deck_el
            if abs(s.el_deg - expected) > cfg.max_elevation_error_deg:
                self._raise(
                    t,
                    "elevation_mismatch",
                    events,
                    detail=f"ACU reports {s.el_deg:.1f}°, expected {expected:.1f}°",
                )
                return "elevation_mismatch"
        if self._alarms:
            self._alarm_off(t, "elevation_mismatch", events)
        if self._compass_lost or self._heading_raw is None:
            return self._compass_invalid or "no_compass"
        ct = self._compass_t
        if ct is None or t - ct > cfg.compass_timeout_s:
            return "no_compass"
        return None

    def _alarms_off(self, t: float, events: list[Event]) -> None:
        """The ACU is not (usably) tracking: its satellite/elevation/fix alarms end."""
        if self._alarms:
            for key in ("wrong_satellite", "elevation_mismatch", "no_fix"):
                self._alarm_off(t, key, events)

    def _expected_elevation(self, fix: tuple[float, float, float, float]) -> float:
        """Look-angle elevation at the fix, cached per ~100 m (it changes by ~0.001° there)."""
        c = self._elev_cache
        lat, lon = fix[1], fix[2]
        if c is not None and abs(c[0] - lat) < 1e-3 and abs(c[1] - lon) < 1e-3:
            return c[3]
        el = geodesy.expected_elevation(lat, lon, self.satellite.lon_deg, fix[3])
        self._elev_cache = (lat, lon, self.satellite.lon_deg, el)
        return el

    def _start_window(self, t: float) -> None:
        cq = self._cq
        while cq and cq[0][0] < t:
            cq.popleft()
        self._carc.rebuild(h for _, h in cq)
        self._fixq.clear()
        fix = self._fix
        if fix is not None:
            self._fixq.append(fix)

    def _trim_span(self, t0: float) -> None:
        cq = self._cq
        if cq and cq[0][0] < t0:
            while cq and cq[0][0] < t0:
                cq.popleft()
            self._carc.rebuild(h for _, h in cq)
        fq = self._fixq
        # keep the last fix at or before t0: it is the position at the window's start
        while len(fq) > 1 and fq[1][0] <= t0:
            fq.popleft()

    def _restart_window(self) -> None:
        self._win.clear()
        self._win_spikes.clear()
        self._parc.n = 0
        self._cq.clear()
        self._carc.n = 0
        self._fixq.clear()

    def _compass_stepped(self, halves: tuple[float, int, int] | None) -> bool:
        """True when the compass means of the window's first and second halves (in time)
        differ by more than chance allows: max(compass_step_deg, 4 standard deviations of the
        difference). The standard deviation is the larger of the samples' own (their rms, as
        if independent) and the scatter of the last windows' half differences at this site
        (median / 0.6745, once there are 3): a compass whose noise is correlated over seconds,
        or that wanders slowly, differs between halves more than its rms shows, and that is
        no step. ``halves`` is from :func:`_circ_halves`."""
        if halves is None:
            return False
        diff, n1, n2 = halves
        sd = max(self._carc.rms() * math.sqrt(1.0 / n1 + 1.0 / n2), _scatter(self._half_diffs))
        self._half_diffs.append(diff)
        return diff > max(self.config.compass_step_deg, 4.0 * sd)

    def _compass_spread_ok(self, t: float, events: list[Event]) -> bool:
        """Motion check on the compass samples of the window so far (exact, O(1))."""
        if self._carc.n > 1 and self._carc.spread() > self.config.max_compass_spread_deg:
            self._motion(t, "moving_compass", events)
            return False
        return True

    def _drop_spike(self) -> bool:
        """Drop the full window's one sample farthest from the mean of the others when those
        others are within the tolerance of their own mean and it is beyond it (an isolated
        pointing spike), at most ``max_pointing_spikes`` per window and always fewer than half
        of its samples. True if one was dropped."""
        cfg = self.config
        win = self._win
        t0 = win[0][0]
        spikes = self._win_spikes
        if spikes and spikes[0] < t0:
            spikes[:] = [ts for ts in spikes if ts >= t0]
        if len(spikes) >= min(cfg.max_pointing_spikes, (cfg.window_samples - 1) // 2):
            return False
        values = [w[1] for w in win]
        m, _ = _circ_mean_spread(values)
        i = max(range(len(values)), key=lambda k: abs(_wrap180(values[k] - m)))
        others = values[:i] + values[i + 1 :]
        m_others, spread_others = _circ_mean_spread(others)
        if spread_others > cfg.window_tolerance_deg:
            return False
        if abs(_wrap180(values[i] - m_others)) <= cfg.window_tolerance_deg:
            return False  # not isolated: the spread is the samples', not one spike's
        spikes.append(win[i][0])
        del win[i]
        self._parc.rebuild(others)
        if i == 0:
            self._trim_span(win[0][0])
        return True

    def _apart(self, a: Result, b: Result) -> bool:
        """The two results differ by more than max(result_step_deg, 4 standard deviations of
        the difference): not the same error measured twice. The standard deviation is the
        larger of the two windows' standard errors (independent samples) and the scatter of
        the last consecutive results at this site (median |difference| / 0.6745, once there
        are 3): a compass whose noise is correlated over seconds wanders from window to window
        more than its samples' rms shows, and that wander is no step."""
        sd = max(
            math.hypot(a.standard_error_deg, b.standard_error_deg), _scatter(self._result_diffs)
        )
        limit = max(self.config.result_step_deg, 4.0 * sd)
        return abs(_wrap180(a.value_deg - b.value_deg)) > limit

    def _weigh_step(self, new: Result) -> bool:
        """Whether the error changed between the held results and ``new``. A new result apart
        from a held one is a *suspect*: no correction is decided on it, and the next result
        tells. If that one agrees with the suspect and not with the results before it (or
        with both, but is nearer the suspect), the error stepped: those are dropped (counter
        ``result_step``), so no correction averages across the change. If it agrees with the
        results before the suspect (and is nearer them), the suspect was a wander and the
        published ±tolerance test decides as usual. True: hold the decision (``new`` is the
        suspect now)."""
        results = self._results
        suspect, self._step_suspect = self._step_suspect, None
        k = next((i for i, r in enumerate(results) if r is suspect), None)
        if k is not None:
            before = results[:k]
            apart_before = any(self._apart(new, r) for r in before)
            if not self._apart(new, results[k]) and (
                apart_before
                # agreeing with both (a window that straddled the step lies between the
                # levels): the nearer side tells
                or abs(_wrap180(new.value_deg - results[k].value_deg))
                < min(abs(_wrap180(new.value_deg - r.value_deg)) for r in before)
            ):
                self._count("result_step")
                del results[:k]
                self._end_verified("compass_jump")  # the error changed: not verified now
                return False
            if not apart_before:
                return False  # the suspect was a wander
        if any(self._apart(new, r) for r in results):
            self._step_suspect = new
            return True
        return False

    def _window_full(self, t: float, events: list[Event]) -> None:
        cfg = self.config
        win = self._win
        parc = self._parc
        spread = parc.spread()
        if spread <= cfg.window_tolerance_deg:
            pointing, spread = _circ_mean_spread([w[1] for w in win])  # exact, once per window
        if spread > cfg.window_tolerance_deg:
            if self._drop_spike():
                self._count("pointing_spike")
            else:
                self._count("pointing_spread")
            return  # slides on (or refills) with the next sample
        t0, t1 = win[0][0], win[-1][0]
        carc = self._carc  # the compass samples since t0 (the span is trimmed to it)
        if carc.n == 0:
            self._count("no_compass")
            self._restart_window()
            self._gate = "no_compass"
            return
        compass, cspread, halves = _circ_halves(self._cq, carc)
        if cspread > cfg.max_compass_spread_deg:
            self._motion(t, "moving_compass", events)
            return
        if self._compass_stepped(halves):
            # the compass shifted inside the window (the radar powering up): a result from
            # it would mix two compass errors; start a clean window after the step
            self._count("compass_step")
            self._restart_window()
            self._results.clear()  # results from before the step measured another error
            self._end_verified("compass_jump")  # a step test saw it: no longer verified
            return
        fixes = [f for f in self._fixq if f[0] <= t1] or ([self._fix] if self._fix else [])
        assert fixes
        lon0 = fixes[0][2]
        lat = sum(f[1] for f in fixes) / len(fixes)
        lon = geodesy.wrap180(lon0 + sum(_wrap180(f[2] - lon0) for f in fixes) / len(fixes))
        alt = sum(f[3] for f in fixes) / len(fixes)
        try:
            ref = geodesy.reference_azimuth(lat, lon, self.satellite.lon_deg, alt, self.method)
            expected_el = (
                ref.elevation_deg  # the look angle gives both
                if ref.elevation_deg is not None
                else geodesy.expected_elevation(lat, lon, self.satellite.lon_deg, alt)
            )
        except ValueError:
            self._count("reference_failed")
            self._restart_window()
            self._gate = "reference_failed"
            return
        els = [w[2] for w in win if w[2] is not None]
        levels = [w[3] for w in win if w[3] is not None]
        nl = len(levels)
        pitch_m = sum(lv[1] for lv in levels) / nl if nl else None
        roll_m = sum(lv[2] for lv in levels) / nl if nl else None
        shift_m = sum(lv[3] for lv in levels) / nl if nl else None
        self._compass_noise_deg = carc.rms()
        # as if the samples were independent: a window straddling a step must not look
        # uncertain for it (correlated noise is the step tests' site scatter's business)
        se = math.hypot(
            self._compass_noise_deg / math.sqrt(carc.n), parc.rms() / math.sqrt(len(win))
        )
        value = _wrap180(ref.azimuth_deg - pointing - compass)
        if not -_INF < value < _INF:  # cannot happen with finite inputs; never apply garbage
            self._count("reference_failed")
            self._restart_window()
            self._gate = "reference_failed"
            return
        result = Result(
            t_start=t0,
            t_end=t1,
            value_deg=value,
            ref_az_deg=ref.azimuth_deg,
            pointing_az_deg=pointing,
            compass_deg=compass,
            compass_samples=carc.n,
            compass_spread_deg=cspread,
            pointing_spread_deg=spread,
            lat=lat,
            lon=lon,
            alt_m=alt,
            acu_elevation_deg=sum(els) / len(els) if els else None,
            expected_elevation_deg=expected_el,
            pitch_deg=pitch_m,
            roll_deg=roll_m,
            attitude_shift_deg=shift_m,
            standard_error_deg=se,
        )
        self._counts["windows"] += 1
        self._noise[t0] = (
            _protection.window_stats(list(map(_second, self._cq)), compass),
            parc.rms() / math.sqrt(len(win)),
        )
        if len(self._noise) > 2 * cfg.protection_max_results:  # results dropped since: forget
            keep = {r.t_start for r in self._results}
            self._noise = {k: v for k, v in self._noise.items() if k in keep or k == t0}
        prev, self._scatter_prev = self._scatter_prev, result
        self._last_result = result
        self._restart_window()  # windows never overlap
        self._evidence_result(result)
        a = self._applied
        if (
            a is not None
            and a.stale is None
            and a.source == "satellite"
            and a.deployment == self._deployment
            and abs(_wrap180(value - a.value_deg))
            > cfg.follow_threshold_deg + cfg.result_tolerance_deg
        ):
            a.stale = "disagrees"  # not verified any more: E until the next correction
        results = self._results
        hold = self._weigh_step(result)
        if prev is not None:  # the results' own window-to-window scatter, for _apart
            self._result_diffs.append(abs(_wrap180(value - prev.value_deg)))
        results.append(result)
        need = cfg.results_required
        if hold or len(results) < need:
            return
        # the newest `need` results must agree (published); while the protection level is too
        # wide, the older ones are kept and the correction is taken over all of them
        del results[: -cfg.protection_max_results]
        mean, rspread = _circ_mean_spread([r.value_deg for r in results[-need:]])
        if rspread > cfg.result_tolerance_deg:
            self._count("result_spread")
            del results[: len(results) - need + 1]
            return
        if len(results) > need:
            mean, rspread = _circ_mean_spread([r.value_deg for r in results])
        inputs = self._inputs(tuple(results), _wrap180(mean), rspread)
        if inputs.uncertainty_deg > cfg.max_protection_deg:
            self._count("protection_wide")  # not verified: the next window adds a result
            self._gate_values = {"protection_deg": inputs.uncertainty_deg}
            return
        results.clear()
        self._noise.clear()
        self._decide(t, _wrap180(mean), inputs, events)

    def _inputs(self, results: tuple[Result, ...], value: float, spread: float) -> CorrectionInputs:
        n = len(results)
        vals = [r.value_deg for r in results]
        cfg = self.config
        noise = [self._noise[r.t_start] for r in results if r.t_start in self._noise]
        if len(noise) == n:
            compass_se, n_eff = _protection.compass_standard_error_of(w[0] for w in noise)
            pointing_se = math.sqrt(sum(w[1] ** 2 for w in noise)) / n
        else:  # results made elsewhere (not by a window): as if independent
            compass_se = math.hypot(*(r.standard_error_deg for r in results)) / n
            n_eff, pointing_se = math.inf, 0.0
        sigma = _protection.results_sigma(vals, value, compass_se, n_eff, pointing_se)
        els = [r.expected_elevation_deg for r in results if r.expected_elevation_deg is not None]
        pl = _protection.correction_protection(
            sigma,
            _METHOD_UNCERTAINTY_DEG.get(self.method, 0.1),
            cfg.pointing_uncertainty_deg,
            sum(els) / len(els) if els else None,
            all(r.pitch_deg is not None for r in results),
            cfg.assumed_tilt_deg,
            cfg.attitude_accuracy_deg,
        )
        u = pl.level_deg
        lon0 = results[0].lon
        tilted = [r for r in results if r.pitch_deg is not None and r.roll_deg is not None]
        pitch = sum(r.pitch_deg or 0.0 for r in tilted) / len(tilted) if tilted else None
        roll = sum(r.roll_deg or 0.0 for r in tilted) / len(tilted) if tilted else None
        return CorrectionInputs(
            ref_az_deg=_circ_mean_spread([r.ref_az_deg for r in results])[0],
            pointing_az_deg=_circ_mean_spread([r.pointing_az_deg for r in results])[0],
            compass_deg=_circ_mean_spread([r.compass_deg for r in results])[0],
            lat=sum(r.lat for r in results) / n,
            lon=geodesy.wrap180(lon0 + sum(_wrap180(r.lon - lon0) for r in results) / n),
            alt_m=sum(r.alt_m for r in results) / n,
            satellite=self.satellite.name,
            sat_lon_deg=self.satellite.lon_deg,
            method=self.method,
            results=results,
            spread_deg=spread,
            uncertainty_deg=u,
            pitch_deg=pitch,
            roll_deg=roll,
            compass_noise_deg=(
                compass_se * math.sqrt(n_eff)
                if math.isfinite(n_eff) and math.isfinite(compass_se)
                else None
            ),
        )

    # ----------------------------------------------------------------------------------------
    # evidence (the rules and the site's baseline live in app/engine/evidence.py)

    def _end_verified(self, key: str) -> None:
        """A step test or the evidence says the correction in use is no longer verified."""
        a = self._applied
        if a is not None and a.source != "override" and a.stale is None:
            a.stale = key

    def _compass_jumped(self, t: float, jump: float, events: list[Event]) -> None:
        """The fast compass test saw a step while the vehicle stands: not verified now. The
        window and the results go on: the split-half and the result step tests keep a step
        out of the next correction, which confirms or re-corrects as before."""
        self._count("compass_jump")
        if self._moving:
            return
        self._end_verified("compass_jump")
        self._update(t, events)

    def _evidence_sample(self, t: float, s: PSATS, p: float, events: list[Event]) -> str | None:
        """Walk the evidence rules on an ACU sample that passed the gates; the gate that blocks
        it, or None when it may enter the window."""
        ev = self._ev
        was_blocked = ev.blocked is not None
        identity = ev.identity
        hit = ev.on_acu(
            t, p, s.signal, s.sat_id, s.sat_lon_deg, self._carc, self._cq if self._win else None
        )
        if identity is not None and ev.identity != identity:
            self._count("identity_changed")  # one window, one satellite identity
            self._restart_window()
            self._results.clear()
        if hit is None:
            if self._alarms:
                self._alarm_off(t, "weak_signal", events)
            return None
        rule, change = hit
        text = _evidence.rule_text(rule, change)
        gate: str
        if rule.action == "weak":
            gate = "weak_signal"
            self._raise(t, "weak_signal", events, detail=text)
            ev.lose(t, "weak_signal")
        elif rule.action == "new_deployment":
            gate = "moving_drift" if rule.key == "position_jump" else "moving_turned"
            self._motion(t, gate, events)
            return gate
        else:  # reject: the antenna re-pointed
            gate = "pointing_jump"
            if not was_blocked or ev.fresh:
                self._reject_repointing(t, text, events)
        self._count(gate)
        self._restart_window()
        self._gate = gate
        return gate

    def _reject_repointing(self, t: float, text: str, events: list[Event]) -> None:
        self._raise(t, "pointing_jump", events, detail=text)
        self._ev.block(t, text)
        self._results.clear()
        self._step_suspect = None
        a = self._applied
        if a is not None and a.source in ("satellite", "restored"):
            self._end_verified("repointed")

    def _evidence_result(self, r: Result) -> None:
        """A window's result: the site's baseline now; a loss ends when it agrees with the
        correction in use."""
        ev = self._ev
        noise = self._compass_noise_deg
        ev.on_result(
            r.pointing_az_deg,
            r.compass_deg,
            noise / math.sqrt(max(1, r.compass_samples)),
            noise,
            r.compass_spread_deg,
            (r.t_start, self._noise[r.t_start][0]) if r.t_start in self._noise else None,
        )
        loss = ev.loss
        a = self._applied
        if loss is None or a is None or a.stale is not None:
            ev.loss = None  # nothing verified to hold
            return
        sd = max(r.standard_error_deg, _scatter(self._result_diffs))
        if abs(_wrap180(r.value_deg - a.value_deg)) <= max(self.config.result_step_deg, 4.0 * sd):
            ev.loss = None

    def _repointed(
        self, t: float, value: float, inputs: CorrectionInputs, a: _Applied, events: list[Event]
    ) -> bool:
        """Walk the evidence rules on a new correction against the one in use (same site):
        True when the change is not the compass's (the antenna re-pointed): rejected."""
        old = a.inputs
        if old is None or (old.pitch_deg is None) != (inputs.pitch_deg is None):
            return False  # nothing to compare with (restored), or another pointing frame
        cfg = self.config
        change = _evidence.Change(
            compass_deg=_wrap180(inputs.compass_deg - old.compass_deg),
            pointing_deg=_wrap180(inputs.pointing_az_deg - old.pointing_az_deg),
            compass_limit=cfg.compass_jump_deg,
            pointing_limit=cfg.pointing_step_deg,
        )
        rule = _evidence.classify(change)
        if rule.action in ("none", "recorrect"):
            return False
        self._count("pointing_jump")
        text = _evidence.rule_text(_evidence.RULES_BY_KEY["repointed"], change)
        if rule.key != "repointed":
            text = _evidence.rule_text(_evidence.RULES_BY_KEY["unexplained"], change)
        text = f"{text} (measured {value:+.2f}°, applied {a.value_deg:+.2f}°)"
        self._reject_repointing(t, text, events)
        return True

    def _set_reason(self, t: float) -> None:
        a = self._applied
        ev = self._ev
        since: float | None = None
        detail: str | None = None
        if self._compass_lost or self._heading_raw is None:
            key = "invalid"
        elif a is None:
            key = "raw"
        elif a.source == "override":
            key, since = "manual", a.t_applied
        elif a.stale is None:
            loss = ev.loss
            if loss is None:
                key = "verified"
            else:
                key, since, detail = "held", loss.t, loss.key
        elif a.stale == "estimated":
            key, since = "estimated", a.t_applied
        elif a.stale == "restored":
            key, since = "restored", a.t_applied
        else:
            key, detail = "stale", a.stale  # its words are made when asked for
        ev.set_reason(key, t, since, detail)

    # ----------------------------------------------------------------------------------------
    # decisions

    def _decide(
        self, t: float, value: float, inputs: CorrectionInputs, events: list[Event]
    ) -> None:
        cfg = self.config
        a = self._applied
        # an estimate from the deviation curve counts as nothing applied in this deployment
        same_site = (
            a is not None
            and a.deployment == self._deployment
            and a.source != "override"
            and a.source != "estimated"
        )
        if (
            a is not None
            and same_site
            and abs(_wrap180(value - a.value_deg)) <= cfg.follow_threshold_deg
        ):
            self._withdraw(t, "the applied correction was confirmed", events)
            if (
                self.approval == "auto"
                and abs(_wrap180(value - a.value_deg)) > cfg.refine_threshold_deg
                # only from results that agree this closely among themselves: three results
                # spread over a run of small compass steps would blend them
                and inputs.spread_deg <= cfg.refine_threshold_deg
            ):
                if self._repointed(t, value, inputs, a, events):
                    return  # the change is the antenna's, not the compass's: never applied
                self._apply(
                    t, self._new_id(), value, "satellite", "engine", "refined", inputs, events
                )
                return
            a.stale = None
            a.t_verified = t
            # the correction kept is not the one just measured: its error can be the measured
            # one's plus the gap between them (up to follow_threshold_deg), a systematic part
            gap = abs(_wrap180(value - a.value_deg))
            a.uncertainty_deg = inputs.uncertainty_deg + gap
            a.bias_deg = self._bias_of(inputs) + gap
            self._ev.loss = None  # three new results agree: the evidence is back
            self._ev.verified(inputs.compass_deg, (r.t_start for r in inputs.results))
            events.append(CorrectionConfirmed(t, a.id, a.value_deg, value, inputs))
            return
        if abs(value) > cfg.max_correction_deg:
            self._count("correction_too_large")
            self._raise(
                t,
                "correction_too_large",
                events,
                detail=f"measured {value:+.2f}°, limit ±{cfg.max_correction_deg:g}°",
            )
            self._propose(t, value, inputs, "correction_too_large", events)
            return
        if a is not None and a.source == "override":
            self._propose(t, value, inputs, "override in force", events)
            return
        if a is None or not same_site:
            if self.approval == "auto":
                self._withdraw(t, "superseded by an applied correction", events)
                self._apply(t, self._new_id(), value, "satellite", "engine", None, inputs, events)
            else:
                self._propose(t, value, inputs, "manual approval", events)
            return
        if self._repointed(t, value, inputs, a, events):
            return  # the change is the antenna's, not the compass's: never applied
        reason = "compass_disturbed" if a.source != "restored" else "restored not confirmed"
        was = a.value_deg
        if self.approval == "auto":
            if a.source != "restored":
                self._raise(
                    t,
                    "compass_disturbed",
                    events,
                    detail=f"{value:+.2f}° measured and applied automatically (was {was:+.2f}°)",
                )
            self._withdraw(t, "superseded by an applied correction", events)
            self._apply(t, self._new_id(), value, "satellite", "engine", reason, inputs, events)
        else:
            a.stale = "disagrees"
            self._propose(t, value, inputs, reason, events)
            p = self._proposal
            if a.source != "restored" and p is not None:
                self._raise(
                    t,
                    "compass_disturbed",
                    events,
                    detail=f"{p.value_deg:+.2f}° measured, {was:+.2f}° in use (not verified): "
                    f"proposal {p.id} waits for an operator",
                )

    def _propose(
        self, t: float, value: float, inputs: CorrectionInputs, reason: str, events: list[Event]
    ) -> None:
        p = self._proposal
        if p is not None:
            if (
                abs(_wrap180(value - p.value_deg)) <= self.config.follow_threshold_deg
                and p.reason == reason
            ):
                return  # the pending proposal still stands
            self._withdraw(t, "superseded by a newer proposal", events)
        pid = self._new_id()
        self._proposal = _Proposal(pid, t, value, inputs, reason, self._deployment)
        events.append(CorrectionProposed(t, pid, value, inputs, reason))

    def _withdraw(self, t: float, reason: str, events: list[Event]) -> None:
        p = self._proposal
        if p is None:
            return
        self._proposal = None
        self._decided[p.id] = "rejected"
        events.append(CorrectionRejected(t, p.id, p.value_deg, "engine", reason, p.inputs))

    def _apply(
        self,
        t: float,
        cid: int,
        value: float,
        source: CorrectionSource,
        author: str,
        reason: str | None,
        inputs: CorrectionInputs | None,
        events: list[Event],
        estimate: DeviationEstimate | None = None,
    ) -> None:
        prev = self._applied
        cfg = self.config
        u = (
            inputs.uncertainty_deg
            if inputs is not None
            else _protection.one_sigma_level(cfg.override_uncertainty_deg)
        )
        bias = self._bias_of(inputs) if inputs is not None else 0.0
        if estimate is not None:
            u = estimate.uncertainty_deg
            bias = self._tilt_bias_now()
        self._applied = _Applied(
            id=cid,
            value_deg=value,
            source=source,
            t_applied=t,
            t_verified=t,
            deployment=self._deployment,
            stale="estimated" if source == "estimated" else None,
            uncertainty_deg=u,
            inputs=inputs,
            estimate=estimate,
            bias_deg=bias,
        )
        self._decided[cid] = "applied"
        self._ev.loss = None  # a new correction: what was lost before does not hold it
        if inputs is not None and source == "satellite":
            self._ev.set_pointing(inputs.pointing_az_deg)
            self._ev.verified(inputs.compass_deg, (r.t_start for r in inputs.results))
        events.append(
            CorrectionApplied(
                t,
                cid,
                value,
                source,
                author,
                reason,
                prev.value_deg if prev is not None else None,
                inputs,
                estimate,
            )
        )

    def _pending(self, proposal_id: int) -> _Proposal:
        p = self._proposal
        if p is not None and p.id == proposal_id:
            return p
        status = self._decided.get(proposal_id)
        if status is not None:
            raise ActionConflict(
                f"proposal_{status}", f"proposal {proposal_id} is already {status}"
            )
        raise ActionConflict("no_such_proposal", f"no pending proposal {proposal_id!r}")

    @staticmethod
    def _need_reason(reason: object) -> str:
        if not isinstance(reason, str) or not reason.strip():
            raise ActionInvalid("reason_required", "this action needs a reason")
        return reason.strip()

    def _new_id(self) -> int:
        i = self._next_id
        self._next_id += 1
        return i

    # ----------------------------------------------------------------------------------------
    # alarms, counters, staleness, derived state

    def _count(self, gate: str) -> None:
        self._gate_counts[gate] = self._gate_counts.get(gate, 0) + 1

    def _block(self, t: float, gate: str) -> None:
        self._count(gate)
        self._gate = gate

    def _raise(self, t: float, key: str, events: list[Event], detail: str | None = None) -> None:
        if key in self._alarms and key not in LATCHED_ALARMS:
            return
        message = _evidence.alarm_message(_alarm_text(key, self.config), key, detail)
        existing = self._alarms.get(key)
        if existing is not None and existing.message == message:
            return
        self._alarms[key] = _Alarm(key, t, message)
        events.append(AlarmRaised(t, key, message, key in LATCHED_ALARMS))

    def _alarm_off(self, t: float, key: str, events: list[Event]) -> None:
        if key in self._alarms and key not in LATCHED_ALARMS:
            self._clear_alarm(t, key, "condition ended", None, events)

    def _clear_alarm(
        self, t: float, key: str, reason: str, author: str | None, events: list[Event]
    ) -> None:
        if self._alarms.pop(key, None) is not None:
            events.append(AlarmCleared(t, key, reason, author))

    def _satellite_lost(self, t: float, events: list[Event]) -> None:
        """The held correction went stale because the evidence stayed lost for hold_s: alarm
        satellite_lost (a condition: it clears when the correction is verified again, replaced,
        cleared, or the vehicle moves)."""
        a = self._applied
        if a is None or a.stale != "lost":
            self._alarm_off(t, "satellite_lost", events)
            return
        loss = self._ev.loss
        detail = None
        if loss is not None:
            what = _evidence.LOSS_TEXT.get(loss.key, loss.key)
            detail = f"{what} since {_evidence.format_since(loss.t)}"
        self._raise(t, "satellite_lost", events, detail=detail)

    def _maybe_estimate(self, t: float, events: list[Event]) -> None:
        """Apply the deviation curve's correction at the compass heading now, as an estimate,
        if this deployment has nothing measured in force and the vehicle has stood 3 s."""
        curve = self._deviation
        if curve is None or not curve.good:
            return
        lm = self._last_motion_t
        if self._moving and lm is not None and t - lm <= _MOVING_HOLD_S:
            return  # still moving: the heading is not settled
        raw = self._heading_raw
        if raw is None or self._compass_lost:
            return  # wait for a valid compass heading
        a = self._applied
        if a is not None and (
            a.source == "override" or (a.deployment == self._deployment and a.stale != "estimated")
        ):
            self._estimate_due = False  # an override, or a measured / restored correction here
            return
        self._estimate_due = False
        cfg = self.config
        try:
            value = _wrap180(curve.predict(raw))
            se = curve.prediction_se(raw)
            sigma = curve.sigma_deg or 0.0
        except ValueError:
            return
        if not math.isfinite(value) or abs(value) > cfg.max_correction_deg:
            self._count("correction_too_large")
            return  # never applied automatically, estimated or not
        if (
            a is not None
            and a.source == "estimated"
            and a.deployment == self._deployment
            and abs(_wrap180(value - a.value_deg)) <= 0.05
        ):
            return  # the estimate in force stands
        u = _protection.estimate_protection(
            math.hypot(sigma, cfg.pointing_uncertainty_deg), se, curve.dof, self._tilt_bias_now()
        ).level_deg
        estimate = DeviationEstimate(raw, u, se, sigma, curve.n)
        self._apply(
            t,
            self._new_id(),
            value,
            "estimated",
            "engine",
            "deviation curve",
            None,
            events,
            estimate,
        )

    def _bias_of(self, inputs: CorrectionInputs) -> float:
        """The tilt bound inside a correction's protection level (as in _inputs)."""
        res = inputs.results
        els = [r.expected_elevation_deg for r in res if r.expected_elevation_deg is not None]
        attitude = bool(res) and all(r.pitch_deg is not None for r in res)
        cfg = self.config
        return _protection.tilt_bias_deg(
            sum(els) / len(els) if els else None,
            cfg.attitude_accuracy_deg if attitude else cfg.assumed_tilt_deg,
        )

    def _tilt_bias_now(self) -> float:
        """The tilt bound at the satellite's elevation here and now (no fix: at 45°)."""
        cfg = self.config
        fix = self._fix
        el = self._expected_elevation(fix) if fix is not None else None
        t = self._t if self._t is not None else 0.0
        tilt = cfg.attitude_accuracy_deg if self._attitude_at(t) else cfg.assumed_tilt_deg
        return _protection.tilt_bias_deg(el, tilt)

    def _check_age(self, t: float) -> None:
        a = self._applied
        if (
            a is not None
            and a.stale is None
            and a.source != "override"
            and t - a.t_verified > self.config.max_correction_age_s
        ):
            a.stale = "aged"
        loss = self._ev.loss
        if (
            loss is not None
            and a is not None
            and a.stale is None
            and a.source != "override"
            and t - loss.t > self.config.hold_s
        ):
            a.stale = "lost"  # held long enough: a confirmation is needed now

    def _settings_changed(self) -> list[Event]:
        self._restart_window()
        self._results.clear()
        self._variation.reset()
        self._elev_cache = None
        self._identity_cache.clear()
        events: list[Event] = []
        self._update(self._t if self._t is not None else 0.0, events)
        return events

    @staticmethod
    def _check_method(method: str) -> None:
        if method not in geodesy.METHODS:
            raise ValueError(f"method {method!r}: must be one of {', '.join(geodesy.METHODS)}")

    @staticmethod
    def _check_approval(approval: str) -> None:
        if approval not in get_args(Approval):
            raise ValueError(f"approval {approval!r}: must be auto or manual")

    def _refresh_output(self) -> None:
        cfg = self.config
        a = self._applied
        self._ages_at = (
            a.t_verified + cfg.max_correction_age_s
            if a is not None and a.stale is None and a.source != "override"
            else math.inf
        )
        loss = self._ev.loss
        if loss is not None and self._ages_at < math.inf:
            self._ages_at = min(self._ages_at, loss.t + cfg.hold_s)
        var = self._variation.current
        noise = self._compass_noise_deg
        # protection levels (99 %, app/engine/protection.py): the compass's short-term noise
        # passes into every sample; the configured figures are one standard deviation. Called
        # on every state update: recomputed only when what it depends on changed
        key = (
            (a.id, a.value_deg, a.source, a.stale, a.uncertainty_deg, a.bias_deg)
            if a is not None
            else None,
            noise,
            var.uncertainty_deg if var is not None else None,
            cfg,
            loss is None,
            self._ev.undetected_deg,
        )
        if key == self._out_key:
            return
        self._out_key = key
        pl_noise = _protection.with_noise
        if a is None:
            u = _protection.one_sigma_level(
                cfg.uncorrected_uncertainty_deg, var.uncertainty_deg if var is not None else 0.0
            )
            self._out = (None, "E", u, None)
        elif a.source == "override":
            u = _protection.one_sigma_level(cfg.override_uncertainty_deg, noise)
            self._out = (a.value_deg, "M", u, a.id)
        elif a.stale is None and loss is None:
            if a.inputs is not None and a.inputs.compass_noise_deg is not None:
                noise = max(noise, a.inputs.compass_noise_deg)  # correlated: more than the rms
            # a compass step the monitors may not see within the time-to-alert is a bias
            u = pl_noise(a.uncertainty_deg, a.bias_deg, noise) + self._ev.undetected_deg
            self._out = (a.value_deg, "A", u, a.id)
        elif a.stale == "estimated":  # the fit's own uncertainty; nothing has gone stale
            self._out = (a.value_deg, "E", pl_noise(a.uncertainty_deg, a.bias_deg, noise), a.id)
        else:
            # after a move the heading-dependent deviation may differ by its whole range: the
            # old correction is then no better known than the compass itself
            stale = (
                cfg.uncorrected_uncertainty_deg if a.stale == "moved" else cfg.stale_uncertainty_deg
            )
            u = pl_noise(a.uncertainty_deg, a.bias_deg, noise, stale)
            self._out = (a.value_deg, "E", u, a.id)

    def _derive_step(self, t: float) -> Step:
        lm = self._last_motion_t
        if self._moving and lm is not None:
            if t - lm <= _MOVING_HOLD_S:
                return "moving"
            if t - lm < self.config.settle_s:
                return "settling"
        if self._proposal is not None:
            return "awaiting_approval"
        if self._gate is not None and self._gate not in ("pointing_spread", "result_spread"):
            return "waiting"
        a = self._applied
        if a is not None and (a.source == "override" or a.stale is None):
            return "monitoring"
        return "measuring"

    def _update(self, t: float, events: list[Event]) -> None:
        """Recompute the derived output and step; emit StateChanged when one changed."""
        lm = self._last_motion_t
        if self._moving and lm is not None and t - lm >= self.config.settle_s:
            self._settled()
            if self._gate == "settling" or self._gate in MOVING_GATES:
                self._gate = None
        if self._estimate_due and self._deviation is not None:
            self._maybe_estimate(t, events)
        self._refresh_output()
        self._set_reason(t)
        a = self._applied
        if (a is not None and a.stale == "lost") != ("satellite_lost" in self._alarms):
            self._satellite_lost(t, events)
        step = self._derive_step(t)
        mode: Mode = "V" if (self._compass_lost or self._heading_raw is None) else self._out[1]
        gate = self._gate
        if step == "settling" and gate is not None and gate in MOVING_GATES:
            gate = self._gate = "settling"
        if step != self._step or mode != self._mode or gate != self._last_gate:
            reason = gate_text(gate, self.config, self._gate_values) if gate else None
            a = self._applied
            if reason is None and a is not None and a.stale is not None:
                reason = _stale_text(a.stale, self.config)
            events.append(
                StateChanged(
                    t,
                    step,
                    mode,
                    gate,
                    reason,
                    self._step,
                    self._mode,
                    self._last_gate,
                )
            )
            self._step = step
            self._mode = mode
            self._last_gate = gate


__all__ = [
    "ALARMS",
    "DECISIONS",
    "GATES",
    "LATCHED_ALARMS",
    "STEPS",
    "Engine",
    "EngineConfig",
    "EngineState",
    "gate_text",
]
