"""Bad input never raises out of the engine, and never becomes a correction.

Typed values can reach the engine without the codec's field checks (the simulator builds them
directly), so the engine is fed arbitrary values here: NaN, infinities, out-of-range angles,
times that jump back and forth.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.engine import (
    Accept,
    AckAlarm,
    ActionError,
    Clear,
    CorrectionApplied,
    CorrectionProposed,
    Engine,
    EngineConfig,
    HeadingOutput,
    Override,
    Reject,
)
from app.nmea.sentences import GGA, GLL, GNS, HDG, HDM, HDT, PSATS, RMC, THS, VTG, Rejected

anyf = st.floats(allow_nan=True, allow_infinity=True)
maybe = st.none() | anyf
angle = st.floats(-720, 720) | anyf

compass = st.one_of(
    st.builds(HDT, st.just("HC"), angle),
    st.builds(HDM, st.just("HC"), angle),
    st.builds(HDG, st.just("II"), angle, maybe, maybe),
    st.builds(THS, st.just("HC"), st.none() | angle, st.sampled_from("AEMSV")),
)
gps = st.one_of(
    st.builds(
        GGA, st.just("GP"), maybe, maybe, maybe, st.integers(-1, 9), st.none(), maybe, maybe, maybe
    ),
    st.builds(
        RMC,
        st.just("GP"),
        maybe,
        st.booleans(),
        maybe,
        maybe,
        maybe,
        maybe,
        st.none() | st.just((2026, 12, 1)) | st.just((1999, 1, 1)),
        maybe,
        st.none(),
    ),
    st.builds(
        GNS,
        st.just("GN"),
        maybe,
        maybe,
        maybe,
        st.sampled_from(["AA", "NN", "A"]),
        st.none(),
        maybe,
        maybe,
        maybe,
    ),
    st.builds(GLL, st.just("GP"), maybe, maybe, maybe, st.booleans(), st.none()),
    st.builds(VTG, st.just("GP"), maybe, maybe, maybe, maybe, st.none()),
)
acu = st.builds(
    PSATS,
    maybe,
    st.sampled_from("ISTBW"),
    st.booleans(),
    st.none() | st.sampled_from(["KS5", "KS6", "XYZ", ""]),
    maybe,
    maybe,
    maybe,
    maybe,
    maybe,
    maybe,
)
item = st.one_of(
    st.tuples(st.just("compass"), compass),
    st.tuples(st.just("gps"), gps),
    st.tuples(st.just("acu"), acu),
    st.tuples(st.sampled_from(["compass", "gps", "acu", "radar"]), compass | gps | acu),
    st.tuples(st.just("compass"), st.just(Rejected("checksum", "x", "$X"))),
)
step = st.floats(-2.0, 3.0) | st.sampled_from([math.nan, math.inf, -math.inf, 1e9])
action = st.one_of(
    st.builds(Accept, st.integers(0, 5), st.just("op")),
    st.builds(Reject, st.integers(0, 5), st.just("op"), st.sampled_from(["", "why"])),
    st.builds(Override, anyf, st.just("op"), st.just("why")),
    st.builds(Clear, st.just("op")),
    st.builds(AckAlarm, st.sampled_from(["compass_lost", "no_fix", "x"]), st.just("op")),
)


@settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    items=st.lists(st.tuples(step, item), max_size=150),
    actions=st.lists(action, max_size=5),
    small=st.booleans(),
)
def test_arbitrary_values_never_raise_and_never_give_a_nan_correction(
    items: list,
    actions: list,
    small: bool,  # type: ignore[type-arg]
) -> None:
    cfg = EngineConfig(window_samples=2, results_required=1, settle_s=0.0) if small else None
    eng = Engine(cfg)
    t = 1_796_083_200.0
    for dt, (role, value) in items:
        t = t + dt if math.isfinite(dt) else dt
        for ev in eng.feed(t, role, value):
            if isinstance(ev, CorrectionApplied | CorrectionProposed):
                assert math.isfinite(ev.value_deg) and -180.0 < ev.value_deg <= 180.0
            if isinstance(ev, HeadingOutput) and ev.heading_deg is not None:
                assert 0.0 <= ev.heading_deg < 360.0
        eng.tick(t)
    for a in actions:
        with contextlib.suppress(ActionError):
            eng.operator(t if math.isfinite(t) else 0.0, a)
    snap = eng.snapshot()
    snap.as_dict()
    if snap.correction_deg is not None:
        assert math.isfinite(snap.correction_deg)


def test_non_finite_fields_in_a_good_log_are_ignored_not_used() -> None:
    """A calibration with NaN altitudes, geoid separations and elevations, and NaN variation
    fields mixed in: still right, never NaN."""
    from tests.loggen import Deployment, Log, Scenario, generate, run_engine

    log = generate(Scenario([Deployment(38.2, 128.6, 40.0)], compass_kind="HDG", seed=5))
    records = []
    for i, (t, ch, v) in enumerate(log.records):
        if isinstance(v, GGA) and i % 2:
            v = dataclasses.replace(v, alt_m=math.nan, geoid_sep_m=math.inf)
        elif isinstance(v, PSATS) and i % 3 == 0:
            v = dataclasses.replace(v, el_deg=math.nan)
        elif isinstance(v, HDG) and i % 7 == 0:
            v = dataclasses.replace(v, variation_deg=math.nan)
        records.append((t, ch, v))
    run = run_engine(Log(log.lines, records, log.truth, [], []))
    assert len(run.applied) == 1
    a = run.applied[0]
    expected = log.truth[0].correction_deg + (log.truth[0].declination_deg + 9.3)
    assert abs(a.value_deg - expected) <= 0.1
    assert a.inputs is not None and math.isfinite(a.inputs.alt_m)
    assert all(o.heading_deg is None or math.isfinite(o.heading_deg) for o in run.outputs)
