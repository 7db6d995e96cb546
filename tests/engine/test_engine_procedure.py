"""The procedure and the safety gates, on logs from the independent generator (tests/loggen.py).

Each test states a field situation, runs the engine over the generated log and checks what an
operator would see: the corrections applied (against the generator's truth), the alarms, the
output mode, and that nothing is applied when it is unsafe.
"""

from __future__ import annotations

import math
from statistics import fmean

import pytest

from app.engine import CorrectionConfirmed, Engine, EngineConfig, HeadingOutput
from app.geodesy import wrap180
from app.nmea.sentences import GGA, HDT, PSATS, RMC
from app.satellites import resolve
from tests.loggen import (
    AcuTarget,
    Deployment,
    Log,
    Run,
    Scenario,
    generate,
    look,
    run_engine,
    truth_for,
)

SOKCHO = (38.2, 128.6)


def _dev(a: float, b: float = 0.0, c: float = 0.0, d: float = 0.0, e: float = 0.0):
    """Deviation curve δ(h) = A + B sin h + C cos h + D sin 2h + E cos 2h (compass error)."""

    def f(h: float) -> float:
        r = math.radians(h)
        return a + b * math.sin(r) + c * math.cos(r) + d * math.sin(2 * r) + e * math.cos(2 * r)

    return f


def _site(i: int) -> tuple[float, float]:
    return SOKCHO[0] + 0.004 * i, SOKCHO[1] + 0.003 * i  # about 500 m apart


def _assert_each_deployment_corrected(log: Log, run: Run, tol: float = 0.1) -> None:
    for tr in log.truth:
        applied = [a for a in run.applied if tr.t_stop <= a.t < tr.t_leave]
        assert applied, f"nothing applied at the deployment stopping at {tr.t_stop}"
        for a in applied:
            err = wrap180(a.value_deg - tr.correction_at(a.t))
            assert abs(err) <= tol, f"applied {a.value_deg:.3f}, truth {tr.correction_deg:.3f}"


def _mean_output_error(log: Log, run: Run, t_from: float, t_to: float) -> float:
    errs = [
        wrap180(o.heading_deg - truth_for(log, o.t).heading_deg)  # type: ignore[union-attr,operator]
        for o in run.outputs
        if t_from <= o.t < t_to and o.heading_deg is not None
    ]
    assert errs
    return fmean(errs)


def test_three_heading_field_check() -> None:
    """The published field check: the truck parked at three headings with a heading-dependent
    compass deviation; the corrected heading is right at every one."""
    dev = _dev(1.5, 2.0, -1.0, 0.5, 0.3)
    deps = [Deployment(*_site(i), heading_deg=h) for i, h in enumerate((30.0, 150.0, 270.0))]
    log = generate(Scenario(deps, deviation=dev, seed=3))
    run = run_engine(log)
    _assert_each_deployment_corrected(log, run)
    # the three truths differ by more than the tolerance: the engine followed each deployment
    truths = sorted(tr.correction_deg for tr in log.truth)
    assert truths[-1] - truths[0] > 2.0
    assert len(run.applied) == 3
    for tr in log.truth:
        a = next(a for a in run.applied if tr.t_stop <= a.t < tr.t_leave)
        assert abs(_mean_output_error(log, run, a.t, tr.t_leave)) <= 0.1
        # a fixed target at a known true azimuth, measured relative to the bow
        target_true = 75.0
        rel = target_true - tr.heading_deg
        outs = [o for o in run.outputs if a.t <= o.t < tr.t_leave]
        assert all(o.mode == "A" for o in outs)
        residual = fmean(wrap180(o.heading_deg + rel - target_true) for o in outs)  # type: ignore[operator]
        assert abs(residual) <= 0.1
    # while moving between sites the correction is stale (mode E)
    for start, end in log.drives:
        modes = {o.mode for o in run.outputs if start + 1 < o.t < end}
        assert modes == {"E"}


