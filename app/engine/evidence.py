"""The evidence model: which sensor moved, and what the heading's mode and reason are.

Theory of operation
===================

A measured correction is ``reference azimuth − pointing relative to the bow − compass``. While
the vehicle stands, each of the three inputs holds still; when the correction changes, one of
them moved, and which one decides what the engine may do. :class:`Evidence` keeps, for the
site the vehicle stands at, a *baseline*: the compass mean and the pointing mean of the last
pointing window that gave a result, and the ACU's signal level and satellite identity while
it was locked there (the position is the engine's drift check's: every fix against where the
vehicle stopped, ``max_drift_m``; beyond it is the ``position_jump`` row, a new deployment). Every new piece of evidence is compared with it:

- the compass, twice a second: the mean of the open window's compass samples of the last
  ``compass_fast_s`` (2 s, from the engine's running sums) against the baseline's compass mean (the *fast compass test*; the threshold is the larger of ``compass_jump_deg``
  and 5 standard deviations of the difference, from the samples' own noise and from this
  site's measured scatter of the difference, so a slow wander is no step);
- each ACU sample: its pointing against the baseline's pointing (``pointing_jump_deg``), its
  signal against the deployment's own level (``signal_drop``), its satellite identity;
- each new correction: its compass and pointing means against those of the correction in use
  (``compass_jump_deg``, ``pointing_step_deg``).

The comparison is a :class:`Change` (how far each sensor moved), and :data:`RULES` is the
table the engine walks, top to bottom, first match wins: condition on the change → action →
the text the operator reads. The actions (:data:`Action`):

  none            nothing moved: carry on
  weak            the lock is well below this deployment's level: no result from the sample,
                  alarm ``weak_signal``, the verified state is suspended
  new_deployment  compass and pointing moved by opposite amounts: the vehicle turned in
                  place (or the position jumped): calibrate afresh
  reject          the pointing moved while the compass held (or both moved, not as a turn):
                  the antenna re-pointed. The measured change is never applied; the verified
                  state ends at once; alarm ``pointing_jump`` (latched) names the jump and what
                  to check; verification waits for a *fresh acquisition* (below)
  recorrect       the compass moved while the pointing held: a compass disturbance; the
                  correction goes stale and is measured again (alarm ``compass_disturbed``
                  when the new one is applied, as before)

One ACU sample out of line is a *suspect*: the verified state is suspended at once (reason
``held``) and the next sample tells: back in line, a spike (the state resumes); out of line
again and near the first, the jump is confirmed (``reject``). So the time-to-alert of a
pointing jump is at most one ACU period.

Fresh acquisition (the rule after a rejected re-pointing): the ACU must report a status that
is not tracking-with-lock (it leaves ``T`` or reports lock 0: it searched again), then lock
again, and then a full pointing window must pass every gate — the identity gates, the
elevation gate, and every sample in line with the site's pointing baseline. Until then every
ACU sample is blocked (gate ``pointing_jump``). A new deployment (the vehicle moved) or an
operator Clear ends the rule (and the baseline).

Losses. Any ACU sample that a gate blocks (lock lost, tracking ended, another satellite,
no fix, ...), the ACU falling silent, a change of the reported satellite identity, a weak
signal or a suspect pointing sample is a *loss of evidence*: a verified correction is held
(mode E, reason ``held``, since the loss) for ``hold_s``, then it goes stale (reason
``stale``; a new confirmation is needed). A loss ends when a new pointing window's result
agrees with the correction in use (within max(result_step_deg, 4 standard errors)); a suspect
pointing sample's loss ends at the next sample in line.

Reasons (:data:`REASONS`), the key every heading output carries next to its mode:

  verified   A  a fresh satellite-verified correction, no loss of evidence
  held       E  verified, but evidence was lost less than ``hold_s`` ago
  stale      E  the correction went stale (the hold ran out, moved, disagrees, aged, ...)
  estimated  E  from the learned deviation curve
  restored   E  restored after a restart, not yet confirmed
  manual     M  an operator's override
  raw        E  no correction in use
  invalid    V  no valid compass heading

Nothing here reads a clock or does I/O; time is passed in.

Why one file (for now): the rules table (``RULES``), its texts and the ``Evidence`` state that
walks it (losses, the fresh-acquisition block, the quick resumption, the compass CUSUM) decide
together which sensor moved; tests/engine/test_engine_monitoring.py exercises them as one.
"""

from __future__ import annotations

