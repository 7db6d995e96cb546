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

4. The correction's life. On each new correction the engine walks the decision table
   (:data:`app.engine.decisions.DECISIONS`: rows of condition -> action -> the words the
   operator reads; first match wins; nothing else decides), in short:
     within follow_threshold of applied-> confirm (the applied one is verified again: mode A);
                                          auto approval and more than refine_threshold
                                          (0.1°) off -> the new one replaces it (refined),
                                          unless the evidence puts the change on the antenna
     too large                         -> propose + alarm correction_too_large
     override in force                 -> propose (the operator decides)
     nothing applied in this deployment-> apply (auto) / propose (manual); an estimated
                                          correction (item 6) counts as nothing applied
     the evidence says the antenna moved-> reject: never applied, alarm pointing_jump
     restored, disagreeing             -> apply (auto) / propose (manual), no alarm
     otherwise                         -> alarm compass_disturbed, and apply (auto) / propose
   The engine walks two tables, each with one job: :data:`app.engine.evidence.RULES` says
   which sensor moved (on an ACU sample out of line, and on a new correction against the one
   in use), :data:`DECISIONS` what a new correction does (it asks the first). The step shown
   (:data:`STEPS`) is derived in its list's order by :meth:`Engine._derive_step`.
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

The parts (each a module that owns its state; :class:`Engine` is the face that joins them):

  config.py    EngineConfig; the gate / alarm / staleness / step words (no state)
  angles.py    circular means and spreads, running statistics of angles (no state)
  compass.py   compass samples, true headings, the variation, the compass step tests
  motion.py    GPS position and speed, motion and settling, deployments, attitude
  window.py    ACU samples, the safety gates and their counts, the pointing window
  results.py   results, the result step test, a correction's inputs and protection level
  life.py      the correction's life: decision, proposal, apply, confirm, hold, stale,
               estimate; the output's mode, uncertainty and reason
  alarms.py    the active alarms
  evidence.py  the evidence model (which sensor moved); protection.py the protection level;
               deviation.py the learned deviation curve; attitude.py, magnetic.py

Each part is a mixin class of :class:`Engine` that holds the state it owns (declared at the
top of its class, set in its ``_init_*``); what it uses of another part is declared at the
end of its class under ``TYPE_CHECKING`` (for the type checker; nothing at run time). This
module is the face: :meth:`Engine.feed`, :meth:`Engine.tick`, :meth:`Engine.operator`,
:meth:`Engine.snapshot`, the settings calls, and the derived step and state. It is a little
over 600 lines because this theory of operation, the whole engine's, is 125 of them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, get_args

from app import geodesy
from app.engine import evidence as _evidence
from app.engine.alarms import AlarmsPart
from app.engine.angles import (  # noqa: F401  (re-exported: tests use them from here)
    _Arc,
    _circ_halves,
    _circ_mean_spread,
    _wrap180,
    _wrap360,
)
from app.engine.compass import CompassPart
from app.engine.config import (
    _MOVING_HOLD_S,
    ALARMS,
    GATES,
    LATCHED_ALARMS,
    MOVING_GATES,
    STALE_REASONS,
    STEPS,
    EngineConfig,
    Step,
    _stale_text,
    gate_text,
)
from app.engine.decisions import DECISIONS
from app.engine.events import (
    Accept,
    AckAlarm,
    ActionConflict,
    ActionInvalid,
    Approval,
    Clear,
    CorrectionRejected,
    Event,
    Mode,
    OperatorAction,
    OperatorActionEvent,
    Override,
    Reject,
    Result,
    Role,
    StateChanged,
)
from app.engine.life import LifePart
from app.engine.magnetic import MagneticModel, parse_date
from app.engine.motion import MotionPart
from app.engine.results import ResultsPart
from app.engine.window import WindowPart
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
from app.satellites import DEFAULT_SATELLITE, Satellite

_INF = math.inf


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


class Engine(CompassPart, MotionPart, WindowPart, ResultsPart, LifePart, AlarmsPart):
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
        # False: compass samples update the state but return no HeadingOutput (batch replays
        # that only want corrections and the final state)
        self._emit_headings = emit_headings
        # counters
        self._counts: dict[str, int] = {"rejected": 0, "unknown": 0, "ignored": 0, "windows": 0}
        self._role_counts: dict[str, int] = {"compass": 0, "gps": 0, "acu": 0}
        self._rejected_by_reason: dict[str, int] = {}
        self._t: float | None = None
        # the parts, each with the state it owns
        self._init_compass(magnetic)
        self._init_motion()
        self._init_window()
        self._init_results()
        self._init_life(next_id)
        self._init_alarms()
        # the evidence model: the site's baseline, losses, the output's reason
        self._ev = _evidence.Evidence(self.config.evidence_limits())

        # derived output state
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
            if "compass_disturbed" in self._alarms:  # its numbers named a correction in use
                self._raise(
                    t,
                    "compass_disturbed",
                    events,
                    detail=f"since then the correction was cleared by {author}: raw compass",
                )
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
            applied=self._applied_dict(),
            proposal=self._proposal_dict(),
            alarms=self._alarms_list(),
            position=self._position_dict(),
            acu=self._acu_dict(),
            compass=self._compass_dict(),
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
            "resumes": ev.resumes,
            "compass_cusum_steps": ev.cusum_alarms,
            "undetected_step_deg": ev.undetected_deg,
            "loss": {"key": loss.key, "t": loss.t, "lift": loss.lift} if loss else None,
        }

    def reason_text(self, key: str, since_t: float | None) -> str:
        """Plain words for a heading output's reason: the engine's own (with its cause) when
        it is the current one, else the key's generic words."""
        ev = self._ev
        if key == ev.reason and since_t == ev.since_t:
            return self._reason_words()
        return _evidence.reason_text(key, since_t)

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
    "MOVING_GATES",
    "STALE_REASONS",
    "STEPS",
    "Engine",
    "EngineConfig",
    "EngineState",
    "gate_text",
]
