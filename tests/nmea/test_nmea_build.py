"""Builders: every type round-trips through parse() at the builder's documented precision."""

from __future__ import annotations

import datetime
import math

import pynmea2
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.nmea import (
    GGA,
    GLL,
    GNS,
    HDG,
    HDM,
    HDT,
    PSATS,
    RMC,
    THS,
    TXT,
    VTG,
    XDR,
    Framer,
    encode_line,
    format_sentence,
    gga,
    hdg,
    hdt,
    parse,
    psats,
    rmc,
    ths,
    txt,
    xdr,
)
from app.nmea.sentences import Sentence


def reference(body: str) -> str:
    """The line as an independent implementation (pynmea2's checksum) writes it."""
    return f"${body}*{pynmea2.NMEASentence.checksum(body):02X}"


def at(decimals: int, lo: float, hi: float) -> st.SearchStrategy[float]:
    """Values held at a builder's precision: k / 10**decimals."""
    s = 10**decimals
    return st.integers(round(lo * s), round(hi * s)).map(lambda k: k / s)


def opt(s: st.SearchStrategy[float]) -> st.SearchStrategy[float | None]:
    return st.none() | s


HEADING2 = at(2, 0, 359.99)
HEADING1 = at(1, 0, 359.9)
TIME = opt(at(2, 0, 86400.99))  # includes a leap second 23:59:60.xx
LAT = opt(st.integers(-90 * 6_000_000, 90 * 6_000_000).map(lambda k: k / 6_000_000))
LON = opt(st.integers(-180 * 6_000_000, 180 * 6_000_000).map(lambda k: k / 6_000_000))
TALKER = st.sampled_from(["GP", "GN", "HC", "II", "IN", "HE", "U1"])
DATE = opt(
    st.dates(min_value=datetime.date(1980, 1, 1))
    .filter(lambda d: d.year <= 2079)
    .map(lambda d: (d.year, d.month, d.day))
)
POS_MODE = st.sampled_from("ADEFMNPRS")
LETTERS = st.text(st.sampled_from("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_- "), max_size=8)
FINITE = st.floats(allow_nan=False, allow_infinity=False, width=64)

SENTENCES: st.SearchStrategy[Sentence] = st.one_of(
    st.builds(HDG, TALKER, HEADING1, opt(at(1, -180, 180)), opt(at(1, -180, 180))),
    st.builds(HDT, TALKER, HEADING2),
    st.builds(HDM, TALKER, HEADING2),
    st.builds(THS, TALKER, HEADING2, st.sampled_from("AEMS"))
    | st.builds(THS, TALKER, opt(HEADING2), st.just("V")),
    st.builds(
        GGA, TALKER, TIME, LAT, LON, st.integers(0, 9), opt(st.integers(0, 99)),
        opt(at(2, 0, 99.99)), opt(at(1, -1000, 20000)), opt(at(1, -200, 200)),
    ),
    st.builds(
        RMC, TALKER, TIME, st.booleans(), LAT, LON, opt(at(2, 0, 999.99)), opt(HEADING2), DATE,
        opt(at(1, -180, 180)), st.none() | POS_MODE,
    ),
    st.builds(
        GNS, TALKER, TIME, LAT, LON, st.text(POS_MODE, min_size=1, max_size=6),
        opt(st.integers(0, 99)), opt(at(2, 0, 99.99)), opt(at(1, -1000, 20000)),
        opt(at(1, -200, 200)),
    ),
    st.builds(GLL, TALKER, LAT, LON, TIME, st.booleans(), st.none() | POS_MODE),
    st.builds(
        VTG, TALKER, opt(HEADING2), opt(HEADING2), opt(at(2, 0, 999.99)), opt(at(2, 0, 1999.99)),
        st.none() | POS_MODE,
    ),
    st.builds(
        PSATS, TIME, st.sampled_from("ISTBW"), st.booleans(), st.none() | LETTERS.filter(bool),
        opt(at(2, -180, 180)), opt(HEADING2), opt(HEADING2), opt(HEADING2), opt(at(2, -90, 90)),
        opt(FINITE),
    ),
    st.builds(
        XDR, TALKER,
        st.lists(
            st.tuples(st.sampled_from("ACDGHPTU"), opt(FINITE), st.sampled_from(["", "D", "C"]),
                      LETTERS),
            min_size=1, max_size=3,
        ).map(tuple),
    ),
    st.builds(
        TXT, TALKER, st.just(99), st.integers(1, 99), st.integers(0, 99),
        st.text(st.characters(min_codepoint=0, max_codepoint=0xFF), max_size=20),
    ),
)  # fmt: skip


@settings(max_examples=600, deadline=None)
@given(SENTENCES)
def test_every_type_round_trips_at_its_precision(value: Sentence) -> None:
    line = format_sentence(value)
    assert parse(line) == value, line


