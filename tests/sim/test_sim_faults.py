"""The simulator's fault scenarios: their ground truth is what each scenario says happens."""

from __future__ import annotations

import math
import statistics

import pytest

from app.geodesy import look_angle, wrap180
from app.nmea.parse import parse
from app.nmea.sentences import PSATS, XDR
from app.sim.scenario import ScenarioError, load_scenario, parse_scenario
from app.sim.simulator import Simulator

FAULT_SCENARIOS = (
    "swap-near",
    "swap-far",
    "side-lobe",
    "high-elevation",
    "high-elevation-attitude",
    "correlated-noise",
    "deviation-extrapolation",
)


def _acu(sim: Simulator, until: float) -> list[tuple[float, PSATS]]:
    out = []
    for t, channel, line in sim.step_until(until):
        if channel == "acu":
            v = parse(line)
            assert isinstance(v, PSATS)
            out.append((t, v))
    return out


def _look(sim: Simulator, sat_lon: float) -> tuple[float, float]:
    site = sim.scenario.deployments[0].site
    la = look_angle(site.lat_deg, site.lon_deg, sat_lon, site.alt_m + sim.scenario.gps.geoid_sep_m)
    return la.azimuth_deg, la.elevation_deg


def _median_rel(rows: list[tuple[float, PSATS]], t0: float, t1: float) -> float:
    vals = [p.az_rel_deg for t, p in rows if t0 <= t < t1 and p.az_rel_deg is not None]
    return statistics.median(vals)


@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_every_fault_scenario_loads_and_records_when_its_fault_begins(name: str) -> None:
    sim = Simulator(name, seed=1)
    sim.step_until(sim.scenario.duration_s)
    assert sim.faults, "no fault recorded"
    first = sim.faults[0]
    truth = sim.take_truth()
    after = [s for s in truth if s.t >= first.t]
    before = [s for s in truth if s.t < first.t]
    assert after and all(s.fault == first.kind and s.fault_since_t == first.t for s in after)
    assert all(s.fault is None for s in before)


@pytest.mark.parametrize(("name", "sat_lon"), [("swap-near", 115.5), ("swap-far", 144.0)])
def test_after_a_swap_the_antenna_points_at_the_other_satellite_while_the_acu_reports_the_old_one(
    name: str, sat_lon: float
) -> None:
    sim = Simulator(name, seed=2)
    rows = _acu(sim, sim.scenario.duration_s)
    onset = sim.faults[0].t
    assert sim.faults[0].kind == "repoint"
    heading = sim.scenario.deployments[0].heading_deg
    ks5_az, ks5_el = _look(sim, 113.0)
    other_az, other_el = _look(sim, sat_lon)
    # inside the engine's 1° elevation gate, yet a jump in azimuth
    assert abs(other_el - ks5_el) < 1.0
    jump = wrap180(other_az - ks5_az)
    assert abs(jump) > 3.0
    rel_before = _median_rel(rows, onset - 100, onset)
    rel_after = _median_rel(rows, onset + 1, onset + 100)
    assert wrap180(rel_before - (ks5_az - heading)) == pytest.approx(0.0, abs=0.05)
    assert wrap180(rel_after - (other_az - heading)) == pytest.approx(0.0, abs=0.05)
    after = [p for t, p in rows if t > onset]
    assert all(p.mode == "T" and p.locked for p in after)  # no lock loss, no search
    assert {p.sat_id for p in after} == {"KS5"}
    assert {p.sat_lon_deg for p in after} == {113.0}
    assert all(abs((p.el_deg or 0.0) - other_el) < 0.3 for p in after)
    truth = [s for s in sim.take_truth() if s.t > onset]
    assert all(s.acu_pointing_lon_deg == sat_lon and s.acu_reported_lon_deg == 113.0 for s in truth)
    assert not any(s.acu_on_configured for s in truth)
    # the compass has not moved: the true correction is the same before and after
    assert len({round(s.correction_deg, 9) for s in truth}) == 1