import datetime as _dt
import math
import statistics
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final, Literal, Protocol

from app.engine import protection as _protection
from app.engine.events import Result
from app.geodesy import wrap180 as _wrap180

Action = Literal["none", "weak", "new_deployment", "reject", "recorrect"]
ReasonKey = Literal[
    "verified", "held", "stale", "estimated", "restored", "manual", "raw", "invalid"
]

# --------------------------------------------------------------------------------------------
# The evidence and the rules


@dataclass(frozen=True, slots=True)
class Change:
    """How far each sensor moved from the baseline (None: not measured) and the limits that
    tell a move from noise."""

    compass_deg: float | None = None  # new compass − baseline compass
    pointing_deg: float | None = None  # new pointing (relative to the bow) − baseline pointing
    position_m: float | None = None  # distance from the baseline position
    signal_drop: float | None = None  # deployment's signal level − the new signal
    compass_limit: float = math.inf
    pointing_limit: float = math.inf
    position_limit: float = math.inf
    signal_limit: float = math.inf

    @property
    def compass_moved(self) -> bool:
        return self.compass_deg is not None and abs(self.compass_deg) > self.compass_limit

    @property
    def pointing_moved(self) -> bool:
        return self.pointing_deg is not None and abs(self.pointing_deg) > self.pointing_limit

    @property
    def as_turn(self) -> bool:
        """Compass and pointing moved by opposite amounts (a turn changes both, the
        correction not): within the pointing limit, or half the move (the compass's mean
        lags the turn), of each other."""
        if self.compass_deg is None or self.pointing_deg is None:
            return False
        limit = max(self.pointing_limit, 0.5 * abs(self.pointing_deg))
        return abs(self.compass_deg + self.pointing_deg) <= limit

    def fields(self) -> dict[str, float]:
        return {
            "compass": self.compass_deg or 0.0,
            "pointing": self.pointing_deg or 0.0,
            "position": self.position_m or 0.0,
            "signal": self.signal_drop or 0.0,
        }


@dataclass(frozen=True, slots=True)
class Rule:
    key: str
    when: str  # the condition, in words (docs/engine.md)
    test: Callable[[Change], bool]
    action: Action
    text: str  # what the operator reads; fields of Change.fields()


RULES: Final[tuple[Rule, ...]] = (
    Rule(
        "weak_signal",
        "the lock's signal is more than signal_drop below this deployment's own level",
        lambda c: c.signal_drop is not None and c.signal_drop > c.signal_limit,
        "weak",
        "the antenna's signal is {signal:.1f} below this deployment's level (a side lobe or "
        "another satellite?): no result from it; check the ACU's signal and pointing",
    ),
    Rule(
        "position_jump",
        "the position moved beyond max_drift_m from the baseline",
        lambda c: c.position_m is not None and c.position_m > c.position_limit,
        "new_deployment",
        "the position jumped {position:.0f} m: a new deployment, calibrating afresh",
    ),
    Rule(
        "turned",
        "compass and pointing both moved, by opposite amounts",
        lambda c: c.compass_moved and c.pointing_moved and c.as_turn,
        "new_deployment",
        "the compass ({compass:+.2f}°) and the antenna pointing ({pointing:+.2f}°) moved "
        "together: the vehicle turned in place; a new deployment, calibrating afresh",
    ),
    Rule(
        "unexplained",
        "compass and pointing both moved, not as a turn",
        lambda c: c.compass_moved and c.pointing_moved,
        "reject",
        "the antenna pointing jumped {pointing:+.2f}° and the compass {compass:+.2f}° at "
        "once, not as a turn: not applied; check the ACU (satellite, lock, signal) and the "
        "compass; verification resumes after a fresh acquisition",
    ),
    Rule(
        "repointed",
        "the pointing moved while the compass and the position held",
        lambda c: c.pointing_moved,
        "reject",
        "the antenna pointing relative to the bow jumped {pointing:+.2f}° while the compass "
        "held: the antenna re-pointed (another satellite, a side lobe, an ACU fault); not "
        "applied; check which satellite the ACU tracks, its signal and its pointing; "
        "verification resumes after a fresh acquisition",
    ),
    Rule(
        "compass_step",
        "the compass moved while the pointing and the position held",
        lambda c: c.compass_moved,
        "recorrect",
        "the compass heading stepped {compass:+.2f}° while the antenna pointing held: a "
        "compass disturbance; measuring the correction again",
    ),
    Rule("steady", "nothing moved", lambda c: True, "none", "no sensor moved"),
)
RULES_BY_KEY: Final = {r.key: r for r in RULES}