def test_hdg_with_variation_field() -> None:
    """An HDG compass whose variation field is always there (the value it got from the GPS)."""
    deps = [Deployment(*_site(0), heading_deg=200.0), Deployment(*_site(1), heading_deg=80.0)]
    log = generate(Scenario(deps, compass_kind="HDG", deviation=_dev(-2.0, 1.0), seed=5))
    run = run_engine(log)
    # the engine uses the sentence's variation (-9.3); truth is relative to the WMM (-9.336)
    for tr in log.truth:
        a = next(a for a in run.applied if tr.t_stop <= a.t < tr.t_leave)
        expected = tr.correction_deg - (tr.variation_field_deg - tr.declination_deg)  # type: ignore[operator]
        assert abs(a.value_deg - expected) <= 0.1
        assert abs(_mean_output_error(log, run, a.t, tr.t_leave)) <= 0.1
    snap = run.engine.snapshot()
    assert snap.compass["kind"] == "HDG"
    assert snap.compass["variation_source"] == "sentence"
    assert snap.compass["variation_deg"] == pytest.approx(-9.3)


def test_hdg_variation_lifetime_never_flips_a_window() -> None:
    """The compass's variation field appears for 5 s and is gone for 20 s (its variation
    lifetime), and carries -8.5° where the model says -9.34°: the engine keeps one variation,
    so the windows, the results and the corrected heading stay right."""
    deps = [Deployment(*_site(0), heading_deg=120.0, duration_s=300.0)]
    sc = Scenario(
        deps, compass_kind="HDG", hdg_variation="flicker", variation_field_deg=-8.5, seed=7
    )
    log = generate(sc)
    run = run_engine(log)
    tr = log.truth[0]
    assert len(run.applied) == 1  # no second correction, no "disturbed" alarm
    assert "compass_disturbed" not in run.alarms()
    confirmed = run.of(CorrectionConfirmed)
    assert len(confirmed) >= 5
    # every output after the correction is right, with the field present or absent
    a = run.applied[0]
    assert abs(_mean_output_error(log, run, a.t, tr.t_leave)) <= 0.1
    assert run.engine.snapshot().compass["variation_source"] == "sentence"


def test_hdm_without_variation_uses_the_world_magnetic_model() -> None:
    deps = [Deployment(*_site(0), heading_deg=300.0)]
    log = generate(Scenario(deps, compass_kind="HDM", deviation=_dev(1.0), seed=11))
    run = run_engine(log)
    _assert_each_deployment_corrected(log, run)
    snap = run.engine.snapshot()
    assert snap.compass["variation_source"] == "wmm"
    assert snap.compass["variation_deg"] == pytest.approx(-9.34, abs=0.01)
    assert 0.25 < snap.compass["variation_uncertainty_deg"] < 0.4


def test_hdm_takes_the_variation_from_the_gps_rmc() -> None:
    deps = [Deployment(*_site(0), heading_deg=300.0)]
    sc = Scenario(deps, compass_kind="HDM", rmc_variation=True, deviation=_dev(1.0), seed=11)
    log = generate(sc)
    run = run_engine(log)
    snap = run.engine.snapshot()
    assert snap.compass["variation_source"] == "rmc"
    assert snap.compass["variation_deg"] == pytest.approx(-9.3)
    tr = log.truth[0]
    # RMC carries -9.3; the truth is relative to the model's -9.336
    assert abs(run.applied[0].value_deg - (tr.correction_deg - (-9.3 - tr.declination_deg))) <= 0.1
    assert abs(_mean_output_error(log, run, run.applied[0].t, tr.t_leave)) <= 0.1


def test_hdm_in_a_log_without_unix_time_takes_the_date_from_rmc() -> None:
    deps = [Deployment(*_site(0), heading_deg=300.0)]
    log = generate(Scenario(deps, compass_kind="HDM", deviation=_dev(1.0), t0=1000.0, seed=11))
    run = run_engine(log)
    _assert_each_deployment_corrected(log, run)


def test_hdm_without_any_date_gives_no_valid_heading_until_one_is_configured() -> None:
    deps = [Deployment(*_site(0), heading_deg=300.0)]
    sc = Scenario(deps, compass_kind="HDM", deviation=_dev(1.0), t0=1000.0, gps_rmc=False)
    log = generate(sc)
    run = run_engine(log)
    assert run.applied == [] and run.proposed == []
    assert {o.mode for o in run.outputs} == {"V"}
    assert run.engine.snapshot().gate_counts.get("no_variation", 0) > 0
    run = run_engine(log, config=EngineConfig(wmm_date="2026-12-01"))
    _assert_each_deployment_corrected(log, run)


