"""Properties of the procedure, checked with hypothesis on bounded generated logs."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.engine import CorrectionApplied, CorrectionConfirmed, CorrectionProposed
from app.geodesy import wrap180
from tests.loggen import Deployment, Scenario, generate, run_engine

_SETTINGS = settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


def _scenario(heading: float, seed: int, deviation: float, **kw: object) -> Scenario:
    deps = [Deployment(38.2, 128.6, heading_deg=heading, duration_s=90.0, **kw)]  # type: ignore[arg-type]
    return Scenario(deps, deviation=lambda h: deviation, seed=seed, round_values=False)


@_SETTINGS
@given(
    heading=st.floats(0.0, 359.9),
    shift=st.floats(-720.0, 720.0).filter(lambda c: abs(c) > 1e-3),
    deviation=st.floats(-20.0, 20.0),
    seed=st.integers(0, 10_000),
)
def test_adding_a_constant_to_the_true_heading_changes_nothing_but_the_heading(
    heading: float, shift: float, deviation: float, seed: int
) -> None:
    a = run_engine(generate(_scenario(heading, seed, deviation)))
    b = run_engine(generate(_scenario((heading + shift) % 360.0, seed, deviation)))
    kinds_a = [type(e).__name__ for e in a.events]
    kinds_b = [type(e).__name__ for e in b.events]
    assert kinds_a == kinds_b  # the same events, at the same times
    assert [e.t for e in a.events] == [e.t for e in b.events]
    assert a.applied, "the scenario should calibrate"
    for x, y in zip(a.applied, b.applied, strict=True):
        assert abs(x.value_deg - y.value_deg) < 1e-6
        assert abs(x.value_deg + deviation) < 0.1
    for x, y in zip(a.outputs, b.outputs, strict=True):
        assert x.mode == y.mode
        assert (x.correction_deg is None) == (y.correction_deg is None)
        if x.heading_deg is not None and y.heading_deg is not None:
            assert abs(wrap180(y.heading_deg - x.heading_deg - shift)) < 1e-6
    sa, sb = a.engine.snapshot(), b.engine.snapshot()
    assert sa.gate_counts == sb.gate_counts and sa.step == sb.step


_drop = st.tuples(st.floats(15.0, 85.0), st.floats(0.5, 6.0)).map(lambda p: (p[0], p[0] + p[1]))


@_SETTINGS
@given(
    drops=st.lists(_drop, min_size=1, max_size=6),
    lock_at=st.floats(15.0, 40.0),
    seed=st.integers(0, 10_000),
)
def test_no_correction_ever_comes_from_a_window_holding_an_unlocked_sample(
    drops: list[tuple[float, float]], lock_at: float, seed: int
) -> None:
    sc = _scenario(77.0, seed, 4.0, acu_track_at=12.0, acu_lock_at=lock_at, lock_drops=drops)
    sc.round_values = True
    log = generate(sc)
    run = run_engine(log)
    unlocked = log.unlocked_times
    assert unlocked
    used = [
        e
        for e in run.events
        if isinstance(e, CorrectionApplied | CorrectionProposed | CorrectionConfirmed)
    ]
    for ev in used:
        assert ev.inputs is not None
        for r in ev.inputs.results:
            inside = [u for u in unlocked if r.t_start <= u <= r.t_end]
            assert not inside, f"window {r.t_start}..{r.t_end} holds unlocked samples {inside}"


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    centre=st.floats(0.0, 360.0, exclude_max=True),
    deviations=st.lists(st.floats(-4.0, 4.0), min_size=1, max_size=120),
)
def test_window_mean_and_spread_match_the_circular_definitions(
    centre: float, deviations: list[float]
) -> None:
    """The per-sample O(1) statistics (within the ±2° the gates let through) and the exact
    once-per-window statistics against geodesy's circular mean and spread, across 0/360."""
    from app.engine.core import _Arc, _circ_mean_spread
    from app.geodesy import circular_mean, circular_spread

    angles = [(centre + d) % 360.0 for d in deviations]
    expected = circular_mean(angles)
    mean, spread = _circ_mean_spread(angles)
    assert abs(wrap180(mean - expected)) < 1e-9
    assert abs(spread - circular_spread(angles, expected)) < 1e-9
    gated = [(centre + d / 2.0) % 360.0 for d in deviations]  # within ±2°
    arc = _Arc()
    arc.rebuild(gated)
    expected = circular_mean(gated)
    assert abs(wrap180(arc.mean() - expected)) < 1e-3
    assert abs(arc.spread() - circular_spread(gated, expected)) < 1e-3
    # the window's compass statistics: the same mean and spread, the spread from the arc
    from collections import deque

    from app.engine.core import _circ_halves

    samples = deque((k * 0.1, a) for k, a in enumerate(angles))
    arc.rebuild(angles)
    mean_w, spread_w, halves = _circ_halves(samples, arc)
    assert abs(wrap180(mean_w - circular_mean(angles))) < 1e-9
    assert abs(spread_w - circular_spread(angles, circular_mean(angles))) < 1e-9
    if len(angles) >= 8:
        assert halves is not None
        k = halves[1]
        assert abs(wrap180(circular_mean(angles[:k]) - circular_mean(angles[k:]))) == (
            pytest.approx(halves[0], abs=1e-9)
        )
        assert samples[k - 1][0] < (samples[0][0] + samples[-1][0]) / 2.0 <= samples[k][0]


@settings(max_examples=10, deadline=None, derandomize=True)
@given(
    lat=st.floats(33.5, 38.5),
    lon=st.floats(125.0, 130.0),
    headings=st.lists(st.floats(0.0, 359.9), min_size=1, max_size=2),
    coeffs=st.tuples(st.floats(-10, 10), st.floats(-5, 5), st.floats(-5, 5)),
    kind=st.sampled_from(["HDT", "HDG", "HDM"]),
    acu_hz=st.sampled_from([1.0, 2.0, 5.0]),
    seed=st.integers(0, 10_000),
)
def test_applied_corrections_are_within_a_tenth_of_truth_at_every_deployment(
    lat: float,
    lon: float,
    headings: list[float],
    coeffs: tuple[float, float, float],
    kind: str,
    acu_hz: float,
    seed: int,
) -> None:
    import math

    a, b, c = coeffs

    def dev(h: float) -> float:
        return a + b * math.sin(math.radians(h)) + c * math.cos(math.radians(h))

    deps = [
        Deployment(lat + 0.004 * i, lon + 0.003 * i, heading_deg=h, duration_s=120.0)
        for i, h in enumerate(headings)
    ]
    sc = Scenario(deps, deviation=dev, compass_kind=kind, acu_hz=acu_hz, seed=seed)  # type: ignore[arg-type]
    log = generate(sc)
    run = run_engine(log)
    for tr in log.truth:
        applied = [x for x in run.applied if tr.t_stop <= x.t < tr.t_leave]
        assert applied
        expected = tr.correction_deg
        if tr.variation_field_deg is not None:  # HDG: the engine uses the field's variation
            expected -= tr.variation_field_deg - tr.declination_deg
        for x in applied:
            assert abs(wrap180(x.value_deg - expected)) <= 0.1
    assert "compass_disturbed" not in run.alarms()
