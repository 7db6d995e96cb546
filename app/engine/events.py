"""What goes into and comes out of the correction engine, as plain frozen dataclasses.

Every event carries ``t``: the time it happened, in the same seconds as the samples that caused
it (UNIX time live, any origin in a replay). Angles are degrees. Nothing here does any work;
the states and the rules live in :mod:`app.engine.core`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

from app.errors import Conflict, Invalid, SatcompassError

Role = Literal["compass", "gps", "acu"]
Approval = Literal["auto", "manual"]
# Output mode, as THS sends it: A satellite-verified, E stale or estimated, M manual, V not valid.
Mode = Literal["A", "E", "M", "V"]
# Where the applied correction came from: measured from the satellite, set by an operator,
# restored after a restart, or estimated from the learned deviation curve (mode E, until the
# satellite verifies one).
CorrectionSource = Literal["satellite", "override", "restored", "estimated"]
# Where the magnetic variation that turned a magnetic heading into a true one came from.
VariationSource = Literal["sentence", "rmc", "wmm"]


# --------------------------------------------------------------------------------------------
# Measurements behind a correction


@dataclass(frozen=True, slots=True)
class Result:
    """One result of the procedure: one complete pointing window and what it gives.

    ``value_deg = wrap180(ref_az_deg - pointing_az_deg - compass_deg)``. With a fresh attitude
    (XDR pitch and roll) the pointing azimuth is in the local-level frame
    (:mod:`app.engine.attitude`), and ``attitude_shift_deg`` says how far that moved it from
    the azimuth the ACU reported relative to the bow.
    """

    t_start: float  # time of the window's first ACU sample
    t_end: float  # time of its last
    value_deg: float  # the correction this window measures, (-180, 180]
    ref_az_deg: float  # true azimuth to the satellite at the mean position
    pointing_az_deg: float  # circular mean of the antenna azimuth relative to the bow
    compass_deg: float  # circular mean of the compass (true) heading over the same span
    compass_samples: int
    compass_spread_deg: float  # largest deviation of a compass sample from that mean
    pointing_spread_deg: float  # largest deviation of a pointing sample from its mean
    lat: float  # mean position over the span
    lon: float
    alt_m: float  # ellipsoidal height used for the look angle (0 when the GPS gave none)
    acu_elevation_deg: float | None  # mean elevation the ACU reported, if it reported one
    expected_elevation_deg: float  # look-angle elevation at the mean position
    # the vehicle's attitude over the window (means; None: no fresh attitude, taken as level)
    pitch_deg: float | None = None  # bow up positive
    roll_deg: float | None = None  # starboard down positive
    attitude_shift_deg: float | None = None  # level pointing − pointing relative to the bow
    # standard error of value_deg from the window's own scatter, as if its samples were
    # independent: sqrt(compass rms² / compass samples + pointing rms² / pointing samples)
    standard_error_deg: float = 0.0


@dataclass(frozen=True, slots=True)
class CorrectionInputs:
    """Everything a correction was computed from (means over its results)."""

    ref_az_deg: float
    pointing_az_deg: float
    compass_deg: float
    lat: float
    lon: float
    alt_m: float
    satellite: str
    sat_lon_deg: float
    method: str
    results: tuple[Result, ...]
    spread_deg: float  # largest deviation of a result from the correction
    uncertainty_deg: float  # of the correction itself: 99 % protection level, docs/engine.md
    # mean attitude over the results that had one (None: none had, the vehicle taken as level)
    pitch_deg: float | None = None
    roll_deg: float | None = None
    # the compass noise's standard deviation over the results' windows, its correlation
    # allowed for (app/engine/protection.py; None: not measured)
    compass_noise_deg: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True, slots=True)
class DeviationEstimate:
    """What an estimated correction (source ``estimated``) was predicted from."""

    compass_deg: float  # the compass heading the learned curve was evaluated at
    uncertainty_deg: float  # 99 % protection level: t(dof) √(s² + se² + pointing²) + tilt
    prediction_se_deg: float  # standard error of the fitted curve at that heading
    sigma_deg: float  # the fit's residual standard error
    samples: int  # samples behind the curve

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


# --------------------------------------------------------------------------------------------
# Events out


@dataclass(slots=True)
class HeadingOutput:
    """Emitted on every compass sample (10 Hz). Not frozen, for speed: a frozen dataclass costs
    about four times as much to build. Treat it as read-only like every other event."""

    t: float
    heading_raw_deg: float | None  # the compass as a true heading (after variation); None: invalid
    heading_deg: float | None  # corrected: wrap360(heading_raw_deg + correction_deg)
    correction_deg: float | None  # None: no correction in use (heading_deg is the raw heading)
    mode: Mode
    uncertainty_deg: float | None  # 99 % protection level, docs/engine.md "Protection level"
    correction_id: int | None
    # the procedure state at this sample (the snapshot has the rest: texts, counters, ...)
    step: str = "measuring"
    gate: str | None = None  # key of the gate that blocks the window now
    window_fill: int = 0  # ACU samples in the pointing window so far
    results: int = 0  # results collected towards the next correction
    # why the mode is what it is (app/engine/evidence.py REASONS): verified, held, stale,
    # estimated, restored, manual, raw, invalid; and since when (e.g. the loss for held)
    reason: str = "raw"
    since_t: float | None = None


@dataclass(frozen=True, slots=True)
class StateChanged:
    """The procedure step, the output mode or the blocking gate changed."""

    t: float
    step: str
    mode: Mode
    gate: str | None  # key of the gate that blocks the procedure now, None when none does
    reason: str | None  # plain-language text of that gate (or of a stale correction)
    previous_step: str
    previous_mode: Mode
    previous_gate: str | None


@dataclass(frozen=True, slots=True)
class CorrectionProposed:
    t: float
    id: int
    value_deg: float
    inputs: CorrectionInputs
    reason: str  # why it waits for an operator (manual approval, too large, disturbed, ...)


@dataclass(frozen=True, slots=True)
class CorrectionApplied:
    t: float
    id: int
    value_deg: float
    source: CorrectionSource
    author: str  # "engine" for automatic approval, else the operator
    reason: str | None
    previous_deg: float | None  # the correction it replaces, if any
    inputs: CorrectionInputs | None  # None for an override, a restored or an estimated one
    estimate: DeviationEstimate | None = None  # for source "estimated": what it came from


@dataclass(frozen=True, slots=True)
class CorrectionConfirmed:
    """New results agree with the correction in use: it is satellite-verified again (mode A)."""

    t: float
    id: int
    value_deg: float  # the correction in use (unchanged)
    measured_deg: float  # what the new results gave
    inputs: CorrectionInputs


@dataclass(frozen=True, slots=True)
class CorrectionRejected:
    t: float
    id: int
    value_deg: float
    author: str  # "engine" when superseded or withdrawn, else the operator
    reason: str
    inputs: CorrectionInputs


@dataclass(frozen=True, slots=True)
class AlarmRaised:
    t: float
    alarm: str  # key, e.g. "compass_disturbed", "wrong_satellite"
    message: str
    latched: bool  # True: stays until acknowledged; False: clears when its condition ends


@dataclass(frozen=True, slots=True)
class AlarmCleared:
    t: float
    alarm: str
    reason: str
    author: str | None  # the operator who acknowledged it, None when its condition ended


@dataclass(frozen=True, slots=True)
class OperatorActionEvent:
    """An operator action the engine carried out (refused actions raise, see ActionError)."""

    t: float
    action: Literal["accept", "reject", "override", "clear", "ack_alarm"]
    author: str
    reason: str | None
    proposal_id: int | None = None
    value_deg: float | None = None
    alarm: str | None = None


Event = (
    HeadingOutput
    | StateChanged
    | CorrectionProposed
    | CorrectionApplied
    | CorrectionConfirmed
    | CorrectionRejected
    | AlarmRaised
    | AlarmCleared
    | OperatorActionEvent
)


# --------------------------------------------------------------------------------------------
# Operator actions in


@dataclass(frozen=True, slots=True)
class Accept:
    proposal_id: int
    author: str
    reason: str | None = None


@dataclass(frozen=True, slots=True)
class Reject:
    proposal_id: int
    author: str
    reason: str  # mandatory


@dataclass(frozen=True, slots=True)
class Override:
    value_deg: float  # the correction to use, (-180, 180]
    author: str
    reason: str  # mandatory


@dataclass(frozen=True, slots=True)
class Clear:
    author: str
    reason: str | None = None


@dataclass(frozen=True, slots=True)
class AckAlarm:
    alarm: str
    author: str


OperatorAction = Accept | Reject | Override | Clear | AckAlarm


class ActionError(SatcompassError):
    """An operator action the engine refuses (app/errors.py's tree). ``code`` is a stable key.
    The engine knows no HTTP: the faces map the class (Conflict 409, Invalid 422) in one
    table, app/faces/errors.py."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class ActionConflict(ActionError, Conflict):
    """The action does not fit the current state (e.g. accepting a rejected proposal)."""


class ActionInvalid(ActionError, Invalid):
    """The action's values are invalid (e.g. override out of range, missing reason)."""
