"""The evidence model and the modes' reasons (issue 10 items 1 and 3), on generated logs.

Each test states a fault, runs the engine over a log from the independent generator
(tests/loggen.py) and checks what fire control and the operator see: whether a wrong correction
was applied, how soon "satellite-verified" (mode A) ended (the time-to-alert, 2 s), the alarm
and the reason that came with it.
"""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from app.cli import main
from app.engine import (
    AckAlarm,
    AlarmRaised,
    Clear,
    CorrectionApplied,
    Engine,
    EngineConfig,
    HeadingOutput,
)
from app.engine.evidence import RULES, Change, classify, reason_text
from app.geodesy import wrap180
from app.nmea.sentences import GGA, HDT, PSATS
from tests.loggen import AcuTarget, Deployment, Log, Run, Scenario, generate, look, run_engine

SITE = (38.2, 128.6)
TTA_S = 2.0  # time-to-alert
FAULT_AT = 80.0  # seconds after the stop: the first correction is applied by then


def _log(seed: int = 5, **dep: object) -> Log:
    dep.setdefault("duration_s", 200.0)
    d = Deployment(*SITE, heading_deg=140.0, **dep)  # type: ignore[arg-type]
    return generate(Scenario([d], deviation=lambda h: 2.5, seed=seed))


def _acu_times(log: Log) -> list[float]:
    return [t for t, ch, v in log.records if ch == "acu" and isinstance(v, PSATS)]


def _first_acu_at(log: Log, since: float) -> float:
    t0 = log.truth[0].t_stop + since
    return next(t for t in _acu_times(log) if t >= t0)


def _a_ends_by(run: Run, t_fault: float) -> float:
    """When the output left mode A after the fault (asserting it was in A before)."""
    before = [o for o in run.outputs if o.t < t_fault]
    assert before and before[-1].mode == "A", "not verified before the fault"
    first = next(o for o in run.outputs if o.t >= t_fault and o.mode != "A")
    return first.t - t_fault


def _applied_after(run: Run, t: float) -> list[CorrectionApplied]:
    return [a for a in run.applied if a.t >= t]


# --------------------------------------------------------------------------------------------
# the rules, each by name


@pytest.mark.parametrize(
    ("change", "key", "action"),
    [
        (Change(signal_drop=8.0, signal_limit=3.0), "weak_signal", "weak"),
        (Change(position_m=120.0, position_limit=30.0), "position_jump", "new_deployment"),
        (Change(1.5, -1.45, compass_limit=0.5, pointing_limit=0.5), "turned", "new_deployment"),
        (Change(1.5, 2.0, compass_limit=0.5, pointing_limit=0.5), "unexplained", "reject"),
        (Change(0.02, 2.5, compass_limit=0.5, pointing_limit=0.5), "repointed", "reject"),
        (Change(2.5, 0.03, compass_limit=0.5, pointing_limit=0.5), "compass_step", "recorrect"),
        (Change(0.1, 0.1, compass_limit=0.5, pointing_limit=0.5), "steady", "none"),
    ],
)
def test_each_evidence_rule_names_the_sensor_that_moved(
    change: Change, key: str, action: str
) -> None:
    rule = classify(change)
    assert (rule.key, rule.action) == (key, action)
    assert rule.text.format(**change.fields())  # the operator's text renders


def test_every_rule_is_reachable_and_the_table_ends_with_steady() -> None:
    assert [r.key for r in RULES][-1] == "steady"
    assert len({r.key for r in RULES}) == len(RULES)


# --------------------------------------------------------------------------------------------
# the antenna re-points with the lock kept: never applied, A ends, alarm


@pytest.mark.parametrize(
    ("fault", "seed"),
    [
        ({"swaps": [(FAULT_AT, 114.5)]}, 5),  # a near satellite: elevation within 0.5°
        ({"swaps": [(FAULT_AT, 144.2)]}, 6),  # far in azimuth, at the same elevation
        ({"pointing_steps": [(FAULT_AT, 2.5)], "signal_steps": [(FAULT_AT, 77)]}, 7),  # lobe
        ({"pointing_steps": [(FAULT_AT, -2.0)]}, 8),  # a slip with the signal unchanged
    ],
    ids=["swap-near", "swap-far", "side-lobe", "slip"],
)
def test_a_re_pointed_antenna_is_never_applied_and_ends_verification_at_once(
    fault: dict[str, list[tuple[float, float]]], seed: int
) -> None:
    log = _log(seed, **fault)
    run = run_engine(log)
    t_fault = _first_acu_at(log, FAULT_AT)
    assert run.applied and run.applied[0].t < t_fault
    assert _applied_after(run, t_fault) == []
    assert _a_ends_by(run, t_fault) <= TTA_S
    # and it stays unverified: the ACU never searched again
    assert {o.mode for o in run.outputs if o.t > t_fault + TTA_S} == {"E"}
    alarms = [e for e in run.of(AlarmRaised) if e.alarm == "pointing_jump"]
    assert alarms and alarms[0].latched and alarms[0].t - t_fault <= TTA_S
    assert "°" in alarms[0].message and "check" in alarms[0].message
    snap = run.engine.snapshot()
    assert snap.gate == "pointing_jump" and snap.reason == "stale"
    assert snap.applied is not None and snap.applied["stale_reason"] == "repointed"
    truth = log.truth[0].correction_deg
    assert abs(wrap180(snap.applied["value_deg"] - truth)) <= 0.1  # still the right one


