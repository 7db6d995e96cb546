"""parse(): published example sentences, every rejection reason, field-shift attacks, fuzzing."""

from __future__ import annotations

import dataclasses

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
    REASONS,
    RMC,
    THS,
    TXT,
    VTG,
    XDR,
    NoData,
    Rejected,
    Unknown,
    parse,
    sentence,
)
from app.nmea.sentences import ParseResult

# Sources of the example lines (cited per line below):
#   [REVEALED] Eric S. Raymond, "NMEA Revealed" v2.24 (gpsd project, www/NMEA.adoc), examples.
#   [DEPRIEST] Dale DePriest, "NMEA data" (gpsinformation.org/dale/nmea.htm), examples.
#   [MARNAV]   marnav library test suite (test/nmea/Test_nmea_hdg.cpp), HDG example.
#   [UBLOX]    the power-up banner of u-blox receivers, and the THS example of u-blox receiver
#              descriptions as quoted by pynmeagps (corrected checksum, see the rejection test).
PUBLISHED: list[tuple[str, ParseResult]] = [
    (  # [REVEALED] GGA
        "$GNGGA,001043.00,4404.14036,N,12118.85961,W,1,12,0.98,1113.0,M,-21.3,M,,*47",
        GGA("GN", 643.0, 44.069006, -121.31432683333334, 1, 12, 0.98, 1113.0, -21.3),
    ),
    (  # [DEPRIEST] GGA
        "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47",
        GGA("GP", 45319.0, 48.1173, 11.516666666666667, 1, 8, 0.9, 545.4, 46.9),
    ),
    (  # [REVEALED] RMC, NMEA 2.3 (mode A, empty course and variation)
        "$GNRMC,001031.00,A,4404.13993,N,12118.86023,W,0.146,,100117,,,A*7B",
        RMC(
            "GN",
            631.0,
            True,
            44.06899883333333,
            -121.31433716666666,
            0.146,
            None,
            (2017, 1, 10),
            None,
            "A",
        ),
    ),
    (  # [DEPRIEST] RMC, NMEA 2.0 (no mode field), variation west
        "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A",
        RMC(
            "GP",
            45319.0,
            True,
            48.1173,
            11.516666666666667,
            22.4,
            84.4,
            (1994, 3, 23),
            -3.1,
            None,
        ),
    ),
    (  # [DEPRIEST] RMC, variation east
        "$GPRMC,225446,A,4916.45,N,12311.12,W,000.5,054.7,191194,020.3,E*68",
        RMC(
            "GP",
            82486.0,
            True,
            49.274166666666666,
            -123.18533333333333,
            0.5,
            54.7,
            (1994, 11, 19),
            20.3,
            None,
        ),
    ),
    (  # [REVEALED] GLL with mode
        "$GNGLL,4404.14012,N,12118.85993,W,001037.00,A,A*67",
        GLL("GN", 44.069002, -121.31433216666667, 637.0, True, "A"),
    ),
    (  # [DEPRIEST] GLL with an empty mode field
        "$GPGLL,4916.45,N,12311.12,W,225444,A,*1D",
        GLL("GP", 49.274166666666666, -123.18533333333333, 82484.0, True, None),
    ),
    (  # [REVEALED] GNS, two-system mode, empty altitude onwards
        "$GPGNS,112257.00,3844.24011,N,00908.43828,W,AN,03,10.5,,,,*57",
        GNS("GP", 40977.0, 38.73733516666667, -9.140638, "AN", 3, 10.5, None, None),
    ),
    (  # [REVEALED] VTG, NMEA 2.3, magnetic course empty but its letter sent
        "$GPVTG,220.86,T,,M,2.550,N,4.724,K,A*34",
        VTG("GP", 220.86, None, 2.55, 4.724, "A"),
    ),
    (  # [DEPRIEST] VTG, pre-2.3 (no mode)
        "$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K*48",
        VTG("GP", 54.7, 34.4, 5.5, 10.2, None),
    ),
    ("$GPHDT,274.07,T*03", HDT("GP", 274.07)),  # [REVEALED] HDT
    ("$HCHDG,45.8,,,0.6,E*16", HDG("HC", 45.8, None, 0.6)),  # [MARNAV] HDG, east variation
    ("$GPTHS,77.52,E*34", THS("GP", 77.52, "E")),  # [UBLOX] THS, estimated
    (  # [UBLOX] TXT banner
        "$GPTXT,01,01,02,u-blox ag - www.u-blox.com*50",
        TXT("GP", 1, 1, 2, "u-blox ag - www.u-blox.com"),
    ),
    (  # [REVEALED] XDR, five quadruples, empty units
        "$HCXDR,A,171,D,PITCH,A,-37,D,ROLL,G,367,,MAGX,G,2420,,MAGY,G,-8984,,MAGZ*41",
        XDR(
            "HC",
            (
                ("A", 171.0, "D", "PITCH"),
                ("A", -37.0, "D", "ROLL"),
                ("G", 367.0, "", "MAGX"),
                ("G", 2420.0, "", "MAGY"),
                ("G", -8984.0, "", "MAGZ"),
            ),
        ),
    ),
    ("$GPZDA,160012.71,11,03,2004,-1,00*7D", Unknown("GP", "ZDA")),  # [REVEALED] ZDA
    ("$HEROT,0.0,A*2B", Unknown("HE", "ROT")),  # [REVEALED] ROT
    ("$GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1*39", Unknown("GP", "GSA")),  # [DEPRIEST]
]


