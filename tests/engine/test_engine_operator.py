"""Approval, operator actions and their refusals, restore after a restart, runtime settings."""

from __future__ import annotations

import math

import pytest

from app import errors
from app.engine import (
    Accept,
    AckAlarm,
    ActionConflict,
    ActionInvalid,
    AlarmCleared,
    Clear,
    CorrectionApplied,
    CorrectionConfirmed,
    CorrectionRejected,
    Engine,
    EngineConfig,
    HeadingOutput,
    OperatorActionEvent,
    Override,
    Reject,
)
from app.nmea.sentences import HDT
from app.satellites import resolve
from tests.loggen import Deployment, Scenario, generate, run_engine


def _log(heading: float = 100.0, deviation: float = 3.0, duration: float = 150.0):
    deps = [Deployment(38.2, 128.6, heading_deg=heading, duration_s=duration)]
    return generate(Scenario(deps, deviation=lambda h: deviation, seed=71))


def _output(eng: Engine, t: float, heading: float = 100.0) -> HeadingOutput:
    out = eng.feed(t, "compass", HDT("HC", heading))[-1]
    assert isinstance(out, HeadingOutput)
    return out


def test_manual_approval_waits_for_an_operator_then_applies_with_the_author() -> None:
    log = _log()
    run = run_engine(log, approval="manual")
    eng = run.engine
    assert run.applied == []
    assert len(run.proposed) == 1  # later agreeing results do not flood the operator
    p = run.proposed[0]
    assert p.reason == "manual approval" and abs(p.value_deg + 3.0) <= 0.1
    snap = eng.snapshot()
    assert snap.step == "awaiting_approval" and snap.proposal is not None
    assert snap.proposal["id"] == p.id and snap.mode == "E"
    t = log.records[-1][0] + 0.1
    events = eng.operator(t, Accept(p.id, "kim", "checked on the plot"))
    assert isinstance(events[0], OperatorActionEvent) and events[0].author == "kim"
    applied = [e for e in events if isinstance(e, CorrectionApplied)]
    assert len(applied) == 1 and applied[0].author == "kim" and applied[0].id == p.id
    out = _output(eng, t + 0.1)
    assert out.mode == "A" and out.correction_deg == p.value_deg
    assert out.heading_deg == pytest.approx(100.0 + p.value_deg)
    with pytest.raises(ActionConflict) as e:
        eng.operator(t + 1, Accept(p.id, "kim"))
    assert isinstance(e.value, errors.Conflict) and e.value.code == "proposal_applied"


def test_rejecting_needs_a_reason_and_a_rejected_proposal_cannot_be_accepted() -> None:
    run = run_engine(_log(), approval="manual")
    eng, p = run.engine, run.proposed[0]
    with pytest.raises(ActionInvalid) as e:
        eng.operator(500.0, Reject(p.id, "lee", "  "))
    assert isinstance(e.value, errors.Invalid)
    events = eng.operator(500.0, Reject(p.id, "lee", "antenna was on the wrong beam"))
    rejected = [e for e in events if isinstance(e, CorrectionRejected)]
    assert rejected[0].author == "lee" and rejected[0].reason == "antenna was on the wrong beam"
    with pytest.raises(ActionConflict) as e2:
        eng.operator(501.0, Accept(p.id, "lee"))
    assert e2.value.code == "proposal_rejected"
    with pytest.raises(ActionConflict):
        eng.operator(501.0, Accept(999, "lee"))
    assert eng.snapshot().proposal is None and eng.snapshot().applied is None


def test_override_needs_a_value_in_range_and_a_reason_and_gives_mode_m() -> None:
    eng = Engine()
    for bad in (-180.0, 180.5, math.nan, math.inf):
        with pytest.raises(ActionInvalid) as e:
            eng.operator(1.0, Override(bad, "park", "survey"))
        assert e.value.code == "override_out_of_range"
    with pytest.raises(ActionInvalid):
        eng.operator(1.0, Override(2.0, "park", ""))
    with pytest.raises(ActionInvalid):
        eng.operator(1.0, Override(2.0, "", "survey"))
    events = eng.operator(1.0, Override(180.0, "park", "surveyed with a theodolite"))
    assert events[0] == OperatorActionEvent(
        1.0, "override", "park", "surveyed with a theodolite", value_deg=180.0
    )
    out = _output(eng, 1.1, 90.0)
    assert out.mode == "M" and out.heading_deg == pytest.approx(270.0)
    eng.operator(2.0, Clear("park", "done"))
    out = _output(eng, 2.1, 90.0)
    assert out.mode == "E" and out.correction_deg is None and out.heading_deg == 90.0


def test_under_an_override_new_corrections_are_only_proposed() -> None:
    log = _log()
    eng = Engine()
    eng.operator(log.records[0][0], Override(1.0, "park", "known offset"))
    run = run_engine(log, engine=eng)
    assert [a.source for a in run.applied] == []
    assert run.proposed and run.proposed[0].reason == "override in force"
    assert eng.snapshot().mode == "M"


def test_clear_goes_back_to_the_uncorrected_compass_and_auto_recalibrates() -> None:
    log = _log(duration=200.0)
    eng = Engine()
    records = list(log.records)
    half = len(records) // 2
    first = run_engine(type(log)(log.lines, records[:half], log.truth, [], []), engine=eng)
    assert len(first.applied) == 1
    events = eng.operator(records[half][0], Clear("choi"))
    assert isinstance(events[0], OperatorActionEvent) and events[0].action == "clear"
    assert eng.snapshot().correction_deg is None
    second = run_engine(type(log)(log.lines, records[half:], log.truth, [], []), engine=eng)
    assert len(second.applied) == 1  # calibrated again, from new results


