"""The learned deviation through the real engine: samples from simulated deployments recover the
curve, and a good curve gives an estimated correction (mode E) at a new deployment before the
satellite locks, replaced by the verified one when it comes.

Two independent generators: tests/loggen.py (its own look angles and sentence formatting) and
the device simulator (app/sim, the wire formats through the codec), both with known truth.
"""

from __future__ import annotations

import math

import numpy as np

from app.engine import (
    AlarmRaised,
    Clear,
    CorrectionApplied,
    CorrectionConfirmed,
    Engine,
    Event,
    HeadingOutput,
    Override,
)
from app.engine.deviation import DeviationCurve, FitLimits, design_row, fit
from app.nmea.parse import parse
from app.sim.models import deviation_deg
from app.sim.scenario import parse_scenario
from app.sim.simulator import Simulator
from tests.loggen import Deployment, Scenario, generate, run_engine, truth_for, typed_events

K = (1.2, 2.0, -1.5, 0.8, -0.6)  # A..E of the correction as a function of compass heading


def correction_of_compass(c: float) -> float:
    r = math.radians(c)
    return (
        K[0]
        + K[1] * math.sin(r)
        + K[2] * math.cos(r)
        + K[3] * math.sin(2 * r)
        + K[4] * math.cos(2 * r)
    )


def compass_error(h: float) -> float:
    """loggen's compass error at true heading h such that the correction, as a function of the
    *compass* heading c = h + e, is exactly the curve K: e = −Δ(h + e) (a fixed point)."""
    e = -correction_of_compass(h)
    for _ in range(40):
        e = -correction_of_compass(h + e)
    return e


def samples_of(events: list[Event]) -> list[tuple[float, float]]:
    """What the runtime stores: every satellite-verified correction and confirmation."""
    out = []
    for e in events:
        if isinstance(e, CorrectionApplied) and e.source == "satellite" and e.inputs is not None:
            out.append((e.inputs.compass_deg, e.value_deg))
        elif isinstance(e, CorrectionConfirmed):
            out.append((e.inputs.compass_deg, e.measured_deg))
    return out


def deployments(headings: list[float], duration_s: float = 110.0) -> list[Deployment]:
    # sites ~1 km apart: every drive is a new deployment for the engine
    return [
        Deployment(37.70 + 0.01 * i, 128.90 + 0.004 * (i % 3), h, duration_s=duration_s)
        for i, h in enumerate(headings)
    ]


def learned_curve(headings: list[float], seed: int = 3) -> DeviationCurve:
    log = generate(Scenario(deployments(headings), deviation=compass_error, seed=seed))
    return fit(samples_of(run_engine(log).events))


def test_curve_recovers_known_coefficients_from_deployments() -> None:
    """Ten deployments at headings 47° apart (loggen: compass noise 0.08°, pointing 0.03°)."""
    heads = [(17.0 + 47.0 * i) % 360.0 for i in range(10)]
    log = generate(Scenario(deployments(heads), deviation=compass_error, seed=3))
    run = run_engine(log)
    got = fit(samples_of(run.events))
    assert got.quality == "good", got.reason
    assert got.n >= 20  # each deployment: an applied correction and confirmations
    errors = [a - b for a, b in zip(got.coefficients or (), K, strict=True)]
    assert max(abs(e) for e in errors) < 0.03, errors  # measured: within 0.004°
    assert got.sigma_deg is not None and got.sigma_deg < 0.05
    # and the applied corrections themselves were the truth (the samples are right)
    for ev in run.applied:
        truth = truth_for(log, ev.t)
        assert truth is not None and abs(ev.value_deg - truth.correction_deg) < 0.1


