"""The demo controls change what the simulated devices send."""

from __future__ import annotations

import statistics

import pytest

from app.geodesy import circular_mean, wrap180, wrap360
from app.nmea.parse import parse
from app.nmea.sentences import GGA, HDG, PSATS, RMC
from app.sim.simulator import Simulator


def _compass_mean(lines: list[tuple[float, str, str]], declination_deg: float) -> float:
    """Mean true compass heading; the demo's variation field comes and goes (Maretron-like),
    so an absent field means the declination the GPS's RMC carries."""
    values = []
    absent = 0
    for _, _, line in lines:
        v = parse(line)
        if isinstance(v, HDG):
            var = v.variation_deg
            if var is None:
                absent += 1
                var = declination_deg
            values.append(wrap360(v.heading_deg + var))
    assert 0 < absent < len(values)
    assert len(values) >= 100
    return circular_mean(values)


def _psats(lines: list[tuple[float, str, str]]) -> list[tuple[float, PSATS]]:
    out = []
    for t, _, line in lines:
        v = parse(line)
        if isinstance(v, PSATS):
            out.append((t, v))
    return out


def _locked_demo(seed: int = 0) -> Simulator:
    sim = Simulator("demo", seed=seed)
    lines = sim.step_until(60.0)
    assert _psats(lines)[-1][1].tracking_locked
    return sim


def test_radar_on_shifts_the_compass_and_radar_off_brings_it_back() -> None:
    sim = _locked_demo()
    decl = sim.controls.status()["declination_deg"]
    before = _compass_mean(sim.step_until(80.0), decl)
    sim.controls.radar(True)
    sim.step_until(125.0)  # power, rotating after 20 s, radiating after 40 s
    status = sim.controls.status()
    assert status["radar"] == ["power", "rotating", "radiating"]
    during = _compass_mean(sim.step_until(145.0), decl)
    # demo compass at the shelter's ceiling centre: about 1° in all
    assert wrap180(during - before) == pytest.approx(status["disturbance_deg"], abs=0.15)
    assert status["disturbance_deg"] == pytest.approx(1.0)
    sim.controls.radar(False)
    after = _compass_mean(sim.step_until(165.0), decl)
    assert wrap180(after - before) == pytest.approx(0.0, abs=0.15)


def test_lose_satellite_leaves_tracking_lock_until_restored() -> None:
    sim = _locked_demo()
    sim.controls.lose_satellite()
    lost = _psats(sim.step_until(120.0))
    assert lost and not any(p.locked for _, p in lost)
    assert {p.mode for t, p in lost if t > 70} == {"S"}  # searching after the hold
    assert sim.controls.status()["acu_locked"] is False
    sim.controls.restore_satellite()
    back = _psats(sim.step_until(150.0))
    assert back[-1][1].tracking_locked


def test_drive_to_stows_the_antenna_moves_the_gps_and_parks_at_the_new_heading() -> None:
    sim = _locked_demo()
    plan = sim.controls.drive_to(heading_deg=200.0, distance_m=400.0)
    assert plan["deployment"] == 1
    arrive = plan["arrive_t"]
    assert arrive == pytest.approx(60.0 + 50.0)  # 400 m at 8 m/s
    lines = sim.step_until(arrive - 1.0)
    acu = _psats(lines)
    assert all(p.mode == "W" and not p.locked for t, p in acu if t > 61)
    speeds = [v.sog_kn for _, _, x in lines if isinstance(v := parse(x), RMC) and v.sog_kn]
    assert max(speeds) > 10.0
    assert not sim.controls.status()["stationary"]
    after = sim.step_until(arrive + 90.0)
    status = sim.controls.status()
    assert status["stationary"] and status["deployment"] == 1
    assert status["heading_deg"] == pytest.approx(200.0)
    gga = [v for _, _, x in after if isinstance(v := parse(x), GGA)]
    assert gga[-1].lat_deg is not None
    moved_m = (gga[-1].lat_deg - 37.772) * 111_132
    assert abs(moved_m) > 100.0  # it really went somewhere (straight ahead, bearing 42°)
    modes = [p.mode for t, p in _psats(after) if t > arrive]
    firsts = [m for i, m in enumerate(modes) if i == 0 or modes[i - 1] != m]
    assert firsts == ["I", "S", "T"]  # initialise, search, track again


def test_set_acu_heading_is_the_heading_the_acu_reports_using() -> None:
    sim = _locked_demo()
    sim.controls.set_acu_heading(123.45)
    acu = _psats(sim.step_until(70.0))
    assert acu and all(p.hdg_used_deg == 123.45 for _, p in acu)
    for _, p in acu:
        assert p.az_true_deg is not None and p.az_rel_deg is not None
        assert abs(wrap180(p.az_true_deg - 123.45 - p.az_rel_deg)) <= 0.011
    sim.controls.set_acu_heading(None)  # back to the raw compass
    raw = _psats(sim.step_until(80.0))
    assert all(p.hdg_used_deg != 123.45 for _, p in raw)
    compass = statistics.fmean(p.hdg_used_deg or 0.0 for _, p in raw)
    assert abs(wrap180(compass - sim.controls.status()["heading_deg"])) < 4.0


def test_set_acu_heading_with_a_hold_lapses_back_to_the_raw_compass() -> None:
    sim = _locked_demo()
    sim.controls.set_acu_heading(10.0, hold_s=5.0)
    acu = _psats(sim.step_until(75.0))
    held = [p.hdg_used_deg for t, p in acu if t < 65.0]
    lapsed = [p.hdg_used_deg for t, p in acu if t > 66.0]
    assert held and all(h == 10.0 for h in held)
    assert lapsed and all(h != 10.0 for h in lapsed)


def test_status_is_the_truth_now() -> None:
    sim = _locked_demo()
    s = sim.controls.status()
    for key in ("t", "heading_deg", "correction_deg", "stationary", "deployment", "acu_mode"):
        assert key in s
    assert s["t"] == 60.0 and s["scenario"] == "demo" and s["seed"] == 0
    assert s["acu_mode"] == "T" and s["acu_locked"] is True
    assert s["correction_deg"] == pytest.approx(-(s["deviation_deg"] + s["disturbance_deg"]))


def test_bad_control_values_are_refused() -> None:
    sim = Simulator("demo", seed=0)
    with pytest.raises(ValueError):
        sim.controls.drive_to(distance_m=-5.0)
    with pytest.raises(ValueError):
        sim.controls.set_acu_heading(float("nan"))
