"""Monitoring a verified correction: the compass CUSUM and its undetected-step bound, the quick
resumption after a brief loss, and alarms that say what to do (issue 10, #16).

Each test runs the engine over a log from the independent generator (tests/loggen.py) and
checks what fire control and the operator see.
"""

from __future__ import annotations

import pytest

from app.engine import (
    Accept,
    AlarmCleared,
    AlarmRaised,
    Clear,
    CorrectionApplied,
    CorrectionProposed,
    Engine,
    EngineConfig,
    Event,
)
from app.engine.config import ALARMS
from app.engine.evidence import ALARM_ACTIONS, RESUMABLE, Evidence, EvidenceLimits, alarm_message
from app.nmea.sentences import PSATS
from tests.loggen import Deployment, Log, Run, Scenario, generate, run_engine, typed_events

SITE = (38.2, 128.6)
TTA_S = 2.0
FAULT_AT = 80.0  # seconds after the stop: the first correction is applied by then


def _log(seed: int = 5, noise: float = 0.08, **dep: object) -> Log:
    dep.setdefault("duration_s", 200.0)
    d = Deployment(*SITE, heading_deg=140.0, **dep)  # type: ignore[arg-type]
    return generate(Scenario([d], deviation=lambda h: 2.5, seed=seed, compass_noise_deg=noise))


def _at(log: Log, since: float) -> float:
    t0 = log.truth[0].t_stop + since
    return next(t for t, ch, v in log.records if ch == "acu" and isinstance(v, PSATS) and t >= t0)


def _a_ends_by(run: Run, t_fault: float) -> float:
    before = [o for o in run.outputs if o.t < t_fault]
    assert before and before[-1].mode == "A", "not verified before the fault"
    first = next(o for o in run.outputs if o.t >= t_fault and o.mode != "A")
    return first.t - t_fault


# --------------------------------------------------------------------------------------------
# the compass CUSUM


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_a_compass_step_below_the_fast_tests_floor_ends_verification_within_two_seconds(
    seed: int,
) -> None:
    # 0.2° is below the fast test's 0.25° floor; with a 0.08° compass the CUSUM sees it
    log = _log(seed, compass_steps=[(FAULT_AT, 0.2)])
    run = run_engine(log)
    t_step = log.truth[0].t_stop + FAULT_AT
    assert _a_ends_by(run, t_step) <= TTA_S
    assert run.engine.snapshot().evidence["compass_cusum_steps"] >= 1


@pytest.mark.parametrize("seed", [24, 25])
def test_a_steady_compass_raises_no_cusum_step_while_verified(seed: int) -> None:
    log = _log(seed, duration_s=600.0)
    run = run_engine(log)
    assert run.engine.snapshot().evidence["compass_cusum_steps"] == 0
    parked = [o for o in run.outputs if o.t > log.truth[0].t_stop + 60.0]
    assert parked and all(o.mode == "A" for o in parked)


def test_the_mode_a_protection_level_holds_the_undetected_step_bound_which_grows_with_noise() -> (
    None
):
    bounds = []
    for noise in (0.08, 0.3):
        run = run_engine(_log(26, noise=noise))
        ev = run.engine.snapshot().evidence
        b = ev["undetected_step_deg"]
        last = run.outputs[-1]
        assert last.mode == "A" and last.uncertainty_deg is not None
        assert b > 0.0 and last.uncertainty_deg > b
        bounds.append(b)
    assert bounds[1] > 2.0 * bounds[0]  # sized from the measured noise, not a constant


def test_a_step_smaller_than_the_undetected_step_bound_stays_inside_the_stated_uncertainty() -> (
    None
):
    log = _log(27, compass_steps=[(FAULT_AT, 0.1)])
    run = run_engine(log)
    truth = log.truth[0]
    t_step = truth.t_stop + FAULT_AT
    after = [o for o in run.outputs if o.t > t_step and o.mode == "A"]
    assert after
    # the true correction after the step is 0.1° further off: within every bound stated
    for o in after:
        assert o.correction_deg is not None and o.uncertainty_deg is not None
        assert abs(o.correction_deg - (-2.5 - 0.1)) <= o.uncertainty_deg


# --------------------------------------------------------------------------------------------
# quick resumption after a brief loss