def _sim_deployments(headings: list[float], **extra: object) -> tuple[Simulator, float]:
    data: dict[str, object] = {
        "start": "2026-12-01T01:00:00Z",
        "duration_s": 100,
        "satellite": "Koreasat 5",
        "sites": {
            f"s{i}": {"lat": 37.70 + 0.01 * i, "lon": 128.95, "alt_m": 10.0}
            for i in range(len(headings))
        },
        "deployment": [
            {"site": f"s{i}", "heading_deg": h, "drive_s": 0 if i == 0 else 60, "stay_s": 90}
            for i, h in enumerate(headings)
        ],
        # default noise (compass 0.3°, pointing 0.05°, 0.2 % spikes); quick ACU acquisition
        "compass": {"variation_deg": -9.0},
        "acu": {"init_s": 2.0, "search_s": 4.0, "search_s_per_deg": 0.0},
        **extra,
    }
    sc = parse_scenario(data)
    return Simulator(sc, seed=1), sum(d.stay_s + d.drive_s for d in sc.deployments)


def _feed(sim: Simulator, until: float, engine: Engine) -> list[Event]:
    events: list[Event] = []
    next_tick = None
    for t, channel, line in sim.step_until(until):
        if next_tick is None or t >= next_tick:
            events += engine.tick(t)
            next_tick = t + 1.0
        events += engine.feed(t, channel, parse(line))  # type: ignore[arg-type]
    return events


def test_prediction_at_unseen_headings_within_0_3_with_default_simulator_noise() -> None:
    """The simulator's compass deviates with its *magnetic* heading (the default A..E), so the
    curve in compass heading is the exact implicit one; the truth is evaluated directly."""
    heads = [(17.0 + 67.0 * i) % 360.0 for i in range(12)]
    sim, total = _sim_deployments(heads)
    events = _feed(sim, total, Engine(satellite=sim.scenario.satellite))
    got = fit(samples_of(events))
    assert got.good, got.reason
    coeffs, decl = sim.scenario.compass.deviation, -9.0
    worst = 0.0
    ordered = sorted(heads)
    # unseen headings: halfway between neighbouring deployments (the farthest from samples)
    unseen = [
        (a + ((b - a) % 360.0) / 2.0) % 360.0
        for a, b in zip(ordered, ordered[1:] + ordered[:1], strict=True)
    ]
    for h in unseen:
        assert min(abs((h - d + 180.0) % 360.0 - 180.0) for d in heads) > 5.0
        truth = -deviation_deg(coeffs, (h - decl) % 360.0)
        compass = (h - truth) % 360.0
        worst = max(worst, abs(got.predict(compass) - truth))
    assert worst < 0.3, worst  # measured: 0.05°
    # the coefficients match the dense least-squares projection of the true curve
    cs, vs = [], []
    for h in np.arange(0.0, 360.0, 0.5):
        truth = -deviation_deg(coeffs, (h - decl) % 360.0)
        cs.append((h - truth) % 360.0)
        vs.append(truth)
    x = np.array([design_row(c) for c in cs])
    k_true, *_ = np.linalg.lstsq(x, np.array(vs), rcond=None)
    assert np.max(np.abs(np.array(got.coefficients) - k_true)) < 0.05


# --------------------------------------------------------------------------------------------
# estimated corrections


def _good_curve() -> DeviationCurve:
    hs = [5.0 + 36.0 * i for i in range(10)]
    got = fit([(h, correction_of_compass(h) + 0.02 * math.sin(7 * h)) for h in hs])
    assert got.good
    return got


def _two_site_log(approval_heading: float = 250.0) -> object:
    return generate(
        Scenario(deployments([40.0, approval_heading], duration_s=120.0), deviation=compass_error)
    )


