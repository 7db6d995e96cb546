"""parse()'s fast paths for GGA, RMC and PSATS give exactly what the decoders give.

The fast paths (one pattern per type, ``app.nmea.parse._FAST``) must return a value only for a
line the decoder accepts, and then the identical value; everything else must fall back to the
full validation, so the rejection and its reason are the decoder's. The reference here is the
decoders (``_gga``, ``_rmc``, ``_psats``) called directly on the split fields. Values are
compared by type, equality and repr (repr tells -0.0 from 0.0 and shows every float exactly).
"""

from __future__ import annotations

import copy
import dataclasses
import pickle
import random
from collections.abc import Callable

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from app.nmea import GGA, PSATS, RMC, Rejected, parse, sentence
from app.nmea.parse import _FAST, _Bad, _gga, _maker, _psats, _rmc
from app.nmea.sentences import ParseResult

SETTINGS = settings(
    max_examples=500,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)

_DECODERS: dict[str, Callable[[str, list[str]], ParseResult]] = {
    "GGA": _gga,
    "RMC": _rmc,
    "PSATS": _psats,
}


def decoded(line: str) -> ParseResult:
    """What the decoder gives for a line with good framing, checksum and address."""
    fields = line[1:-3].split(",")
    addr = fields[0]
    talker, kind = ("P", "PSATS") if addr == "PSATS" else (addr[:2], addr[2:])
    try:
        return _DECODERS[kind](talker, fields)
    except _Bad as e:
        return Rejected(e.reason, e.detail, line)


def fast(line: str) -> ParseResult | None:
    return _FAST[line[3:7]](line)


def same(a: object, b: object) -> bool:
    return type(a) is type(b) and a == b and repr(a) == repr(b)


# ----------------------------------------------------------------------------------------------
# field strategies: well-formed (the shapes the fast paths take) and near misses


def _digits(n: int) -> st.SearchStrategy[str]:
    return st.text("0123456789", min_size=n, max_size=n)


def _two(lo: int, hi: int) -> st.SearchStrategy[str]:
    return st.integers(lo, hi).map(lambda i: f"{i:02d}")


@st.composite
def good_time(draw: st.DrawFn) -> str:
    hms = draw(_two(0, 23)) + draw(_two(0, 59)) + draw(_two(0, 59))
    frac = draw(st.sampled_from(["", "."]))
    return hms + (frac + draw(st.text("0123456789", min_size=1, max_size=3)) if frac else "")


@st.composite
def good_coord(draw: st.DrawFn, width: int, hemispheres: str) -> tuple[str, str]:
    deg = draw(st.integers(0, 89 if width == 2 else 179))
    head = f"{deg:0{width}d}" + draw(_two(0, 59))
    return head + "." + draw(st.text("0123456789", min_size=1, max_size=11)), draw(
        st.sampled_from(hemispheres)
    )


UNSIGNED = st.from_regex(
    r"[0-9]{1,4}(\.[0-9]{0,4})?|\.[0-9]{1,4}|0{0,6}[0-9]\.[0-9]{0,2}", fullmatch=True
)
SIGNED = st.builds(lambda s, n: s + n, st.sampled_from(["", "-"]), UNSIGNED)
ANGLE = st.one_of(
    UNSIGNED.filter(lambda s: float(s) < 360.0),
    st.sampled_from(["0", "0.0", "359.99", "359.9999999", "000.0"]),
)
EMPTY_OR = st.one_of(st.just(""), UNSIGNED)

