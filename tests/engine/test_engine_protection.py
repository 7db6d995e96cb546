"""The protection level (app/engine/protection.py): each term, and on simulated data with known
truth that the stated level bounds the error, that correlated compass noise gives no applied
correction far from the truth, and that a high satellite needs an attitude source."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import pytest

from app.engine import CorrectionApplied, Engine, EngineConfig, HeadingOutput, StateChanged
from app.engine import protection as pl
from app.geodesy import look_angle, wrap180, wrap360
from app.nmea.sentences import GGA, HDT, PSATS, XDR
from app.satellites import DEFAULT_SATELLITE
from app.sim.models import vehicle_pointing
from tests.loggen import Deployment, Scenario, generate, run_engine

SAT = DEFAULT_SATELLITE  # Koreasat 5, 113.0°E


def _ar1(rng: random.Random, n: int, sigma: float, tau_s: float, dt: float) -> list[float]:
    rho = math.exp(-dt / tau_s)
    s = sigma * math.sqrt(1.0 - rho * rho)
    x = rng.gauss(0.0, sigma)
    out = []
    for _ in range(n):
        x = rho * x + rng.gauss(0.0, s)
        out.append(x)
    return out


# --------------------------------------------------------------------------------------------
# the terms


def test_tilt_term_is_tilt_times_tan_elevation() -> None:
    assert pl.tilt_bias_deg(43.0, 1.0) == pytest.approx(0.93, abs=0.01)  # REFERENCES.md
    assert pl.tilt_bias_deg(43.0, 0.2) == pytest.approx(0.2 * math.tan(math.radians(43.0)))
    # near the sub-satellite point a 0.2° tilt is 7–19 times larger than at 43°
    assert 7.0 < pl.tilt_bias_deg(82.0, 0.2) / pl.tilt_bias_deg(43.0, 0.2) < 19.0
    assert pl.tilt_bias_deg(45.0, 0.0) == 0.0
    assert pl.tilt_bias_deg(90.0, 0.2) <= 180.0


def test_white_compass_noise_gives_sigma_over_root_n() -> None:
    rng = random.Random(1)
    windows = [[100.0 + rng.gauss(0.0, 0.1) for _ in range(100)] for _ in range(3)]
    se, n_eff = pl.compass_standard_error(windows, 100.0)
    assert n_eff > 200
    assert se == pytest.approx(0.1 / math.sqrt(300), rel=0.25)


def test_correlated_compass_noise_counts_effective_samples_not_samples() -> None:
    rng = random.Random(2)
    xs = _ar1(rng, 1200, 0.3, 8.0, 0.1)
    windows = [[100.0 + v for v in xs[i : i + 100]] for i in range(0, 1200, 100)]
    se, n_eff = pl.compass_standard_error(windows, 100.0)
    assert n_eff < 60  # of 1200 samples
    assert se > 3.0 * 0.3 / math.sqrt(1200)
    # three windows of a compass wandering over 8 s carry too little to say anything
    short, _ = pl.compass_standard_error(windows[:1], 100.0)
    assert short == math.inf


def test_the_compass_term_bounds_the_mean_at_99_percent_over_seeded_series() -> None:
    """AR(1), σ 0.3°, τ 8 s, twelve 10 s windows: the error of their mean exceeds the
    compass term's 99 % bound (t(N_eff − 1) × standard error) in about 1 % of 400 seeds."""
    exceed = finite = 0
    for seed in range(400):
        xs = _ar1(random.Random(seed), 3000, 0.3, 8.0, 0.1)
        windows = [[100.0 + v for v in xs[i : i + 100]] for i in range(0, 3000, 100)]
        se, n_eff = pl.compass_standard_error(windows, 100.0)
        if not math.isfinite(se):
            continue  # "keep measuring": stated as unbounded, never exceeded
        finite += 1
        bound = pl.t_factor(int(n_eff) - 1) * se
        if abs(sum(xs) / len(xs)) > bound:
            exceed += 1
    assert finite >= 300  # 300 s of it: ~19 effective samples
    assert exceed <= 0.02 * finite, (exceed, finite)