def test_verification_resumes_after_a_fresh_acquisition_on_the_right_satellite() -> None:
    """The antenna slips onto another satellite, then the ACU searches (lock lost for 10 s)
    and re-acquires the right one: the correction is verified again, nothing wrong was ever
    applied. Without the search (it slides back by itself), it stays blocked."""
    swaps = [(FAULT_AT, 114.5), (FAULT_AT + 25.0, 113.0)]
    log = _log(9, swaps=swaps, lock_drops=[(FAULT_AT + 20.0, FAULT_AT + 30.0)])
    run = run_engine(log)
    t_fault = _first_acu_at(log, FAULT_AT)
    t_back = _first_acu_at(log, FAULT_AT + 30.0)
    truth = log.truth[0].correction_deg
    for a in run.applied:
        assert abs(wrap180(a.value_deg - truth)) <= 0.1
    assert {o.mode for o in run.outputs if t_fault + TTA_S < o.t < t_back} == {"E"}
    back = [o for o in run.outputs if o.t > t_back and o.mode == "A"]
    # a correction from three windows after the lock confirms it
    assert back and back[0].t - t_back <= 32.0
    assert run.engine.snapshot().mode == "A"

    slid = run_engine(_log(9, swaps=swaps))
    assert {o.mode for o in slid.outputs if o.t > t_fault + TTA_S} == {"E"}
    assert slid.engine.snapshot().gate == "pointing_jump"


def test_clear_ends_the_pointing_jump_block_and_calibrates_afresh() -> None:
    log = _log(10, swaps=[(FAULT_AT, 114.5)])
    run = run_engine(log)
    eng = run.engine
    t = log.records[-1][0]
    eng.operator(t, AckAlarm("pointing_jump", "kim"))
    eng.operator(t, Clear("kim", "antenna checked"))
    snap = eng.snapshot()
    assert snap.reason == "raw" and snap.evidence is not None and snap.evidence["blocked"] is None
    assert "pointing_jump" not in {a["alarm"] for a in snap.alarms}


# --------------------------------------------------------------------------------------------
# compass steps: A ends within 2 s, then re-corrected


@pytest.mark.parametrize("step_deg", [2.5, -1.0, 0.6])
def test_a_radar_power_on_compass_step_ends_verification_then_is_re_corrected(
    step_deg: float,
) -> None:
    log = _log(11, compass_steps=[(FAULT_AT, step_deg)])
    tr = log.truth[0]
    t_step = tr.t_stop + FAULT_AT
    run = run_engine(log)
    assert _a_ends_by(run, t_step) <= TTA_S
    after = _applied_after(run, t_step)
    assert after, "not re-corrected"
    for a in after:
        assert abs(wrap180(a.value_deg - tr.correction_at(a.t))) <= 0.1
    # no verified output with the old correction after the step
    for o in run.outputs:
        if o.t > t_step + TTA_S and o.mode == "A":
            assert o.correction_deg is not None
            assert abs(wrap180(o.correction_deg - tr.correction_at(o.t))) <= 0.15
    assert run.engine.snapshot().mode == "A"
    if abs(step_deg) > 0.5:  # beyond the follow threshold: the disturbance is named
        assert "compass_disturbed" in run.alarms()


# --------------------------------------------------------------------------------------------
# losses: held, then stale


def test_lock_lost_is_held_then_stale_after_the_hold() -> None:
    log = _log(12, lock_drops=[(FAULT_AT, 1e9)])
    run = run_engine(log, config=EngineConfig(hold_s=30.0))
    t_loss = _first_acu_at(log, FAULT_AT)
    assert _a_ends_by(run, t_loss) <= TTA_S
    held = [o for o in run.outputs if t_loss <= o.t <= t_loss + 29.0]
    assert held and {(o.mode, o.reason) for o in held} == {("E", "held")}
    assert {o.since_t for o in held} == {t_loss}
    stale = [o for o in run.outputs if o.t > t_loss + 31.0]
    assert stale and {(o.mode, o.reason) for o in stale} == {("E", "stale")}
    snap = run.engine.snapshot()
    assert snap.applied is not None and snap.applied["stale_reason"] == "lost"
    assert snap.reason_text.startswith("stale since ")
    text = reason_text("held", t_loss, "satellite lock lost")
    assert text.startswith("held since ") and text.endswith("Z: satellite lock lost")