@pytest.mark.parametrize(("line", "expected"), PUBLISHED, ids=[p[0][:12] for p in PUBLISHED])
def test_published_examples_decode_to_these_values(line: str, expected: ParseResult) -> None:
    assert parse(line) == expected


@pytest.mark.parametrize(
    "line",
    [
        "$GPTHS,77.52,E*32",  # THS example as printed in u-blox descriptions: the XOR is 34
        "$PGRME,15.0,M,45.0,M,25.0,M*22",  # [REVEALED] PGRME example: the XOR is 1C
    ],
)
def test_published_examples_with_a_wrong_checksum_are_rejected(line: str) -> None:
    r = parse(line)
    assert isinstance(r, Rejected) and r.reason == "checksum"


def test_psats_follows_the_design_contract() -> None:
    # DESIGN.md: $PSATS,<utc>,<mode>,<lock>,<sat_id>,<sat_lon>,<az_rel>,<az_true>,<hdg_used>,<el>,<signal>
    full = parse(sentence("PSATS,031500.50,T,1,KS5,113.0,45.25,210.30,165.05,44.1,-61.5"))
    assert full == PSATS(11700.5, "T", True, "KS5", 113.0, 45.25, 210.3, 165.05, 44.1, -61.5)
    assert isinstance(full, PSATS) and full.tracking_locked and full.pointing_rel_deg == 45.25
    sparse = parse(sentence("PSATS,,S,0,,,,,,,"))
    assert sparse == PSATS(None, "S", False, None, None, None, None, None, None, None)
    derived = parse(sentence("PSATS,,T,1,KS5,113.0,,10.0,350.0,,"))
    assert isinstance(derived, PSATS) and derived.pointing_rel_deg == 20.0


def test_hdg_signs_deviation_and_variation_east_positive() -> None:
    assert parse(sentence("IIHDG,123.4,1.5,W,9.3,W")) == HDG("II", 123.4, -1.5, -9.3)
    assert parse(sentence("IIHDG,123.4,0.0,E,,")) == HDG("II", 123.4, 0.0, None)


def test_other_forms_the_standard_allows() -> None:
    assert parse(sentence("HCHDM,0.0,M")) == HDM("HC", 0.0)
    assert parse(sentence("INTHS,,V")) == THS("IN", None, "V")
    assert parse("$GPHDT,274.07,T", allow_no_checksum=True) == HDT("GP", 274.07)
    assert parse("$HCHDG,101.1,,,7.1,W*3c") == HDG("HC", 101.1, None, -7.1)  # lower-case hex
    lower = sentence("gphdt,274.07,t")
    assert parse(lower) == Rejected("bad_address", "address 'gphdt' is not ttSSS or P...", lower)
    # RMC of NMEA 4.1 (mode and navigational status), leap second, 2-digit year pivot
    assert parse(sentence("GNRMC,235960.25,V,,,,,,,010180,,,N,V")) == RMC(
        "GN", 86400.25, False, None, None, None, None, (1980, 1, 1), None, "N"
    )
    assert parse(sentence("GNGNS,000000,,,,,NNN,00,,,,,,V")) == GNS(
        "GN", 0.0, None, None, "NNN", 0, None, None, None
    )
    assert parse("!AIVDM,1,1,,A,13aEOK?P00PD2wVMdLDRhgvL289?,0*26") == Unknown("AI", "VDM")
    assert parse(sentence("PGRMZ,2282,f,3")) == Unknown("P", "GRMZ")