def test_t_points_and_quadrature() -> None:
    assert pl.t_factor(2) == pytest.approx(9.925)
    assert pl.t_factor(0) == math.inf
    assert pl.t_factor(10_000) == pytest.approx(pl.K)
    assert pl.t_factor(11) == pl.t_factor(10)  # between tabulated points: the wider
    assert pl.with_noise(0.5, 0.2, 0.0) == pytest.approx(0.5)
    got = pl.with_noise(pl.K * 0.1 + 0.2, 0.2, 0.08)
    assert got == pytest.approx(pl.K * math.hypot(0.1, 0.08) + 0.2)
    p = pl.correction_protection(0.0, 0.01, 0.1, 43.0, False, 0.2, 0.05)
    assert p.level_deg == pytest.approx(pl.K * math.hypot(0.01, 0.1) + 0.2 * 0.9325, abs=1e-3)
    with_attitude = pl.correction_protection(0.0, 0.01, 0.1, 43.0, True, 0.2, 0.05)
    assert with_attitude.level_deg < p.level_deg


def test_results_scatter_is_a_floor_with_its_t_point() -> None:
    vals = [1.0, 1.2, 0.8]
    got = pl.results_sigma(vals, 1.0, 0.0, math.inf, 0.0)
    assert got == pytest.approx(pl.t_factor(2) / pl.K * 0.2 / math.sqrt(3))
    assert pl.results_sigma(vals, 1.0, math.inf, 3.0, 0.0) == math.inf


# --------------------------------------------------------------------------------------------
# the engine on simulated streams with known truth


@dataclass
class Site:
    lat: float
    lon: float
    heading_deg: float = 70.0
    correction_deg: float = 1.7  # true − compass


def _stream(
    site: Site,
    seed: int,
    duration_s: float,
    *,
    compass_sigma: float = 0.05,
    compass_tau_s: float = 0.0,
    pitch_deg: float = 0.0,
    roll_deg: float = 0.0,
    xdr: bool = False,
    t0: float = 1_796_083_200.0,
) -> list[tuple[float, str, object]]:
    """A parked vehicle: HDT at 10 Hz (true heading − correction + noise, white or AR(1)),
    GGA at 1 Hz, a locked ACU at 1 Hz whose relative azimuth is the look azimuth seen from
    the (possibly tilted) deck, with 0.03° noise, and optionally XDR pitch/roll at 1 Hz."""
    rng = random.Random(seed)
    la = look_angle(site.lat, site.lon, SAT.lon_deg, 0.0)
    az, el = la.azimuth_deg, la.elevation_deg
    n = int(duration_s * 10)
    if compass_tau_s > 0.0:
        noise = _ar1(rng, n, compass_sigma, compass_tau_s, 0.1)
    else:
        noise = [rng.gauss(0.0, compass_sigma) for _ in range(n)]
    rel_level = wrap360(az - site.heading_deg)
    rel_deck, el_deck = vehicle_pointing(rel_level, el, pitch_deg, roll_deg)
    out: list[tuple[float, str, object]] = []
    for i in range(n):
        t = t0 + i * 0.1
        compass = wrap360(site.heading_deg - site.correction_deg + noise[i])
        out.append((t, "compass", HDT("HE", round(compass, 2) % 360.0)))
        if i % 10 == 0:
            out.append((t, "gps", GGA("GP", None, site.lat, site.lon, 1, 10, 0.9, 0.0, 0.0)))
            if xdr:
                m = (("A", pitch_deg, "D", "PTCH"), ("A", roll_deg, "D", "ROLL"))
                out.append((t, "compass", XDR("YX", m)))
        if i % 10 == 5:
            rel = wrap360(rel_deck + rng.gauss(0.0, 0.03))
            ps = PSATS(None, "T", True, SAT.name, SAT.lon_deg, rel, None, None, el_deck, 60.0)
            out.append((t, "acu", ps))
    return out


