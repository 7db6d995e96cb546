"""The integrity report's scoring (bench/accuracy.py) on hand-made event sequences: HMI,
time-to-alert, availability and the estimate bound count what they say, so a report of 0 HMI
cannot come from scoring that misses them."""

from __future__ import annotations

from dataclasses import replace

import pytest

from app.sim.simulator import Fault, TruthSample
from bench.accuracy import Applied, Output, score, summarise

TRUE_CORRECTION = -2.0
TRUE_HEADING = 100.0


def _truth(seconds: int, driving_from: int | None = None) -> list[TruthSample]:
    out = []
    for k in range(seconds):
        parked = driving_from is None or k < driving_from
        out.append(
            TruthSample(
                t=float(k),
                heading_deg=TRUE_HEADING,
                correction_deg=TRUE_CORRECTION,
                deviation_deg=-TRUE_CORRECTION,
                disturbance_deg=0.0,
                stationary=parked,
                deployment=0 if parked else None,
                lat_deg=37.0,
                lon_deg=129.0,
                reference_azimuth_deg=205.0,
                declination_deg=-9.0,
                acu_mode="T",
                acu_locked=True,
                acu_sat_id="KS5",
                acu_on_configured=True,
                acu_heading_deg=None,
                gps_fix=True,
                radar=(),
            )
        )
    return out


def _outputs(
    t0: float, t1: float, mode: str, correction: float | None, unc: float = 0.3, **kw: object
) -> list[Output]:
    """Outputs at 10 Hz in [t0, t1); the compass reads the truth (no noise)."""
    out = []
    k = round(t0 * 10)
    while k < round(t1 * 10):
        t = k / 10
        raw = TRUE_HEADING - TRUE_CORRECTION
        heading = raw + (correction or 0.0)
        reason = kw.get("reason")
        out.append(Output(t, heading, raw, correction, mode, unc, reason))  # type: ignore[arg-type]
        k += 1
    return out


def test_a_wrong_verified_heading_a_wrong_correction_and_a_late_alert_are_each_counted() -> None:
    outputs = (
        _outputs(0.0, 10.0, "A", -2.0)  # verified and right
        + _outputs(10.0, 11.5, "A", -2.0)  # fault at 10: still verified for 1.5 s
        + _outputs(11.5, 14.0, "E", -2.0)  # the alert
        + _outputs(14.0, 16.0, "A", 1.0)  # a wrong correction, verified: 20 outputs of HMI
        + _outputs(16.0, 18.0, "A", -2.0)  # a lock loss at 16 that is never alerted
        + _outputs(18.0, 20.0, "A", 5.0)  # wrong, but the vehicle drives: not scored
    )
    corrections = [
        Applied(3.0, -1.0, "estimated", 0.5),  # 1.0° off, states ±0.5°: a bound miss
        Applied(5.0, -2.1, "satellite", 0.1),  # within 0.3°: fine
        Applied(14.0, 1.0, "satellite", 0.1),  # 3° off: HMI
    ]
    faults = [
        Fault("repoint", 10.0),
        Fault("lock_loss", 16.0, 17.0),
        Fault("tilt_unreported", 0.0),  # a standing condition: no onset to alert on
    ]
    r = score("hand", 0, outputs, corrections, _truth(20, driving_from=18), faults)
    assert r.hmi_outputs == 20
    assert r.hmi_corrections == 1
    assert r.hmi == 21
    assert r.first_hmi_t == 14.0
    assert r.worst_a_deg == pytest.approx(3.0)
    assert r.onsets == 2
    assert r.tta_s == [pytest.approx(1.5)]
    assert r.not_alerted == 1
    assert r.estimates == 1 and r.estimate_misses == 1
    # parked for 18 s, less the last second before the drive (the truth, one sample a second,
    # cannot say when in that second the drive began): 170 outputs, 25 (2.5 s) in mode E
    assert r.stationary_outputs == 170
    assert r.verified_outputs == 145
    assert r.availability == pytest.approx(145 / 170)
    assert r.sound_outputs == 125  # verified less the 20 beyond their bound
    s = summarise("hand", [r])
    text = "; ".join(s.misses())
    assert "MISSED HMI: 21 in 1 of 1 seeds" in text
    assert "1 onsets never alerted" in text
    assert "MISSED estimate bound" in text