def test_alarms_are_acknowledged_by_an_author() -> None:
    deps = [Deployment(38.2, 128.6, heading_deg=100.0)]
    log = generate(Scenario(deps, deviation=lambda h: -30.0, seed=73))
    run = run_engine(log)
    eng = run.engine
    assert "correction_too_large" in run.alarms()
    with pytest.raises(ActionConflict):
        eng.operator(900.0, AckAlarm("no_such_alarm", "kim"))
    events = eng.operator(900.0, AckAlarm("correction_too_large", "kim"))
    assert events[0].author == "kim"  # type: ignore[union-attr]
    cleared = [e for e in events if isinstance(e, AlarmCleared)]
    assert cleared and cleared[0].author == "kim"
    assert all(a["alarm"] != "correction_too_large" for a in eng.snapshot().alarms)
    # the operator may still accept the large proposal explicitly
    p = run.proposed[-1]
    t_accept = log.records[-1][0] + 1.0
    events = eng.operator(t_accept, Accept(p.id, "kim", "known 30° mounting offset"))
    assert any(isinstance(e, CorrectionApplied) and e.value_deg == p.value_deg for e in events)
    # once accepted, agreeing results at the same site confirm it: no new proposal or alarm
    more = generate(Scenario(deps, deviation=lambda h: -30.0, seed=74, t0=t_accept + 1.0))
    run2 = run_engine(more, engine=eng)
    assert run2.proposed == [] and "correction_too_large" not in run2.alarms()
    assert run2.of(CorrectionConfirmed) and eng.snapshot().mode == "A"


def test_a_condition_alarm_acknowledged_stays_until_its_condition_ends() -> None:
    from tests.loggen import AcuTarget

    deps = [Deployment(38.2, 128.6, heading_deg=10.0, acu=AcuTarget(116.0, "KS6", 116.0))]
    run = run_engine(generate(Scenario(deps, seed=79)))
    eng = run.engine
    eng.operator(1e10, AckAlarm("wrong_satellite", "kim"))
    alarm = next(a for a in eng.snapshot().alarms if a["alarm"] == "wrong_satellite")
    assert alarm["acknowledged"] and alarm["acknowledged_by"] == "kim"


def test_restored_correction_is_stale_until_confirmed() -> None:
    log = _log(deviation=3.0)
    eng = Engine(next_id=40)
    eng.restore(-3.0, log.records[0][0] - 3600.0, 39)
    out = _output(eng, log.records[0][0] - 1.0)
    assert out.mode == "E" and out.correction_deg == -3.0 and out.correction_id == 39
    assert eng.snapshot().applied["stale_reason"] == "restored"  # type: ignore[index]
    run = run_engine(log, engine=eng)
    assert run.applied == []  # the restored one was right: confirmed, not replaced
    confirmed = run.of(CorrectionConfirmed)
    assert confirmed and confirmed[0].id == 39
    assert eng.snapshot().mode == "A"


def test_restored_correction_that_disagrees_is_replaced() -> None:
    log = _log(deviation=3.0)
    eng = Engine(next_id=40)
    eng.restore(+2.0, log.records[0][0] - 3600.0, 39)
    run = run_engine(log, engine=eng)
    assert len(run.applied) == 1 and run.applied[0].id == 40
    assert abs(run.applied[0].value_deg + 3.0) <= 0.1
    assert run.applied[0].previous_deg == 2.0


def test_settings_changes_reset_windows_and_keep_the_correction() -> None:
    log = _log()
    run = run_engine(log)
    eng = run.engine
    value = eng.snapshot().correction_deg
    eng.set_satellite(resolve("KS6"))
    eng.set_method("geodesic")
    eng.set_approval("manual")
    eng.set_config(EngineConfig(window_samples=5))
    snap = eng.snapshot()
    assert snap.window_fill == 0 and snap.results == ()
    assert snap.correction_deg == value
    assert snap.satellite["name"] == "Koreasat 6" and snap.method == "geodesic"
    assert snap.approval == "manual" and snap.window_size == 5
    with pytest.raises(ValueError, match="method"):
        eng.set_method("flat")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="approval"):
        eng.set_approval("sometimes")  # type: ignore[arg-type]


def test_bad_input_is_counted_never_raised() -> None:
    from app.nmea.sentences import GGA, PSATS, Rejected, Unknown

    eng = Engine()
    assert eng.feed(1.0, "compass", Rejected("checksum", "x", "$bad")) == []
    assert eng.feed(1.0, "compass", Unknown("II", "MWV")) == []
    assert eng.feed(1.0, "radar", HDT("HC", 1.0)) == []  # type: ignore[arg-type]
    assert eng.feed(1.0, "gps", HDT("HC", 1.0)) == []  # a heading on the GPS role
    eng.feed(1.0, "compass", HDT("HC", math.nan))
    eng.feed(1.0, "gps", GGA("GP", 1.0, None, None, 0, None, None, None, None))
    eng.feed(1.0, "acu", PSATS(None, "T", True, None, None, None, None, None, None, None))
    counts = eng.snapshot().counts
    assert counts["rejected"] == 1 and counts["unknown"] == 1 and counts["ignored"] == 2
    assert eng.snapshot().rejected_by_reason == {"checksum": 1}
    assert eng.snapshot().gate == "no_pointing"  # checked before the fix
