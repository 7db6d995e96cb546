"""A simulated log replayed through the real engine finds the scenario's true correction."""

from __future__ import annotations

import io
import json

import pytest

from app.engine import Engine
from app.engine.events import CorrectionApplied
from app.nmea.logfile import LogRecord, iter_log
from app.nmea.parse import parse
from app.sim.command import write_log
from app.sim.simulator import Simulator


def _replay(log_text: str, engine: Engine) -> list[CorrectionApplied]:
    applied = []
    for r in iter_log(log_text.splitlines()):
        assert isinstance(r, LogRecord)
        for ev in engine.feed(r.t, r.channel, parse(r.sentence)):
            if isinstance(ev, CorrectionApplied):
                applied.append(ev)
    return applied


def test_field_check_log_through_the_engine_gives_the_true_correction_within_0_1() -> None:
    sim = Simulator("field-check", seed=0)
    log, truth_out = io.StringIO(), io.StringIO()
    write_log(sim, sim.scenario.duration_s, log, truth_out)
    truth = {}
    for line in truth_out.getvalue().splitlines():
        s = json.loads(line)
        truth[s["t"]] = s
    applied = _replay(log.getvalue(), Engine(satellite=sim.scenario.satellite))
    by_deployment: dict[int, list[float]] = {}
    for ev in applied:
        s = truth[float(int(ev.t))]
        assert s["stationary"], ev
        err = abs(ev.value_deg - s["correction_deg"])
        assert err <= 0.1, (ev.t, ev.value_deg, s["correction_deg"])
        by_deployment.setdefault(s["deployment"], []).append(ev.value_deg)
    assert set(by_deployment) == {0, 1, 2}  # one correction per heading at least
    # the three headings have clearly different corrections (the compass's deviation)
    firsts = [v[0] for v in by_deployment.values()]
    assert max(firsts) - min(firsts) > 1.0


def test_the_engine_does_not_apply_a_correction_from_the_wrong_satellite() -> None:
    sim = Simulator("wrong-satellite", seed=0)
    log = io.StringIO()
    write_log(sim, 400.0, log, None)
    applied = _replay(log.getvalue(), Engine(satellite=sim.scenario.satellite))
    assert applied and all(ev.t > 180.0 for ev in applied)  # only once back on KS5


@pytest.mark.parametrize(("seed", "until_s"), [(1, 400.0), (12, 4200.0)])
def test_the_day_scenarios_radar_power_ups_give_no_mixed_correction(
    seed: int, until_s: float
) -> None:
    """The `day` scenario's radar comes up in three stages 20 s apart at each site (a sensor
    beside the radar shifts −0.2°, −0.3°, −0.5°): consecutive windows straddle the stages,
    and three results across them agree within the published ±0.3°. With these seeds that
    once gave corrections 0.15–0.4° off (docs/accuracy.md); every correction applied must be
    within 0.1° of the compass's error at its time."""
    sim = Simulator("day", seed=seed)
    engine = Engine(satellite=sim.scenario.satellite)
    applied = []
    for t, channel, line in sim.iter_lines(until_s):
        for ev in engine.feed(t, channel, parse(line)):  # type: ignore[arg-type]
            if isinstance(ev, CorrectionApplied):
                applied.append(ev)
    truth = {round(s.t): s for s in sim.take_truth()}
    after_power_up = 0
    for ev in applied:
        s = truth[int(ev.t)]
        assert s.stationary, ev
        assert abs(ev.value_deg - s.correction_deg) <= 0.1, (ev.t, ev.value_deg, s.correction_deg)
        after_power_up += s.disturbance_deg != 0.0
    assert after_power_up >= 1  # the power-up was followed