def test_an_error_just_inside_the_bound_is_not_hmi_and_just_outside_it_is() -> None:
    inside = _outputs(0.0, 1.0, "A", -2.0 + 0.299, unc=0.3)
    outside = _outputs(1.0, 2.0, "A", -2.0 - 0.301, unc=0.3)
    r = score("edge", 0, inside + outside, [], _truth(5), [])
    assert r.hmi_outputs == 10
    assert r.bounded_outputs == 20 and r.bound_misses == 10


def test_a_wrong_verified_heading_within_the_time_to_alert_is_not_hmi_but_after_it_is() -> None:
    # a compass step at 5.0 makes the verified heading wrong at once; mode A ends at 6.5 in
    # the first run (in time: no HMI) and at 8.0 in the second (the outputs from 7.0 are HMI)
    truth = _truth(10)
    for k in range(5, 10):
        truth[k] = replace(truth[k], correction_deg=TRUE_CORRECTION - 1.0)
    step = [Fault("compass_step", 5.0)]
    in_time = _outputs(0.0, 6.5, "A", -2.0) + _outputs(6.5, 10.0, "E", -2.0, unc=2.0)
    late = _outputs(0.0, 8.0, "A", -2.0) + _outputs(8.0, 10.0, "E", -2.0, unc=2.0)
    a = score("step", 0, in_time, [], truth, step)
    b = score("step", 0, late, [], truth, step)
    assert (a.hmi_outputs, a.grace_outputs, a.tta_s) == (0, 15, [pytest.approx(1.5)])
    assert (b.hmi_outputs, b.grace_outputs, b.tta_s) == (10, 20, [pytest.approx(3.0)])


def test_an_alert_counts_only_for_a_fault_met_in_mode_a() -> None:
    outputs = _outputs(0.0, 5.0, "E", None, unc=2.0) + _outputs(5.0, 8.0, "A", -2.0)
    faults = [Fault("blockage", 2.0, 4.0), Fault("side_lobe", 6.0)]
    r = score("modes", 0, outputs, [], _truth(10), faults)
    assert r.onsets == 2
    assert r.tta_s == []  # the blockage came while not verified
    assert r.not_alerted == 1  # the side lobe came in mode A and mode A never ended
    s = summarise("modes", [r])
    assert any("never alerted" in m for m in s.misses())


def test_a_clean_run_passes_and_a_reason_other_than_verified_in_mode_a_is_counted() -> None:
    outputs = _outputs(0.0, 3.0, "A", -2.0) + _outputs(3.0, 4.0, "A", -2.0, reason="held")
    r = score("clean", 0, outputs, [Applied(1.0, -2.05, "satellite", 0.1)], _truth(5), [])
    assert r.hmi == 0 and r.not_alerted == 0 and r.estimate_misses == 0
    assert r.reason_mismatch == 10
    assert summarise("clean", [r]).misses() == []


def test_a_compass_step_inside_the_bound_is_not_a_time_to_alert_miss_and_one_beyond_it_is() -> None:
    # a 0.1° step at 2 s never alerted, the bound (0.3°) covering it: reported, not a miss
    inside = _outputs(0.0, 10.0, "A", -2.0 + 0.1)
    r = score("step", 0, inside, [], _truth(12), [Fault("compass_step", 2.0)])
    assert r.not_alerted == 1 and r.not_alerted_matter == 0 and r.hmi == 0
    assert not summarise("step", [r]).misses()
    # a 0.5° step alerted after 3 s: its verified outputs were beyond the bound, a late alert
    late = _outputs(0.0, 5.0, "A", -2.0 + 0.5) + _outputs(5.0, 10.0, "E", -2.0 + 0.5)
    r = score("step", 0, late, [], _truth(12), [Fault("compass_step", 2.0)])
    assert r.tta_s == [pytest.approx(3.0)] and r.tta_matter_s == [pytest.approx(3.0)]
    assert "max 3.0 s > 2 s where the onset matters" in "; ".join(summarise("step", [r]).misses())
    # a lock loss always matters, whatever the error
    r = score("loss", 0, inside, [], _truth(12), [Fault("lock_loss", 2.0, 3.0)])
    assert r.not_alerted_matter == 1