def classify(change: Change) -> Rule:
    """The first row of :data:`RULES` whose condition holds (``steady`` when none)."""
    for rule in RULES:
        if rule.test(change):
            return rule
    return RULES[-1]  # pragma: no cover - steady always matches


def rule_text(rule: Rule, change: Change) -> str:
    return rule.text.format(**change.fields())


# --------------------------------------------------------------------------------------------
# Reasons

REASONS: Final[dict[str, tuple[str, str]]] = {
    # key: (mode, text; {since} is HH:MM:SSZ, {detail} the cause)
    "verified": ("A", "satellite-verified"),
    "held": ("E", "held since {since}: {detail}"),
    "stale": ("E", "stale since {since}: {detail}"),
    "estimated": ("E", "estimated from the deviation curve since {since}"),
    "restored": ("E", "restored after a restart at {since}, not yet confirmed"),
    "manual": ("M", "manual override since {since}"),
    "raw": ("E", "raw compass: no correction in use"),
    "invalid": ("V", "no valid compass heading"),
}

# what was lost, by the gate (or evidence key) that said so
LOSS_TEXT: Final[dict[str, str]] = {
    "acu_not_tracking": "the antenna stopped tracking",
    "acu_not_locked": "satellite lock lost",
    "acu_silent": "no status from the antenna controller",
    "acu_gap": "no status from the antenna controller",
    "wrong_satellite": "the antenna reports another satellite",
    "identity_changed": "the antenna reports a changed satellite identity",
    "elevation_mismatch": "the antenna elevation does not match the satellite",
    "no_fix": "no GPS fix",
    "fix_stale": "the GPS fix is stale",
    "no_pointing": "the ACU status carries no antenna azimuth",
    "pointing_off": "an antenna pointing sample out of line with this site's",
    "pointing_jump": "the antenna pointing jumped",
    "weak_signal": "the antenna's signal is weak",
    "attitude_invalid": "the reported pitch/roll cannot place the antenna",
    "no_compass": "no valid compass heading",
    "no_variation": "no magnetic variation",
}


# what the operator should do, by alarm (appended to every alarm's message, unless its detail
# already says what to check: the rules' texts above do)
ALARM_ACTIONS: Final[dict[str, str]] = {
    "compass_disturbed": "check what changed near the compass (radar or other equipment "
    "switched on or off, cargo moved), then acknowledge",
    "correction_too_large": "not applied: check the compass installation and the configured "
    "satellite, then accept or reject the proposal",
    "wrong_satellite": "check the satellite the ACU is set to against the configured one",
    "elevation_mismatch": "check the configured satellite, the ACU's elevation and that the "
    "vehicle stands level",
    "no_fix": "check the GPS receiver, its antenna and its cable",
    "compass_lost": "check the compass, its power and its cable; the heading is invalid "
    "(mode V) until it is back",
    "pointing_jump": "check which satellite the ACU tracks, its signal and its pointing, then "
    "acknowledge",
    "weak_signal": "check the ACU's signal and pointing (a side lobe or another satellite?)",
    "satellite_lost": "check the antenna: lock, tracking, a blockage (trees, buildings, a "
    "mast); verification resumes when the satellite is back",
}


def alarm_message(text: str, key: str, detail: str | None = None) -> str:
    """An alarm's message: what happened (``text``), the numbers (``detail``), and what to do
    (:data:`ALARM_ACTIONS`), e.g. "no valid compass heading; check the compass, ..."."""
    message = f"{text}: {detail}" if detail else text
    action = ALARM_ACTIONS.get(key)
    if action and (detail is None or "check " not in detail):
        message = f"{message}; {action}"
    return message


def format_since(t: float | None) -> str:
    """``HH:MM:SSZ`` of a UNIX time (the time as given for one outside the calendar)."""
    if t is None or not math.isfinite(t):
        return "?"
    try:
        return _dt.datetime.fromtimestamp(t, _dt.UTC).strftime("%H:%M:%SZ")
    except (OverflowError, OSError, ValueError):
        return f"{t:.0f}"


def reason_text(key: str, since_t: float | None, detail: str | None = None) -> str:
    """The plain words for a reason key, e.g. "held since 18:02:11Z: satellite lock lost"."""
    text = REASONS.get(key, ("E", key))[1]
    return text.format(since=format_since(since_t), detail=detail or "evidence lost")