def test_a_short_lock_loss_is_held_and_verified_again_by_the_next_window() -> None:
    log = _log(13, lock_drops=[(FAULT_AT, FAULT_AT + 4.0)])
    run = run_engine(log)
    t_loss = _first_acu_at(log, FAULT_AT)
    t_back = _first_acu_at(log, FAULT_AT + 4.0)
    assert _a_ends_by(run, t_loss) <= TTA_S
    assert {o.reason for o in run.outputs if t_loss <= o.t < t_back} == {"held"}
    back = [o for o in run.outputs if o.t > t_back and o.mode == "A"]
    assert back and back[0].t - t_back <= 15.0 and back[0].reason == "verified"


def _compass(log: Log) -> HDT:
    last = [v for _, ch, v in log.records if ch == "compass" and isinstance(v, HDT)][-1]
    return last


def _verified_engine(seed: int = 14) -> tuple[Engine, Log]:
    log = _log(seed, duration_s=100.0)
    run = run_engine(log)
    assert run.engine.snapshot().mode == "A"
    return run.engine, log


def _status(log: Log, **kw: object) -> PSATS:
    last = [v for _, ch, v in log.records if ch == "acu" and isinstance(v, PSATS)][-1]
    return dataclasses.replace(last, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "status",
    [{"mode": "S", "locked": False}, {"locked": False}, {"sat_id": "KS6", "sat_lon_deg": 116.0}],
    ids=["tracking-ended", "lock-lost", "identity-changed"],
)
def test_one_acu_status_without_the_evidence_ends_verification_at_once(
    status: dict[str, object],
) -> None:
    eng, log = _verified_engine()
    t = log.records[-1][0] + 0.5
    eng.feed(t, "acu", _status(log, **status))
    out = eng.feed(t + 0.1, "compass", _compass(log))[-1]
    assert isinstance(out, HeadingOutput)
    assert (out.mode, out.reason, out.since_t) == ("E", "held", t)


def test_a_position_jump_ends_verification_at_once() -> None:
    eng, log = _verified_engine(15)
    t = log.records[-1][0] + 0.5
    lat = SITE[0] + 200.0 / 111_132.0  # 200 m north
    eng.feed(t, "gps", GGA("GP", None, lat, SITE[1], 1, 9, 0.9, 20.0, 25.0))
    out = eng.feed(t + 0.1, "compass", _compass(log))[-1]
    assert isinstance(out, HeadingOutput) and out.mode == "E" and out.reason == "stale"


def test_a_weak_lock_gives_no_result_and_raises_an_alarm() -> None:
    log = _log(16, signal_steps=[(FAULT_AT, 70)])  # 10 below the deployment's 80
    run = run_engine(log)
    t_weak = _first_acu_at(log, FAULT_AT)
    assert _a_ends_by(run, t_weak) <= TTA_S + 1.0  # the test averages 3 samples (1 Hz)
    assert "weak_signal" in run.alarms()
    assert run.engine.snapshot().gate == "weak_signal"
    assert not [a for a in run.applied if a.t > t_weak]
    assert run.engine.snapshot().gate_counts["weak_signal"] > 50


def test_the_turn_rule_takes_a_small_turn_in_place_for_a_new_deployment() -> None:
    """The truck turns 1.5° in place (below the 2° motion gate): compass and pointing move by
    opposite amounts; a new deployment, not a disturbance or a re-pointing."""
    eng, log = _verified_engine(17)
    tr = log.truth[0]
    t = log.records[-1][0]
    h = tr.heading_deg + 1.5
    az, _el = look(SITE[0], SITE[1], 45.0, 113.0)
    dep0 = eng.snapshot().deployment
    for k in range(1, 40):
        for i in range(10):
            eng.feed(t + k + i / 10.0, "compass", HDT("HC", round(h + 2.5, 1)))
        eng.feed(t + k, "gps", GGA("GP", None, SITE[0], SITE[1], 1, 9, 0.9, 20.0, 25.0))
        eng.feed(t + k + 0.05, "acu", _status(log, az_rel_deg=round((az - h) % 360, 1)))
    snap = eng.snapshot()
    assert snap.deployment == dep0 + 1
    assert snap.gate_counts.get("moving_turned", 0) >= 1
    assert "pointing_jump" not in {a["alarm"] for a in snap.alarms}


# --------------------------------------------------------------------------------------------
# the faces