def test_on_a_side_lobe_the_pointing_is_off_by_the_lobe_with_lock_kept_and_a_weaker_signal() -> (
    None
):
    sim = Simulator("side-lobe", seed=3)
    rows = _acu(sim, sim.scenario.duration_s)
    onset = sim.faults[0].t
    before = _median_rel(rows, onset - 100, onset)
    after = _median_rel(rows, onset + 1, onset + 100)
    assert wrap180(after - before) == pytest.approx(2.5, abs=0.05)
    assert all(p.locked for t, p in rows if t > onset)
    sig_before = statistics.median(p.signal or 0.0 for t, p in rows if onset - 100 <= t < onset)
    sig_after = statistics.median(p.signal or 0.0 for t, p in rows if t > onset)
    assert sig_before - sig_after == pytest.approx(4.0, abs=0.5)
    truth = [s for s in sim.take_truth() if s.t > onset]
    assert all(s.acu_lobe_offset_deg == 2.5 and not s.acu_on_configured for s in truth)


@pytest.mark.parametrize("name", ["high-elevation", "high-elevation-attitude"])
def test_near_the_sub_satellite_point_a_small_tilt_shifts_the_azimuth_by_tilt_times_tan_elevation(
    name: str,
) -> None:
    sim = Simulator(name, seed=4)
    lines = sim.step_until(sim.scenario.duration_s)
    truth = [s for s in sim.take_truth() if s.stationary]
    _, el = _look(sim, 113.0)
    assert el > 80.0
    expected = 0.2 * math.tan(math.radians(el))
    assert all(abs(s.tilt_shift_deg) == pytest.approx(expected, rel=0.05) for s in truth)
    assert all(math.hypot(s.pitch_deg, s.roll_deg) == pytest.approx(0.2) for s in truth)
    xdr = [parse(line) for _, ch, line in lines if ch == "compass" and "XDR" in line]
    if name == "high-elevation":
        assert not xdr  # no sensor reports the tilt
    else:
        assert xdr and all(isinstance(x, XDR) for x in xdr)
        pitches = [x.measurements[0][1] for x in xdr if isinstance(x, XDR)]
        assert statistics.median(pitches[:200]) == pytest.approx(0.2, abs=0.1)


def _lag_corr(xs: list[float], lag: int) -> float:
    m = statistics.fmean(xs)
    num = sum((a - m) * (b - m) for a, b in zip(xs, xs[lag:], strict=False))
    return num / sum((a - m) ** 2 for a in xs)


def test_correlated_compass_noise_has_its_sigma_and_time_constant_and_white_noise_has_none() -> (
    None
):
    sim = Simulator("correlated-noise", seed=5)
    sim.step_until(4000.0)
    noise = [s.compass_noise_deg for s in sim.take_truth()]
    assert statistics.pstdev(noise) == pytest.approx(0.3, rel=0.2)
    # first-order Gauss-Markov, τ 8 s: correlation exp(−1/8) ≈ 0.88 after 1 s, e⁻¹ after 8 s
    assert _lag_corr(noise, 1) == pytest.approx(math.exp(-1 / 8), abs=0.05)
    assert _lag_corr(noise, 8) == pytest.approx(math.exp(-1), abs=0.12)
    white = Simulator("field-check", seed=5)
    white.step_until(1000.0)
    wn = [s.compass_noise_deg for s in white.take_truth()]
    assert abs(_lag_corr(wn, 1)) < 0.1


def test_the_deviation_scenario_learns_on_an_arc_and_then_stops_in_the_gap_outside_it() -> None:
    sc = load_scenario("deviation-extrapolation")
    assert sc.learn_deviation
    learned = sorted(d.heading_deg for d in sc.deployments[:-1])
    new = sc.deployments[-1].heading_deg
    assert len(set(learned)) == 5
    # the new heading lies in the widest gap between the learned ones, away from both ends
    gaps = [(learned[(i + 1) % 5] - h) % 360.0 for i, h in enumerate(learned)]
    widest = max(range(5), key=lambda i: gaps[i])
    assert 30.0 <= (new - learned[widest]) % 360.0 <= gaps[widest] - 30.0
    sim = Simulator(sc, seed=6)
    sim.step_until(sc.duration_s)
    (fault,) = sim.faults
    assert fault.kind == "deviation_extrapolated"
    assert fault.t == sc.arrivals_s[-1]


