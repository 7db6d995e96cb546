"""A tilted vehicle through the simulator and the real engine: with the compass's XDR pitch and
roll the engine finds the true correction; without them (the same log, XDR lines removed) it
misses by the tilt's azimuth shift, about tilt × tan(elevation)."""

from __future__ import annotations

import math

from app.engine import CorrectionApplied, Engine, Event
from app.engine.events import CorrectionConfirmed
from app.nmea.parse import parse
from app.nmea.sentences import XDR
from app.sim.scenario import parse_scenario
from app.sim.simulator import Simulator, TruthSample

SAT_AZ = 205.07  # Koreasat 5 from 37.70°N 128.95°E
EL = 43.2


def _scenario(tilts: list[tuple[float, float, float]], **compass: object) -> Simulator:
    """One deployment per (heading, pitch, roll), sites ~1 km apart."""
    data = {
        "start": "2026-12-01T01:00:00Z",
        "duration_s": 100,
        "satellite": "Koreasat 5",
        "sites": {
            f"s{i}": {"lat": 37.70 + 0.01 * i, "lon": 128.95, "alt_m": 10.0}
            for i in range(len(tilts))
        },
        "deployment": [
            {
                "site": f"s{i}",
                "heading_deg": h,
                "pitch_deg": p,
                "roll_deg": r,
                "drive_s": 0 if i == 0 else 60,
                "stay_s": 100,
            }
            for i, (h, p, r) in enumerate(tilts)
        ],
        "compass": {"variation_deg": -9.0, "attitude": True, **compass},
        "acu": {"init_s": 2.0, "search_s": 4.0, "search_s_per_deg": 0.0},
    }
    return Simulator(parse_scenario(data), seed=2)


def _run(
    lines: list[tuple[float, str, str]], engine: Engine
) -> tuple[list[CorrectionApplied], list[Event]]:
    events: list[Event] = []
    next_tick = None
    for t, channel, line in lines:
        if next_tick is None or t >= next_tick:
            events += engine.tick(t)
            next_tick = t + 1.0
        events += engine.feed(t, channel, parse(line))  # type: ignore[arg-type]
    return [e for e in events if isinstance(e, CorrectionApplied)], events


def _truth_at(truth: list[TruthSample], t: float) -> TruthSample:
    return min(truth, key=lambda s: abs(s.t - t))


# satellite on the starboard beam (α = 90°): pitch moves the azimuth by pitch × tan(el), roll
# changes mostly the elevation (kept small, inside the 1° elevation gate of a level engine);
# then on the port beam (α = 270°); then 60° off the bow, where the tilt also raises the
# elevation the ACU sees by ~1.3°: a level engine's elevation gate refuses it
TILTS = [
    ((SAT_AZ - 90.0) % 360.0, 2.0, 0.4),
    ((SAT_AZ + 90.0) % 360.0, 1.5, -0.3),
    ((SAT_AZ - 60.0) % 360.0, -1.8, 0.5),
]


def test_with_attitude_the_engine_recovers_the_truth_and_without_it_misses_by_the_tilt() -> None:
    sim = _scenario(TILTS)
    total = sum(d.stay_s + d.drive_s for d in sim.scenario.deployments)
    lines = sim.step_until(total)
    truth = sim.take_truth()
    assert any("XDR" in line for _, _, line in lines)

    applied, events = _run(lines, Engine(satellite=sim.scenario.satellite))
    level_engine = Engine(satellite=sim.scenario.satellite)
    applied_level, _ = _run([x for x in lines if "XDR," not in x[2]], level_engine)

    errors: dict[int, float] = {}
    for ev in applied:
        s = _truth_at(truth, ev.t)
        assert s.deployment is not None and ev.inputs is not None
        err = ev.value_deg - s.correction_deg
        assert abs(err) < 0.1, (s.deployment, err)  # measured: within 0.035°
        # the attitude's mean is recorded with the correction and each of its results
        assert ev.inputs.pitch_deg is not None and ev.inputs.roll_deg is not None
        assert abs(ev.inputs.pitch_deg - s.pitch_deg) < 0.05
        assert abs(ev.inputs.roll_deg - s.roll_deg) < 0.05
        for r in ev.inputs.results:
            assert r.attitude_shift_deg is not None
            assert abs(r.attitude_shift_deg - s.tilt_shift_deg) < 0.05
        errors.setdefault(s.deployment, err)
    assert set(errors) == {0, 1, 2}

    misses: dict[int, float] = {}
    for ev in applied_level:
        s = _truth_at(truth, ev.t)
        assert s.deployment is not None and ev.inputs is not None
        assert ev.inputs.pitch_deg is None  # level: no attitude
        miss = ev.value_deg - s.correction_deg
        # the level engine is off by the tilt's azimuth shift (the simulator's own figure)...
        assert abs(miss - s.tilt_shift_deg) < 0.1, (s.deployment, miss, s.tilt_shift_deg)
        # ...which is about the tilt across the line of sight × tan(elevation)
        across = s.pitch_deg * math.sin(math.radians(SAT_AZ - s.heading_deg))
        assert abs(miss - across * math.tan(math.radians(EL))) < 0.1
        assert abs(miss) > 1.0 > 10 * abs(errors[s.deployment])
        misses.setdefault(s.deployment, miss)
    assert set(misses) == {0, 1}  # measured: +1.90° and −1.40°
    # at the third site the tilt changes the elevation the (vehicle-mounted) ACU reports by
    # more than 1°: a level engine holds the procedure there, the attitude-aware one does not
    assert level_engine.snapshot().gate_counts.get("elevation_mismatch", 0) > 10
    assert not [
        e for e in events if isinstance(e, CorrectionConfirmed) and e.inputs.pitch_deg is None
    ]


def test_stale_attitude_restarts_the_window_and_the_vehicle_counts_as_level() -> None:
    sim = _scenario([TILTS[0]], attitude_rate_hz=1.0)
    lines = sim.step_until(100.0)
    # XDR only for the first 40 s: then the attitude goes stale mid-measurement
    cut = [x for x in lines if "XDR," not in x[2] or x[0] < 40.0]
    eng = Engine(satellite=sim.scenario.satellite)
    _run(cut, eng)
    snap = eng.snapshot()
    assert snap.attitude is not None and snap.attitude["fresh"] is False
    assert abs(snap.attitude["pitch_deg"] - 2.0) < 0.3
    assert snap.gate_counts.get("attitude_changed", 0) >= 1


def test_xdr_from_the_acu_counts_too_and_bad_xdr_is_ignored() -> None:
    eng = Engine()
    assert (
        eng.feed(1.0, "acu", XDR("II", (("A", 1.0, "D", "PITCH"), ("A", 2.0, "D", "ROLL")))) == []
    )
    assert eng.feed(1.0, "compass", XDR("II", (("C", 21.0, "C", "TEMP"),))) == []
    att = eng.snapshot().attitude
    assert att is not None and (att["pitch_deg"], att["roll_deg"]) == (1.0, 2.0)
    assert att["fresh"] is True
    eng.tick(10.0)
    att = eng.snapshot().attitude
    assert att is not None and att["fresh"] is False
