"""The simulator's scenarios and device models: loading, determinism, wire validity, physics."""

from __future__ import annotations

import itertools
import math
import statistics
from functools import reduce
from operator import xor

import pynmea2
import pytest

from app.geodesy import look_angle, wrap180, wrap360
from app.nmea.logfile import format_log_line, iter_log
from app.nmea.parse import parse
from app.nmea.sentences import HDG, HDT, PSATS, RMC, Rejected
from app.sim.scenario import ScenarioError, list_scenarios, load_scenario, parse_scenario
from app.sim.simulator import Simulator, TruthSample

BUNDLED = {
    "field-check",
    "radar-power-up",
    "wrong-satellite",
    "gps-dropout",
    "lock-loss",
    "day",
    "demo",
}

# A compact scenario that passes through every device state within a few minutes: two
# deployments with a drive between, a radar power-up, GPS loss, a short and a long lock loss,
# a blockage and a wrong satellite; flickering variation on the compass.
TOUR = {
    "name": "tour",
    "duration_s": 420,
    "sites": {
        "a": {"lat": 37.772, "lon": 128.947, "alt_m": 15.0},
        "b": {"lat": 37.790, "lon": 128.930, "alt_m": 10.0},
    },
    "deployment": [
        {"site": "a", "heading_deg": 30.0, "stay_s": 200},
        {"site": "b", "heading_deg": 250.0, "drive_s": 60, "stay_s": 1000},
    ],
    "compass": {"variation_field": "flicker", "flicker_on_s": 3, "flicker_off_s": 3},
    "event": [
        {"at_s": 45, "action": "radar_on"},
        {"at_s": 60, "action": "gps_loss", "duration_s": 10},
        {"at_s": 80, "action": "lock_loss", "duration_s": 2},
        {"at_s": 100, "action": "lock_loss", "duration_s": 20},
        {"at_s": 150, "action": "blockage", "duration_s": 10},
        {"at_s": 300, "action": "wrong_satellite", "satellite": "KS6", "duration_s": 60},
    ],
}


def _tour() -> Simulator:
    return Simulator(parse_scenario(TOUR, "tour"), seed=3)


def _lines(sim: Simulator, duration: float) -> list[tuple[float, str, str]]:
    return list(sim.iter_lines(duration))


# --------------------------------------------------------------------------------------------
# scenarios


def test_bundled_scenarios_all_load_and_have_truthful_deployments() -> None:
    assert set(list_scenarios()) >= BUNDLED
    for name in list_scenarios():
        sc = load_scenario(name)
        assert sc.name == name
        assert sc.deployments and sc.duration_s > 0
    fc = load_scenario("field-check")
    assert len({d.site for d in fc.deployments}) == 1  # one site...
    assert len({d.heading_deg for d in fc.deployments}) == 3  # ...three headings
    assert load_scenario("demo").interactive
    assert math.isinf(load_scenario("demo").deployments[-1].stay_s)
    assert len(load_scenario("day").deployments) >= 4


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"colour": "red"}, "unknown key(s) colour"),
        ({"compass": {"noise": 1}}, "tour.compass: unknown key(s) noise"),
        ({"compass": {"sentence": "HDM"}}, "tour.compass.sentence"),
        ({"deployment": [{"site": "nowhere", "heading_deg": 1, "stay_s": 5}]}, "not in [sites]"),
        ({"deployment": []}, "at least one [[deployment]]"),
        ({"event": [{"at_s": 1, "action": "explode"}]}, "tour.event[0].action"),
        ({"event": [{"at_s": 1, "action": "blockage"}]}, "duration_s: required"),
        ({"event": [{"at_s": 1, "action": "wrong_satellite", "satellite": "XX"}]}, "satellite"),
        ({"satellite": "Nonesat"}, "tour.satellite"),
        ({"gps": {"noise_m": -1}}, "tour.gps.noise_m"),
    ],
)
def test_a_bad_scenario_is_an_error_naming_the_key(patch: dict[str, object], message: str) -> None:
    data = {**TOUR, **patch}
    with pytest.raises(ScenarioError) as e:
        parse_scenario(data, "tour")
    assert message in str(e.value)


def test_an_unknown_scenario_name_lists_the_bundled_ones() -> None:
    with pytest.raises(ScenarioError, match="field-check"):
        load_scenario("no-such-scenario")