def test_compass_step_mid_deployment_is_recorrected_within_60_s() -> None:
    """The radar powers up and the compass jumps by -8°: the engine re-corrects within 60 s
    and raises "compass disturbed"."""
    step_at = 95.0
    deps = [
        Deployment(*_site(0), heading_deg=45.0, duration_s=220.0, compass_steps=[(step_at, -8.0)])
    ]
    log = generate(Scenario(deps, deviation=_dev(2.0), seed=13))
    run = run_engine(log)
    tr = log.truth[0]
    t_step = tr.t_stop + step_at
    first = [a for a in run.applied if a.t < t_step]
    after = [a for a in run.applied if a.t >= t_step]
    assert len(first) == 1 and abs(first[0].value_deg - tr.correction_deg) <= 0.1
    assert after, "never re-corrected"
    assert after[0].t - t_step <= 60.0
    assert abs(after[0].value_deg - tr.correction_at(after[0].t)) <= 0.1
    assert after[0].previous_deg == first[0].value_deg
    assert "compass_disturbed" in run.alarms()
    # between the jump and the re-correction the output is flagged stale (E), not verified
    assert {o.mode for o in run.outputs if t_step + 12.0 < o.t < after[0].t} == {"E"}
    # the output is right again after the re-correction
    assert abs(_mean_output_error(log, run, after[0].t, tr.t_leave)) <= 0.1


def test_acu_on_a_wrong_satellite_by_id() -> None:
    """The ACU locks onto Koreasat 6 (116°E) and says so by its id only."""
    deps = [Deployment(*_site(0), heading_deg=10.0, acu=AcuTarget(116.0, "KS6", None))]
    log = generate(Scenario(deps, seed=17))
    run = run_engine(log)
    assert run.applied == [] and run.proposed == []
    assert "wrong_satellite" in run.alarms()
    snap = run.engine.snapshot()
    assert snap.gate == "wrong_satellite"
    assert snap.gate_counts["wrong_satellite"] > 100
    assert "KS6" in next(a["message"] for a in snap.alarms if a["alarm"] == "wrong_satellite")
    # the same log against Koreasat 6 as the configured satellite is fine
    run = run_engine(log, satellite=resolve("KS6"))
    assert len(run.applied) == 1


def test_acu_on_a_wrong_satellite_by_elevation_alone() -> None:
    """The ACU reports neither id nor longitude, but its elevation is AsiaSat 9's (122°E):
    2.4° above Koreasat 5's from Sokcho."""
    deps = [Deployment(*_site(0), heading_deg=10.0, acu=AcuTarget(122.0, None, None))]
    log = generate(Scenario(deps, seed=19))
    run = run_engine(log)
    assert run.applied == [] and run.proposed == []
    assert "elevation_mismatch" in run.alarms()
    assert run.engine.snapshot().gate == "elevation_mismatch"


def test_lock_lost_while_tracking() -> None:
    drops = [(26.0, 28.0), (39.5, 40.5), (51.0, 53.0), (66.0, 67.0), (79.0, 80.0)]
    deps = [Deployment(*_site(0), heading_deg=250.0, duration_s=200.0, lock_drops=drops)]
    log = generate(Scenario(deps, deviation=_dev(-4.0), seed=23))
    run = run_engine(log)
    _assert_each_deployment_corrected(log, run)
    assert run.engine.snapshot().gate_counts["acu_not_locked"] >= 10
    for a in run.applied:
        assert a.inputs is not None
        for r in a.inputs.results:
            assert not [u for u in log.unlocked_times if r.t_start <= u <= r.t_end]
    # the window filling when the first drop came was thrown away: the first result starts
    # after it, and each window of the first correction lies between two drops
    first = run.applied[0].inputs
    assert first is not None
    assert first.results[0].t_start >= log.truth[0].t_stop + 28.0


def test_tracking_while_driving_applies_nothing_on_the_move() -> None:
    deps = [Deployment(*_site(i), heading_deg=h) for i, h in enumerate((90.0, 180.0))]
    log = generate(Scenario(deps, acu_tracks_while_driving=True, drive_s=60.0, seed=29))
    run = run_engine(log)
    start, end = log.drives[0]
    settle = EngineConfig().settle_s
    for ev in run.applied + run.proposed:
        assert not (start <= ev.t < end + settle + 10.0), "a correction from a moving window"
        assert ev.inputs is not None
        for r in ev.inputs.results:
            assert r.t_start >= end + settle or r.t_end < start
    _assert_each_deployment_corrected(log, run)
    counts = run.engine.snapshot().gate_counts
    assert counts["moving_sog"] > 0
    assert run.engine.snapshot().deployment == 1
    assert "compass_disturbed" not in run.alarms()
    steps = {e.step for e in run.events if hasattr(e, "step")}
    assert {"moving", "settling"} <= steps