# --------------------------------------------------------------------------------------------
# The state


@dataclass(frozen=True, slots=True)
class EvidenceLimits:
    """The evidence thresholds (fields of EngineConfig of the same names)."""

    hold_s: float = 60.0
    pointing_jump_deg: float = 0.5
    pointing_step_deg: float = 0.25
    compass_jump_deg: float = 0.25
    compass_fast_s: float = 2.0
    signal_drop: float = 3.0
    max_drift_m: float = 30.0
    resume_samples: int = 3
    resume_tolerance_deg: float = 0.3


_SIGMAS: Final = 5.0  # standard deviations of the fast compass test
_BLOCK_S: Final = 0.5  # the fast compass test runs once per block of this many seconds
# the compass CUSUM (see Evidence._cusum): allowance and decision interval in standard
# deviations of a block mean (one-sided false alarm about once a week of verified time at
# 2 blocks a second), and the full blocks within which a step of the undetected-step bound is
# seen with 99 % (the time-to-alert, 2 s, less the block the step falls in)
CUSUM_K: Final = 1.5
CUSUM_H: Final = 4.0
_CUSUM_BLOCKS: Final = 3.0
_Z_CLIP: Final = CUSUM_K + 0.5 * CUSUM_H  # a block's contribution is clipped to h / 2
_CUSUM_WINDOWS: Final = 64  # windows (results) whose compass samples are kept for it
_Z99: Final = 2.326  # one-sided 99 % point of the normal distribution
# losses that a short confirmation may end (the ACU or the GPS paused; the same satellite,
# pointing and compass come back); any other (another satellite, a changed identity, a weak
# signal, a pointing jump, an impossible attitude) needs a window's result
RESUMABLE: Final = frozenset(
    {
        "acu_not_tracking",
        "acu_not_locked",
        "acu_silent",
        "acu_gap",
        "no_fix",
        "fix_stale",
        "no_pointing",
        "no_compass",
        "no_variation",
    }
)


class RunningAngles(Protocol):
    """The engine's running statistics of the open window's compass samples: each angle
    as its deviation from ``anchor``, their sum ``sd`` and count ``n``."""

    anchor: float
    n: int
    sd: float


_SIGNAL_SAMPLES: Final = 3  # the signal test averages the last few samples (1 Hz: 2 s)


@dataclass(slots=True)
class Loss:
    key: str  # what was lost (LOSS_TEXT)
    t: float  # when
    lift: Literal["sample", "result"]  # what ends it: the next sample in line, or a result
    # every cause since it began is in RESUMABLE: a short confirmation may end it
    resumable: bool = False