# near misses of a number field: what the readers reject, and the edges they accept
BAD_NUMBER = st.sampled_from(
    [".", "-", "--1", "+1.5", "1e3", "1.2.3", "nan", "inf", " 1", "1 ", "0x1f", "1_0", "-.",
     "-0.0", "-5", "1" * 25, "9" * 21 + ".5", "360", "360.0", "359.9999999999", "180.0",
     "180.0001", "-180.0", "-180.1", "90", "90.00001", "-90.0", "-91", "999", "1000"]
)  # fmt: skip
BAD_TIME = st.one_of(
    st.from_regex(r"[0-9]{0,8}(\.[0-9]{0,11})?", fullmatch=True),
    st.sampled_from(["240000", "236000", "235960", "235960.5", "246000.00", "123519.",
                     "12351", "1235190", "123519.1234", "-12351", "12:35:19", "a23519"]),
)  # fmt: skip
BAD_COORD = st.one_of(
    st.from_regex(r"[0-9]{0,6}(\.[0-9]{0,12})?", fullmatch=True),
    st.sampled_from(["9000.000", "9000", "8959.99999", "9000.0001", "18000.000", "17959.9",
                     "18000.00001", "4867.038", "4807", "4807.", "01131", ".5", "-4807.038"]),
)  # fmt: skip
BAD_LETTER = st.sampled_from(["", "A", "V", "N", "S", "E", "W", "M", "T", "I", "B", "0", "1",
                              "a", "n", "e", "m", "s", "w", "X", "AA", "NN"])  # fmt: skip
BAD_DATE = st.one_of(
    _digits(6),
    st.sampled_from(["290224", "290223", "290200", "290100", "310499", "300299", "000100",
                     "010000", "011300", "01122", "0112260", ""]),
)  # fmt: skip
BAD_INT = st.sampled_from(["", "0", "9", "09", "12", "999", "1000", "0123", "1023", "1024",
                          "00000", "-1", "1.5", "a", " 1"])  # fmt: skip
BAD_ANY = st.one_of(BAD_NUMBER, BAD_TIME, BAD_COORD, BAD_LETTER, BAD_DATE, BAD_INT)
# per type, what each field is (after the address), so a near miss is mostly a near miss of
# that field's own kind
BAD_OF = {"t": BAD_TIME, "c": BAD_COORD, "l": BAD_LETTER, "n": BAD_NUMBER, "i": BAD_INT,
          "d": BAD_DATE, "s": st.sampled_from(["", "KS5", "-", "1.5", "a,b"])}  # fmt: skip
SHAPES = {"GGA": "tclcliinnlnlni", "RMC": "tlclcnndnlll", "PSATS": "tlisnnnnnn"}


@st.composite
def good_gga(draw: st.DrawFn) -> list[str]:
    lat, ns = draw(good_coord(2, "NS"))
    lon, ew = draw(good_coord(3, "EW"))
    alt = draw(st.one_of(st.just(""), SIGNED))
    sep = draw(st.one_of(st.just(""), SIGNED))
    return [
        draw(st.sampled_from(["GP", "GN", "GL", "II", "A1"])) + "GGA",
        draw(good_time()),
        lat,
        ns,
        lon,
        ew,
        draw(_digits(1)),
        draw(st.one_of(st.just(""), st.text("0123456789", min_size=1, max_size=3))),
        draw(EMPTY_OR),
        alt,
        "M" if alt else draw(st.sampled_from(["", "M"])),
        sep,
        "M" if sep else draw(st.sampled_from(["", "M"])),
        draw(EMPTY_OR),
        draw(st.sampled_from(["", "0", "12", "999", "0123", "0000"])),
    ]


@st.composite
def good_rmc(draw: st.DrawFn) -> list[str]:
    lat, ns = draw(good_coord(2, "NS"))
    lon, ew = draw(good_coord(3, "EW"))
    var = draw(st.one_of(st.just(""), UNSIGNED.filter(lambda s: float(s) <= 180.0)))
    day, month = draw(
        st.integers(1, 12).flatmap(lambda m: st.tuples(st.integers(1, 28), st.just(m)))
    )
    fields = [
        draw(st.sampled_from(["GP", "GN", "GA", "BD"])) + "RMC",
        draw(good_time()),
        draw(st.sampled_from("AV")),
        lat,
        ns,
        lon,
        ew,
        draw(EMPTY_OR),
        draw(st.one_of(st.just(""), ANGLE)),
        draw(st.sampled_from(["", f"{day:02d}{month:02d}{draw(_two(0, 99))}"])),
        var,
        draw(st.sampled_from("EW")) if var else "",
    ]
    version = draw(st.integers(0, 2))  # NMEA 2.0, 2.3 (mode), 4.1 (mode, navigational status)
    if version >= 1:
        fields.append(draw(st.sampled_from(["", "A", "D", "E", "N", "R", "F", "P", "M", "S"])))
    if version == 2:
        fields.append(draw(st.sampled_from(["", "S", "C", "U", "V"])))
    return fields