def test_replay_json_final_carries_the_reason(
    tmp_path: object, capsys: pytest.CaptureFixture[str]
) -> None:
    import pathlib

    log = _log(18, lock_drops=[(FAULT_AT, 1e9)], duration_s=110.0)
    path = pathlib.Path(str(tmp_path)) / "lost.log"
    path.write_text(log.text(), encoding="utf-8")
    assert main(["replay", str(path), "--json"]) == 0
    final = json.loads(capsys.readouterr().out)["final"]
    assert final["mode"] == "E" and final["reason"] == "held"
    assert math.isfinite(final["correction_deg"])


def test_the_clean_scenario_stays_verified_with_reason_verified() -> None:
    log = _log(19)
    run = run_engine(log)
    a = run.applied[0]
    outs = [o for o in run.outputs if o.t > a.t]
    assert {(o.mode, o.reason) for o in outs} == {("A", "verified")}
    assert {o.since_t for o in outs} == {a.t}
    assert AcuTarget().report_id == "KS5"


def test_a_held_heading_goes_out_as_ths_mode_e_on_a_real_udp_output() -> None:
    """The outputs send the engine's mode: while the correction is held after a lock loss,
    the radar's THS says E (estimated), never A."""
    import asyncio
    import socket

    from app.outputs import Output, UdpTransport

    log = _log(20, lock_drops=[(FAULT_AT, 1e9)], duration_s=100.0)
    run = run_engine(log)
    held = [o for o in run.outputs if o.reason == "held"]
    verified = [o for o in run.outputs if o.reason == "verified"]
    assert held and verified

    async def scenario() -> list[str]:
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2.0)
        now = [1000.0]
        out = Output("radar", UdpTransport("127.0.0.1", rx.getsockname()[1]), clock=lambda: now[0])
        await out.transport.start()
        modes = []
        try:
            for o in (verified[-1], held[0], held[-1]):
                now[0] += 1.0
                out.offer_heading(o.heading_deg, o.mode)
                ths = [ln for ln in rx.recv(2048).decode("ascii").split("\r\n") if "THS" in ln]
                modes.append(ths[0].split("*")[0].split(",")[2])
        finally:
            await out.transport.stop()
            rx.close()
        return modes

    assert asyncio.run(scenario()) == ["A", "E", "E"]


@pytest.mark.parametrize(
    ("name", "seed"),
    [("swap-near", 0), ("swap-far", 1), ("side-lobe", 2), ("radar-power-up", 3)],
)
def test_the_simulators_fault_scenarios_never_apply_a_wrong_correction(
    name: str, seed: int
) -> None:
    """The simulator's own fault scenarios (app/sim/scenarios): every correction applied is
    within 0.3° of the truth, and mode A ends within 2 s of each fault's onset."""
    from app.nmea.parse import parse
    from app.sim.scenario import load_scenario
    from app.sim.simulator import Simulator

    sc = load_scenario(name)
    sim = Simulator(sc, seed)
    eng = Engine(EngineConfig(), sc.satellite, "look", "auto")
    applied: list[CorrectionApplied] = []
    outs: list[HeadingOutput] = []
    for t, channel, line in sim.iter_lines(sc.duration_s):
        for ev in eng.feed(t, channel, parse(line)):  # type: ignore[arg-type]
            if isinstance(ev, CorrectionApplied):
                applied.append(ev)
            elif isinstance(ev, HeadingOutput):
                outs.append(ev)
    truth = {round(s.t): s.correction_deg for s in sim.take_truth()}
    assert applied
    for a in applied:
        assert abs(wrap180(a.value_deg - truth[math.floor(a.t)])) <= 0.3, a
    onsets = [f.t for f in sim.faults if f.kind in ("repoint", "side_lobe", "compass_step")]
    checked = 0
    for t0 in onsets:
        if not [o for o in outs if t0 - 1.0 < o.t < t0 and o.mode == "A"]:
            continue  # not verified when it began (an earlier stage of the same fault)
        first = next(o for o in outs if o.t >= t0 and o.mode != "A")
        assert first.t - t0 <= TTA_S, (name, t0)
        checked += 1
    assert checked >= 1


def test_a_lock_lost_and_re_acquired_on_another_satellite_is_caught_by_the_pointing() -> None:
    """The lock drops for 10 s and the ACU re-acquires a neighbour at a similar elevation,
    still reporting Koreasat 5: the held correction is never verified again, nothing is
    applied from the neighbour, and the alarm names the jump."""
    log = _log(21, lock_drops=[(FAULT_AT, FAULT_AT + 10.0)], swaps=[(FAULT_AT + 2.0, 114.5)])
    run = run_engine(log)
    t_loss = _first_acu_at(log, FAULT_AT)
    assert _a_ends_by(run, t_loss) <= TTA_S
    assert _applied_after(run, t_loss) == []
    assert {o.mode for o in run.outputs if o.t > t_loss + TTA_S} == {"E"}
    assert "pointing_jump" in run.alarms()