# Each rejection: a sentence with a *correct* checksum that a field check must refuse.
FIELD_REJECTIONS = [
    ("GPHDT,360.0,T", "out_of_range"),
    ("GPHDT,-0.5,T", "out_of_range"),
    ("GPHDT,12.5,M", "bad_unit"),
    ("GPHDT,,M", "missing_field"),
    ("GPHDT,12.5", "field_count"),
    ("GPHDT,12.5,T,", "field_count"),
    ("GPHDT,1e2,T", "bad_number"),
    ("GPHDT,nan,T", "bad_number"),
    ("GPHDT, 12.5,T", "bad_number"),
    ("GPHDT,1_2.5,T", "bad_number"),
    ("GPHDT,+12.5,T", "bad_number"),
    ("HCHDM,12.5,T", "bad_unit"),
    ("GPTHS,12.5,X", "bad_mode"),
    ("GPTHS,,A", "missing_field"),
    ("IIHDG,123.4,0.0,N,,", "bad_unit"),
    ("IIHDG,123.4,,E,,", "missing_field"),
    ("IIHDG,123.4,190.0,E,,", "out_of_range"),
    ("IIHDG,123.4,0.0,E,,,", "field_count"),
    ("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M", "field_count"),
    ("GPGGA,123519,4807.038,N,01131.000,E,A,08,0.9,545.4,M,46.9,M,,", "bad_mode"),
    ("GPGGA,123519,4807.038,N,01131.000,E,12,08,0.9,545.4,M,46.9,M,,", "bad_mode"),
    ("GPGGA,246000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_time"),
    ("GPGGA,126000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_time"),
    ("GPGGA,12351,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_time"),
    ("GPGGA,123519.,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_time"),
    ("GPGGA,123519,4867.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_lat"),
    ("GPGGA,123519,9100.000,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_lat"),
    ("GPGGA,123519,807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_lat"),
    ("GPGGA,123519,4807.038,E,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_lat"),
    ("GPGGA,123519,4807.038,,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_lat"),
    ("GPGGA,123519,4807.038,N,18100.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_lon"),
    ("GPGGA,123519,4807.038,N,1131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_lon"),
    ("GPGGA,123519,4807.038,N,01131.000,N,1,08,0.9,545.4,M,46.9,M,,", "bad_lon"),
    ("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,F,46.9,M,,", "bad_unit"),
    ("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,5x45.4,M,46.9,M,,", "bad_number"),
    ("GPRMC,123519,X,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W", "bad_status"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,-22.4,084.4,230394,003.1,W", "out_of_range"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,360.0,230394,003.1,W", "out_of_range"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,X", "bad_mode"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,A,X", "bad_mode"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,A,S,", "field_count"),
    ("GPGNS,112257.00,3844.24011,N,00908.43828,W,,03,10.5,,,,", "bad_mode"),
    ("GPGNS,112257.00,3844.24011,N,00908.43828,W,AX,03,10.5,,,,", "bad_mode"),
    ("GPGLL,4916.45,N,12311.12,W,225444,", "bad_status"),
    ("GPVTG,054.7,M,034.4,M,005.5,N,010.2,K", "bad_unit"),
    ("GPVTG,054.7,T,034.4,M,005.5,,010.2,K", "bad_unit"),
    ("GPVTG,054.7,034.4,005.5,010.2", "field_count"),  # the pre-2.0 VTG form is not accepted
    ("PSATS,,X,1,,,,,,,", "bad_mode"),
    ("PSATS,,T,2,,,,,,,", "bad_status"),
    ("PSATS,,T,1,,,360.0,,,,", "out_of_range"),
    ("PSATS,,T,1,,,,-1.0,,,", "out_of_range"),
    ("PSATS,,T,1,,181.0,,,,,", "out_of_range"),
    ("PSATS,,T,1,,,,,,91.0,", "out_of_range"),
    ("PSATS,,T,1,,,,,,", "field_count"),
    ("PSATS,,T,1,,,,,,,,", "field_count"),
    ("PSATS,,T,1,,,,,,,strong", "bad_number"),
    ("HCXDR,A,1.0,D", "field_count"),
    ("HCXDR,AB,1.0,D,PTCH", "bad_field"),
    ("HCXDR,A,1.0,DD,PTCH", "bad_unit"),
    ("IITXT,02,03,01,HELLO", "out_of_range"),
    ("IITXT,,01,01,HELLO", "missing_field"),
    ("IITXT,01,01,01,BAD ^ZZ ESCAPE", "bad_field"),
    ("GPHDTX,1.0,T", "bad_address"),
    ("G1HD2,1.0,T", "bad_address"),
    ("P,1.0", "bad_address"),
]


@pytest.mark.parametrize(("body", "reason"), FIELD_REJECTIONS, ids=[b for b, _ in FIELD_REJECTIONS])
def test_field_checks_reject_lines_whose_checksum_is_right(body: str, reason: str) -> None:
    line = sentence(body)
    r = parse(line)
    assert isinstance(r, Rejected), r
    assert (r.reason, r.line) == (reason, line), r.detail
    assert r.detail


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("", "empty"),
        ("GPHDT,274.07,T*03", "no_start"),
        ("$GPHDT,274.07,T*04", "checksum"),
        ("$GPHDT,274.07,T", "no_checksum"),
        ("$GPHDT,274.07,T*3", "bad_checksum"),
        ("$GPHDT,274.07,T*033", "bad_checksum"),
        ("$GPHDT,274.07,T*+3", "bad_checksum"),
        ("$GPHDT,274.07,T* 3", "bad_checksum"),
        ("$GPHDT,274.07,T*03\r\n", "non_ascii"),  # the framer strips line ends, not parse
        ("$GPHDT,274.07,T\x00*03", "non_ascii"),
        ("$GPHDT,274.07°,T*03", "non_ascii"),
        # `$` swapped for `!` leaves the checksum intact (it starts after the start character)
        ("!GPHDT,274.07,T*03", "bad_start"),
    ],
)
def test_framing_and_checksum_rejections(line: str, reason: str) -> None:
    r = parse(line)
    assert isinstance(r, Rejected) and r.reason == reason, r