@st.composite
def good_psats(draw: st.DrawFn) -> list[str]:
    def maybe(s: st.SearchStrategy[str]) -> str:
        return draw(st.one_of(st.just(""), s))

    return [
        "PSATS",
        draw(good_time()),
        draw(st.sampled_from("ISTBW")),
        draw(st.sampled_from("01")),
        maybe(st.sampled_from(["KS5", "JCSAT-3A", "x", "K S*5", "ks5"])),
        maybe(st.one_of(SIGNED.filter(lambda s: abs(float(s)) <= 180.0), st.just("-180.0"))),
        maybe(ANGLE),
        maybe(ANGLE),
        maybe(ANGLE),
        maybe(st.one_of(SIGNED.filter(lambda s: abs(float(s)) <= 90.0), st.just("90.0"))),
        maybe(SIGNED),
    ]


GOOD = st.one_of(good_gga(), good_rmc(), good_psats())


@st.composite
def near_miss(draw: st.DrawFn) -> list[str]:
    """A well-formed field list with a few fields rewritten, dropped, doubled or added."""
    fields = draw(GOOD)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["rewrite", "rewrite", "rewrite", "drop", "double", "append"]))
        i = draw(st.integers(1, len(fields) - 1))
        if op == "rewrite":
            kind = "PSATS" if fields[0] == "PSATS" else fields[0][2:]
            shape = SHAPES[kind] + "l" * len(fields)  # (a field past the type's: a letter)
            own = BAD_OF[shape[i - 1]]
            fields[i] = draw(st.one_of(own, own, own, BAD_ANY))
        elif op == "drop":
            del fields[i]
        elif op == "double":
            fields.insert(i, fields[i])
        else:
            fields.append(draw(st.sampled_from(["", "A", "0", "S"])))
        if draw(st.booleans()):  # lower case somewhere
            j = draw(st.integers(1, len(fields) - 1))
            fields[j] = fields[j].lower()
    return fields


def line_of(fields: list[str]) -> str:
    return sentence(",".join(fields))  # the checksum recomputed, so the line reaches a decoder


# ----------------------------------------------------------------------------------------------
# properties


@SETTINGS
@given(GOOD, st.booleans())
def test_the_fast_path_takes_well_formed_lines_and_gives_the_decoders_value(
    fields: list[str], lower_hex: bool
) -> None:
    line = line_of(fields)
    if lower_hex:
        line = line[:-2] + line[-2:].lower()
    expected = decoded(line)
    assert not isinstance(expected, Rejected), (line, expected)
    got = fast(line)
    assert got is not None, line
    assert same(got, expected), (line, got, expected)
    assert same(parse(line), expected)


@SETTINGS
@given(near_miss())
@example(["GPGGA", "000001.00", "3812.00007", "N", "12836.00054", "E", "1", "09", "0.9",
          "20.0", "M", "25.0", "M", "", "", ""])  # fmt: skip
def test_near_misses_give_what_the_decoder_gives(fields: list[str]) -> None:
    line = line_of(fields)
    expected = decoded(line)
    got = fast(line)
    if got is not None:  # taken: then it is the decoder's value, and the decoder accepts it
        assert not isinstance(expected, Rejected), (line, got, expected)
        assert same(got, expected), (line, got, expected)
    assert same(parse(line), expected), (line, parse(line), expected)


