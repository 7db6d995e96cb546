"""The decision table (app/engine/decisions.py): each row named, exercised through the engine.

Each row has a test that puts a real :class:`Engine` in the row's situation, hands it a new
correction (the results stage calls ``_decide`` the same way), and checks what the operator
sees: the events and the correction in use. Each test also checks that the table alone picks
the row for a situation that the rows after it match too, so deleting a row, or swapping two
whose conditions overlap, fails a test (three neighbouring pairs never overlap, so their order
is free: override / fresh, fresh_manual / repointed, restored_manual / disturbed);
``test_the_rows_are_walked_in_this_order`` pins the order itself. The steps (STEPS) have a
test each too, on the engine's own derivation.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import pytest

from app.engine import (
    STEPS,
    Accept,
    AlarmRaised,
    CorrectionApplied,
    CorrectionConfirmed,
    CorrectionInputs,
    CorrectionProposed,
    DeviationEstimate,
    Engine,
    EngineConfig,
    Event,
    Override,
)
from app.engine.decisions import DECISIONS, DECISIONS_BY_KEY, Situation, decide

CFG = EngineConfig()
T0 = 1_000.0


def _inputs(value: float, *, pointing: float = 40.0, spread: float = 0.02) -> CorrectionInputs:
    """Inputs of a correction ``value`` = reference − pointing − compass at a fixed site."""
    ref = 180.0
    return CorrectionInputs(
        ref_az_deg=ref,
        pointing_az_deg=pointing,
        compass_deg=(ref - pointing - value) % 360.0,
        lat=37.5,
        lon=127.0,
        alt_m=30.0,
        satellite="Koreasat 5",
        sat_lon_deg=113.0,
        method="look",
        results=(),
        spread_deg=spread,
        uncertainty_deg=0.2,
    )


def _engine(approval: str = "auto") -> Engine:
    return Engine(approval=approval)


def _decide(eng: Engine, t: float, value: float, inputs: CorrectionInputs) -> list[Event]:
    events: list[Event] = []
    eng._decide(t, value, inputs, events)
    return events


def _measured(eng: Engine, value: float = 1.0) -> None:
    """A satellite-verified correction of this deployment in use (applied by the engine)."""
    auto = eng.approval
    eng.approval = "auto"
    _decide(eng, T0, value, _inputs(value))
    eng.approval = auto
    a = eng._applied
    assert a is not None and a.source == "satellite" and a.stale is None


def _of(events: list[Event], kind: type) -> list[Event]:
    return [e for e in events if isinstance(e, kind)]


def _alarms(events: list[Event]) -> list[str]:
    return [e.alarm for e in events if isinstance(e, AlarmRaised)]


def _row(situation: Situation) -> str:
    return decide(situation, CFG).key


def _situation(**kw: object) -> Situation:
    base: dict[str, object] = {
        "value_deg": 1.0,
        "applied": "satellite",
        "gap_deg": 0.3,
        "spread_deg": 0.02,
        "auto": True,
        "pointing_moved": False,
    }
    base.update(kw)
    return Situation(**base)


def test_the_rows_are_walked_in_this_order() -> None:
    assert [d.key for d in DECISIONS] == [
        "refine_repointed",
        "refine",
        "confirm",
        "too_large",
        "override",
        "fresh",
        "fresh_manual",
        "repointed",
        "restored",
        "restored_manual",
        "disturbed",
        "disturbed_manual",
    ]
    assert len(DECISIONS_BY_KEY) == len(DECISIONS)


def test_every_situation_has_a_row() -> None:
    kinds = ("none", "override", "elsewhere", "estimated", "satellite", "restored")
    for kind, auto, gap, spread, moved, value in itertools.product(
        kinds,
        (True, False),
        (0.0, 0.05, 0.3, 0.5, 0.51, 3.0),
        (0.0, 0.1, 0.2),
        (True, False),
        (1.0, -30.0),
    ):
        s = Situation(value, kind, gap, spread, auto, moved)
        assert decide(s, CFG).key in DECISIONS_BY_KEY


def test_a_refinement_the_evidence_puts_on_the_antenna_is_rejected_not_applied() -> None:
    assert _row(_situation(pointing_moved=True)) == "refine_repointed"
    eng = _engine()
    _measured(eng, 1.0)
    before = eng._applied
    # 0.3° off, from tight results; the compass held and the pointing moved 0.3°
    events = _decide(eng, T0 + 60, 1.3, _inputs(1.3, pointing=39.7))
    assert _alarms(events) == ["pointing_jump"]
    assert not _of(events, CorrectionApplied) and not _of(events, CorrectionConfirmed)
    assert eng._applied is before and before.stale == "repointed"


def test_a_correction_a_little_off_from_tight_results_refines_the_one_in_use() -> None:
    assert _row(_situation()) == "refine"
    eng = _engine()
    _measured(eng, 1.0)
    events = _decide(eng, T0 + 60, 1.3, _inputs(1.3))
    (applied,) = _of(events, CorrectionApplied)
    assert applied.reason == "refined" and applied.value_deg == 1.3
    assert _alarms(events) == []


def test_a_correction_within_the_follow_threshold_confirms_the_one_in_use() -> None:
    assert _row(_situation(gap_deg=0.05)) == "confirm"  # within refine_threshold_deg
    assert _row(_situation(spread_deg=0.2)) == "confirm"  # results too spread to refine
    assert _row(_situation(auto=False)) == "confirm"  # manual: never refined
    # a large correction an operator accepted is confirmed, not proposed again every 3 windows
    assert _row(_situation(value_deg=30.0, gap_deg=0.05)) == "confirm"
    eng = _engine()
    _measured(eng, 1.0)
    events = _decide(eng, T0 + 60, 1.05, _inputs(1.05))
    (confirmed,) = _of(events, CorrectionConfirmed)
    assert confirmed.measured_deg == 1.05
    assert eng._applied is not None and eng._applied.value_deg == 1.0
    assert eng._applied.t_verified == T0 + 60 and not _of(events, CorrectionApplied)


def test_a_correction_too_large_is_proposed_with_an_alarm_never_applied() -> None:
    assert _row(_situation(value_deg=30.0, applied="none", gap_deg=float("inf"))) == "too_large"
    # under an override too: the alarm says how large it is
    assert _row(_situation(value_deg=30.0, applied="override")) == "too_large"
    eng = _engine()
    events = _decide(eng, T0, 30.0, _inputs(30.0))
    assert _alarms(events) == ["correction_too_large"]
    (proposed,) = _of(events, CorrectionProposed)
    assert proposed.reason == "correction_too_large"
    assert eng._applied is None
    assert eng.snapshot().gate_counts.get("correction_too_large") == 1


def test_a_correction_under_an_override_is_only_proposed() -> None:
    assert _row(_situation(applied="override", gap_deg=0.3)) == "override"
    eng = _engine()
    eng.operator(T0, Override(2.0, "op", "survey"))
    events = _decide(eng, T0 + 60, 1.0, _inputs(1.0))
    (proposed,) = _of(events, CorrectionProposed)
    assert proposed.reason == "override in force"
    assert eng._applied is not None and eng._applied.source == "override"


@pytest.mark.parametrize("kind", ["none", "estimated", "elsewhere"])
def test_a_first_correction_of_a_deployment_is_applied_with_auto_approval(kind: str) -> None:
    assert _row(_situation(applied=kind, gap_deg=3.0)) == "fresh"
    eng = _engine()
    if kind == "estimated":
        est = DeviationEstimate(200.0, 0.5, 0.1, 0.2, 20)
        eng._apply(T0, eng._new_id(), 4.0, "estimated", "engine", "deviation curve", None, [], est)
    elif kind == "elsewhere":
        _measured(eng, 4.0)
        eng._motion(T0 + 1, "moving_sog", [])  # the vehicle drove on: a new deployment
    events = _decide(eng, T0 + 60, 1.0, _inputs(1.0))
    (applied,) = _of(events, CorrectionApplied)
    assert applied.reason is None and _alarms(events) == []
    assert eng._applied is not None and eng._applied.value_deg == 1.0


def test_a_first_correction_of_a_deployment_waits_for_an_operator_with_manual_approval() -> None:
    assert _row(_situation(applied="none", gap_deg=float("inf"), auto=False)) == "fresh_manual"
    eng = _engine("manual")
    events = _decide(eng, T0, 1.0, _inputs(1.0))
    (proposed,) = _of(events, CorrectionProposed)
    assert proposed.reason == "manual approval"
    assert eng._applied is None


def test_a_disagreeing_correction_the_evidence_puts_on_the_antenna_is_rejected() -> None:
    assert _row(_situation(gap_deg=3.0, pointing_moved=True)) == "repointed"
    assert _row(_situation(applied="restored", gap_deg=3.0, pointing_moved=True)) == "repointed"
    eng = _engine()
    _measured(eng, 1.0)
    events = _decide(eng, T0 + 60, 4.0, _inputs(4.0, pointing=37.0))  # compass held
    assert _alarms(events) == ["pointing_jump"]
    assert not _of(events, CorrectionApplied) and not _of(events, CorrectionProposed)
    assert eng._applied is not None and eng._applied.value_deg == 1.0
    assert eng._applied.stale == "repointed"


def test_a_restored_correction_that_disagrees_is_replaced_without_the_disturbed_alarm() -> None:
    assert _row(_situation(applied="restored", gap_deg=3.0)) == "restored"
    eng = _engine()
    eng.restore(1.0, T0, 7)
    events = _decide(eng, T0 + 60, 4.0, _inputs(4.0))
    (applied,) = _of(events, CorrectionApplied)
    assert applied.reason == "restored not confirmed"
    assert _alarms(events) == []


def test_a_restored_correction_that_disagrees_goes_stale_and_the_new_one_waits() -> None:
    assert _row(_situation(applied="restored", gap_deg=3.0, auto=False)) == "restored_manual"
    eng = _engine("manual")
    eng.restore(1.0, T0, 7)
    events = _decide(eng, T0 + 60, 4.0, _inputs(4.0))
    (proposed,) = _of(events, CorrectionProposed)
    assert proposed.reason == "restored not confirmed"
    assert _alarms(events) == []
    assert eng._applied is not None and eng._applied.stale == "disagrees"


def test_a_compass_disturbance_is_re_corrected_with_an_alarm_under_auto_approval() -> None:
    assert _row(_situation(gap_deg=3.0)) == "disturbed"
    eng = _engine()
    _measured(eng, 1.0)
    # the compass moved 3° and the pointing held: the compass's own change
    events = _decide(eng, T0 + 60, 4.0, _inputs(4.0))
    assert _alarms(events) == ["compass_disturbed"]
    (applied,) = _of(events, CorrectionApplied)
    assert applied.reason == "compass_disturbed"
    message = eng._alarms["compass_disturbed"].message
    assert "+4.00° measured and applied automatically (was +1.00°)" in message
    assert "; check " in message  # and what to do


def test_a_compass_disturbance_is_proposed_with_an_alarm_under_manual_approval() -> None:
    assert _row(_situation(gap_deg=3.0, auto=False)) == "disturbed_manual"
    eng = _engine("manual")
    _measured(eng, 1.0)
    events = _decide(eng, T0 + 60, 4.0, _inputs(4.0))
    assert _alarms(events) == ["compass_disturbed"]
    (proposed,) = _of(events, CorrectionProposed)
    assert proposed.reason == "compass_disturbed"
    assert not _of(events, CorrectionApplied)
    assert eng._applied is not None and eng._applied.stale == "disagrees"


def test_deleting_a_row_changes_what_its_situation_decides() -> None:
    situations = {
        "refine_repointed": _situation(pointing_moved=True),
        "refine": _situation(),
        "confirm": _situation(gap_deg=0.05),
        "too_large": _situation(value_deg=30.0, applied="none", gap_deg=float("inf")),
        "override": _situation(applied="override"),
        "fresh": _situation(applied="none", gap_deg=float("inf")),
        "fresh_manual": _situation(applied="none", gap_deg=float("inf"), auto=False),
        "repointed": _situation(gap_deg=3.0, pointing_moved=True),
        "restored": _situation(applied="restored", gap_deg=3.0),
        "restored_manual": _situation(applied="restored", gap_deg=3.0, auto=False),
        "disturbed": _situation(gap_deg=3.0),
        "disturbed_manual": _situation(gap_deg=3.0, auto=False),
    }
    assert set(situations) == set(DECISIONS_BY_KEY)
    for key, s in situations.items():
        assert decide(s, CFG).key == key
        rest = [d for d in DECISIONS if d.key != key]
        other = next((d.key for d in rest if d.test(s, CFG)), None)
        assert other != key


def test_an_accepted_large_correction_is_confirmed_by_the_next_one_not_proposed_again() -> None:
    eng = _engine()
    (proposed,) = _of(_decide(eng, T0, 30.0, _inputs(30.0)), CorrectionProposed)
    eng.operator(T0 + 1, Accept(proposed.id, "op"))
    events = _decide(eng, T0 + 60, 30.05, _inputs(30.05))
    assert _of(events, CorrectionConfirmed) and not _of(events, CorrectionProposed)


def test_a_row_s_alarm_detail_formats_with_the_settings() -> None:
    cfg = replace(CFG, max_correction_deg=20.0)
    row = DECISIONS_BY_KEY["too_large"]
    text = row.detail.format(value=21.0, applied=0.0, **cfg.as_dict())
    assert text == "measured +21.00°, limit ±20°"


# --------------------------------------------------------------------------------------------
# The steps (STEPS, derived by Engine._derive_step in the table's order)


class _View:
    """What the step derivation reads, set by hand."""

    def __init__(self, **kw: object) -> None:
        self.config = CFG
        self._moving = False
        self._last_motion_t: float | None = None
        self._proposal: object | None = None
        self._gate: str | None = None
        self._applied: object | None = None
        self.__dict__.update(kw)


class _InUse:
    def __init__(self, source: str = "satellite", stale: str | None = None) -> None:
        self.source, self.stale = source, stale


def _step(view: _View, t: float = T0) -> str:
    return Engine._derive_step(view, t)  # type: ignore[arg-type]


def test_the_steps_are_listed_in_the_order_they_are_derived() -> None:
    assert [step for step, _ in STEPS] == [
        "moving",
        "settling",
        "awaiting_approval",
        "waiting",
        "monitoring",
        "measuring",
    ]


def test_motion_in_the_last_three_seconds_shows_moving_before_anything_else() -> None:
    view = _View(_moving=True, _last_motion_t=T0 - 3.0, _proposal=object(), _gate="no_fix")
    assert _step(view) == "moving"


def test_motion_within_the_settle_time_shows_settling() -> None:
    view = _View(_moving=True, _last_motion_t=T0 - 3.5, _proposal=object(), _gate="no_fix")
    assert _step(view) == "settling"
    assert _step(_View(_moving=True, _last_motion_t=T0 - CFG.settle_s)) == "measuring"


def test_a_pending_proposal_shows_awaiting_approval_before_a_gate() -> None:
    view = _View(_proposal=object(), _gate="no_fix", _applied=_InUse())
    assert _step(view) == "awaiting_approval"


def test_a_blocking_gate_shows_waiting_but_a_spread_does_not() -> None:
    assert _step(_View(_gate="acu_not_locked", _applied=_InUse())) == "waiting"
    assert _step(_View(_gate="pointing_spread", _applied=_InUse())) == "monitoring"
    assert _step(_View(_gate="result_spread")) == "measuring"


def test_a_fresh_correction_or_an_override_in_use_shows_monitoring() -> None:
    assert _step(_View(_applied=_InUse())) == "monitoring"
    assert _step(_View(_applied=_InUse("override", "moved"))) == "monitoring"
    assert _step(_View(_applied=_InUse("satellite", "aged"))) == "measuring"


def test_otherwise_the_step_is_measuring() -> None:
    assert _step(_View()) == "measuring"


def test_an_engine_with_no_acu_status_yet_shows_waiting_with_the_step_s_words() -> None:
    eng = _engine()
    eng.tick(T0)
    state = eng.snapshot()
    assert state.step == "waiting" and state.step_text == dict(STEPS)["waiting"]