def test_every_documented_reason_is_produced_somewhere_in_these_tests() -> None:
    produced = {reason for _, reason in FIELD_REJECTIONS} | {
        "empty", "no_start", "checksum", "no_checksum", "bad_checksum", "non_ascii", "internal",
        "bad_start",
    }  # fmt: skip
    assert set(REASONS) == produced


def test_a_defect_in_a_decoder_comes_back_as_internal_not_an_exception() -> None:
    r = parse(None)  # type: ignore[arg-type]
    assert isinstance(r, Rejected) and r.reason == "empty"
    r = parse(12345)  # type: ignore[arg-type]
    assert isinstance(r, Rejected) and r.reason == "internal"


# ----------------------------------------------------------------------------------------------
# field-shift attacks: the checksum is recomputed, so only the field checks stand in the way

FULL_SENTENCES = [
    "GNGGA,001043.00,4404.14036,N,12118.85961,W,1,12,0.98,1113.0,M,-21.3,M,1.5,0123",
    "GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W",
    "GNRMC,001031.00,A,4404.13993,N,12118.86023,W,0.146,12.5,100117,3.1,W,A",
    # (nav status C, not S: with S, deleting the mode leaves a valid RMC of mode S, simulator)
    "GNRMC,001031.00,A,4404.13993,N,12118.86023,W,0.146,12.5,100117,3.1,W,A,C",
    "GNGLL,4404.14012,N,12118.85993,W,001037.00,A,D",
    "GPGNS,112257.00,3844.24011,N,00908.43828,W,AN,03,10.5,12.0,3.0,1.0,0012",
    "GPVTG,220.86,T,200.1,M,2.550,N,4.724,K,A",
    "HCHDG,98.3,0.5,E,12.6,W",
    "GPHDT,274.07,T",
    "HCHDM,277.19,M",
    "GPTHS,77.52,E",
    "PSATS,123456.00,T,1,KS5,113.0,45.5,210.3,164.8,40.1,12",
    "IITXT,01,01,02,CAL DONE",
    "HCXDR,A,1.5,D,PTCH,A,-0.5,D,ROLL",
]


