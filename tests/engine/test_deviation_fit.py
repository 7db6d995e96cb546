"""The deviation fit (app/engine/deviation.py): coefficients, conditioning, quality, prediction."""

from __future__ import annotations

import math
import random

import pytest

from app.engine.deviation import DeviationCurve, FitLimits, fit, quadrants_covered

K = (1.2, 2.0, -1.5, 0.8, -0.6)  # A..E


def curve(c: float, k: tuple[float, ...] = K) -> float:
    r = math.radians(c)
    return (
        k[0]
        + k[1] * math.sin(r)
        + k[2] * math.cos(r)
        + k[3] * math.sin(2 * r)
        + k[4] * math.cos(2 * r)
    )


def samples(headings: list[float], noise: float = 0.0, seed: int = 1) -> list[tuple[float, float]]:
    rng = random.Random(seed)
    return [(h, curve(h) + rng.gauss(0.0, noise)) for h in headings]


def test_recovers_the_coefficients_and_the_sign_convention() -> None:
    got = fit(samples([10, 55, 100, 150, 190, 240, 280, 330], noise=1e-9))
    assert got.quality == "good" and got.good
    assert got.coefficients == pytest.approx(K, abs=1e-6)
    # the curve is the correction: true = compass + correction
    true_heading = 123.0
    compass = true_heading - curve(true_heading)  # not exactly: the curve is in compass heading
    for _ in range(20):
        compass = true_heading - curve(compass)
    assert compass + got.predict(compass) == pytest.approx(true_heading, abs=1e-6)


def test_cardinal_headings_alone_are_refused_whatever_the_count() -> None:
    hs = [0.0, 90.0, 180.0, 270.0] * 5
    got = fit(samples(hs, noise=0.05))
    assert got.quality == "insufficient" and got.coefficients is None
    assert got.n == 20 and got.quadrants == 4
    assert got.condition is not None and got.condition > 1e6
    assert "cardinal" in got.reason and "D" in got.reason
    # the same near the cardinals (a compass mean is never exactly 90.0)
    near = fit(samples([0.4, 89.7, 180.2, 269.9, 359.8, 90.3], noise=0.05))
    assert near.quality == "insufficient" and "cardinal" in near.reason
    # samples off the cardinals make D observable (and 8 distinct headings make a good curve)
    assert fit(samples([*hs, 30.0, 120.0, 210.0, 300.0], noise=0.05)).quality == "good"


def test_intercardinal_headings_alone_are_refused() -> None:
    got = fit(samples([45.0, 135.0, 225.0, 315.0] * 3, noise=0.05))
    assert got.quality == "insufficient" and "intercardinal" in got.reason and "E" in got.reason


def test_count_and_quadrants() -> None:
    few = fit(samples([10, 100, 200, 300], noise=0.05))
    assert few.quality == "insufficient" and "4 samples" in few.reason
    two_quadrants = fit(samples([10, 30, 50, 70, 100, 120, 140, 170], noise=0.05))
    assert two_quadrants.quadrants == 2
    assert two_quadrants.quality == "insufficient" and "quadrants" in two_quadrants.reason
    # three quadrants but bunched: the condition number catches it
    bunched = fit(samples([80, 88, 95, 170, 185, 262, 268], noise=0.05))
    assert bunched.quadrants == 3 and bunched.quality == "insufficient"
    assert "condition number" in bunched.reason
    assert quadrants_covered([0, 89.9, 90, 359.9]) == 3


def test_poor_without_redundancy_or_with_scatter() -> None:
    exact = fit(samples([10, 80, 150, 220, 290]))
    assert exact.quality == "poor" and "no redundancy" in exact.reason
    assert exact.coefficients == pytest.approx(K, abs=1e-9) and exact.sigma_deg is None
    noisy = fit(samples([10 + 25 * i for i in range(14)], noise=1.0))
    assert noisy.quality == "poor" and noisy.sigma_deg is not None and noisy.sigma_deg > 0.5
    assert fit(
        samples([10 + 25 * i for i in range(14)], noise=1.0), FitLimits(max_rms_deg=2.0)
    ).good


def test_prediction_uncertainty_grows_away_from_the_samples() -> None:
    hs = [10, 40, 70, 100, 130, 160, 190, 220, 250]  # nothing between 250° and 360°
    got = fit(samples(hs, noise=0.1, seed=3))
    assert got.good
    assert got.prediction_se(305.0) > 2.0 * got.prediction_se(100.0)
    assert got.uncertainty(100.0) >= (got.sigma_deg or 0.0)
    pts = got.sampled(5.0)
    assert len(pts) == 73 and pts[0]["compass_deg"] == 0.0 and pts[-1]["compass_deg"] == 360.0
    assert pts[0]["correction_deg"] == pytest.approx(pts[-1]["correction_deg"])