class Evidence:
    """The baseline at this site, the per-sample tests, the loss of evidence and the reason.

    The engine calls :meth:`on_compass` on every compass sample, :meth:`on_acu` on every ACU
    sample that passed the gates, :meth:`lose` when a gate blocks one, :meth:`on_result` on
    every window's result, :meth:`reset` when the site ends."""

    def __init__(self, limits: EvidenceLimits) -> None:
        self.limits = limits
        self.loss: Loss | None = None
        # blocked after a rejected re-pointing: (text) until a fresh acquisition
        self.blocked: str | None = None
        self.fresh = False  # since blocked, the ACU left tracking-with-lock
        self.reason: str = "raw"
        self.since_t: float | None = None
        self.detail: str | None = None
        self.resumes = 0  # losses ended by a short confirmation
        self.cusum_alarms = 0  # compass steps the CUSUM saw
        self._init_site()

    def _init_site(self) -> None:
        self.pointing: float | None = None  # baseline pointing (frame of the window samples)
        self._suspect: tuple[float, float] | None = None  # (t, pointing) out of line
        self._signals: deque[float] = deque(maxlen=60)  # signals of samples in results
        self._win_signals: deque[float] = deque(maxlen=30)  # of samples since the last result
        self._recent_signal: deque[float] = deque(maxlen=_SIGNAL_SAMPLES)
        self.signal_level: float | None = None
        self.identity: tuple[str | None, float | None] | None = None
        # the compass samples of the last windows that gave results, by their start (the
        # noise of a correction's windows, with its correlation, sizes the CUSUM)
        self._stats: deque[tuple[float, _protection.WindowStats]] = deque(maxlen=_CUSUM_WINDOWS)
        self._rate = 0.0  # compass samples per second (last block)
        self._compass_reset()

    def _compass_reset(self) -> None:
        self.compass: float | None = None  # baseline compass mean
        self._compass_sd = 0.0  # its standard error
        self._noise = 0.0  # rms of a compass sample about the window mean
        self._spread = 0.0  # largest deviation of a sample from the window mean
        # when the fast compass test runs next (every _BLOCK_S; never without a baseline)
        self.next_t = math.inf
        # (t, running sum, count, first sample's t) of the engine's window compass sums
        self._snaps: deque[tuple[float, float, int, float | None]] = deque()
        self._jumped = False  # the fast test fired since the last result
        # |fast mean − baseline| once a second: the site's own scatter of the test
        self._diffs: deque[float] = deque(maxlen=21)
        self._scatter = 0.0  # median(_diffs) / 0.6745, once there are 5
        self._scatter2 = 0.0
        self._noise2 = 0.0  # _noise², _compass_sd², the test's floor² (see check_compass)
        self._compass_se2 = 0.0
        self._floor2 = self.limits.compass_jump_deg**2
        self._next_diff_t = -math.inf
        # the CUSUM: the compass mean the correction in use was verified at, the two sums,
        # the long-run standard deviation of one compass sample (inf: unknown, no CUSUM)
        self.ref: float | None = None
        self._cpos = self._cneg = 0.0
        self._lr = math.inf
        self._bsum = 0.0  # the block's compass samples: Σ (sample − ref), count, start
        self._bn = 0
        self._bt: float | None = None
        # a step no larger than this may go unseen within the time-to-alert: in the mode-A
        # protection level (set at each verification)
        self.undetected_deg = 0.0
        self._resume_n = 0  # samples in line since the last loss of evidence

    def set_limits(self, limits: EvidenceLimits) -> None:
        self.limits = limits

    def reset(self) -> None:
        """The site ended (a new deployment, an operator Clear): no baseline, no block."""
        self.blocked = None
        self.fresh = False
        self.loss = None
        self._init_site()

    def compass_changed(self) -> None:
        """The heading changed (moving_compass): the compass and pointing baselines are void."""
        self.pointing = None
        self._suspect = None
        self._compass_reset()

    # ---- losses

    def lose(self, t: float, key: str, lift: Literal["sample", "result"] = "result") -> None:
        self._resume_n = 0
        loss = self.loss
        if loss is None:
            self.loss = Loss(key, t, lift, key in RESUMABLE)
            return
        if key not in RESUMABLE:
            loss.resumable = False
        if lift == "result" and loss.lift == "sample":
            loss.lift = "result"  # the stronger rule wins; the loss keeps its start
            loss.key = key

    def _maybe_resume(
        self, t: float, dp: float | None, arc: RunningAngles, window_open: bool
    ) -> None:
        """A sample in line during a loss: after ``resume_samples`` of them in a row, each
        within ``resume_tolerance_deg`` of the site's pointing, the same satellite identity
        (a changed one makes the loss not resumable), within ``hold_s`` of the loss, and the
        compass mean since they began within the undetected-step bound of the compass the
        correction was verified at (less its own 99 % noise), the loss ends: verified again
        without waiting for a window's result."""
        loss = self.loss
        if loss is None or loss.lift != "result" or not loss.resumable or self.ref is None:
            return
        lim = self.limits
        if t - loss.t > lim.hold_s:
            return  # held too long: the correction is stale, a confirmation is needed
        if dp is None or abs(dp) > lim.resume_tolerance_deg:
            self._resume_n = 0
            return
        self._resume_n += 1
        n = arc.n
        if self._resume_n < lim.resume_samples or not window_open or n < 2:
            return
        diff = _wrap180(arc.anchor + arc.sd / n - self.ref)
        limit = self.undetected_deg - _Z99 * self._lr / math.sqrt(n)
        if abs(diff) <= limit:
            self.loss = None
            self._resume_n = 0
            self.resumes += 1

    # ---- the compass

    def _fast_mean(
        self, t: float, arc: RunningAngles, first_t: float | None
    ) -> tuple[float, int, bool] | None:
        """(mean compass of about the last ``compass_fast_s`` − the baseline, the samples it
        is of, whether it spans the whole ``compass_fast_s``), from the engine's running sums
        of the open window's compass samples (``arc``; ``first_t`` the time of its first
        sample, which changes when the sums are rebuilt) and the snapshots of them taken at
        each test: O(1)."""
        base = self.compass
        n = arc.n
        if base is None or n == 0:
            return None
        snaps = self._snaps
        if snaps and snaps[-1][3] != first_t:
            snaps.clear()  # the sums were rebuilt: older snapshots do not apply
        t0 = t - self.limits.compass_fast_s
        while len(snaps) > 1 and snaps[1][0] <= t0:
            snaps.popleft()
        if snaps and snaps[0][0] <= t0 and snaps[0][2] < n:
            sd = arc.sd - snaps[0][1]
            k = n - snaps[0][2]
            full = True
        else:  # the window began less than a span ago: all of its samples
            sd, k, full = arc.sd, n, False
        return _wrap180(arc.anchor + sd / k - base), k, full

    def check_compass(self, t: float, arc: RunningAngles, first_t: float | None) -> float | None:
        """The fast compass test, at ``t`` (the engine calls it once ``t >= next_t``, every
        ``_BLOCK_S``: half a second more to alert at most, nothing per sample). ``arc`` and
        ``first_t`` as for :meth:`_fast_mean` (the same arithmetic, inline: this runs twice a
        second). Returns the step (degrees) when it sees one, else None."""
        self.next_t = t + _BLOCK_S
        if self.ref is not None:
            step = self._cusum(t)
            if step is not None:
                return step
        n = arc.n
        base = self.compass
        if not n or base is None:
            return None
        snaps = self._snaps
        if snaps and snaps[-1][3] != first_t:
            snaps.clear()  # the sums were rebuilt: older snapshots do not apply
        total = arc.sd
        snaps.append((t, total, n, first_t))
        if self._jumped:
            return None  # one step per baseline; the ACU samples still compare with it
        t0 = t - self.limits.compass_fast_s
        while len(snaps) > 1 and snaps[1][0] <= t0:  # the current one is newer than t0
            snaps.popleft()
        s0 = snaps[0]
        full = s0[0] <= t0 and s0[2] < n
        if full:
            total -= s0[1]
            n -= s0[2]
        if n < 5:
            return None
        mean = (arc.anchor + total / n - base + 180.0) % 360.0 - 180.0
        # beyond max(floor, 5 sd): sd² from the samples' noise and the baseline's standard
        # error, or the site's scatter once known (else the floor is the last window's spread)
        var = self._noise2 / n + self._compass_se2
        if self._scatter2 > var:
            var = self._scatter2
        m2 = mean * mean
        if m2 > self._floor2 and m2 > _SIGMAS * _SIGMAS * var:
            self._jumped = True
            return mean
        if full and t >= self._next_diff_t:
            diffs = self._diffs
            diffs.append(abs(mean))  # the site's scatter of the test, once a second
            if len(diffs) >= 5:
                self._scatter = statistics.median(diffs) / 0.6745
                self._scatter2 = self._scatter * self._scatter
                self._floor2 = self.limits.compass_jump_deg**2
            self._next_diff_t = t + 1.0
        return None

    def add_compass(self, heading: float) -> None:
        """A compass sample while a verified correction is watched (``ref`` is set): into the
        CUSUM's block (O(1))."""
        self._bsum += (heading - self.ref + 180.0) % 360.0 - 180.0  # type: ignore[operator]
        self._bn += 1

    def _cusum(self, t: float) -> float | None:
        """One block of the two-sided CUSUM on the compass: the mean of the samples since the
        last test minus the compass the correction was verified at, in standard deviations
        of such a mean (the long-run one, so a correlated compass counts for what it is
        worth). A sum beyond CUSUM_H is a step: returned (the block's difference), and the
        CUSUM stops until the next verification. It runs with or without a pointing window
        (between windows, while the lock is lost)."""
        k = self._bn
        bt, self._bt = self._bt, t
        if k == 0:
            return None
        x = self._bsum / k
        self._bsum = 0.0
        self._bn = 0
        if bt is not None and t > bt:
            self._rate = k / (t - bt)
        lr = self._lr
        if lr == math.inf or lr <= 0.0:
            return None
        z = x * math.sqrt(k) / lr
        # one block alone never decides (a compass spike): at most half the interval each
        if z > _Z_CLIP:
            z = _Z_CLIP
        elif z < -_Z_CLIP:
            z = -_Z_CLIP
        cp = self._cpos + z - CUSUM_K
        cn = self._cneg - z - CUSUM_K
        self._cpos = cp if cp > 0.0 else 0.0
        self._cneg = cn if cn > 0.0 else 0.0
        if cp > CUSUM_H or cn > CUSUM_H:
            self.ref = None
            self._cpos = self._cneg = 0.0
            self.cusum_alarms += 1
            return x
        return None

    def verified(self, compass_deg: float, results: Sequence[Result]) -> None:
        """A correction was verified (applied or confirmed) at this compass mean, from these
        windows' results: the CUSUM watches the compass against it from now, and the
        undetected-step bound is set from those windows' compass noise (with its correlation;
        unknown: no CUSUM), their compass rate and the fast test's limits."""
        self.ref = compass_deg
        self._cpos = self._cneg = 0.0
        self._bsum = 0.0
        self._bn = 0
        starts = {r.t_start for r in results}
        stats = [w for t0, w in self._stats if t0 in starts]
        if len(stats) < len(starts):
            stats = []  # some are gone: the noise is not known
        se, _n_eff = _protection.compass_standard_error_of(stats)
        total = sum(w[0] for w in stats)
        self._lr = se * math.sqrt(total) if math.isfinite(se) and total else math.inf
        # the compass rate: the verifying windows' own (samples less one per window, over
        # their spans: never more than it was), or the CUSUM's last block's if lower; a faster
        # rate assumed than the compass has would make the bound too small
        span = sum(r.t_end - r.t_start for r in results)
        counted = sum(r.compass_samples for r in results) - len(results)
        rate = counted / span if span > 0.0 and counted > 0 else 0.0
        if self._rate > 0.0 and (rate <= 0.0 or self._rate < rate):
            rate = self._rate
        if rate <= 0.0:
            rate = 1.0  # unknown: the slowest compass this engine verifies with
        per_block = max(1.0, rate * _BLOCK_S)
        # the CUSUM's sum after m full blocks of a step δ is m (δ/σ_b − k) ± √m: beyond h with
        # 99 % from δ = (k + (h + z √m) / m) σ_b
        m = _CUSUM_BLOCKS
        sigma_b = self._lr / math.sqrt(per_block)
        bound = (CUSUM_K + (CUSUM_H + _Z99 * math.sqrt(m)) / m) * sigma_b
        if not sigma_b > 0.0:
            bound = math.inf  # no noise measured: no CUSUM (it divides by it); the fast test's
        # the fast test: a step beyond its threshold plus the 99 % noise of its mean, of which
        # its span holds (span − one block) / span within the time-to-alert
        span = self.limits.compass_fast_s
        var = self._noise2 / max(1.0, rate * span) + self._compass_se2
        if self._scatter2 > var:
            var = self._scatter2
        fast = math.sqrt(max(self._floor2, _SIGMAS * _SIGMAS * var)) + _Z99 * math.sqrt(var)
        if span > _BLOCK_S:
            fast *= span / (span - _BLOCK_S)
        self.undetected_deg = min(bound, fast)

    # ---- the ACU

    def acu_status(self, tracking_locked: bool) -> None:
        """Every ACU status: one that is not tracking-with-lock counts towards a fresh
        acquisition."""
        if not tracking_locked and self.blocked is not None:
            self.fresh = True

    def on_acu(
        self,
        t: float,
        pointing: float,
        signal: float | None,
        sat_id: str | None,
        sat_lon: float | None,
        arc: RunningAngles,
        samples: deque[tuple[float, float]] | None,
    ) -> tuple[Rule, Change] | None:
        """An ACU sample that passed the gates. Returns the rule that fired (with the change)
        when it calls for an action, None when the sample may enter the window. ``arc``: the
        engine's compass sums, ``samples`` the open window's compass samples (None: no window;
        as for :meth:`check_compass`). A position jump is the engine's drift gate's, on every
        fix."""
        lim = self.limits
        ident = self.identity
        if ident is None:
            self.identity = (sat_id, sat_lon)
        elif ident[0] != sat_id or ident[1] != sat_lon:
            self.identity = (sat_id, sat_lon)
            self.lose(t, "identity_changed")
            self._suspect = None
        drop: float | None = None
        if signal is not None and signal == signal:  # not NaN
            recent = self._recent_signal
            recent.append(signal)
            if self.signal_level is not None and len(recent) == _SIGNAL_SAMPLES:
                drop = self.signal_level - sum(recent) / _SIGNAL_SAMPLES
        dp: float | None = None
        base = self.pointing
        if base is not None:
            dp = (pointing - base + 180.0) % 360.0 - 180.0
        in_line = (dp is None or -lim.pointing_jump_deg <= dp <= lim.pointing_jump_deg) and (
            drop is None or drop <= lim.signal_drop
        )  # every rule but steady and compass_step needs one of these beyond its limit
        if in_line and self.blocked is None:
            self._in_line(signal)  # the common case, without walking the table
            if self.loss is not None:
                self._maybe_resume(t, dp, arc, samples is not None)
            return None
        dc: float | None = None
        if not in_line:
            fm = self._fast_mean(t, arc, samples[0][0] if samples else None)
            dc = fm[0] if fm is not None else None
        change = Change(
            compass_deg=dc,
            pointing_deg=dp,
            signal_drop=drop,
            compass_limit=max(lim.compass_jump_deg, lim.pointing_jump_deg),
            pointing_limit=lim.pointing_jump_deg,
            position_limit=lim.max_drift_m,
            signal_limit=lim.signal_drop,
        )
        rule = classify(change)
        if rule.action == "none" or rule.action == "recorrect":
            # in line (a compass step is the fast compass test's business)
            if self.blocked is not None and not self.fresh:
                self._suspect = None
                return RULES_BY_KEY["repointed"], change  # still waiting for a fresh lock
            self._in_line(signal)
            if self.loss is not None and self.blocked is None:
                self._maybe_resume(t, dp, arc, samples is not None)
            return None
        if rule.action == "reject" and dp is not None:
            s = self._suspect
            if s is None or abs(_wrap180(pointing - s[1])) > lim.pointing_jump_deg:
                # the first sample out of line (or not near the one before): a suspect
                self._suspect = (t, pointing)
                self.lose(t, "pointing_off", "sample")
                if self.blocked is not None:
                    return rule, change
                return None
            self._suspect = None
        return rule, change

    def _in_line(self, signal: float | None) -> None:
        self._suspect = None
        loss = self.loss
        if loss is not None and loss.lift == "sample":
            self.loss = None
        if signal is not None and signal == signal:
            self._win_signals.append(signal)

    def block(self, t: float, text: str) -> None:
        """A re-pointing was rejected: the verified state ends; a fresh acquisition needed."""
        self.blocked = text
        self.fresh = False
        self._suspect = None
        self.lose(t, "pointing_jump")

    # ---- results

    def on_result(
        self,
        pointing: float,
        compass: float,
        compass_se: float,
        noise: float,
        spread: float,
        stats: tuple[float, _protection.WindowStats] | None = None,
    ) -> None:
        """A window gave a result: it is the site's baseline now. The pointing baseline is
        kept once set (a re-pointing must not move it), the compass one follows. ``stats``:
        the window's start and compass samples (:func:`app.engine.protection.window_stats`)."""
        if stats is not None:
            self._stats.append(stats)
        if self.pointing is None:
            self.pointing = pointing
        self.compass = compass
        self._compass_sd = compass_se
        self._noise = noise
        self._spread = spread
        self._noise2 = noise * noise
        self._compass_se2 = compass_se * compass_se
        floor = self.limits.compass_jump_deg
        if len(self._diffs) < 5 and spread > floor:
            floor = spread  # until the site's scatter is known: beyond every sample of it
        self._floor2 = floor * floor
        self._jumped = False
        self.next_t = -math.inf  # the fast compass test runs from the next sample
        self.blocked = None
        self.fresh = False
        self._signals.extend(self._win_signals)
        self._win_signals.clear()
        if self._signals:
            self.signal_level = statistics.median(self._signals)

    def set_pointing(self, pointing: float) -> None:
        """An applied satellite correction's pointing is the site's pointing baseline."""
        self.pointing = pointing

    # ---- the reason

    def set_reason(self, key: str, t: float, since: float | None, detail: str | None) -> None:
        if key != self.reason:
            self.reason = key
            self.since_t = since if since is not None else t
        elif key == "held" and since is not None:
            self.since_t = since
        self.detail = detail

    def text(self) -> str:
        """The reason in words, ``detail`` as it is (the engine formats its keys)."""
        return reason_text(self.reason, self.since_t, self.detail)


__all__ = [
    "ALARM_ACTIONS",
    "CUSUM_H",
    "CUSUM_K",
    "LOSS_TEXT",
    "REASONS",
    "RESUMABLE",
    "RULES",
    "Action",
    "Change",
    "Evidence",
    "EvidenceLimits",
    "Loss",
    "ReasonKey",
    "Rule",
    "alarm_message",
    "classify",
    "format_since",
    "reason_text",
    "rule_text",
]