def _is_number(s: str) -> bool:
    t = s.lstrip("-")
    return bool(t) and t.replace(".", "", 1).isdigit()


def shifts(fields: list[str]) -> list[tuple[str, list[str]]]:
    """Every single deletion, duplication, empty insertion, and swap of two adjacent fields."""
    out = []
    n = len(fields)
    for i in range(1, n + 1):
        out.append((f"insert empty at {i}", [*fields[:i], "", *fields[i:]]))
        if i < n:
            out.append((f"delete {i}", fields[:i] + fields[i + 1 :]))
            out.append((f"double {i}", fields[: i + 1] + fields[i:]))
        if i + 1 < n and fields[i] != fields[i + 1]:
            out.append(
                (f"swap {i}-{i + 1}", [*fields[:i], fields[i + 1], fields[i], *fields[i + 2 :]])
            )
    return out


def _undetectable(original: list[str], mutated: list[str]) -> bool:
    """Shifts no field check can see: dropping or adding the *last* field of a type whose NMEA
    versions differ by an optional trailing field, and swapping two in-range numbers."""
    if mutated == original[:-1] or mutated[:-1] == original:
        return True
    diff = [i for i, (a, b) in enumerate(zip(original, mutated, strict=False)) if a != b]
    return (
        len(original) == len(mutated)
        and len(diff) == 2
        and all(_is_number(original[i]) for i in diff)
    )


# The fields a shift must never change: the core of each type. An optional field read leniently
# (RMC date and variation, GGA/GNS satellites and HDOP) may come out absent, never wrong.
CORE = {
    "GGA": ("time_s", "lat_deg", "lon_deg", "quality", "alt_m", "geoid_sep_m"),
    "RMC": ("time_s", "valid", "lat_deg", "lon_deg", "sog_kn", "cog_deg"),
    "GNS": ("time_s", "lat_deg", "lon_deg", "mode", "alt_m", "geoid_sep_m"),
}


def _only_optional_fields_lost(original: object, survivor: object) -> bool:
    """The survivor has the original's type and every value of the original, except optional
    fields that came out absent."""
    if type(survivor) is not type(original):
        return False
    core = CORE.get(type(original).__name__)
    for f in dataclasses.fields(original):  # type: ignore[arg-type]
        a, b = getattr(original, f.name), getattr(survivor, f.name)
        if a != b and (core is None or f.name in core or b is not None):
            return False
    return True


@pytest.mark.parametrize("body", FULL_SENTENCES, ids=[b[:5] for b in FULL_SENTENCES])
def test_shifted_or_doubled_fields_with_a_recomputed_checksum_are_rejected(body: str) -> None:
    fields = body.split(",")
    original = parse(sentence(body))
    assert not isinstance(original, Rejected)
    survivors = []
    for what, mutated in shifts(fields):
        if _undetectable(fields, mutated):
            continue
        r = parse(sentence(",".join(mutated)))
        if not isinstance(r, Rejected) and not _only_optional_fields_lost(original, r):
            survivors.append((what, r))
    assert survivors == []


@pytest.mark.parametrize("body", FULL_SENTENCES[:4], ids=[b[:5] for b in FULL_SENTENCES[:4]])
def test_a_doubled_or_missing_comma_among_the_core_fields_is_rejected(body: str) -> None:
    # GGA up to the geoid separation's unit, RMC up to the course: every comma doubled or lost
    # there leaves a line whose checksum is right and which is still refused
    fields = body.split(",")
    last_core = 12 if body[2:5] == "GGA" else 8
    for i in range(1, last_core + 1):
        doubled = ",".join([*fields[:i], "", *fields[i:]])
        lost = ",".join([*fields[: i - 1], fields[i - 1] + fields[i], *fields[i + 1 :]])
        for mutated in (doubled, lost):
            r = parse(sentence(mutated))
            assert isinstance(r, Rejected), (mutated, r)


def test_an_optional_trailing_field_can_come_and_go() -> None:
    with_mode = parse(sentence(FULL_SENTENCES[2]))
    without = parse(sentence(FULL_SENTENCES[2].rsplit(",", 1)[0]))
    assert isinstance(with_mode, RMC) and isinstance(without, RMC)
    assert (with_mode.mode, without.mode) == ("A", None)


# ----------------------------------------------------------------------------------------------
# fuzzing: nothing raises; any single-character damage to a valid sentence is rejected