@SETTINGS
@given(GOOD, st.integers(1, 255))
def test_a_wrong_checksum_falls_back_and_is_rejected_as_the_decoder_would(
    fields: list[str], flip: int
) -> None:
    good = line_of(fields)
    line = good[:-2] + f"{int(good[-2:], 16) ^ flip:02X}"
    assert fast(line) is None
    r = parse(line)
    assert isinstance(r, Rejected) and r.reason == "checksum", r


# ----------------------------------------------------------------------------------------------
# seeded bulk: many well-formed lines with every digit drawn (exact conversions differ from
# naive float arithmetic in a few lines per hundred), and one-character edits of each


def _rng_fields(rng: random.Random) -> list[str]:
    def digits(n: int) -> str:
        return "".join(rng.choice("0123456789") for _ in range(n))

    def number(signed: bool = False, hi: float = 1000.0) -> str:
        v = rng.uniform(0.0, hi)
        text = rng.choice([f"{v:.{rng.randrange(0, 6)}f}", f"{int(v)}.", f"{v:09.3f}"])
        if text.startswith("0.") and len(text) > 2 and rng.random() < 0.2:
            text = text[1:]  # .5
        return ("-" if signed and rng.random() < 0.3 else "") + text

    def maybe(text: str) -> str:
        return text if rng.random() < 0.8 else ""

    time = f"{rng.randrange(24):02d}{rng.randrange(60):02d}{rng.randrange(60):02d}"
    time += rng.choice(["", "." + digits(rng.randrange(1, 4))])
    lat = f"{rng.randrange(90):02d}{rng.randrange(60):02d}.{digits(rng.randrange(1, 12))}"
    lon = f"{rng.randrange(180):03d}{rng.randrange(60):02d}.{digits(rng.randrange(1, 12))}"
    ns, ew = rng.choice("NS"), rng.choice("EW")
    kind = rng.choice(["GGA", "RMC", "PSATS"])
    if kind == "GGA":
        alt, sep = maybe(number(True)), maybe(number(True))
        return ["GPGGA", time, lat, ns, lon, ew, digits(1), maybe(digits(rng.randrange(1, 4))),
                maybe(number()), alt, "M" if alt else "", sep, "M" if sep else "",
                maybe(number()), maybe(digits(rng.randrange(1, 4)))]  # fmt: skip
    if kind == "RMC":
        var = maybe(number(hi=180.0))
        date = f"{rng.randrange(1, 29):02d}{rng.randrange(1, 13):02d}{rng.randrange(100):02d}"
        return ["GNRMC", time, rng.choice("AV"), lat, ns, lon, ew, maybe(number()),
                maybe(number(hi=359.0)), maybe(date), var, rng.choice("EW") if var else "",
                *rng.choice([[], [rng.choice("ADEN")], [rng.choice("ADEN"), rng.choice("SCUV")]])]  # fmt: skip
    return ["PSATS", time, rng.choice("ISTBW"), rng.choice("01"), maybe("KS5"),
            maybe(number(True, hi=180.0)), maybe(number(hi=359.0)), maybe(number(hi=359.0)),
            maybe(number(hi=359.0)), maybe(number(True, hi=90.0)), maybe(number(True))]  # fmt: skip


def test_seeded_lines_and_one_character_edits_of_them_decode_as_the_decoder_does() -> None:
    rng = random.Random(2026)
    taken = edits_taken = 0
    for _ in range(2500):
        fields = _rng_fields(rng)
        line = line_of(fields)
        expected = decoded(line)
        got = fast(line)
        assert got is not None and not isinstance(expected, Rejected), (line, expected)
        assert same(got, expected), (line, got, expected)
        taken += 1
        head, body = fields[0], ",".join(fields[1:])
        for _ in range(4):
            i = rng.randrange(len(body) + 1)
            c = rng.choice("0123456789.,-+NSEWAVMTnsewmav *")
            edited = rng.choice([body[:i] + c + body[i + 1 :], body[:i] + body[i + 1 :],
                                 body[:i] + c + body[i:]])  # fmt: skip
            line = line_of([head, edited])
            expected = decoded(line)
            got = fast(line)
            if got is not None:
                assert same(got, expected), (line, got, expected)
                edits_taken += 1
            assert same(parse(line), expected), (line, parse(line), expected)
    assert taken == 2500 and edits_taken > 1000  # many edits leave a valid line of the shape


