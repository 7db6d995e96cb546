"""The correction's life: decided, proposed, applied, confirmed, held, stale; the output.

Owns the correction in use (:class:`_Applied`), the pending proposal (:class:`_Proposal`), the
fate of every proposal (for refusals), the id sequence, the learned deviation curve and
whether this deployment still wants an estimate from it, and the derived output (correction,
mode, uncertainty, id) with the time the correction goes stale by age. The decision on each
new correction walks :data:`app.engine.decisions.DECISIONS` (:meth:`_decide` builds the
situation and carries out the row); staleness, the hold after a loss of evidence and the
output's reason are here too.

A mixin of :class:`app.engine.core.Engine`: what it uses of the other parts is declared at the
end of the class, under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from app.engine import evidence as _evidence
from app.engine import protection as _protection
from app.engine.angles import _wrap180
from app.engine.config import _MOVING_HOLD_S, NOT_A_LOSS, EngineConfig, _stale_text
from app.engine.decisions import Applied, Situation, decide
from app.engine.deviation import DeviationCurve
from app.engine.events import (
    ActionConflict,
    ActionInvalid,
    Approval,
    CorrectionApplied,
    CorrectionConfirmed,
    CorrectionInputs,
    CorrectionProposed,
    CorrectionRejected,
    CorrectionSource,
    DeviationEstimate,
    Event,
    Mode,
    Result,
)
from app.engine.magnetic import VariationSelector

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


class LifePart:
    """The correction's life and the output it gives (a part of :class:`Engine`)."""

    _next_id: int
    _applied: _Applied | None
    _proposal: _Proposal | None
    _decided: dict[int, str]
    _deviation: DeviationCurve | None
    _estimate_due: bool
    _out: tuple[float | None, Mode, float | None, int | None]
    _out_key: tuple[Any, ...] | None
    _ages_at: float

    def _init_life(self, next_id: int) -> None:
        self._next_id = int(next_id)
        self._applied = None
        self._proposal = None
        self._decided = {}  # proposal id -> "applied" | "rejected"
        # the learned deviation curve, and whether this deployment still wants an estimate
        self._deviation = None
        self._estimate_due = True
        self._out = (None, "E", None, None)
        self._out_key = None  # what _refresh_output last computed from
        self._ages_at = math.inf  # when the applied correction goes stale by age

    def _decide(
        self, t: float, value: float, inputs: CorrectionInputs, events: list[Event]
    ) -> None:
        """Walk the decision table (app/engine/decisions.py) on a new correction and carry out
        the row that matches."""
        a = self._applied
        kind: Applied
        if a is None:
            kind = "none"
        elif a.source == "override":
            kind = "override"
        elif a.deployment != self._deployment:
            kind = "elsewhere"
        else:
            kind = a.source
        moved = None
        if a is not None and (kind == "satellite" or kind == "restored"):
            moved = self._pointing_change(inputs, a)
        situation = Situation(
            value_deg=value,
            applied=kind,
            gap_deg=abs(_wrap180(value - a.value_deg)) if a is not None else math.inf,
            spread_deg=inputs.spread_deg,
            auto=self.approval == "auto",
            pointing_moved=moved is not None,
        )
        row = decide(situation, self.config)
        if row.count is not None:
            self._count(row.count)
        if row.alarm is not None:
            cfg = self.config
            applied = a.value_deg if a is not None else math.nan
            detail = row.detail.format(value=value, applied=applied, **cfg.as_dict())
            self._raise(t, row.alarm, events, detail=detail)
        if row.withdraw is not None:
            self._withdraw(t, row.withdraw, events)
        if row.stale is not None and a is not None:
            a.stale = row.stale
        if row.action == "confirm":
            assert a is not None  # a confirmation has a correction in use
            self._confirm(t, a, value, inputs, events)
        elif row.action == "apply":
            self._apply(t, self._new_id(), value, "satellite", "engine", row.reason, inputs, events)
        elif row.action == "propose":
            assert row.reason is not None  # every proposal says why
            self._propose(t, value, inputs, row.reason, events)
        else:  # reject: the change is the antenna's, not the compass's: never applied
            assert a is not None and moved is not None
            self._reject_change(t, value, a, moved, events)

    def _confirm(
        self, t: float, a: _Applied, value: float, inputs: CorrectionInputs, events: list[Event]
    ) -> None:
        """New results agree with the correction in use: it is verified again."""
        a.stale = None
        a.t_verified = t
        # the correction kept is not the one just measured: its error can be the measured
        # one's plus the gap between them (up to follow_threshold_deg), a systematic part
        gap = abs(_wrap180(value - a.value_deg))
        a.uncertainty_deg = inputs.uncertainty_deg + gap
        a.bias_deg = self._bias_of(inputs) + gap
        self._ev.loss = None  # three new results agree: the evidence is back
        self._ev.verified(inputs.compass_deg, inputs.results)
        events.append(CorrectionConfirmed(t, a.id, a.value_deg, value, inputs))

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
        if reason != "compass_disturbed" and "compass_disturbed" in self._alarms:
            # the alarm's numbers name a correction no longer in use: restate them
            why = reason or source
            self._raise(
                t,
                "compass_disturbed",
                events,
                detail=f"since then {value:+.2f}° in use ({why}, by {author})",
            )
        self._ev.loss = None  # a new correction: what was lost before does not hold it
        gate = self._gate
        if gate is not None and gate not in NOT_A_LOSS:
            # ...but what is missing now does (the ACU silent, the lock gone when an operator
            # accepts): the correction is held, not verified, until the evidence is back
            self._ev.lose(t, gate)
        if inputs is not None and source == "satellite":
            self._ev.set_pointing(inputs.pointing_az_deg)
            self._ev.verified(inputs.compass_deg, inputs.results)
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

    def _end_verified(self, key: str) -> None:
        """A step test or the evidence says the correction in use is no longer verified."""
        a = self._applied
        if a is not None and a.source != "override" and a.stale is None:
            a.stale = key

    def _reject_repointing(self, t: float, text: str, events: list[Event]) -> None:
        self._raise(t, "pointing_jump", events, detail=text)
        self._ev.block(t, text)
        self._results.clear()
        self._step_suspect = None
        a = self._applied
        if a is not None and a.source in ("satellite", "restored"):
            self._end_verified("repointed")

    def _pointing_change(
        self, inputs: CorrectionInputs, a: _Applied
    ) -> tuple[_evidence.Rule, _evidence.Change] | None:
        """Walk the evidence rules on a new correction against the one in use (same site):
        the rule and the change when the change is not the compass's (the antenna
        re-pointed), else None. No side effects: :meth:`_reject_change` carries it out."""
        old = a.inputs
        if old is None or (old.pitch_deg is None) != (inputs.pitch_deg is None):
            return None  # nothing to compare with (restored), or another pointing frame
        cfg = self.config
        change = _evidence.Change(
            compass_deg=_wrap180(inputs.compass_deg - old.compass_deg),
            pointing_deg=_wrap180(inputs.pointing_az_deg - old.pointing_az_deg),
            compass_limit=cfg.compass_jump_deg,
            pointing_limit=cfg.pointing_step_deg,
        )
        rule = _evidence.classify(change)
        if rule.action in ("none", "recorrect"):
            return None
        return rule, change

    def _reject_change(
        self,
        t: float,
        value: float,
        a: _Applied,
        moved: tuple[_evidence.Rule, _evidence.Change],
        events: list[Event],
    ) -> None:
        """A new correction whose change the evidence puts on the antenna: never applied."""
        rule, change = moved
        self._count("pointing_jump")
        text = _evidence.rule_text(_evidence.RULES_BY_KEY["repointed"], change)
        if rule.key != "repointed":
            text = _evidence.rule_text(_evidence.RULES_BY_KEY["unexplained"], change)
        text = f"{text} (measured {value:+.2f}°, applied {a.value_deg:+.2f}°)"
        self._reject_repointing(t, text, events)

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

    def _reason_words(self) -> str:
        """The current reason in words, its cause formatted only now (not on every update)."""
        ev = self._ev
        detail = ev.detail
        if ev.reason == "held" and detail is not None:
            detail = _evidence.LOSS_TEXT.get(detail, detail)
        elif ev.reason == "stale" and detail is not None:
            detail = _stale_text(detail, self.config)
        return _evidence.reason_text(ev.reason, ev.since_t, detail)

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

    def _applied_dict(self) -> dict[str, Any] | None:
        """The correction in use, for the snapshot."""
        a = self._applied
        if a is None:
            return None
        return {
            "id": a.id,
            "value_deg": a.value_deg,
            "source": a.source,
            "t_applied": a.t_applied,
            "t_verified": a.t_verified,
            "stale": a.stale is not None,
            "stale_reason": a.stale,
            "stale_text": _stale_text(a.stale, self.config) if a.stale else None,
            "uncertainty_deg": a.uncertainty_deg,
            "inputs": a.inputs.as_dict() if a.inputs is not None else None,
            "estimate": a.estimate.as_dict() if a.estimate is not None else None,
        }

    def _proposal_dict(self) -> dict[str, Any] | None:
        """The pending proposal, for the snapshot."""
        p = self._proposal
        if p is None:
            return None
        return {
            "id": p.id,
            "t": p.t,
            "value_deg": p.value_deg,
            "reason": p.reason,
            "inputs": p.inputs.as_dict(),
        }

    if TYPE_CHECKING:  # of the other parts (they own it)
        _compass_lost: bool
        _compass_noise_deg: float
        _deployment: int
        _alarms: dict[str, Any]
        _ev: _evidence.Evidence
        _fix: tuple[float, float, float, float] | None
        _gate: str | None
        _heading_raw: float | None
        _last_motion_t: float | None
        _moving: bool
        _results: list[Result]
        _step_suspect: Result | None
        _t: float | None
        _variation: VariationSelector
        approval: Approval
        config: EngineConfig

        def _attitude_at(self, t: float) -> tuple[float, float] | None: ...
        def _count(self, gate: str) -> None: ...
        def _expected_elevation(self, fix: tuple[float, float, float, float]) -> float: ...
        def _raise(
            self, t: float, key: str, events: list[Event], detail: str | None = None
        ) -> None: ...
        def _update(self, t: float, events: list[Event]) -> None: ...