def test_gps_without_speed_over_ground_detects_moves_by_drift() -> None:
    """GGA only (no RMC, no speed): the drive is seen as drift from where the vehicle stopped."""
    deps = [Deployment(*_site(i), heading_deg=h) for i, h in enumerate((20.0, 200.0))]
    log = generate(
        Scenario(deps, gps_rmc=False, acu_tracks_while_driving=True, deviation=_dev(2, 1), seed=83)
    )
    run = run_engine(log)
    _assert_each_deployment_corrected(log, run)
    counts = run.engine.snapshot().gate_counts
    assert counts["moving_drift"] > 3 and "moving_sog" not in counts
    start, end = log.drives[0]
    assert not [a for a in run.applied + run.proposed if start <= a.t < end]
    assert run.engine.snapshot().deployment == 1
    assert "compass_disturbed" not in run.alarms()  # a new site, not a disturbed compass


def test_gps_silent_while_the_acu_tracks() -> None:
    """At the second site the GPS says nothing: no position, no correction."""
    deps = [
        Deployment(*_site(0), heading_deg=90.0),
        Deployment(*_site(1), heading_deg=200.0, gps_silent=[(0.0, 1e9)]),
    ]
    log = generate(Scenario(deps, seed=31))
    run = run_engine(log)
    first, second = log.truth
    assert [a for a in run.applied if first.t_stop <= a.t < first.t_leave]
    assert not [a for a in run.applied + run.proposed if a.t >= second.t_stop]
    assert "no_fix" in run.alarms()
    snap = run.engine.snapshot()
    assert snap.gate == "fix_stale"
    assert snap.mode == "E"  # the first site's correction, stale since the vehicle moved
    assert snap.applied is not None and snap.applied["stale_reason"] == "moved"


def test_gps_never_there() -> None:
    deps = [Deployment(*_site(0), heading_deg=90.0, gps_silent=[(0.0, 1e9)])]
    run = run_engine(generate(Scenario(deps, seed=37)))
    assert run.applied == [] and run.proposed == []
    assert run.engine.snapshot().gate == "no_fix"


def test_noisy_pointing_with_occasional_spikes() -> None:
    deps = [Deployment(*_site(0), heading_deg=333.0, duration_s=240.0)]
    sc = Scenario(
        deps, pointing_noise_deg=0.06, spike_prob=0.07, spike_deg=1.5, deviation=_dev(5.0), seed=41
    )
    log = generate(sc)
    run = run_engine(log)
    _assert_each_deployment_corrected(log, run)
    assert run.engine.snapshot().gate_counts["pointing_spread"] > 0
    for ev in run.applied + run.of(CorrectionConfirmed):
        for r in ev.inputs.results:  # type: ignore[union-attr]
            assert r.pointing_spread_deg <= 0.3


def test_pointing_too_noisy_never_gives_a_correction() -> None:
    deps = [Deployment(*_site(0), heading_deg=333.0, duration_s=150.0)]
    log = generate(Scenario(deps, pointing_noise_deg=0.6, seed=43))
    run = run_engine(log)
    assert run.applied == [] and run.proposed == []
    assert run.engine.snapshot().gate_counts["pointing_spread"] > 50


def test_a_correction_over_25_degrees_is_only_proposed_with_an_alarm() -> None:
    deps = [Deployment(*_site(0), heading_deg=100.0)]
    log = generate(Scenario(deps, deviation=_dev(-31.0), seed=47))
    run = run_engine(log)
    assert run.applied == []
    assert run.proposed and run.proposed[0].reason == "correction_too_large"
    assert abs(run.proposed[0].value_deg - 31.0) <= 0.1
    assert "correction_too_large" in run.alarms()
    assert {o.mode for o in run.outputs} == {"E"}