@settings(max_examples=300, deadline=None)
@given(
    SENTENCES.filter(
        lambda v: (
            not isinstance(v, (XDR, TXT))
            and not (isinstance(v, PSATS) and v.signal is not None and "e" in repr(v.signal))
        )
    )
)
def test_built_lines_fit_in_82_characters_and_survive_the_framer(value: Sentence) -> None:
    wire = encode_line(format_sentence(value))
    assert len(wire) <= 82 and wire.endswith(b"\r\n")
    f = Framer()
    assert [parse(line) for line in f.feed(wire)] == [value]
    assert f.dropped == {}


def test_headings_are_wrapped_after_rounding() -> None:
    assert hdt(359.996) == reference("HCHDT,0.00,T")
    assert parse(hdt(359.996)) == HDT("HC", 0.0)
    assert parse(hdt(-0.004)) == HDT("HC", 0.0)
    assert parse(hdt(-90.0)) == HDT("HC", 270.0)
    assert parse(hdt(720.125, decimals=1)) == HDT("HC", 0.1)  # half-even on the binary value
    assert parse(ths(12.345678, "A", "IN")) == THS("IN", 12.35, "A")


def test_exact_lines_for_the_corrected_heading_outputs() -> None:
    # the output contract (DESIGN.md): $--HDT and $--THS, talker configurable
    assert hdt(123.4) == reference("HCHDT,123.40,T")
    assert ths(123.4, "A") == reference("HCTHS,123.40,A")
    assert ths(None, "V", "II") == reference("IITHS,,V")
    assert encode_line(ths(None, "V", "II")) == reference("IITHS,,V").encode() + b"\r\n"
    assert hdt(123.4, "GP", decimals=1) == reference("GPHDT,123.4,T")
    assert hdg(5.0, 0.0, -9.34, "II") == reference("IIHDG,5.0,0.0,E,9.3,W")
    assert hdg(5.0) == reference("HCHDG,5.0,,,,")


def test_signed_values_take_the_right_letter() -> None:
    assert parse(hdg(10.0, -0.04, 0.04)) == HDG("HC", 10.0, 0.0, 0.0)  # rounds to 0: E, not -0 W
    assert parse(rmc(RMC("GP", 0.0, True, -0.0, -0.0, 0.0, 0.0, (2026, 5, 3), -0.0, "A"))) == RMC(
        "GP", 0.0, True, 0.0, 0.0, 0.0, 0.0, (2026, 5, 3), 0.0, "A"
    )
    line = gga(GGA("GP", 1.0, -33.5, -70.25, 1, 8, 0.9, -5.0, 20.0))
    assert ",3330.00000,S,07015.00000,W," in line


def test_psats_line_is_the_design_contract() -> None:
    v = PSATS(11700.5, "T", True, "KS5", 113.0, 45.25, None, None, 44.1, 12.0)
    assert psats(v) == reference("PSATS,031500.50,T,1,KS5,113.00,45.25,,,44.10,12.0")


def test_txt_escapes_reserved_characters() -> None:
    line = txt(TXT("II", 1, 1, 0, "a,b*c$d!e\\f^g~h\r\n"))
    assert line.startswith("$IITXT,01,01,00,a^2Cb^2Ac^24d^21e^5Cf^5Eg^7Eh^0D^0A*")
    assert parse(line) == TXT("II", 1, 1, 0, "a,b*c$d!e\\f^g~h\r\n")


@pytest.mark.parametrize(
    "build",
    [
        lambda: hdt(math.nan),
        lambda: hdt(math.inf),
        lambda: hdt(1.0, talker="H"),
        lambda: hdt(1.0, talker="hc"),
        lambda: ths(None, "A"),
        lambda: ths(1.0, "X"),
        lambda: gga(GGA("GP", None, 91.0, None, 1, None, None, None, None)),
        lambda: gga(GGA("GP", None, None, 181.0, 1, None, None, None, None)),
        lambda: gga(GGA("GP", None, None, None, 10, None, None, None, None)),
        lambda: gga(GGA("GP", None, None, None, 1, None, -1.0, None, None)),
        lambda: rmc(RMC("GP", None, True, None, None, -1.0, None, None, None, None)),
        lambda: rmc(RMC("GP", None, True, None, None, None, None, (2080, 1, 1), None, None)),
        lambda: rmc(RMC("GP", None, True, None, None, None, None, None, None, "X")),
        lambda: psats(PSATS(None, "X", True, None, None, None, None, None, None, None)),  # type: ignore[arg-type]
        lambda: psats(PSATS(None, "T", True, "K,S5", None, None, None, None, None, None)),
        lambda: psats(PSATS(None, "T", True, None, None, None, None, None, 95.0, None)),
        lambda: xdr(XDR("HC", ())),
        lambda: xdr(XDR("HC", (("a", 1.0, "D", "X"),))),
        lambda: txt(TXT("II", 1, 2, 0, "x")),
        lambda: txt(TXT("II", 1, 1, 0, "\u0394")),
        lambda: format_sentence("not a sentence"),  # type: ignore[arg-type]
    ],
)
def test_values_no_sentence_can_carry_raise(build: object) -> None:
    with pytest.raises((ValueError, TypeError)):
        build()  # type: ignore[operator]