def test_bad_samples_are_left_out_and_never_raise() -> None:
    good = samples([10, 55, 100, 150, 190, 240, 280, 330], noise=0.01)
    bad: list[tuple[float, float]] = [(math.nan, 1.0), (20.0, math.inf), (math.inf, 0.0)]
    got = fit([*bad, *good])
    assert got.n == 8 and got.good
    assert all(math.isnan(r) for r in got.residuals[:3])
    assert fit([]).quality == "insufficient"
    with pytest.raises(ValueError):
        DeviationCurve("insufficient", "none", 0, 0, None).predict(10.0)


def test_wraps_corrections_and_headings() -> None:
    hs = [10, 55, 100, 150, 190, 240, 280, 330]
    shifted = [(h + 360.0, v + 360.0) for h, v in samples(hs, noise=1e-9)]
    assert fit(shifted).coefficients == pytest.approx(K, abs=1e-6)


def test_limits_validate() -> None:
    with pytest.raises(ValueError, match="min_samples"):
        FitLimits(min_samples=4)
    with pytest.raises(ValueError, match="min_quadrants"):
        FitLimits(min_quadrants=5)
    with pytest.raises(ValueError, match="max_condition"):
        FitLimits(max_condition=0.5)


def test_engine_settings_for_the_fit_and_attitude() -> None:
    from app.engine import EngineConfig

    c = EngineConfig()
    assert (c.deviation_max_age_days, c.deviation_min_samples, c.deviation_min_quadrants) == (
        365.0,
        5,
        3,
    )
    assert (c.deviation_max_condition, c.deviation_max_rms_deg, c.attitude_max_age_s) == (
        10.0,
        0.5,
        2.0,
    )
    assert c.deviation_limits() == FitLimits()
    got = EngineConfig.from_mapping({"deviation_min_samples": 8, "deviation_max_age_days": 30})
    assert got.deviation_limits().min_samples == 8 and got.deviation_max_age_days == 30.0
    for field, value in (
        ("deviation_min_samples", 4),
        ("deviation_min_samples", 5.5),
        ("deviation_min_quadrants", 0),
        ("deviation_min_quadrants", 5),
        ("deviation_max_condition", 0.5),
        ("deviation_max_rms_deg", 0.0),
        ("deviation_max_age_days", -1.0),
        ("attitude_max_age_s", math.nan),
    ):
        with pytest.raises(ValueError, match=field):
            EngineConfig(**{field: value})  # type: ignore[arg-type]


def test_twenty_samples_at_five_headings_are_not_a_good_curve() -> None:
    """The field case: 20 corrections at only 5 headings (confirmations of the same
    deployments) were rated good and gave ±0.10° where the estimate was 0.80° off."""
    hs = [h + 0.7 * (i % 4) for h in (20.0, 95.0, 160.0, 200.0, 250.0) for i in range(4)]
    got = fit(samples(hs, noise=0.02, seed=5))
    assert got.n == 20 and got.headings == 5
    assert not got.good and "distinct headings" in got.reason
    # its 99 % interval at a heading outside the arc covers the true error (it is unbounded:
    # five points determine five coefficients and nothing checks them)
    assert got.interval(320.0) == math.inf


def test_the_interval_at_an_unseen_heading_covers_the_true_error() -> None:
    """Nine distinct headings over 10–250°, a curve with a third harmonic the five terms do
    not model: at 305°, outside the arc, the 99 % interval is wide and covers the truth in
    every seed; at the fitted headings it is narrow."""

    def truth(c: float) -> float:
        return curve(c) + 0.15 * math.sin(math.radians(3 * c))

    hs = [10, 40, 70, 100, 130, 160, 190, 220, 250]
    one_sigma_misses = 0
    for seed in range(20):
        rng = random.Random(seed)
        got = fit([(h, truth(h) + rng.gauss(0.0, 0.05)) for h in hs])
        assert got.headings == 9 and got.dof == 4
        assert got.good
        err = abs(got.predict(305.0) - truth(305.0))
        assert err <= got.interval(305.0), (seed, err, got.interval(305.0))
        assert got.interval(305.0) > 1.5 * got.interval(100.0)
        one_sigma_misses += err > got.uncertainty(305.0)
    assert one_sigma_misses >= 5  # the one-standard-deviation figure of before did not hold


def test_distinct_headings_count_ten_degree_bins() -> None:
    from app.engine.deviation import distinct_headings, heading_bin

    assert heading_bin(9.99) == 0 and heading_bin(10.0) == 1 and heading_bin(359.9) == 35
    assert distinct_headings([1.0, 2.0, 9.0, 11.0, 355.0, -5.0]) == 3
    with pytest.raises(ValueError, match="min_headings"):
        FitLimits(min_headings=4)