VALID = [sentence(b) for b in FULL_SENTENCES]
PRINTABLE = st.characters(min_codepoint=0x20, max_codepoint=0x7E)


@settings(max_examples=400, deadline=None)
@given(st.text(max_size=100), st.booleans())
def test_any_text_never_raises(text: str, allow: bool) -> None:
    r = parse(text, allow_no_checksum=allow)
    assert r is not None


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(VALID), st.data())
def test_any_single_character_damage_is_rejected(line: str, data: st.DataObject) -> None:
    i = data.draw(st.integers(0, len(line) - 1), label="position")
    op = data.draw(st.sampled_from(["replace", "delete", "insert"]), label="op")
    c = data.draw(PRINTABLE, label="char")
    if op == "replace":
        if c == line[i] or (i >= len(line) - 2 and c.lower() == line[i].lower()):
            return  # no damage (hex digits are case-insensitive)
        damaged = line[:i] + c + line[i + 1 :]
    elif op == "delete":
        damaged = line[:i] + line[i + 1 :]
    else:
        damaged = line[:i] + c + line[i:]
    r = parse(damaged)
    assert isinstance(r, Rejected), (damaged, r)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(FULL_SENTENCES), st.data())
def test_random_field_rewrites_with_a_recomputed_checksum_never_raise(
    body: str, data: st.DataObject
) -> None:
    fields = body.split(",")
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(1, len(fields) - 1))
        fields[i] = data.draw(st.text(PRINTABLE.filter(lambda ch: ch not in ",*$!"), max_size=12))
    r = parse(sentence(",".join(fields)))
    assert (
        isinstance(r, Rejected | NoData)
        or r.__class__.__name__ == body[2:5]
        or (body.startswith("P") and isinstance(r, PSATS))
    )


def test_the_fast_constructors_make_exactly_the_dataclass_values() -> None:
    import dataclasses

    from app.nmea.parse import _maker

    for value in [p[1] for p in PUBLISHED] + [
        PSATS(1.5, "T", True, "KS5", 113.0, 45.0, None, None, 44.0, 1.0),
        HDM("HC", 1.0),
    ]:
        cls = type(value)
        args = [getattr(value, f.name) for f in dataclasses.fields(value)]
        made = _maker(cls)(*args)
        assert type(made) is cls
        assert made == cls(*args) == value
        assert hash(made) == hash(value) and repr(made) == repr(value)
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(made, dataclasses.fields(value)[0].name, None)


# ----------------------------------------------------------------------------------------------
# lenient where devices vary: null sentences, optional fields, the layouts of real receivers


@pytest.mark.parametrize(
    "body",
    [
        "GPHDT,,T",
        "GPHDT,,",
        "HCHDM,,M",
        "IIHDG,,,,,",
        "GPGGA,,,,,,,,,,,,,,",
        "GPGGA,,,,,,,,,,M,,M,,",
        "GNGGA,,,,,,,,,,,,,,,",
        "GPRMC,,,,,,,,,,,",
        "GPRMC,,,,,,,,,,,,",
        "GNGNS,,,,,,,,,,,,",
        "GPGLL,,,,,,",
    ],
)
def test_null_sentences_are_no_data_not_rejections(body: str) -> None:
    r = parse(sentence(body))
    assert r == NoData(body[:2], body[2:5])


def test_a_sentence_that_says_no_fix_is_still_its_type() -> None:
    assert isinstance(parse(sentence("GPGGA,,,,,,0,,,,M,,M,,")), GGA)  # hemi.log
    assert isinstance(parse(sentence("GPRMC,,V,,,,,,,,,,N")), RMC)
    assert parse(sentence("INTHS,,V")) == THS("IN", None, "V")