# ----------------------------------------------------------------------------------------------
# examples: lines the fast path must leave to the decoder (a value at an edge the pattern does
# not judge, or a shape it does not take), with what the decoder says

FALL_BACK: list[tuple[str, str]] = [
    # accepted by the decoder, not by the fast path
    ("GPGGA,235960.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,", "GGA"),  # leap s
    ("GPGGA,000001.00,9000.00000,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,", "GGA"),  # pole
    ("GPGGA,000001.00,3812.00007,S,18000.00000,W,1,09,0.9,20.0,M,25.0,M,,", "GGA"),  # 180 W
    ("GPGGA,000001.1234,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,", "GGA"),
    ("GPGGA,000001.00,3812,N,12836,E,1,09,0.9,20.0,M,25.0,M,,", "GGA"),  # whole minutes
    ("GPGGA,,,,,,0,00,99.99,,,,,,", "GGA"),  # no fix yet
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,2,09,0.9,20.0,M,25.0,M,1.0,1023", "GGA"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,30.0,290224,,,A", "RMC"),  # leap day
    ("GPRMC,,V,,,,,,,,,,N", "RMC"),
    ("PSATS,,W,0,,,,,,,", "PSATS"),
    ("PSATS,000000.05,I,0,KS5,113.0,18.8,,,42.8,1234567890123456789012", "PSATS"),
    # an optional field the decoder reads leniently (a bad value: the field absent), or a layout
    # of real receivers (15 fields with an empty last one, 13 without the station id)
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,.,20.0,M,25.0,M,,", "GGA"),
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,.,", "GGA"),
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,1024", "GGA"),
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,,", "GGA"),
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,0000,4.9", "GGA"),
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,", "GGA"),
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,,09,0.9,20.0,M,25.0,M,,", "GGA"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,30.0,290223,,,A", "RMC"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,30.0,011226,180.5,E,A", "RMC"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,30.0,011226,,E,A", "RMC"),
    ("GPRMC,000001.00,,3812.00007,N,12836.00054,E,0.0,30.0,011226,,,A", "RMC"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,30.0,011226,,,A,E", "RMC"),
    # null sentences: no data, not a rejection
    ("GPGGA,,,,,,,,,,,,,,", "NoData"),
    ("GPRMC,,,,,,,,,,,,", "NoData"),
    # rejected by the decoder, with its reason
    ("GPGGA,240000.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,", "bad_time"),
    ("GPGGA,000001.00,3860.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,", "bad_lat"),
    ("GPGGA,000001.00,9000.00001,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,", "bad_lat"),
    ("GPGGA,000001.00,3812.00007,n,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,", "bad_lat"),
    ("GPGGA,000001.00,3812.00007,N,18000.00001,E,1,09,0.9,20.0,M,25.0,M,,", "bad_lon"),
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,m,25.0,M,,", "bad_unit"),
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,,25.0,M,,", "bad_unit"),
    ("GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,,4.9,", "field_count"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,360.0,011226,,,A", "out_of_range"),
    ("GPRMC,000001.00,a,3812.00007,N,12836.00054,E,0.0,30.0,011226,,,A", "bad_status"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,-0.0,30.0,011226,,,A", "out_of_range"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,1e1,30.0,011226,,,A", "bad_number"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,30.0,011226,,,X", "bad_mode"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,30.0,011226,,,A,X", "bad_mode"),
    ("GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,30.0,011226,,,A,S,", "field_count"),
    ("PSATS,000000.05,I,0,KS5,180.5,18.8,,,42.8,20", "out_of_range"),
    ("PSATS,000000.05,I,0,KS5,-180.5,18.8,,,42.8,20", "out_of_range"),
    ("PSATS,000000.05,I,0,KS5,113.0,,10.0,360.0,42.8,20", "out_of_range"),
    ("PSATS,000000.05,I,0,KS5,113.0,,360.0,10.0,42.8,20", "out_of_range"),
    ("PSATS,000000.05,I,0,KS5,113.0,-1.0,,,42.8,20", "out_of_range"),
    ("PSATS,000000.05,I,0,KS5,113.0,18.8,,,-90.5,20", "out_of_range"),
    ("PSATS,000000.05,I,0,KS5,113.0,18.8,,,42.8,+20", "bad_number"),
    ("PSATS,000000.05,I,0,KS5,113.0,360,,,42.8,20", "out_of_range"),
    ("PSATS,000000.05,I,0,KS5,113.0,18.8,,,90.01,20", "out_of_range"),
    ("PSATS,000000.05,t,0,KS5,113.0,18.8,,,42.8,20", "bad_mode"),
    ("PSATS,000000.05,I,0,KS5,113.0,18.8,,,42.8,2e1", "bad_number"),
]


@pytest.mark.parametrize(("body", "outcome"), FALL_BACK, ids=[b for b, _ in FALL_BACK])
def test_lines_the_fast_path_leaves_to_the_decoder(body: str, outcome: str) -> None:
    line = sentence(body)
    assert fast(line) is None
    r = parse(line)
    assert same(r, decoded(line)), (r, decoded(line))
    assert (r.reason if isinstance(r, Rejected) else type(r).__name__) == outcome, r


def test_addresses_the_decoders_do_not_own_are_not_taken() -> None:
    gga = ",000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,"
    for addr, expected in [
        ("gpGGA", "bad_address"),
        ("GPgga", "bad_address"),
        ("PGGGA", "Unknown"),  # a leading P is a proprietary address, not talker PG
        ("GPGGAX", "bad_address"),
    ]:
        line = sentence(addr + gga)
        assert _FAST.get(line[3:7]) is None or fast(line) is None, line
        r = parse(line)
        assert (r.reason if isinstance(r, Rejected) else type(r).__name__) == expected, r
    bang = "!" + sentence("GPGGA" + gga)[1:]  # '!' keeps the checksum (it starts after it)
    assert fast(bang) is None
    r = parse(bang)
    assert isinstance(r, Rejected) and r.reason == "bad_start"


def test_the_bench_lines_take_the_fast_path() -> None:
    # the 1 Hz lines of the replay bench (bench/replay.py) and of the simulator
    for line, value in [
        (
            "$GPGGA,000001.00,3812.00007,N,12836.00054,E,1,09,0.9,20.0,M,25.0,M,,*58",
            GGA("GP", 1.0, 38.20000116666667, 128.600009, 1, 9, 0.9, 20.0, 25.0),
        ),
        (
            "$GPRMC,000001.00,A,3812.00007,N,12836.00054,E,0.0,30.0,011226,,,A*6A",
            RMC(
                "GP", 1.0, True, 38.20000116666667, 128.600009, 0.0, 30.0, (2026, 12, 1), None, "A"
            ),
        ),
        (
            "$PSATS,000000.05,I,0,KS5,113.0,18.8,,,42.8,20*1A",
            PSATS(0.05, "I", False, "KS5", 113.0, 18.8, None, None, 42.8, 20.0),
        ),
    ]:
        assert same(fast(line), value)
        assert same(parse(line), value)


def test_the_fast_constructors_make_plain_values() -> None:
    # _maker fills a twin of the class and then gives the value its class: the value must be an
    # ordinary instance in every way a caller can see
    value = GGA("GP", 1.0, 38.2, -128.6, 1, 9, 0.9, -0.0, 25.0)
    made = _maker(GGA)(*dataclasses.astuple(value))
    assert type(made) is GGA and same(made, value)
    assert not hasattr(made, "__dict__")
    assert same(pickle.loads(pickle.dumps(made)), value)
    assert same(copy.deepcopy(made), value)
    assert same(dataclasses.replace(made, quality=2), dataclasses.replace(value, quality=2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.quality = 2  # type: ignore[misc]