def _run(cfg: EngineConfig, stream: list[tuple[float, str, object]]) -> list[object]:
    eng = Engine(cfg, satellite=SAT)
    events: list[object] = []
    last_tick = stream[0][0]
    for t, role, s in stream:
        events.extend(eng.feed(t, role, s))  # type: ignore[arg-type]
        if t - last_tick >= 1.0:
            events.extend(eng.tick(t))
            last_tick = t
    return events


KOREA = Site(37.5, 129.1)  # elevation ~46°


def test_correlated_compass_noise_gives_no_applied_correction_beyond_0_3_deg() -> None:
    """AR(1) compass noise, σ 0.3°, τ 8 s, 15 seeds of 8 minutes: every applied correction
    is within 0.3° of the truth; the protection limit makes the engine measure on."""
    cfg = EngineConfig()
    worst = 0.0
    applied_runs = 0
    wide = 0
    for seed in range(15):
        events = _run(cfg, _stream(KOREA, seed, 480.0, compass_sigma=0.3, compass_tau_s=8.0))
        applied = [
            e for e in events if isinstance(e, CorrectionApplied) and e.source == "satellite"
        ]
        applied_runs += bool(applied)
        for a in applied:
            assert a.inputs is not None and a.inputs.uncertainty_deg <= cfg.max_protection_deg
            worst = max(worst, abs(wrap180(a.value_deg - KOREA.correction_deg)))
        wide += any(
            isinstance(e, StateChanged) and e.gate == "protection_wide" for e in events
        ) or bool(applied and len(applied[0].inputs.results) > 3)  # type: ignore[union-attr]
    assert worst <= 0.3, worst
    assert applied_runs >= 5  # the limit delays corrections; it does not forbid them
    assert wide >= 5  # corrections were taken over more results than three


def _verified(events: list[object]) -> list[CorrectionApplied]:
    return [e for e in events if isinstance(e, CorrectionApplied) and e.source == "satellite"]


def test_a_satellite_too_high_is_not_verified_without_attitude_and_is_with_it() -> None:
    high = Site(7.5, 116.5)  # near Koreasat 5's sub-satellite point: elevation ~80.5°
    el = look_angle(high.lat, high.lon, SAT.lon_deg, 0.0).elevation_deg
    assert 80.0 < el < 81.0
    cfg = EngineConfig()
    # a 0.2° tilt no sensor reports, its axis towards the satellite: the level assumption
    # would be 0.2 × tan(80.5°) ≈ 1.2° wrong
    rel = math.radians(look_angle(high.lat, high.lon, SAT.lon_deg, 0.0).azimuth_deg - 70.0)
    tilt = {"pitch_deg": 0.2 * math.sin(rel), "roll_deg": 0.2 * math.cos(rel)}
    blind = _run(cfg, _stream(high, 1, 240.0, **tilt))
    assert not _verified(blind)
    gates = [e for e in blind if isinstance(e, StateChanged) and e.gate == "elevation_too_high"]
    assert gates
    assert f"elevation {el:.1f}° above 75°" in (gates[0].reason or "")
    assert "attitude source is needed" in (gates[0].reason or "")
    # the same with XDR pitch and roll: rotated into the level frame, verified
    seen = _run(cfg, _stream(high, 1, 240.0, xdr=True, **tilt))
    got = _verified(seen)
    assert got
    assert abs(wrap180(got[0].value_deg - high.correction_deg)) < 0.15
    # a raised limit lets the level assumption through, and shows what it costs
    lax = _run(
        EngineConfig(max_level_elevation_deg=85.0, max_protection_deg=180.0),
        _stream(high, 1, 240.0, **tilt),
    )
    off = _verified(lax)
    assert off and abs(wrap180(off[0].value_deg - high.correction_deg)) > 0.9
    assert off[0].inputs is not None and off[0].inputs.uncertainty_deg > 1.0