def test_a_third_harmonic_adds_to_the_deviation_the_five_terms_give() -> None:
    base = {
        "sites": {"a": {"lat": 37.772, "lon": 128.947}},
        "deployment": [{"site": "a", "heading_deg": 100.0, "stay_s": 50}],
        "compass": {"variation_deg": -9.0},
    }
    plain = Simulator(parse_scenario(base, "x"), seed=0)
    with_f = dict(base, compass={"variation_deg": -9.0, "deviation": {"F": 0.3, "G": -0.2}})
    third = Simulator(parse_scenario(with_f, "x"), seed=0)
    plain.step_until(2.0)
    third.step_until(2.0)
    a, b = plain.take_truth()[0], third.take_truth()[0]
    mag = math.radians(3 * (100.0 + 9.0))
    assert b.deviation_deg - a.deviation_deg == pytest.approx(
        0.3 * math.sin(mag) - 0.2 * math.cos(mag)
    )
    assert b.correction_deg == pytest.approx(-b.deviation_deg)


def test_a_radar_power_up_records_each_compass_step_and_a_lock_loss_its_span() -> None:
    radar = Simulator("radar-power-up", seed=0)
    radar.step_until(radar.scenario.duration_s)
    steps = [(f.t, f.detail.split("°")[0]) for f in radar.faults]
    assert steps == [(300.0, "+2.50"), (320.0, "+3.50"), (340.0, "+4.60")]
    assert {f.kind for f in radar.faults} == {"compass_step"}
    loss = Simulator("lock-loss", seed=0)
    loss.step_until(loss.scenario.duration_s)
    spans = [(f.kind, f.t, f.end_t) for f in loss.faults]
    assert spans == [
        ("lock_loss", 150.0, 153.0),
        ("lock_loss", 300.0, 340.0),
        ("blockage", 500.0, 530.0),
    ]


@pytest.mark.parametrize(
    ("event", "field"),
    [
        ({"at_s": 1, "action": "side_lobe"}, "value_deg"),
        ({"at_s": 1, "action": "mark"}, "fault"),
        ({"at_s": 1, "action": "repoint"}, "satellite"),
        ({"at_s": 1, "action": "repoint", "satellite": "nowhere"}, "satellite"),
    ],
)
def test_a_fault_event_missing_its_parameter_is_an_error_naming_it(
    event: dict[str, object], field: str
) -> None:
    data = {
        "sites": {"a": {"lat": 37.0, "lon": 129.0}},
        "deployment": [{"site": "a", "heading_deg": 0.0, "stay_s": 100}],
        "event": [event],
    }
    with pytest.raises(ScenarioError, match=rf"event\[0\]\.{field}"):
        parse_scenario(data, "x")


def test_restore_satellite_ends_a_repoint_and_brings_the_antenna_back() -> None:
    data = {
        "sites": {"a": {"lat": 37.772, "lon": 128.947}},
        "deployment": [{"site": "a", "heading_deg": 10.0, "stay_s": 400}],
        "event": [
            {"at_s": 100, "action": "repoint", "satellite": "144"},
            {"at_s": 200, "action": "restore_satellite"},
        ],
    }
    sim = Simulator(parse_scenario(data, "x"), seed=0)
    rows = _acu(sim, 300.0)
    assert [(f.kind, f.t, f.end_t) for f in sim.faults] == [("repoint", 100.0, 200.0)]
    assert wrap180(_median_rel(rows, 50, 100) - _median_rel(rows, 220, 300)) == pytest.approx(
        0.0, abs=0.05
    )