def test_a_bad_optional_field_is_absent_and_the_sentence_stands() -> None:
    base = "GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,{date},{var}"
    for date, var, want_date, want_var in [
        ("230394", "999.9,E", (1994, 3, 23), None),  # the sentinel variation
        ("230394", ",W", (1994, 3, 23), None),  # a letter without a value
        ("230394", "3.1,", (1994, 3, 23), None),  # a value without its letter
        ("230394", "3.1,X", (1994, 3, 23), None),
        ("2208-1", "3.1,W", None, -3.1),  # a garbled date with a valid fix
        ("310294", "3.1,W", None, -3.1),  # 31 February
    ]:
        r = parse(sentence(base.format(date=date, var=var)))
        assert isinstance(r, RMC), (date, var, r)
        assert (r.valid, r.lat_deg, r.sog_kn, r.date, r.variation_deg) == (
            True, 48.1173, 22.4, want_date, want_var,
        )  # fmt: skip
    gga = parse(sentence("GPGGA,123519,4807.038,N,01131.000,E,1,8.5,-0.9,545.4,M,46.9,M,x,2000"))
    assert isinstance(gga, GGA) and (gga.satellites, gga.hdop, gga.alt_m) == (None, None, 545.4)


def test_the_layouts_real_receivers_send_decode() -> None:
    fix = "123519.00,4807.038,N,01131.000,E"
    # GGA: 13 fields (no station id), 15 (BeiDou's extra field, empty or not), quality empty
    for tail in (
        ",1,08,0.9,545.4,M,46.9,M,",
        ",1,08,0.9,545.4,M,46.9,M,,0000,",
        ",1,08,0.9,545.4,M,46.9,M,,0000,4.9",
    ):
        r = parse(sentence(f"GNGGA,{fix}{tail}"))
        assert isinstance(r, GGA) and (r.quality, r.alt_m, r.geoid_sep_m) == (1, 545.4, 46.9), tail
    assert parse(sentence(f"GPGGA,{fix},,08,0.9,545.4,M,46.9,M,,")).quality == 0  # type: ignore[union-attr]
    rmc = "GPRMC,123519.00,{status},4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W{tail}"
    for status, tail, valid, mode in [
        ("A", "", True, None),  # NMEA 2.0
        ("A", ",D", True, "D"),  # 2.3: mode
        ("A", ",A,S", True, "A"),  # 4.10: navigational status S C U V
        ("A", ",A,V", True, "A"),
        ("A", ",M,E", True, "M"),  # 4.11 devices: a mode-like letter there (nmea crate's test)
        ("A", ",N,A", True, "N"),  # (pynmea2's tests)
        ("", ",N,V", False, "N"),  # an empty status is not a valid fix
        ("", "", False, None),
    ]:
        r = parse(sentence(rmc.format(status=status, tail=tail)))
        assert isinstance(r, RMC) and (r.valid, r.mode, r.variation_deg) == (valid, mode, -3.1), (
            tail
        )
    # the mode letter where a 2.0 RMC has the variation direction, and no variation
    r = parse(sentence("GPRMC,101010.00,V,3812.0000,N,12836.0000,E,,,011226,,N"))
    assert isinstance(r, RMC) and (r.variation_deg, r.mode) == (None, "N")
    # GNS multi-mode: one letter per constellation (GPS, GLONASS, Galileo, BeiDou, QZSS, NavIC)
    gns = parse(sentence(f"GNGNS,{fix},AANDFR,14,0.6,161.5,48.0,,,S"))
    assert isinstance(gns, GNS) and gns.mode == "AANDFR" and gns.valid
    gns = parse(sentence(f"GPGNS,{fix},D,12,0.9,545.4,46.9,6.0,0138,S,"))  # an empty 14th
    assert isinstance(gns, GNS) and gns.alt_m == 545.4
    # a maker's proprietary text after its three-letter code (SiRF) is not decoded, not malformed
    assert parse(sentence("PSRFTXTVersion 1.0 x")) == Unknown("P", "SRFTXTVersion 1.0 x")


def test_a_source_counts_no_data_and_not_decoded_apart_from_malformed() -> None:
    from app.devices.base import HealthTracker

    health = HealthTracker("gps", "gps", "test", lambda: 1.0)
    lines = [
        sentence("GPHDT,,T"),  # no data (twice)
        sentence("GPGGA,,,,,,,,,,,,,,"),
        sentence("GPGSV,1,1,00"),  # not decoded
        sentence("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
        "$GPHDT,274.07,T*04",  # malformed: checksum
        sentence("GPGGA,123519,4807.038,N,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,"),  # shifted
    ]
    for line in lines:
        health.count(1.0, parse(line))
    h = health.as_dict()
    assert (h["accepted"], h["no_data"], h["ignored"]) == (1, 2, 1)
    assert h["rejected"] == {"checksum": 1, "bad_lon": 1} and h["rejected_total"] == 2