def test_a_brief_lock_loss_resumes_verification_after_resume_samples_in_line() -> None:
    log = _log(13, lock_drops=[(FAULT_AT, FAULT_AT + 4.0)])
    run = run_engine(log)
    t_loss, t_back = _at(log, FAULT_AT), _at(log, FAULT_AT + 4.0)
    assert _a_ends_by(run, t_loss) <= TTA_S
    assert {o.reason for o in run.outputs if t_loss <= o.t < t_back} == {"held"}
    back = next(o for o in run.outputs if o.t > t_back and o.mode == "A")
    # three samples at 1 Hz, not a whole window (10 s) and its result
    assert back.t - t_back <= 3.5 and back.reason == "verified"
    assert run.engine.snapshot().evidence["resumes"] == 1


def test_resume_samples_sets_how_many_samples_a_resumption_waits_for() -> None:
    log = _log(13, lock_drops=[(FAULT_AT, FAULT_AT + 4.0)])
    run = run_engine(log, config=EngineConfig(resume_samples=6))
    t_back = _at(log, FAULT_AT + 4.0)
    back = next(o for o in run.outputs if o.t > t_back and o.mode == "A")
    assert 4.5 <= back.t - t_back <= 6.5


def test_a_compass_step_during_a_lock_loss_is_not_resumed_but_measured_again() -> None:
    log = _log(14, lock_drops=[(FAULT_AT, FAULT_AT + 6.0)], compass_steps=[(FAULT_AT + 2.0, 0.6)])
    run = run_engine(log)
    t_back = _at(log, FAULT_AT + 6.0)
    back = next(o for o in run.outputs if o.t > t_back and o.mode == "A")
    # verified again only by a new correction (three windows), never by the short confirmation
    assert back.t - t_back > 10.0
    assert [a for a in run.applied if t_back <= a.t <= back.t]
    assert run.engine.snapshot().evidence["resumes"] == 0


def test_a_loss_is_resumable_only_while_every_cause_since_it_began_is_a_pause() -> None:
    ev = Evidence(EvidenceLimits())
    ev.lose(10.0, "acu_not_locked")
    assert ev.loss is not None and ev.loss.resumable
    ev.lose(11.0, "fix_stale")
    assert ev.loss.resumable
    ev.lose(12.0, "identity_changed")  # another satellite identity: a window is needed
    assert not ev.loss.resumable and ev.loss.t == 10.0
    for key in ("wrong_satellite", "weak_signal", "pointing_jump", "elevation_mismatch"):
        assert key not in RESUMABLE


def test_resume_samples_must_be_a_positive_integer() -> None:
    with pytest.raises(ValueError, match="resume_samples"):
        EngineConfig(resume_samples=0)


# --------------------------------------------------------------------------------------------
# alarms say what to do, and their numbers stay true


def test_every_alarm_says_what_to_do() -> None:
    assert set(ALARMS) <= set(ALARM_ACTIONS)
    for key, text in ALARMS.items():
        message = alarm_message(text, key, "a detail")
        assert message.startswith(f"{text}: a detail; ") and "check" in message


def test_accepting_a_disturbed_proposal_clears_its_alarm_and_its_old_numbers() -> None:
    log = _log(16, duration_s=240.0, compass_steps=[(120.0, 3.0)])
    eng = Engine(approval="manual")
    events: list[Event] = []
    accepted: list[int] = []
    next_tick: float | None = None
    for t, channel, value in typed_events(log):
        if next_tick is None or t >= next_tick:
            events.extend(eng.tick(t))
            next_tick = t + 1.0
        new = eng.feed(t, channel, value)  # type: ignore[arg-type]
        events.extend(new)
        p = next((e for e in new if isinstance(e, CorrectionProposed)), None)
        if p is not None and not accepted:  # the operator accepts the site's first proposal
            accepted.append(p.id)
            events.extend(eng.operator(t, Accept(p.id, "kim")))
    raised = [e for e in events if isinstance(e, AlarmRaised) and e.alarm == "compass_disturbed"]
    assert raised, "the 3° step after the accepted correction is a disturbance"
    message = raised[-1].message
    assert "measured" in message and "waits for an operator" in message
    assert "check what changed near the compass" in message
    pending = eng.snapshot().proposal
    assert pending is not None and pending["id"] != accepted[0]
    out = eng.operator(log.records[-1][0] + 1.0, Accept(pending["id"], "lee"))
    cleared = [e for e in out if isinstance(e, AlarmCleared) and e.alarm == "compass_disturbed"]
    assert cleared and cleared[0].reason == "proposal accepted" and cleared[0].author == "lee"
    assert "compass_disturbed" not in {a["alarm"] for a in eng.snapshot().alarms}