def test_events_may_be_given_relative_to_a_deployment() -> None:
    data = {**TOUR, "event": [{"deployment": 1, "after_s": 30, "action": "radar_on"}]}
    sc = parse_scenario(data, "tour")
    assert sc.events[0].at_s == pytest.approx(200 + 60 + 30)


# --------------------------------------------------------------------------------------------
# determinism


def test_same_seed_gives_the_same_log_and_another_seed_does_not() -> None:
    a = _lines(_tour(), 240)
    b = _lines(_tour(), 240)
    assert a == b
    other = Simulator(parse_scenario(TOUR, "tour"), seed=4)
    assert _lines(other, 240) != a
    # chunking the steps differently does not change anything
    c = _tour()
    chunked: list[tuple[float, str, str]] = []
    t = 0.0
    while t < 240:
        t = min(240.0, t + 0.37)
        chunked += c.step_until(t)
    assert chunked == a


# --------------------------------------------------------------------------------------------
# wire validity


def _check_psats_by_hand(line: str) -> None:
    assert line.startswith("$PSATS,")
    body, _, cs = line[1:].partition("*")
    assert len(cs) == 2 and int(cs, 16) == reduce(xor, body.encode("ascii"), 0)
    fields = body.split(",")
    assert len(fields) == 11  # PSATS + the 10 fields of the contract
    assert fields[2] in "ISTBW" and len(fields[2]) == 1
    assert fields[3] in ("0", "1")


def test_every_sentence_parses_with_pynmea2_and_fits_82_characters() -> None:
    sim = _tour()
    lines = _lines(sim, 420)
    kinds: set[str] = set()
    modes: set[str] = set()
    for _, channel, line in lines:
        assert len(line) + 2 <= 82, line
        if line.startswith("$PSATS"):
            _check_psats_by_hand(line)
            modes.add(line.split(",")[2])
            continue
        msg = pynmea2.parse(line, check=True)
        kinds.add(f"{channel}:{msg.sentence_type}")
        # and our own codec agrees it is valid
        assert not isinstance(parse(line), Rejected), line
    assert kinds == {"compass:HDG", "gps:GGA", "gps:RMC"}
    assert modes == set("ISTBW"), modes  # the tour visits every ACU mode


def test_bundled_scenarios_start_with_valid_sentences() -> None:
    for name in list_scenarios():
        sim = Simulator(name, seed=0)
        for _, _, line in sim.step_until(60.0):
            if line.startswith("$PSATS"):
                _check_psats_by_hand(line)
            else:
                pynmea2.parse(line, check=True)


def test_a_written_log_reads_back_in_the_recorded_log_format() -> None:
    sim = _tour()
    text = [format_log_line(t, c, s) for t, c, s in sim.step_until(30)]  # type: ignore[arg-type]
    records = list(iter_log(text))
    assert len(records) == len(text)
    assert all(hasattr(r, "sentence") for r in records)
    assert [r.t for r in records] == sorted(r.t for r in records)  # type: ignore[union-attr]


# --------------------------------------------------------------------------------------------
# physics and the truth


def _truth_at(truth: list[TruthSample], t: float) -> TruthSample:
    return truth[int(t)]


def test_compass_on_the_wire_is_true_heading_minus_true_correction() -> None:
    """heading + variation (HDG) averaged over a stationary minute gives
    true heading − correction, i.e. correction = wrap180(true − compass)."""
    for name in ("field-check", "wrong-satellite"):  # HDG with variation; HDT
        sim = Simulator(name, seed=1)
        lines = sim.step_until(60.0)
        truth = sim.take_truth()
        readings = []
        for _, _, line in lines:
            v = parse(line)
            if isinstance(v, HDG):
                assert v.variation_deg is not None
                readings.append(wrap360(v.heading_deg + v.variation_deg))
            elif isinstance(v, HDT):
                readings.append(v.heading_deg)
        assert len(readings) == 600  # 10 Hz
        s = truth[30]
        errors = [wrap180(r - s.heading_deg) for r in readings]
        assert statistics.fmean(errors) == pytest.approx(-s.correction_deg, abs=0.06)
        assert 0.2 < statistics.stdev(errors) < 0.4  # the configured 0.3° white noise
        assert abs(s.correction_deg) > 0.5  # a deviation worth finding


