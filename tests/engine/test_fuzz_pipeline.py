"""Bounded fuzzing of framing -> parsing -> engine with hypothesis (a few thousand examples; the
million-input run is ``bench/fuzz.py``). Bad input never raises: it is counted and dropped.

The last two tests are failing examples that ``bench/fuzz.py`` found: ``Engine.feed`` raises on
typed values with non-finite numbers (which ``parse`` never produces, but any other producer of
typed values can: a new source, a test harness, a replay of a hand-written log)."""

from __future__ import annotations

import math
from functools import cache

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.engine import Engine, EngineConfig, HeadingOutput
from app.nmea import GGA, HDG, HDT, PSATS, Framer, Rejected, parse

SETTINGS = settings(
    max_examples=1500,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
ROLES = ("compass", "gps", "acu")
T0 = 1_796_083_200.0


@cache
def samples() -> tuple[tuple[str, str], ...]:
    """(channel, sentence) from the simulator's output: every kind of line the devices send."""
    from app.sim.simulator import Simulator

    out = []
    for i, (_t, channel, line) in enumerate(Simulator("day", seed=3).iter_lines(120.0)):
        out.append((channel, line))
        if i > 1500:
            break
    return tuple(out)


def fast_engine() -> Engine:
    return Engine(EngineConfig(window_samples=2, results_required=1, settle_s=0.0))


def pipeline(engine: Engine, role: str, chunks: list[bytes], t: float) -> int:
    """What a device source does with bytes; returns how many lines the framer gave."""
    framer = Framer()
    n = 0
    for chunk in chunks:
        for line in framer.feed(chunk):
            n += 1
            result = parse(line)
            assert isinstance(result, object)
            t += 0.1
            engine.feed(t, role, result)  # type: ignore[arg-type]
    return n


def mutate(line: str, ops: list[tuple[int, int, int]]) -> str:
    s = line
    for kind, pos, value in ops:
        if not s:
            break
        i = pos % len(s)
        if kind == 0:
            s = s[:i] + chr(ord(s[i]) ^ (1 << (value % 7))) + s[i + 1 :]
        elif kind == 1:
            s = s[:i] + chr(value % 256) + s[i:]
        elif kind == 2:
            s = s[:i] + s[i + 1 + value % 3 :]
        else:
            body = s[1:].split("*", 1)[0]
            fields = body.split(",")
            j = 1 + value % max(1, len(fields) - 1)
            if j < len(fields):
                fields[j] = ["", "nan", "inf", "-1", "1e309", "999999", "A", "é"][pos % 8]
            body = ",".join(fields)
            x = 0
            for b in body.encode("utf-8"):
                x ^= b
            s = f"${body}*{x:02X}"
    return s


@SETTINGS
@given(
    data=st.lists(
        st.binary(max_size=120)
        | st.lists(st.sampled_from(b"$,*\r\n0123456789ABCDEF.-GPHDTS"), max_size=120).map(bytes),
        min_size=1,
        max_size=6,
    ),
    role=st.sampled_from(ROLES),
)
def test_any_bytes_through_framing_parsing_and_engine_never_raise(
    data: list[bytes], role: str
) -> None:
    engine = fast_engine()
    pipeline(engine, role, data, T0)
    assert engine.snapshot().counts["sentences"] >= 0


@SETTINGS
@given(
    picks=st.lists(st.integers(0, 10_000), min_size=1, max_size=12),
    ops=st.lists(st.tuples(st.integers(0, 3), st.integers(0, 200), st.integers(0, 255)),
                 max_size=4),
    split=st.integers(1, 90),
)  # fmt: skip
def test_mutated_device_sentences_never_raise_and_valid_ones_still_count(
    picks: list[int], ops: list[tuple[int, int, int]], split: int
) -> None:
    pool = samples()
    engine = fast_engine()
    t = T0
    for k, p in enumerate(picks):
        channel, line = pool[p % len(pool)]
        text = mutate(line, ops) if k % 2 else line
        raw = (text + "\r\n").encode("utf-8", "surrogatepass")
        chunks = [raw[i : i + split] for i in range(0, len(raw), split)]
        t += 0.1
        pipeline(engine, channel, chunks, t)
    counts = engine.snapshot().counts
    # every unmutated line of a known kind was taken as a sample of its role
    assert counts["compass"] + counts["gps"] + counts["acu"] >= (len(picks) + 1) // 2


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
angle = st.floats(0.0, 359.99, allow_nan=False)
typed = st.one_of(
    st.builds(lambda h: ("compass", HDT("HC", h)), angle),
    st.builds(lambda h, d, v: ("compass", HDG("II", h, d, v)), angle,
              st.none() | st.floats(-30, 30), st.none() | st.floats(-30, 30)),
    st.builds(lambda la, lo, q, alt: ("gps", GGA("GP", 1.0, la, lo, q, 8, 0.9, alt, 20.0)),
              st.floats(-90, 90), st.floats(-180, 180), st.integers(0, 9),
              st.none() | st.floats(-500, 9000)),
    st.builds(lambda az, el, lock, mode: ("acu", PSATS(1.0, mode, lock, "KS5", 113.0, az, None,
                                                       None, el, 10.0)),
              st.none() | angle, st.none() | st.floats(-5, 90), st.booleans(),
              st.sampled_from("ISTBW")),
)  # fmt: skip


@settings(SETTINGS, max_examples=600)
@given(
    steps=st.lists(
        st.tuples(typed, st.floats(-7200, 7200) | st.sampled_from([0.0, 0.1, 0.1, 0.1])),
        min_size=1,
        max_size=60,
    )
)
def test_any_parser_shaped_values_at_any_times_never_raise(
    steps: list[tuple[tuple[str, object], float]],
) -> None:
    """Values the parser can produce, at times that go back and forth (clock jumps)."""
    engine = fast_engine()
    t = T0
    for (role, value), dt in steps:
        t += dt
        for ev in engine.feed(t, role, value):  # type: ignore[arg-type]
            if isinstance(ev, HeadingOutput) and ev.heading_deg is not None:
                assert math.isfinite(ev.heading_deg) and 0.0 <= ev.heading_deg < 360.0
        engine.tick(t)
    engine.snapshot()


def _line(body: str) -> str:
    x = 0
    for b in body.encode():
        x ^= b
    return f"${body}*{x:02X}"


def test_parse_rejects_a_number_too_long_to_be_finite() -> None:
    # a 309-digit altitude parses to alt_m = inf (float("9" * 309)); lines that long arrive
    # from a source whose max_len was raised for long proprietary sentences (up to 4096)
    line = _line("GPGGA,120000.00,3746.32,N,12856.82,E,1,08,0.9," + "9" * 309 + ",M,20.0,M,,")
    result = parse(line)
    assert isinstance(result, Rejected) or (
        isinstance(result, GGA) and result.alt_m is not None and math.isfinite(result.alt_m)
    ), result


def test_a_fix_with_a_non_finite_altitude_does_not_stop_the_heading() -> None:
    # bench.fuzz: OverflowError "cannot convert float infinity to integer" in
    # MagneticModel.declination's cache key (round(alt_m / 100)). Once such a fix is held,
    # every magnetic compass sentence (HDG/HDM) raises in Engine.feed until a new fix comes:
    # the runtime counts an engine error and sends no heading for it.
    # here both the altitude and the geoid separation are finite (308 digits, ~1e308) and their
    # sum, the ellipsoidal height, is not
    engine = Engine()
    framer = Framer(max_len=700)
    big = "9" * 308
    gga_line = _line(f"GPGGA,120000.00,3746.32,N,12856.82,E,1,08,0.9,{big},M,{big},M,,")
    for line in framer.feed((gga_line + "\r\n").encode()):
        engine.feed(T0, "gps", parse(line))
    events = engine.feed(T0 + 0.1, "compass", parse(_line("IIHDG,97.5,0.0,E,,")))
    assert any(isinstance(e, HeadingOutput) for e in events)


def test_engine_feed_does_not_raise_on_a_psats_with_a_non_finite_azimuth() -> None:
    # bench.fuzz: ValueError "math domain error" from app.geodesy.wrap360 via
    # PSATS.pointing_rel_deg (az_true_deg - hdg_used_deg is inf). parse() rejects such a line
    # (az fields are range-checked); a typed PSATS from any other producer reaches it.
    engine = Engine()
    engine.feed(T0, "acu", PSATS(None, "T", True, "KS5", 113.0, None, math.inf, 12.0, 45.0, 10.0))
