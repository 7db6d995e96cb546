"""Parsing: one framed NMEA line -> a typed sentence value, or a reasoned rejection.

Theory of operation
-------------------
``parse(line)`` never raises. It checks, in order:

1. framing: a start character (``$`` or ``!``), printable ASCII only;
2. the checksum: ``*hh`` present (unless ``allow_no_checksum``), two hex digits, equal to the XOR
   of the characters between the start character and ``*``;
3. the address: ``ttSSS`` (2-character talker, 3-letter type) or ``P...`` (proprietary);
4. for the types we decode, *every* field: the field count (the optional trailing fields of
   later NMEA versions are accepted), then each field's format and range, in field order (the
   reason given is the first failing field's). A line whose fields are shifted or doubled but
   whose checksum was recomputed still fails here.

A well-formed sentence of a type we do not decode is :class:`Unknown`. Any failure is
:class:`Rejected` with a short stable ``reason`` key (the table is in ``docs/nmea.md`` and in
:data:`REASONS`) and a human ``detail``.

Conventions: angles in degrees, latitude north and longitude east positive, E/W-lettered
deviation/variation signed east positive, time as UTC seconds of day, dates as
(year, month, day) with two-digit years 80-99 -> 19xx and 00-79 -> 20xx. Numbers are plain
decimals (``-12.5``, ``.5``, ``5.``); exponents, ``+``, ``nan``, ``inf`` and spaces are rejected.
Decimal times and positions are converted with one exact integer division, so a value printed
by :mod:`app.nmea.build` reads back bit-for-bit.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import reduce
from operator import xor

from app.nmea.sentences import (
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
    AcuMode,
    ParseResult,
    Rejected,
    ThsMode,
    Unknown,
)

REASONS: dict[str, str] = {
    "empty": "empty line",
    "no_start": "does not begin with $ or !",
    "non_ascii": "holds a character outside printable ASCII",
    "no_checksum": "no *hh checksum (and allow_no_checksum not set)",
    "bad_checksum": "the checksum field is not exactly two hex digits at the end",
    "checksum": "checksum mismatch",
    "bad_address": "the address field is not ttSSS (talker + type) or P... (proprietary)",
    "field_count": "wrong number of fields for the sentence type",
    "missing_field": "a field the type requires is empty",
    "bad_time": "time not hhmmss(.s...) or out of range",
    "bad_date": "date not ddmmyy or not a calendar day",
    "bad_status": "status not A or V",
    "bad_lat": "latitude not ddmm.m... with N/S, or beyond 90°",
    "bad_lon": "longitude not dddmm.m... with E/W, or beyond 180°",
    "bad_number": "a numeric field is not a plain decimal number",
    "out_of_range": "a number outside its range (e.g. heading not in [0,360), negative speed)",
    "bad_unit": "a unit or reference letter is not the one the type requires",
    "bad_mode": "a mode, quality or status letter/digit not among those defined",
    "bad_field": "another field failed its format check (e.g. XDR type, TXT text escape)",
    "internal": "a defect in the codec (please report the line)",
}


class _Bad(Exception):
    """A field check failed (internal; becomes a Rejected)."""

    __slots__ = ("detail", "reason")

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail


def _hex_table() -> dict[str, int]:
    digits = "0123456789abcdefABCDEF"
    return {a + b: int(a + b, 16) for a in digits for b in digits}


_HEX = _hex_table()

# ----------------------------------------------------------------------------------------------
# field readers (each raises _Bad; '' means "field empty" and gives None where that is allowed)


def _count(kind: str, f: list[str], expected: str) -> _Bad:
    return _Bad("field_count", f"{kind} has {len(f) - 1} fields, expected {expected}")


def _num(s: str, name: str) -> float | None:
    """Plain signed decimal, or None if empty."""
    if not s:
        return None
    t = s[1:] if s[0] == "-" else s
    if not t.replace(".", "", 1).isdigit():
        raise _Bad("bad_number", f"{name} {s!r} is not a decimal number")
    return float(s)


def _nonneg(s: str, name: str) -> float | None:
    """Unsigned decimal (>= 0), or None if empty."""
    if not s:
        return None
    if not s.replace(".", "", 1).isdigit():
        if s[0] == "-" and s[1:].replace(".", "", 1).isdigit():
            raise _Bad("out_of_range", f"{name} {s} is negative")
        raise _Bad("bad_number", f"{name} {s!r} is not a decimal number")
    return float(s)


def _angle(s: str, name: str) -> float | None:
    """Direction in [0, 360), or None if empty."""
    v = _nonneg(s, name)
    if v is not None and v >= 360.0:
        raise _Bad("out_of_range", f"{name} {s} is not in [0, 360)")
    return v


def _req_angle(s: str, name: str) -> float:
    if not s:
        raise _Bad("missing_field", f"{name} is empty")
    v = _nonneg(s, name)
    assert v is not None
    if v >= 360.0:
        raise _Bad("out_of_range", f"{name} {s} is not in [0, 360)")
    return v


def _ranged(s: str, name: str, lo: float, hi: float) -> float | None:
    v = _num(s, name)
    if v is not None and not lo <= v <= hi:
        raise _Bad("out_of_range", f"{name} {s} is not in [{lo:g}, {hi:g}]")
    return v


def _signed_ew(v: str, h: str, name: str) -> float | None:
    """Magnitude in [0, 180] with an E/W letter -> signed, east positive; both empty -> None."""
    if not v:
        if h:
            raise _Bad("missing_field", f"{name} letter {h!r} without a value")
        return None
    x = _nonneg(v, name)
    assert x is not None
    if x > 180.0:
        raise _Bad("out_of_range", f"{name} {v} is beyond 180")
    if h == "E":
        return x
    if h == "W":
        return -x
    raise _Bad("bad_unit", f"{name} direction {h!r} is not E or W")


def _int(s: str, name: str, lo: int, hi: int) -> int | None:
    if not s:
        return None
    if not s.isdigit():
        raise _Bad("bad_number", f"{name} {s!r} is not an unsigned integer")
    n = int(s)
    if not lo <= n <= hi:
        raise _Bad("out_of_range", f"{name} {s} is not in [{lo}, {hi}]")
    return n


def _time(s: str) -> float | None:
    """hhmmss or hhmmss.s... -> UTC seconds of day (an exact decimal division)."""
    if not s:
        return None
    n = len(s)
    if (
        n < 6
        or not s[:6].isdigit()
        or (n > 6 and (n < 8 or n > 16 or s[6] != "." or not s[7:].isdigit()))
    ):
        raise _Bad("bad_time", f"time {s!r} is not hhmmss(.ss)")
    hh = int(s[0:2])
    mm = int(s[2:4])
    ss = int(s[4:6])
    if hh > 23 or mm > 59 or ss > 60:  # 60: a leap second
        raise _Bad("bad_time", f"time {s} is out of range")
    whole = hh * 3600 + mm * 60 + ss
    if n == 6:
        return float(whole)
    p: int = 10 ** (n - 7)
    return (whole * p + int(s[7:])) / p


_MONTH_DAYS = (31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31)


def _date(s: str) -> tuple[int, int, int] | None:
    """ddmmyy -> (year, month, day); years 80-99 are 19xx, 00-79 are 20xx."""
    if not s:
        return None
    if len(s) != 6 or not s.isdigit():
        raise _Bad("bad_date", f"date {s!r} is not ddmmyy")
    d = int(s[0:2])
    m = int(s[2:4])
    y = int(s[4:6])
    year = 1900 + y if y >= 80 else 2000 + y
    if not 1 <= m <= 12:
        raise _Bad("bad_date", f"date {s}: no month {m}")
    last = _MONTH_DAYS[m - 1]
    if m == 2 and year % 4 == 0 and (year % 100 != 0 or year % 400 == 0):
        last = 29
    if not 1 <= d <= last:
        raise _Bad("bad_date", f"date {s}: no day {d} in month {m}")
    return (year, m, d)


def _coord(v: str, h: str, ndeg: int, pos: str, neg: str, reason: str, maxdeg: int) -> float | None:
    """(d)ddmm(.m...) with a hemisphere letter -> signed degrees; both empty -> None."""
    if not v:
        if h:
            raise _Bad(reason, f"hemisphere {h!r} without a value")
        return None
    n = len(v)
    w = ndeg + 2  # integer digits: degrees then two of minutes
    if (
        n < w
        or not v[:w].isdigit()
        or (n > w and (n == w + 1 or n > w + 11 or v[w] != "." or not v[w + 1 :].isdigit()))
    ):
        raise _Bad(reason, f"{v!r} is not {'d' * ndeg}mm.m...")
    deg = int(v[:ndeg])
    mins = int(v[ndeg:w])
    if mins > 59:
        raise _Bad(reason, f"{v}: minutes {mins} > 59")
    if n > w:
        p: int = 10 ** (n - w - 1)
        total = (deg * 60 + mins) * p + int(v[w + 1 :])
        value = total / (60 * p)
    else:
        value = (deg * 60 + mins) / 60
    if value > maxdeg:
        raise _Bad(reason, f"{v} is beyond {maxdeg}°")
    if h == pos:
        return value
    if h == neg:
        return -value
    raise _Bad(reason, f"hemisphere {h!r} is not {pos} or {neg}")


def _lat(v: str, h: str) -> float | None:
    return _coord(v, h, 2, "N", "S", "bad_lat", 90)


def _lon(v: str, h: str) -> float | None:
    return _coord(v, h, 3, "E", "W", "bad_lon", 180)


def _status(s: str, name: str = "status") -> bool:
    if s == "A":
        return True
    if s == "V":
        return False
    raise _Bad("bad_status", f"{name} {s!r} is not A or V")


_POS_MODES = frozenset("ADEFMNPRS")  # autonomous, differential, estimated, float RTK, manual,
# not valid, precise, RTK, simulator (NMEA 2.3+ mode indicator / GNS per-system mode)
_NAV_STATUS = frozenset(("", "S", "C", "U", "V"))  # NMEA 4.1 navigational status


def _mode(s: str) -> str | None:
    if not s:
        return None
    if len(s) != 1 or s not in _POS_MODES:
        raise _Bad("bad_mode", f"mode {s!r} is not one of {''.join(sorted(_POS_MODES))}")
    return s


def _nav_status(s: str) -> None:
    if s not in _NAV_STATUS:
        raise _Bad("bad_mode", f"navigational status {s!r} is not S, C, U or V")


def _unit(s: str, expected: str, value: object, name: str) -> None:
    """A unit/reference letter: must be ``expected``; may be empty only when the value is."""
    if s != expected and (s or value is not None):
        raise _Bad("bad_unit", f"{name} letter {s!r}, expected {expected!r}")


def _station(s: str) -> None:
    if s and (not s.isdigit() or int(s) > 1023):
        raise _Bad("bad_field", f"differential station id {s!r} is not 0-1023")


# ----------------------------------------------------------------------------------------------
# decoders: (talker, fields including the address at [0]) -> typed value


def _hdg(t: str, f: list[str]) -> HDG:
    if len(f) != 6:
        raise _count("HDG", f, "5")
    return HDG(
        t,
        _req_angle(f[1], "heading"),
        _signed_ew(f[2], f[3], "deviation"),
        _signed_ew(f[4], f[5], "variation"),
    )


def _hdm(t: str, f: list[str]) -> HDM:
    if len(f) != 3:
        raise _count("HDM", f, "2")
    h = _req_angle(f[1], "heading")
    if f[2] != "M":
        raise _Bad("bad_unit", f"HDM reference {f[2]!r}, expected 'M'")
    return HDM(t, h)


def _hdt(t: str, f: list[str]) -> HDT:
    if len(f) != 3:
        raise _count("HDT", f, "2")
    h = _req_angle(f[1], "heading")
    if f[2] != "T":
        raise _Bad("bad_unit", f"HDT reference {f[2]!r}, expected 'T'")
    return HDT(t, h)


_THS_MODES: dict[str, ThsMode] = {"A": "A", "E": "E", "M": "M", "S": "S", "V": "V"}


def _ths(t: str, f: list[str]) -> THS:
    if len(f) != 3:
        raise _count("THS", f, "2")
    h = _angle(f[1], "heading")
    mode = _THS_MODES.get(f[2])
    if mode is None:
        raise _Bad("bad_mode", f"THS mode {f[2]!r} is not A, E, M, S or V")
    if h is None and mode != "V":
        raise _Bad("missing_field", f"THS heading empty with mode {mode}")
    return THS(t, h, mode)


def _gga(t: str, f: list[str]) -> GGA:
    if len(f) != 15:
        raise _count("GGA", f, "14")
    time_s = _time(f[1])
    lat = _lat(f[2], f[3])
    lon = _lon(f[4], f[5])
    q = f[6]
    if len(q) != 1 or not q.isdigit():
        raise _Bad("bad_mode", f"GGA quality {q!r} is not one digit")
    sats = _int(f[7], "satellites", 0, 999)
    hdop = _nonneg(f[8], "HDOP")
    alt = _num(f[9], "altitude")
    _unit(f[10], "M", alt, "altitude unit")
    sep = _num(f[11], "geoid separation")
    _unit(f[12], "M", sep, "geoid separation unit")
    _nonneg(f[13], "age of differential data")
    _station(f[14])
    return GGA(t, time_s, lat, lon, int(q), sats, hdop, alt, sep)


def _rmc(t: str, f: list[str]) -> RMC:
    n = len(f)
    if n < 12 or n > 14:
        raise _count("RMC", f, "11, 12 (NMEA 2.3) or 13 (NMEA 4.1)")
    time_s = _time(f[1])
    valid = _status(f[2])
    lat = _lat(f[3], f[4])
    lon = _lon(f[5], f[6])
    sog = _nonneg(f[7], "speed over ground")
    cog = _angle(f[8], "course over ground")
    date = _date(f[9])
    var = _signed_ew(f[10], f[11], "magnetic variation")
    mode = _mode(f[12]) if n > 12 else None
    if n == 14:
        _nav_status(f[13])
    return RMC(t, time_s, valid, lat, lon, sog, cog, date, var, mode)


def _gns(t: str, f: list[str]) -> GNS:
    n = len(f)
    if n != 13 and n != 14:
        raise _count("GNS", f, "12 or 13 (NMEA 4.1)")
    time_s = _time(f[1])
    lat = _lat(f[2], f[3])
    lon = _lon(f[4], f[5])
    mode = f[6]
    if not mode or len(mode) > 8 or not _POS_MODES.issuperset(mode):
        raise _Bad("bad_mode", f"GNS mode {mode!r} is not 1-8 letters of ADEFMNPRS")
    sats = _int(f[7], "satellites", 0, 999)
    hdop = _nonneg(f[8], "HDOP")
    alt = _num(f[9], "altitude")
    sep = _num(f[10], "geoid separation")
    _nonneg(f[11], "age of differential data")
    _station(f[12])
    if n == 14:
        _nav_status(f[13])
    return GNS(t, time_s, lat, lon, mode, sats, hdop, alt, sep)


def _gll(t: str, f: list[str]) -> GLL:
    n = len(f)
    if n != 7 and n != 8:
        raise _count("GLL", f, "6 or 7 (NMEA 2.3)")
    return GLL(
        t,
        _lat(f[1], f[2]),
        _lon(f[3], f[4]),
        _time(f[5]),
        _status(f[6]),
        _mode(f[7]) if n == 8 else None,
    )


def _vtg(t: str, f: list[str]) -> VTG:
    n = len(f)
    if n != 9 and n != 10:
        raise _count("VTG", f, "8 or 9 (NMEA 2.3)")
    cog_t = _angle(f[1], "true course")
    _unit(f[2], "T", cog_t, "true course")
    cog_m = _angle(f[3], "magnetic course")
    _unit(f[4], "M", cog_m, "magnetic course")
    sog_kn = _nonneg(f[5], "speed (knots)")
    _unit(f[6], "N", sog_kn, "speed (knots)")
    sog_kmh = _nonneg(f[7], "speed (km/h)")
    _unit(f[8], "K", sog_kmh, "speed (km/h)")
    return VTG(t, cog_t, cog_m, sog_kn, sog_kmh, _mode(f[9]) if n == 10 else None)


_ACU_MODES: dict[str, AcuMode] = {"I": "I", "S": "S", "T": "T", "B": "B", "W": "W"}


def _psats(t: str, f: list[str]) -> PSATS:
    if len(f) != 11:
        raise _count("PSATS", f, "10")
    time_s = _time(f[1])
    mode = _ACU_MODES.get(f[2])
    if mode is None:
        raise _Bad("bad_mode", f"PSATS mode {f[2]!r} is not I, S, T, B or W")
    lock = f[3]
    if lock != "0" and lock != "1":
        raise _Bad("bad_status", f"PSATS lock {lock!r} is not 0 or 1")
    return PSATS(
        time_s,
        mode,
        lock == "1",
        f[4] or None,
        _ranged(f[5], "satellite longitude", -180.0, 180.0),
        _angle(f[6], "relative azimuth"),
        _angle(f[7], "true azimuth"),
        _angle(f[8], "heading used"),
        _ranged(f[9], "elevation", -90.0, 90.0),
        _num(f[10], "signal"),
    )


def _xdr(t: str, f: list[str]) -> XDR:
    n = len(f) - 1
    if n < 4 or n % 4:
        raise _count("XDR", f, "a multiple of 4")
    out: list[tuple[str, float | None, str, str]] = []
    for i in range(1, n, 4):
        kind, unit = f[i], f[i + 2]
        if len(kind) != 1 or not ("A" <= kind <= "Z"):
            raise _Bad("bad_field", f"XDR transducer type {kind!r} is not one letter")
        if len(unit) > 1 or (unit and not unit.isalpha()):
            raise _Bad("bad_unit", f"XDR unit {unit!r} is not one letter")
        out.append((kind, _num(f[i + 1], "XDR value"), unit, f[i + 3]))
    return XDR(t, tuple(out))


def _unescape(text: str) -> str:
    """IEC 61162-1 ``^hh`` escapes -> characters."""
    parts = text.split("^")
    out = [parts[0]]
    for p in parts[1:]:
        code = _HEX.get(p[:2])
        if code is None:
            raise _Bad("bad_field", f"TXT text escape ^{p[:2]!r} is not ^ and two hex digits")
        out.append(chr(code))
        out.append(p[2:])
    return "".join(out)


def _txt(t: str, f: list[str]) -> TXT:
    if len(f) != 5:
        raise _count("TXT", f, "4")
    total = _int(f[1], "TXT total", 1, 99)
    number = _int(f[2], "TXT number", 1, 99)
    ident = _int(f[3], "TXT identifier", 0, 99)
    if total is None or number is None or ident is None:
        raise _Bad("missing_field", "TXT total, number and identifier are required")
    if number > total:
        raise _Bad("out_of_range", f"TXT number {number} > total {total}")
    text = f[4]
    return TXT(t, total, number, ident, _unescape(text) if "^" in text else text)


_Decoder = Callable[[str, list[str]], ParseResult]

_STANDARD: dict[str, _Decoder] = {
    "HDG": _hdg,
    "HDM": _hdm,
    "HDT": _hdt,
    "THS": _ths,
    "GGA": _gga,
    "RMC": _rmc,
    "GNS": _gns,
    "GLL": _gll,
    "VTG": _vtg,
    "XDR": _xdr,
    "TXT": _txt,
}
_PROPRIETARY: dict[str, _Decoder] = {"PSATS": _psats}

# address -> (talker, kind, decoder or None): a bounded memo of addresses already validated
_ADDR: dict[str, tuple[str, str, _Decoder | None]] = {}
_ADDR_MAX = 4096


def _address(addr: str) -> tuple[str, str, _Decoder | None] | None:
    hit = _ADDR.get(addr)
    if hit is not None:
        return hit
    if not (addr.isalnum() and addr.isupper()):
        return None
    if addr[0] == "P":
        if len(addr) < 2:
            return None
        hit = ("P", addr[1:], _PROPRIETARY.get(addr))
    else:
        if len(addr) != 5 or not addr[2:].isalpha():
            return None
        kind = addr[2:]
        hit = (addr[:2], kind, _STANDARD.get(kind))
    if len(_ADDR) < _ADDR_MAX:
        _ADDR[addr] = hit
    return hit


def checksum_of(body: str) -> int:
    """XOR of the characters of ``body`` (everything between the start character and ``*``)."""
    return reduce(xor, body.encode("ascii"), 0)


def parse(line: str, *, allow_no_checksum: bool = False) -> ParseResult:
    """Decode one NMEA line (without CR LF). Never raises."""
    try:
        return _parse(line, allow_no_checksum)
    except _Bad as e:
        return Rejected(e.reason, e.detail, line)
    except Exception as e:  # a defect, but bad input must never escape the codec
        return Rejected("internal", f"{type(e).__name__}: {e}", str(line))


def _parse(line: str, allow_no_checksum: bool) -> ParseResult:
    if not line:
        return Rejected("empty", "empty line", line)
    c = line[0]
    if c != "$" and c != "!":
        return Rejected("no_start", f"begins with {c!r}, not $ or !", line)
    if not (line.isascii() and line.isprintable()):
        return Rejected("non_ascii", "holds a character outside printable ASCII", line)
    star = line.find("*")
    if star < 0:
        if not allow_no_checksum:
            return Rejected("no_checksum", "no *hh checksum", line)
        body = line[1:]
    else:
        given = _HEX.get(line[star + 1 :])
        if given is None:
            return Rejected(
                "bad_checksum", f"checksum field {line[star + 1 :]!r} is not two hex digits", line
            )
        body = line[1:star]
        computed = reduce(xor, body.encode("ascii"), 0)
        if computed != given:
            return Rejected(
                "checksum", f"computed {computed:02X}, sentence says {line[star + 1 :]}", line
            )
    fields = body.split(",")
    addr = _address(fields[0])
    if addr is None:
        return Rejected("bad_address", f"address {fields[0]!r} is not ttSSS or P...", line)
    talker, kind, decoder = addr
    if decoder is None:
        return Unknown(talker, kind)
    return decoder(talker, fields)