def test_heading_output_on_every_compass_sample() -> None:
    deps = [Deployment(*_site(0), heading_deg=100.0, duration_s=90.0)]
    log = generate(Scenario(deps, seed=53))
    run = run_engine(log)
    n_compass = sum(1 for _, ch, v in log.records if ch == "compass" and v is not None)
    outs = run.outputs
    assert len(outs) == n_compass
    a = run.applied[0]
    before = [o for o in outs if o.t < a.t]
    after = [o for o in outs if o.t > a.t]
    assert all(o.correction_deg is None and o.heading_deg == o.heading_raw_deg for o in before)
    assert all(o.mode == "E" for o in before)
    assert all(o.mode == "A" and o.correction_id == a.id for o in after)
    for o in after:
        assert o.heading_deg == pytest.approx((o.heading_raw_deg + a.value_deg) % 360.0)  # type: ignore[operator]
        # a 99 % protection level (was one standard deviation, < 0.5)
        assert o.uncertainty_deg is not None and 0.0 < o.uncertainty_deg < 1.0
    assert before[0].uncertainty_deg is not None and before[0].uncertainty_deg >= 5.0
    # each output carries the procedure state: the window filling, the results, the gate
    assert {o.step for o in before} >= {"waiting", "measuring"}
    assert "acu_not_tracking" in {o.gate for o in before}
    assert max(o.window_fill for o in before) == 9  # the 10th sample completes a window
    assert max(o.results for o in before) == 2  # the 3rd result makes the correction
    assert {o.step for o in after} == {"monitoring"}


def test_compass_silence_gives_mode_v_and_an_alarm() -> None:
    deps = [Deployment(*_site(0), heading_deg=100.0, duration_s=90.0)]
    log = generate(Scenario(deps, seed=59))
    eng = Engine()
    run = run_engine(log, engine=eng)
    t_end = log.records[-1][0]
    events = eng.tick(t_end + 5.0)
    assert eng.snapshot().mode == "V"
    assert eng.snapshot().heading_deg is None
    assert any(getattr(e, "alarm", None) == "compass_lost" for e in events)
    assert run.applied  # it had a correction; it is kept for when the compass comes back
    out = eng.feed(t_end + 6.0, "compass", next(v for _, ch, v in log.records if ch == "compass"))  # type: ignore[arg-type]
    assert isinstance(out[-1], HeadingOutput) and out[-1].correction_deg is not None
    # the ACU fell silent with it: the correction is held, not verified (docs/engine.md)
    assert (out[-1].mode, out[-1].reason) == ("E", "held")


def test_correction_goes_stale_when_not_verified_for_too_long() -> None:
    deps = [Deployment(*_site(0), heading_deg=100.0, duration_s=200.0, lock_drops=[(60.0, 1e9)])]
    log = generate(Scenario(deps, seed=61))
    run = run_engine(log, config=EngineConfig(max_correction_age_s=60.0, hold_s=600.0))
    a = run.applied[0]
    lost = log.truth[0].t_stop + 60.0
    assert {o.mode for o in run.outputs if a.t < o.t < lost} == {"A"}
    # the lock is lost: held (not verified) at once, and stale once it is too old
    assert {(o.mode, o.reason) for o in run.outputs if lost + 0.5 < o.t < a.t + 60.0} == {
        ("E", "held")
    }
    assert {(o.mode, o.reason) for o in run.outputs if o.t > a.t + 61.0} == {("E", "stale")}
    snap = run.engine.snapshot()
    assert snap.applied is not None and snap.applied["stale_reason"] == "aged"


def test_small_compass_step_is_refined_quietly_in_auto_and_only_confirmed_in_manual() -> None:
    """A 0.3° step (a sensor at the ceiling centre as the radar powers up) is inside the 0.5°
    follow threshold: with auto approval the newer agreeing results replace the applied value
    without a "compass disturbed" alarm; with manual approval nothing changes what fire control
    receives without an operator."""
    step_at = 95.0
    deps = [
        Deployment(*_site(1), heading_deg=120.0, duration_s=260.0, compass_steps=[(step_at, 0.3)])
    ]
    log = generate(Scenario(deps, deviation=_dev(1.0), seed=21))
    tr = log.truth[0]
    t_step = tr.t_stop + step_at
    run = run_engine(log)
    after = [a for a in run.applied if a.t >= t_step]
    assert after, "the 0.3° step was never followed"
    assert after[-1].reason == "refined" and "compass_disturbed" not in run.alarms()
    assert abs(after[-1].value_deg - tr.correction_at(after[-1].t)) <= 0.1
    # without refinement (threshold = follow threshold) the first value would have stayed,
    # 0.3° off the truth after the step
    plain = run_engine(log, config=EngineConfig(refine_threshold_deg=0.5))
    assert [a for a in plain.applied if a.t >= t_step] == []
    assert abs(plain.applied[-1].value_deg - tr.correction_at(tr.t_leave - 1.0)) > 0.2