def test_a_lost_satellite_raises_an_alarm_once_the_hold_time_has_run_out() -> None:
    log = _log(12, lock_drops=[(FAULT_AT, 1e9)])
    run = run_engine(log, config=EngineConfig(hold_s=30.0))
    t_loss = _at(log, FAULT_AT)
    raised = [e for e in run.of(AlarmRaised) if e.alarm == "satellite_lost"]
    assert len(raised) == 1
    assert t_loss + 30.0 <= raised[0].t <= t_loss + 32.0
    assert "check the antenna" in raised[0].message and "satellite lock lost" in raised[0].message


def test_the_satellite_lost_alarm_clears_when_the_satellite_verifies_again() -> None:
    log = _log(12, lock_drops=[(FAULT_AT, FAULT_AT + 40.0)], duration_s=220.0)
    run = run_engine(log, config=EngineConfig(hold_s=20.0))
    raised = [e for e in run.of(AlarmRaised) if e.alarm == "satellite_lost"]
    cleared = [e for e in run.of(AlarmCleared) if e.alarm == "satellite_lost"]
    assert len(raised) == 1 and len(cleared) == 1 and cleared[0].t > raised[0].t
    applied_or_confirmed = [o for o in run.outputs if o.t >= cleared[0].t and o.mode == "A"]
    assert applied_or_confirmed and applied_or_confirmed[0].t - cleared[0].t <= 1.0
    assert not [a for a in run.of(CorrectionApplied) if a.t > raised[0].t and a.reason]


def test_a_disturbed_alarm_is_restated_when_its_correction_is_replaced_or_cleared() -> None:
    log = _log(18, duration_s=200.0, compass_steps=[(FAULT_AT, 3.0)])
    run = run_engine(log)
    eng = run.engine
    assert "compass_disturbed" in run.alarms()
    before = next(a["message"] for a in eng.snapshot().alarms if a["alarm"] == "compass_disturbed")
    assert "measured and applied automatically" in before
    events = eng.operator(log.records[-1][0] + 1.0, Clear("kim", "checking the radar"))
    restated = [e for e in events if isinstance(e, AlarmRaised) and e.alarm == "compass_disturbed"]
    assert restated and "cleared by kim: raw compass" in restated[0].message
    assert "check what changed near the compass" in restated[0].message


# --------------------------------------------------------------------------------------------
# an operator's accept while the evidence is gone (review finding)


def test_a_correction_accepted_while_the_acu_is_silent_is_held_not_verified() -> None:
    """The ACU falls silent; the operator accepts the waiting proposal 5 s later. The
    correction is applied, but nothing verifies it now: held, then stale after hold_s, never
    satellite-verified while the ACU stays silent (before: mode A for the rest of the log)."""
    log = _log()
    silent_at = log.truth[0].t_stop + 60.0
    accept_at = silent_at + 5.0
    eng = Engine(config=EngineConfig(), approval="manual")
    proposal: CorrectionProposed | None = None
    accepted = False
    outs = []
    next_tick = None
    for t, ch, v in typed_events(log):
        if isinstance(v, PSATS) and t >= silent_at:
            continue
        if next_tick is None or t >= next_tick:
            eng.tick(t)
            next_tick = t + 1.0
        if proposal is not None and not accepted and t >= accept_at:
            events = eng.operator(t, Accept(proposal.id, "op"))
            assert any(isinstance(e, CorrectionApplied) for e in events)
            accepted = True
        for e in eng.feed(t, ch, v):
            if isinstance(e, CorrectionProposed) and proposal is None:
                proposal = e
            if type(e).__name__ == "HeadingOutput":
                outs.append(e)
    assert accepted
    after = [o for o in outs if o.t >= accept_at]
    assert after and all(o.mode != "A" for o in after)
    assert after[0].correction_deg is not None  # the accepted correction is in use, held
    assert {o.reason for o in after} <= {"held", "stale"}
    assert after[-1].reason == "stale"