def test_estimate_is_applied_before_lock_and_replaced_by_the_satellite() -> None:
    log = _two_site_log()
    eng = Engine()
    eng.set_deviation(_good_curve())
    run = run_engine(log, engine=eng)  # type: ignore[arg-type]
    applied = run.applied
    second = log.truth[1]  # type: ignore[attr-defined]
    lock_at = second.t_stop + 20.0  # loggen: the ACU locks 20 s after the stop
    est = [a for a in applied if a.source == "estimated" and a.t >= second.t_stop]
    assert len(est) == 1, [(a.t, a.source) for a in applied]
    e = est[0]
    assert second.t_stop < e.t < second.t_stop + 6.0  # at once, once it stood 3 s
    assert e.t < lock_at and e.inputs is None and e.estimate is not None
    assert e.author == "engine" and e.reason == "deviation curve"
    assert abs(e.value_deg - second.correction_deg) < 0.3  # measured: ~0.02°
    # a 99 % protection level: t(10 headings − 5) √(s² + se² + 0.1²) + the tilt bound
    assert e.estimate.samples == 10 and 0.4 <= e.estimate.uncertainty_deg < 0.8
    # until the satellite verifies: mode E, with the estimate in the corrected heading
    verified = [a for a in applied if a.source == "satellite" and a.t > e.t]
    assert verified and verified[0].previous_deg == e.value_deg
    between = [h for h in run.outputs if e.t <= h.t < verified[0].t]
    assert between and all(h.mode == "E" and h.correction_deg == e.value_deg for h in between)
    assert all(h.correction_id == e.id for h in between)
    assert all(h.uncertainty_deg is not None and h.uncertainty_deg < 0.8 for h in between)
    after = [h for h in run.outputs if h.t > verified[0].t]
    assert after and all(h.mode == "A" for h in after)
    assert abs(verified[0].value_deg - second.correction_deg) < 0.1
    # the estimate counts as nothing applied: no "compass disturbed" alarm when replaced
    assert "compass_disturbed" not in run.alarms()
    # the snapshot says what it was
    assert eng.snapshot().deviation is not None and eng.snapshot().deviation["quality"] == "good"


def test_an_estimate_stays_under_manual_approval_until_accepted() -> None:
    log = _two_site_log()
    eng = Engine(approval="manual")
    eng.set_deviation(_good_curve())
    run = run_engine(log, engine=eng)  # type: ignore[arg-type]
    second = log.truth[1]  # type: ignore[attr-defined]
    assert any(a.source == "estimated" and a.t > second.t_stop for a in run.applied)
    assert not [a for a in run.applied if a.source == "satellite"]
    assert run.proposed  # the verified correction waits for an operator; the estimate holds
    snap = eng.snapshot()
    assert snap.applied is not None and snap.applied["source"] == "estimated"
    assert snap.mode == "E" and snap.proposal is not None


def test_no_estimate_from_a_curve_that_is_not_good() -> None:
    refused = fit([(h, correction_of_compass(h)) for h in [0.0, 90.0, 180.0, 270.0] * 3])
    assert refused.quality == "insufficient"
    for curve in (None, refused):
        eng = Engine()
        eng.set_deviation(curve)
        run = run_engine(_two_site_log(), engine=eng)  # type: ignore[arg-type]
        assert not [a for a in run.applied if a.source == "estimated"]


def test_no_estimate_over_an_override_or_after_clear() -> None:
    log = _two_site_log()
    eng = Engine()
    eng.operator(log.truth[0].t_stop, Override(1.5, "op", "test"))  # type: ignore[attr-defined]
    eng.set_deviation(_good_curve())
    run = run_engine(log, engine=eng)  # type: ignore[arg-type]
    assert not [a for a in run.applied if a.source == "estimated"]

    eng = Engine()
    eng.set_deviation(_good_curve())
    t0 = log.truth[0].t_stop  # type: ignore[attr-defined]
    events = _feed_records(eng, log, t0 + 10.0)
    assert [a for a in events if isinstance(a, CorrectionApplied) and a.source == "estimated"]
    eng.operator(t0 + 10.0, Clear("op", "raw compass please"))
    assert eng.snapshot().applied is None
    assert not [e for e in eng.tick(t0 + 11.0) if isinstance(e, CorrectionApplied)]