@pytest.mark.parametrize(("step_deg", "seed"), [(-0.5, 3), (0.5, 4), (1.0, 5)])
def test_a_window_straddling_a_compass_step_gives_no_result(step_deg: float, seed: int) -> None:
    """The radar powers up mid-window and a ceiling-mounted compass shifts by half a degree:
    inside the 2° motion gate and small enough that a mixed window's result could still agree
    with its neighbours. Such windows are discarded, so every correction applied after the
    step is within 0.1° of the truth at its time."""
    step_at = 95.0
    deps = [
        Deployment(*_site(2), heading_deg=300.0, duration_s=300.0,
                   compass_steps=[(step_at, step_deg)])
    ]  # fmt: skip
    log = generate(Scenario(deps, deviation=_dev(1.5), seed=seed))
    tr = log.truth[0]
    t_step = tr.t_stop + step_at
    run = run_engine(log)
    after = [a for a in run.applied if a.t >= t_step]
    assert after, "the step was never followed"
    for a in after:
        assert abs(a.value_deg - tr.correction_at(a.t)) <= 0.1, (a.t - t_step, a.value_deg)
    assert run.engine.snapshot().gate_counts.get("compass_step", 0) >= 1


def _lock_to_first_applied(log: Log, run: Run, lock_at: float = 20.0) -> float:
    tr = log.truth[0]
    return run.applied[0].t - (tr.t_stop + lock_at)


def test_an_isolated_pointing_spike_costs_one_sample_not_a_window() -> None:
    """One ACU sample 1.5° off in the middle of the first window: the published procedure
    slides the window until the spike has left it (up to a window's time lost); the engine
    drops the isolated sample instead, so the first correction still comes within three
    windows + 2 s of lock, and is as accurate."""
    deps = [Deployment(*_site(0), heading_deg=70.0, duration_s=120.0, pointing_spikes=[25.0])]
    log = generate(Scenario(deps, spike_deg=1.5, deviation=_dev(2.0), seed=71))
    run = run_engine(log)
    published = run_engine(log, config=EngineConfig(max_pointing_spikes=0))
    _assert_each_deployment_corrected(log, run)
    _assert_each_deployment_corrected(log, published)
    assert run.engine.snapshot().gate_counts.get("pointing_spike", 0) == 1
    assert _lock_to_first_applied(log, run) <= 32.0
    assert published.engine.snapshot().gate_counts.get("pointing_spike", 0) == 0
    assert _lock_to_first_applied(log, published) >= _lock_to_first_applied(log, run) + 4.0
    for ev in run.applied:  # the spike is in no window: every window's spread is the noise's
        for r in ev.inputs.results:  # type: ignore[union-attr]
            assert r.pointing_spread_deg < 0.2


def test_a_second_spike_in_the_same_window_slides_it_as_published() -> None:
    deps = [Deployment(*_site(0), heading_deg=70.0, duration_s=120.0, pointing_spikes=[23.0, 27.0])]
    log = generate(Scenario(deps, spike_deg=1.5, deviation=_dev(2.0), seed=72))
    run = run_engine(log)
    _assert_each_deployment_corrected(log, run)
    counts = run.engine.snapshot().gate_counts
    assert counts.get("pointing_spike", 0) == 1 and counts.get("pointing_spread", 0) >= 1


def test_results_either_side_of_a_compass_step_between_windows_are_not_averaged() -> None:
    """The compass shifts by 0.4° in the second between two windows: no window straddles the
    step, and the three results (two before, one after) still agree within the published
    ±0.3°, so the published procedure would apply their mean, 0.27° off the compass's new
    error. The engine sees the result step and drops the results from before it."""
    deps = [Deployment(*_site(3), heading_deg=200.0, duration_s=150.0, compass_steps=[(39.6, 0.4)])]
    log = generate(Scenario(deps, deviation=_dev(-1.0), seed=73))
    tr = log.truth[0]
    run = run_engine(log)
    assert run.applied
    for a in run.applied:
        assert abs(wrap180(a.value_deg - tr.correction_at(a.t))) <= 0.1, a.t - tr.t_stop
    assert run.engine.snapshot().gate_counts.get("result_step", 0) >= 1
    # the published procedure: no result step test, no protection limit
    published = run_engine(log, config=EngineConfig(result_step_deg=90.0, max_protection_deg=180.0))
    first = published.applied[0]
    assert abs(wrap180(first.value_deg - tr.correction_at(first.t))) > 0.2