def test_the_stated_level_bounds_the_heading_error_at_99_percent() -> None:
    """20 seeds, a tilt no sensor reports (0.18°, within the assumed 0.2°) and white compass
    noise: of the heading outputs labelled verified (mode A), at most 1 % have an error
    beyond their uncertainty_deg; and every applied correction is within its own level."""
    cfg = EngineConfig()
    n = exceed = 0
    for seed in range(20):
        rng = random.Random(100 + seed)
        site = Site(34.0 + 4.0 * rng.random(), 126.0 + 3.0 * rng.random(), 360.0 * rng.random())
        pitch = 0.18 * math.cos(rng.uniform(0, 2 * math.pi))
        roll = math.copysign(math.sqrt(max(0.0, 0.18**2 - pitch**2)), rng.random() - 0.5)
        events = _run(cfg, _stream(site, seed, 200.0, pitch_deg=pitch, roll_deg=roll))
        for a in _verified(events):
            assert a.inputs is not None
            assert abs(wrap180(a.value_deg - site.correction_deg)) <= a.inputs.uncertainty_deg
        for e in events:
            if isinstance(e, HeadingOutput) and e.mode == "A":
                assert e.uncertainty_deg is not None and e.heading_deg is not None
                n += 1
                if abs(wrap180(e.heading_deg - site.heading_deg)) > e.uncertainty_deg:
                    exceed += 1
    assert n > 10_000
    assert exceed <= 0.01 * n, (exceed, n)


def test_the_protection_settings_validate_and_name_the_field() -> None:
    c = EngineConfig()
    assert (c.assumed_tilt_deg, c.attitude_accuracy_deg, c.max_level_elevation_deg) == (
        0.2,
        0.05,
        75.0,
    )
    assert (c.max_protection_deg, c.protection_max_results, c.deviation_min_headings) == (
        0.6,
        30,
        8,
    )
    assert EngineConfig(assumed_tilt_deg=0.0).assumed_tilt_deg == 0.0  # a levelled platform
    for field, value in (
        ("assumed_tilt_deg", -0.1),
        ("max_level_elevation_deg", 91.0),
        ("max_protection_deg", 0.0),
        ("protection_max_results", 2),
        ("deviation_min_headings", 4),
    ):
        with pytest.raises(ValueError, match=field):
            EngineConfig.from_mapping({field: value})
    assert EngineConfig.from_mapping({"max_protection_deg": 1}).max_protection_deg == 1.0


@pytest.mark.parametrize(("noise", "offset"), [(0.02, 0.45), (0.02, 0.49), (0.05, 0.49)])
def test_a_confirmed_correction_that_differs_from_the_measurement_keeps_its_error_in_bound(
    noise: float, offset: float
) -> None:
    """A correction in use (here restored after a restart, 0.45–0.49° off the truth) that new
    results confirm within follow_threshold_deg stays in use: its level must cover the gap to
    what was measured, not only the measurement's own level (found in review: 0.005–0.046°
    beyond the bound without the gap)."""
    deps = [Deployment(38.2, 128.6, heading_deg=100.0, duration_s=150.0)]
    log = generate(
        Scenario(deps, deviation=lambda h: 3.0, seed=71, compass_noise_deg=noise,
                 pointing_noise_deg=0.01)
    )  # fmt: skip
    eng = Engine(next_id=40, approval="manual")
    eng.restore(-3.0 + offset, log.records[0][0] - 3600.0, 39)
    run = run_engine(log, engine=eng)
    verified = [e for e in run.events if isinstance(e, HeadingOutput) and e.mode == "A"]
    assert verified, "the restored correction is confirmed by the satellite"
    for h in verified:
        assert h.correction_deg is not None and h.uncertainty_deg is not None
        assert abs(h.correction_deg + 3.0) <= h.uncertainty_deg
