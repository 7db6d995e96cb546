"""The engine's settings and its words: thresholds, gate / alarm / staleness keys, steps.

:class:`EngineConfig` holds every threshold of the procedure, the gates, the evidence model and
the protection level (defaults: the published values; a bad value is a ValueError naming the
field). :data:`GATES`, :data:`ALARMS` and :data:`STALE_REASONS` give each key its plain words
with the configured values; :data:`STEPS` the procedure's steps. No state: every part of the
engine reads these.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Final, Literal

from app.engine import evidence as _evidence
from app.engine.deviation import FitLimits
from app.engine.magnetic import parse_date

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
    "against the last window, or the CUSUM against the compass the correction was verified "
    "at): not verified until the next correction",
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
#: The gates that are no loss of evidence: the vehicle moving, or settling after a stop (a move
#: has its own rule: a new deployment). Every other gate ends a verified correction's evidence.
NOT_A_LOSS: Final = MOVING_GATES | {"settling"}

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

_MOVING_HOLD_S = 3.0  # motion evidence this recent: the step shows "moving", not "settling"