def test_acu_relative_azimuth_is_the_true_look_azimuth_minus_the_true_heading() -> None:
    sim = Simulator("field-check", seed=2)
    lines = sim.step_until(120.0)
    truth = sim.take_truth()
    tracked = 0
    for t, _, line in lines:
        v = parse(line)
        if not isinstance(v, PSATS) or not v.tracking_locked:
            continue
        s = _truth_at(truth, t)
        la = look_angle(s.lat_deg, s.lon_deg, 113.0, 15.0 + 25.0)
        assert v.az_rel_deg is not None and v.az_true_deg is not None
        assert v.hdg_used_deg is not None and v.el_deg is not None
        assert abs(wrap180(v.az_rel_deg - (la.azimuth_deg - s.heading_deg))) < 0.25
        assert abs(v.el_deg - la.elevation_deg) < 0.25
        assert abs(wrap180(v.az_true_deg - v.hdg_used_deg - v.az_rel_deg)) <= 0.011
        assert v.sat_id == "KS5" and v.sat_lon_deg == 113.0
        tracked += 1
    assert tracked > 60  # locked within the first minute


def test_reference_azimuth_in_the_truth_matches_the_geodesy() -> None:
    sim = Simulator("field-check", seed=0)
    sim.step_until(2.0)
    s = sim.take_truth()[0]
    la = look_angle(37.772, 128.947, 113.0, 40.0)
    assert s.reference_azimuth_deg == pytest.approx(la.azimuth_deg, abs=1e-9)


def test_gps_reports_position_with_noise_and_loses_its_fix_on_cue() -> None:
    sim = _tour()
    lines = sim.step_until(75.0)
    fixes, lost = [], []
    for t, _, line in lines:
        v = parse(line)
        if isinstance(v, RMC):
            (lost if 60 <= t < 70 else fixes).append(v)
    assert all(not r.valid and r.lat_deg is None for r in lost) and len(lost) == 10
    assert all(r.valid for r in fixes)
    north_m = [(r.lat_deg - 37.772) * 111_132 for r in fixes if r.lat_deg is not None]
    assert 0.0 < statistics.pstdev(north_m) < 6.0
    assert max(abs(x) for x in north_m) < 10.0


def test_truth_flags_driving_and_deployments() -> None:
    sim = _tour()
    sim.step_until(300.0)
    truth = sim.take_truth()
    assert truth[100].stationary and truth[100].deployment == 0
    assert not truth[230].stationary and truth[230].deployment is None
    assert truth[290].stationary and truth[290].deployment == 1
    assert truth[290].heading_deg == pytest.approx(250.0)
    assert truth[230].acu_mode == "W"
    # the radar stages came on in order after radar_on at 45 s
    assert truth[50].radar == ("power",)
    assert truth[120].radar == ("power", "rotating", "radiating")
    assert truth[120].disturbance_deg == pytest.approx(1.0)  # ceiling centre
    assert truth[120].correction_deg == pytest.approx(
        -(truth[120].deviation_deg + truth[120].disturbance_deg)
    )


def test_wrong_satellite_is_reported_truthfully_by_the_acu() -> None:
    sim = Simulator("wrong-satellite", seed=0)
    lines = sim.step_until(260.0)
    on_ks6 = [parse(x) for t, _, x in lines if x.startswith("$PSATS") and t < 170]
    on_ks5 = [parse(x) for t, _, x in lines if x.startswith("$PSATS") and t > 240]
    locked6 = [p for p in on_ks6 if isinstance(p, PSATS) and p.tracking_locked]
    assert locked6 and all(p.sat_id == "KS6" and p.sat_lon_deg == 116.0 for p in locked6)
    assert all(isinstance(p, PSATS) and p.tracking_locked and p.sat_id == "KS5" for p in on_ks5)


def test_the_variation_field_always_never_or_flickering() -> None:
    def fields(variation: str) -> list[float | None]:
        data = {**TOUR, "compass": {"variation_field": variation}, "event": []}
        sim = Simulator(parse_scenario(data, "tour"), seed=0)
        out = []
        for _, _, line in sim.step_until(120.0):
            v = parse(line)
            if isinstance(v, HDG):
                assert v.deviation_deg == 0.0  # Maretron-like: its own table already applied
                out.append(v.variation_deg)
        return out

    assert all(v is not None for v in fields("always"))
    assert all(v is None for v in fields("never"))
    flicker = fields("flicker")
    present = [v is not None for v in flicker]
    switches = sum(1 for a, b in itertools.pairwise(present) if a != b)
    assert any(present) and not all(present) and switches >= 4