def test_a_new_curve_replaces_or_withdraws_the_estimate_in_force() -> None:
    eng = Engine()
    log = _two_site_log()
    t0 = log.truth[0].t_stop  # type: ignore[attr-defined]
    _feed_records(eng, log, t0 + 8.0)
    first = [e for e in eng.set_deviation(_good_curve()) if isinstance(e, CorrectionApplied)]
    assert len(first) == 1 and first[0].source == "estimated"
    assert eng.snapshot().mode == "E"
    # the same curve again: the estimate stands (no new id)
    assert not [e for e in eng.set_deviation(_good_curve()) if isinstance(e, CorrectionApplied)]
    # a curve 1° off: a new estimate replaces it
    shifted = fit([(h, correction_of_compass(h) + 1.0 + 0.01 * (i % 3)) for i, h in
                   enumerate([5.0 + 36.0 * i for i in range(10)])])  # fmt: skip
    again = [e for e in eng.set_deviation(shifted) if isinstance(e, CorrectionApplied)]
    assert len(again) == 1 and again[0].previous_deg == first[0].value_deg
    # no curve: the estimate is withdrawn, the compass is uncorrected
    eng.set_deviation(None)
    snap = eng.snapshot()
    assert snap.applied is None and snap.correction_deg is None and snap.mode == "E"
    heading = eng.feed(t0 + 9.0, "compass", parse("$HCHDT,40.0,T*" + _cs("HCHDT,40.0,T")))
    assert isinstance(heading[-1], HeadingOutput) and heading[-1].correction_deg is None


def test_estimate_never_exceeds_the_correction_limit() -> None:
    big = fit([(5.0 + 36.0 * i, 30.0 + 0.01 * (i % 2)) for i in range(10)])
    assert big.good
    eng = Engine()
    eng.set_deviation(big)
    run = run_engine(_two_site_log(), engine=eng)  # type: ignore[arg-type]
    assert not [a for a in run.applied if a.source == "estimated"]
    assert eng.snapshot().gate_counts.get("correction_too_large", 0) >= 1
    assert not [a for a in run.events if isinstance(a, AlarmRaised)]


def test_estimate_in_the_simulator_at_every_new_site() -> None:
    """Learn from six sites, then drive to four more: each gets an estimate within 0.3° of the
    truth before the ACU locks."""
    heads = [(17.0 + 67.0 * i) % 360.0 for i in range(10)]
    sim, total = _sim_deployments(heads)
    eng = Engine(satellite=sim.scenario.satellite)
    arrivals = sim.scenario.arrivals_s
    learn_until = arrivals[6] - 30.0  # driving to the 7th site
    events = _feed(sim, learn_until, eng)
    # six sites are six distinct headings: below the default 8 of a good curve
    assert not fit(samples_of(events)).good
    curve = fit(samples_of(events), FitLimits(min_headings=6))
    assert curve.good, curve.reason
    eng.set_deviation(curve)
    later = _feed(sim, total, eng)
    truth = {round(s.t): s for s in sim.take_truth()}
    for i in range(6, 10):
        stop = arrivals[i]
        est = [
            a
            for a in later
            if isinstance(a, CorrectionApplied)
            and a.source == "estimated"
            and stop <= a.t < stop + 90.0
        ]
        assert len(est) == 1, i
        s = truth[round(est[0].t)]
        assert s.deployment == i and s.acu_mode != "T"  # before the ACU tracks
        assert abs(est[0].value_deg - s.correction_deg) < 0.3


def _feed_records(eng: Engine, log: object, until: float) -> list[Event]:
    events: list[Event] = []
    for t, channel, value in typed_events(log):  # type: ignore[arg-type]
        if t >= until:
            break
        events += eng.tick(t)
        events += eng.feed(t, channel, value)  # type: ignore[arg-type]
    return events


def _cs(body: str) -> str:
    x = 0
    for ch in body.encode():
        x ^= ch
    return f"{x:02X}"


def test_conditioning_refuses_deployments_at_the_cardinal_headings_only() -> None:
    """Deployments whose compass reads the four cardinal headings: many good samples, but D
    (the sin 2c term) is not observable there."""
    heads = [c + correction_of_compass(c) for c in (0.0, 90.0, 180.0, 270.0)] * 2
    got = learned_curve([h % 360.0 for h in heads])
    assert got.n >= 8 and got.quadrants >= 3
    assert got.quality == "insufficient" and "cardinal" in got.reason, got.reason