@pytest.mark.parametrize("wave", [(0.15, 20.0), (0.2, 20.0), (0.2, 21.0), (0.25, 22.0)])
def test_a_slow_compass_wander_is_not_taken_for_steps(wave: tuple[float, float]) -> None:
    """A compass beside a slowly rotating antenna wanders ±0.15–0.25° with a period of about
    two windows: consecutive results alternate by more than the 0.15° step floor, and the
    halves of a window differ as much, yet the error does not change. The step tests measure
    against the site's own window-to-window scatter, and a suspected result step waits for
    the next result: corrections keep coming as often as with the published procedure and
    stay within 0.1° of the truth (the wander averages out over three windows)."""
    deps = [Deployment(*_site(4), heading_deg=250.0, duration_s=600.0)]
    log = generate(Scenario(deps, compass_wave=wave, deviation=_dev(1.2), seed=77))
    tr = log.truth[0]
    # the step tests against the published procedure, both without the protection limit (a
    # wander is correlated compass noise: with the limit, fewer windows verify, 12 in one of these)
    run = run_engine(log, config=EngineConfig(max_protection_deg=180.0))
    published = run_engine(
        log,
        config=EngineConfig(
            compass_step_deg=180.0,
            result_step_deg=90.0,
            max_pointing_spikes=0,
            max_protection_deg=180.0,
        ),
    )
    measured = run.applied + run.of(CorrectionConfirmed)
    # as many as the published procedure gets, less one while the step tests learn the
    # site's window-to-window scatter
    assert len(measured) >= len(published.applied + published.of(CorrectionConfirmed)) - 1
    assert len(measured) >= 15
    for a in run.applied:
        assert abs(wrap180(a.value_deg - tr.correction_deg)) <= 0.1
    assert run.engine.snapshot().mode == "A"


def test_a_vehicle_that_stops_just_short_of_a_drift_anchor_is_not_seen_moving_again() -> None:
    """The truck drives in at 3 kn, stops, settles, and stands: GPS noise of ±2 m around where
    it stopped is not a 30 m drift, whatever point of the drive the drift check last measured
    from. (The engine used to go on measuring from a point up to 30 m behind the stop, so noise
    pushed it over: a phantom move, a new deployment, results dropped, 10 s more settling.)"""
    lat0, lon0 = _site(0)
    m_per_deg_lat = 111_000.0
    heading = 0.0  # driving north, parked facing north
    speed_mps = 1.5
    stop_m = 118.5  # 28.5 m beyond the last point the drive was measured from (90 m)
    az, el = look(lat0 + stop_m / m_per_deg_lat, lon0, 45.0, 113.0)
    eng = Engine()
    drift = []
    t = 1_796_083_200.0
    for k in range(200):
        driving = k * speed_mps < stop_m
        # GPS noise: none for the first 15 s after the stop (the vehicle settles), then ±2 m
        quiet = k * speed_mps < stop_m + 15 * speed_mps
        north = min(k * speed_mps, stop_m) + (0.0 if quiet else (2.0, -2.0, 1.0, -1.0)[k % 4])
        lat = lat0 + north / m_per_deg_lat
        sog = speed_mps * 1.943844 if driving else 0.02
        for i in range(10):
            eng.feed(t + k + i / 10.0, "compass", HDT("HC", heading + 2.0))
        eng.feed(t + k, "gps", GGA("GP", None, lat, lon0, 1, 9, 0.9, 20.0, 25.0))
        eng.feed(t + k, "gps", RMC("GP", None, True, lat, lon0, sog, 0.0, None, None, "A"))
        status = PSATS(None, "T", True, "KS5", 113.0, (az - heading) % 360.0, None, None, el, 50)
        eng.feed(t + k + 0.5, "acu", status)
        if not driving:
            drift.append(eng.snapshot().gate_counts.get("moving_drift", 0))
    assert drift[-1] == drift[0], "GPS noise at a stop was taken for a drift"
    snap = eng.snapshot()
    assert snap.applied is not None and abs(snap.applied["value_deg"] + 2.0) <= 0.1
