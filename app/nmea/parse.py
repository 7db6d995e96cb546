"""Parsing: one framed NMEA line -> a typed sentence value, or a reasoned rejection.

Theory of operation
-------------------
``parse(line)`` never raises. It checks, in order:

1. framing: a start character (``$`` or ``!``), printable ASCII only;
2. the checksum: ``*hh`` present (unless ``allow_no_checksum``), two hex digits, equal to the XOR
   of the characters between the start character and ``*``;
3. the address: ``ttSSS`` (2-character talker, 3-letter type) or ``P...`` (proprietary);
4. for the types we decode, *every* field: the field count (the optional trailing fields of
   later NMEA versions, and the layouts of real receivers, are accepted), then each field's
   format and range, in field order (the reason given is the first failing field's). A line
   whose core fields are shifted or doubled but whose checksum was recomputed still fails here.

Lenient where devices vary, strict where it protects (docs/nmea.md says which field is which):
a *null sentence* (every data field empty, ``$GPHDT,,T``) is :class:`NoData`, not a rejection;
an *optional* field with a bad or sentinel value (RMC date and variation, GGA/GNS satellites and
HDOP) is read by :func:`_optional` and comes out ``None`` while the sentence stands; the *core*
fields (time, status, position, quality, altitude and separation with their unit letters,
speed, course, headings, mode letters) are checked strictly, so a shift can at most lose an
optional field, never make a wrong value.

GGA, RMC and PSATS (the 1 Hz GPS and ACU sentences) first try a fast path: one pattern per type
that matches the whole line in its common shapes and converts the groups directly. It gives a
value only where the steps above would give that same value; anything else (no match, a bad
checksum, a value at an edge the pattern leaves alone) takes the steps above, so every rejection
and its reason are theirs (see the "fast paths" section below).

A well-formed sentence of a type we do not decode is :class:`Unknown`; a null sentence of a type
we decode is :class:`NoData`. Any failure is
:class:`Rejected` with a short stable ``reason`` key (the table is in ``docs/nmea.md`` and in
:data:`REASONS`) and a human ``detail``.

Conventions: angles in degrees, latitude north and longitude east positive, E/W-lettered
deviation/variation signed east positive, time as UTC seconds of day, dates as
(year, month, day) with two-digit years 80-99 -> 19xx and 00-79 -> 20xx. Numbers are plain
decimals (``-12.5``, ``.5``, ``5.``); exponents, ``+``, ``nan``, ``inf`` and spaces are rejected.
Decimal times and positions are converted with one exact integer division, so a value printed
by :mod:`app.nmea.build` reads back bit-for-bit.

Why one file (for now): the full decoders and the whole-line fast paths must agree field for
field (tests/nmea/test_nmea_parse_fast.py holds them to each other); keeping both in one module
keeps each fast path beside the decoder it shortcuts. A split by sentence family is possible
once the fast paths settle (issue #17).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable
from functools import reduce
from operator import xor
from typing import Any, TypeVar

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
    NoData,
    ParseResult,
    Rejected,
    ThsMode,
    Unknown,
)

REASONS: dict[str, str] = {
    "bad_start": "a sentence we decode that begins with '!' (the start of encapsulated sentences)",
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

_T = TypeVar("_T")


def _maker(cls: type[_T]) -> Callable[..., _T]:
    """A constructor for one of the frozen, slotted sentence dataclasses that gives exactly
    ``cls(*args)``, faster: the generated ``__init__`` of a frozen dataclass goes through
    ``object.__setattr__`` per field, which is about half of the cost of decoding a short
    sentence. Instead the value is filled in as an instance of a plain slotted twin class (same
    slots, same layout, so each store is the interpreter's own slot store) and then given its
    class, the one thing Python allows a twin of the same layout to do. (Built with ``exec`` the
    way ``dataclasses`` builds ``__init__``; tests check it against ``cls(*args)`` for every
    type: type, equality, hash, repr, frozenness.)"""
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    twin = type(f"_{cls.__name__}Draft", (), {"__slots__": tuple(cls.__slots__)})  # type: ignore[attr-defined]
    ns: dict[str, Any] = {"_new": object.__new__, "_cls": cls, "_twin": twin}
    body = [f"def make({', '.join(names)}):", "    o = _new(_twin)"]
    body += [f"    o.{name} = {name}" for name in names]
    body += ["    o.__class__ = _cls", "    return o"]
    exec("\n".join(body), ns)
    make: Callable[..., _T] = ns["make"]
    return make


# ----------------------------------------------------------------------------------------------
# field readers (each raises _Bad; '' means "field empty" and gives None where that is allowed)


# A field of hundreds of digits parses to infinity (possible where a source allows long lines)
_HUGE = float("inf")


def _count(kind: str, f: list[str], expected: str) -> _Bad:
    return _Bad("field_count", f"{kind} has {len(f) - 1} fields, expected {expected}")


def _num(s: str, name: str) -> float | None:
    """Plain signed decimal, or None if empty."""
    if not s:
        return None
    if (s[1:] if s[0] == "-" else s).replace(".", "", 1).isdigit():
        v = float(s)
        if -_HUGE < v < _HUGE:
            return v
        raise _Bad("out_of_range", f"{name} has {len(s)} digits: not a finite number")
    raise _Bad("bad_number", f"{name} {s!r} is not a decimal number")


def _not_nonneg(s: str, name: str) -> _Bad:
    """The error for a non-empty field that is not an unsigned decimal."""
    if s[0] == "-" and s[1:].replace(".", "", 1).isdigit():
        return _Bad("out_of_range", f"{name} {s} is negative")
    return _Bad("bad_number", f"{name} {s!r} is not a decimal number")


# The readers below inline their fast path (a valid field costs one str.replace, one isdigit
# and one float) and build the error only on failure: this is the codec's hot loop.


def _nonneg(s: str, name: str) -> float | None:
    """Unsigned decimal (>= 0), or None if empty."""
    if s.replace(".", "", 1).isdigit():
        v = float(s)
        if v < _HUGE:
            return v
        raise _Bad("out_of_range", f"{name} has {len(s)} digits: not a finite number")
    if not s:
        return None
    raise _not_nonneg(s, name)


def _angle(s: str, name: str) -> float | None:
    """Direction in [0, 360), or None if empty."""
    if s.replace(".", "", 1).isdigit():
        v = float(s)
        if v < 360.0:
            return v
        raise _Bad("out_of_range", f"{name} {s} is not in [0, 360)")
    if not s:
        return None
    raise _not_nonneg(s, name)


def _req_angle(s: str, name: str) -> float:
    """Direction in [0, 360), required."""
    if s.replace(".", "", 1).isdigit():
        v = float(s)
        if v < 360.0:
            return v
        raise _Bad("out_of_range", f"{name} {s} is not in [0, 360)")
    if not s:
        raise _Bad("missing_field", f"{name} is empty")
    raise _not_nonneg(s, name)


def _ranged(s: str, name: str, lo: float, hi: float) -> float | None:
    v = _num(s, name)
    if v is not None and not lo <= v <= hi:
        raise _Bad("out_of_range", f"{name} {s} is not in [{lo:g}, {hi:g}]")
    return v


def _signed_ew(v: str, h: str, name: str) -> float | None:
    """Magnitude in [0, 180] with an E/W letter -> signed, east positive; both empty -> None."""
    if v.replace(".", "", 1).isdigit():
        x = float(v)
        if x > 180.0:
            raise _Bad("out_of_range", f"{name} {v} is beyond 180")
        if h == "E":
            return x
        if h == "W":
            return -x
        raise _Bad("bad_unit", f"{name} direction {h!r} is not E or W")
    if v:
        raise _not_nonneg(v, name)
    if h:
        raise _Bad("missing_field", f"{name} letter {h!r} without a value")
    return None


def _int(s: str, name: str, lo: int, hi: int) -> int | None:
    if not s:
        return None
    if not s.isdigit():
        raise _Bad("bad_number", f"{name} {s!r} is not an unsigned integer")
    n = int(s)
    if not lo <= n <= hi:
        raise _Bad("out_of_range", f"{name} {s} is not in [{lo}, {hi}]")
    return n


_P10: tuple[int, ...] = tuple(10**k for k in range(12))


def _time(s: str) -> float | None:
    """hhmmss or hhmmss.s... -> UTC seconds of day (an exact decimal division)."""
    if len(s) == 9 and s[6] == ".":  # hhmmss.ss, the common form: one int() for all of it
        d = s[:6] + s[7:]
        if d.isdigit():
            v = int(d)
            hh = v // 1000000
            mm = v // 10000 % 100
            ss = v // 100 % 100
            if hh < 24 and mm < 60 and ss <= 60:
                return (hh * 360000 + mm * 6000 + ss * 100 + v % 100) / 100
    if not s:
        return None
    head = s[:6]
    if len(head) == 6 and head.isdigit():
        v = int(head)
        hh = v // 10000
        mm = v // 100 % 100
        ss = v % 100
        if hh < 24 and mm < 60 and ss <= 60:  # 60: a leap second
            whole = hh * 3600 + mm * 60 + ss
            n = len(s)
            if n == 6:
                return float(whole)
            frac = s[7:]
            if s[6] == "." and frac.isdigit() and n <= 17:
                p = _P10[n - 7]
                return (whole * p + int(frac)) / p
        else:
            raise _Bad("bad_time", f"time {s} is out of range")
    raise _Bad("bad_time", f"time {s!r} is not hhmmss(.ss)")


_MONTH_DAYS = (0, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31)


def _date(s: str) -> tuple[int, int, int] | None:
    """ddmmyy -> (year, month, day); years 80-99 are 19xx, 00-79 are 20xx."""
    if not s:
        return None
    if len(s) != 6 or not s.isdigit():
        raise _Bad("bad_date", f"date {s!r} is not ddmmyy")
    v = int(s)
    d = v // 10000
    m = v // 100 % 100
    y = v % 100
    year = 1900 + y if y >= 80 else 2000 + y
    if not 1 <= m <= 12:
        raise _Bad("bad_date", f"date {s}: no month {m}")
    if 1 <= d <= _MONTH_DAYS[m] or (
        m == 2 and d == 29 and year % 4 == 0 and (year % 100 != 0 or year % 400 == 0)
    ):
        return (year, m, d)
    raise _Bad("bad_date", f"date {s}: no day {d} in month {m}")


def _coord(v: str, h: str, w: int, pos: str, neg: str, reason: str, maxdeg: int) -> float | None:
    """(d)ddmm(.m...) with a hemisphere letter -> signed degrees; both empty -> None.
    ``w`` is the count of integer digits: 4 for latitude (ddmm), 5 for longitude (dddmm)."""
    if not v:
        if h:
            raise _Bad(reason, f"hemisphere {h!r} without a value")
        return None
    n = len(v)
    head = v[:w]
    frac = v[w + 1 :]
    if head.isdigit() and len(head) == w and (n == w or (v[w] == "." and frac.isdigit())):
        deg, mins = divmod(int(head), 100)
        if mins > 59:
            raise _Bad(reason, f"{v}: minutes {mins} > 59")
        if n > w:
            p: int = _P10[n - w - 1] if n - w - 1 < 12 else 10 ** (n - w - 1)
            value = ((deg * 60 + mins) * p + int(frac)) / (60 * p)
        else:
            value = (deg * 60 + mins) / 60
        if value > maxdeg:
            raise _Bad(reason, f"{v} is beyond {maxdeg}°")
        if h == pos:
            return value
        if h == neg:
            return -value
        raise _Bad(reason, f"hemisphere {h!r} is not {pos} or {neg}")
    raise _Bad(reason, f"{v!r} is not {'d' * (w - 2)}mm.m...")


def _lat(v: str, h: str) -> float | None:
    return _coord(v, h, 4, "N", "S", "bad_lat", 90)


def _lon(v: str, h: str) -> float | None:
    return _coord(v, h, 5, "E", "W", "bad_lon", 180)


def _status(s: str, name: str = "status") -> bool:
    if s == "A":
        return True
    if s == "V":
        return False
    raise _Bad("bad_status", f"{name} {s!r} is not A or V")


_POS_MODES = frozenset("ADEFMNPRS")  # autonomous, differential, estimated, float RTK, manual,
# not valid, precise, RTK, simulator (NMEA 2.3+ mode indicator / GNS per-system mode)
# NMEA 4.10 navigational status (S safe, C caution, U unsafe, V not valid); NMEA 4.11 devices
# send a mode-like letter there instead (A D E M N; V "valid")
_NAV_STATUS = frozenset(("", "S", "C", "U", "V", "A", "D", "E", "M", "N"))


def _mode(s: str) -> str | None:
    if not s:
        return None
    if len(s) != 1 or s not in _POS_MODES:
        raise _Bad("bad_mode", f"mode {s!r} is not one of {''.join(sorted(_POS_MODES))}")
    return s


def _nav_status(s: str) -> None:
    if s not in _NAV_STATUS:
        raise _Bad("bad_mode", f"navigational status {s!r} is not one of ACDEMNSUV")


def _unit(s: str, expected: str, value: object, name: str) -> None:
    """A unit/reference letter: must be ``expected``; may be empty only when the value is."""
    if s != expected and (s or value is not None):
        raise _Bad("bad_unit", f"{name} letter {s!r}, expected {expected!r}")


# ----------------------------------------------------------------------------------------------
# decoders: (talker, fields including the address at [0]) -> typed value

_new_hdg = _maker(HDG)
_new_hdm = _maker(HDM)
_new_hdt = _maker(HDT)
_new_ths = _maker(THS)
_new_gga = _maker(GGA)
_new_rmc = _maker(RMC)
_new_gns = _maker(GNS)
_new_gll = _maker(GLL)
_new_vtg = _maker(VTG)
_new_psats = _maker(PSATS)
_new_xdr = _maker(XDR)
_new_txt = _maker(TXT)


def _hdg(t: str, f: list[str]) -> HDG | NoData:
    # The compass's 10 Hz sentence, the hottest path: the common forms are decoded inline and
    # anything else goes through the general readers (which also produce the reasons).
    if len(f) != 6:
        raise _count("HDG", f, "5")
    _, h, d, dh, v, vh = f
    if h.replace(".", "", 1).isdigit() and (heading := float(h)) < 360.0:
        pass
    elif not (h or d or dh or v or vh):
        return NoData(t, "HDG")
    else:
        heading = _req_angle(h, "heading")
    dev: float | None
    if dh == "E" and d.replace(".", "", 1).isdigit() and (east := float(d)) <= 180.0:
        dev = east
    else:
        dev = _signed_ew(d, dh, "deviation") if d or dh else None
    var = None if not v and not vh else _signed_ew(v, vh, "variation")
    return _new_hdg(t, heading, dev, var)


def _hdm(t: str, f: list[str]) -> HDM | NoData:
    if len(f) != 3:
        raise _count("HDM", f, "2")
    if not f[1] and (f[2] == "M" or not f[2]):
        return NoData(t, "HDM")
    h = _req_angle(f[1], "heading")
    if f[2] != "M":
        raise _Bad("bad_unit", f"HDM reference {f[2]!r}, expected 'M'")
    return _new_hdm(t, h)


def _hdt(t: str, f: list[str]) -> HDT | NoData:
    if len(f) != 3:
        raise _count("HDT", f, "2")
    if not f[1] and (f[2] == "T" or not f[2]):
        return NoData(t, "HDT")
    h = _req_angle(f[1], "heading")
    if f[2] != "T":
        raise _Bad("bad_unit", f"HDT reference {f[2]!r}, expected 'T'")
    return _new_hdt(t, h)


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
    return _new_ths(t, h, mode)


def _optional(read: Callable[..., _T | None], *args: Any) -> _T | None:
    """An optional field read leniently: a value the reader refuses (garbage, a sentinel out of
    range) makes the field absent, and the sentence stands."""
    try:
        return read(*args)
    except _Bad:
        return None


def _null(f: list[str], letters: tuple[int, ...]) -> bool:
    """Every field but the address and the unit/reference letters at ``letters`` is empty."""
    return not any(x for i, x in enumerate(f) if i and i not in letters)


_GGA_LETTERS = (10, 12)  # the altitude and geoid separation unit letters


def _gga(t: str, f: list[str]) -> GGA | NoData:
    n = len(f)
    if n != 15 and n != 16 and n != 14:
        raise _count("GGA", f, "14 (13 without the station id, 15 with BeiDou's extra field)")
    if _null(f, _GGA_LETTERS):
        return NoData(t, "GGA")
    time_s = _time(f[1])
    lat = _coord(f[2], f[3], 4, "N", "S", "bad_lat", 90)
    lon = _coord(f[4], f[5], 5, "E", "W", "bad_lon", 180)
    q = f[6]
    if not q:
        quality = 0  # unknown: taken as no fix
    elif len(q) == 1 and q.isdigit():
        quality = int(q)
    else:
        raise _Bad("bad_mode", f"GGA quality {q!r} is not one digit")
    sats = _optional(_int, f[7], "satellites", 0, 999)
    hdop = _optional(_nonneg, f[8], "HDOP")
    alt = _num(f[9], "altitude")
    _unit(f[10], "M", alt, "altitude unit")
    sep = _num(f[11], "geoid separation")
    _unit(f[12], "M", sep, "geoid separation unit")
    # the age of differential data and the station id are read by no one: not checked
    return _new_gga(t, time_s, lat, lon, quality, sats, hdop, alt, sep)


_RMC_LETTERS = (11, 12, 13)  # variation direction, mode, navigational status


def _rmc(t: str, f: list[str]) -> RMC | NoData:
    n = len(f)
    if n < 12 or n > 14:
        raise _count("RMC", f, "11, 12 (NMEA 2.3) or 13 (NMEA 4.1)")
    if _null(f, _RMC_LETTERS):
        return NoData(t, "RMC")
    time_s = _time(f[1])
    valid = _status(f[2]) if f[2] else False  # an empty status is not a valid fix
    lat = _coord(f[3], f[4], 4, "N", "S", "bad_lat", 90)
    lon = _coord(f[5], f[6], 5, "E", "W", "bad_lon", 180)
    sog = _nonneg(f[7], "speed over ground")
    cog = _angle(f[8], "course over ground")
    date = _optional(_date, f[9])
    vh = f[11]
    var = _optional(_signed_ew, f[10], vh, "magnetic variation")
    if n > 12:
        mode = _mode(f[12])
    elif vh in _POS_MODES and vh != "E" and not f[10]:
        mode = vh  # NMEA 2.3's mode letter where a 2.0 RMC has the variation direction
    else:
        mode = None
    if n == 14:
        _nav_status(f[13])
    return _new_rmc(t, time_s, valid, lat, lon, sog, cog, date, var, mode)


def _gns(t: str, f: list[str]) -> GNS | NoData:
    n = len(f)
    if n != 13 and n != 14 and not (n == 15 and not f[14]):
        raise _count("GNS", f, "12 or 13 (NMEA 4.1), 14 with an empty last field")
    if _null(f, ()):
        return NoData(t, "GNS")
    time_s = _time(f[1])
    lat = _coord(f[2], f[3], 4, "N", "S", "bad_lat", 90)
    lon = _coord(f[4], f[5], 5, "E", "W", "bad_lon", 180)
    mode = f[6]
    if not mode or len(mode) > 8 or not _POS_MODES.issuperset(mode):
        raise _Bad("bad_mode", f"GNS mode {mode!r} is not 1-8 letters of ADEFMNPRS")
    sats = _optional(_int, f[7], "satellites", 0, 999)
    hdop = _optional(_nonneg, f[8], "HDOP")
    alt = _num(f[9], "altitude")
    sep = _num(f[10], "geoid separation")
    # the age of differential data and the station id are read by no one: not checked
    if n >= 14:
        _nav_status(f[13])
    return _new_gns(t, time_s, lat, lon, mode, sats, hdop, alt, sep)


def _gll(t: str, f: list[str]) -> GLL | NoData:
    n = len(f)
    if n != 7 and n != 8:
        raise _count("GLL", f, "6 or 7 (NMEA 2.3)")
    if _null(f, ()):
        return NoData(t, "GLL")
    return _new_gll(
        t,
        _coord(f[1], f[2], 4, "N", "S", "bad_lat", 90),
        _coord(f[3], f[4], 5, "E", "W", "bad_lon", 180),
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
    return _new_vtg(t, cog_t, cog_m, sog_kn, sog_kmh, _mode(f[9]) if n == 10 else None)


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
    return _new_psats(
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
    return _new_xdr(t, tuple(out))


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
    return _new_txt(t, total, number, ident, _unescape(text) if "^" in text else text)


# ----------------------------------------------------------------------------------------------
# fast paths: GGA, RMC and PSATS (the GPS's and the ACU's sentences) in their common shapes
#
# One precompiled pattern per type fullmatches the whole line in the shapes devices send, and
# its groups are converted directly: one match in C instead of the framing checks, a split and
# a reader call per field. The contract is one-way. A fast path returns a value only for a line
# that parse() would accept through the decoder above, and then the very value the decoder
# gives (the same integers, the same divisions, float() of the same text). For anything else
# it returns None and the line goes the whole way, which gives the rejection and its reason:
# no match (an empty time or position, a hemisphere letter out of place, a field too many or
# too few, lower case, no checksum...), a checksum that does not add up, or a value the pattern
# leaves to the decoder (a latitude of 90 or more, a longitude of 180 or more, a leap second,
# a course of 360, 29 February, a number float() refuses...). A match implies the framing
# parse() checks: '$', printable ASCII, '*' and two hex digits at the end. The patterns hold no
# comma inside a field, so the field count is the pattern's. Ranges a pattern can state it
# states (hh 00-23, mm and ss 00-59, minutes of arc 00-59, degrees below 90 / 180); the rest
# is checked in code. A number field is matched as at most 20 digits and dots: float() of such
# a text succeeds exactly when the readers above accept it (one dot at most, a digit at least),
# and is finite. Shapes taken: a time hhmmss(.s to .sss), a position ddmm.m... / dddmm.m...
# (1 to 11 decimals) with its letter, every other field as the decoder allows it, lines of up
# to 128 characters. Left to the decoder: an empty time (PSATS may send one) or position (no
# fix), whole minutes of arc, 4+ decimals of a second, station ids 1000-1023. The checksum is
# the XOR of the whole line folded as in parse(), against a table that takes '$', '*' and hh
# out. tests/nmea/test_nmea_parse_fast.py holds the fast paths to the decoders.

_TALKER = "([A-OQ-Z0-9][A-Z0-9])"  # a ttSSS talker (a leading P would make it proprietary)
_TIME = r"((?:[01]\d|2[0-3])[0-5]\d)([0-5]\d)(?:\.(\d{1,3}))?"  # hhmm, ss, fraction
_LAT = r"([0-8]\d)([0-5]\d)\.(\d{1,11}),([NS])"  # dd, mm, fraction, hemisphere
_LON = r"(0\d\d|1[0-7]\d)([0-5]\d)\.(\d{1,11}),([EW])"  # ddd, mm, fraction, hemisphere
_U = r"[\d.]{0,20}"  # an unsigned number or empty (float() decides)
_S = r"-?[\d.]{0,20}"  # a signed number or empty
_END = r"\*([0-9A-Fa-f]{2})"  # the checksum field (its value is checked in code)

_GGA_MATCH = re.compile(
    # time, lat, lon, quality, satellites, HDOP, altitude + M, separation + M (a unit only
    # with its number, or alone), age of differential data, station (0-999 or 0ddd)
    rf"\${_TALKER}GGA,{_TIME},{_LAT},{_LON},(\d),(\d{{0,3}}),({_U}),"
    rf"(?:(-?[\d.]{{1,20}}),M|,M?),(?:(-?[\d.]{{1,20}}),M|,M?),({_U}),(?:0\d{{3}}|\d{{0,3}}){_END}",
    re.ASCII,
).fullmatch
_RMC_MATCH = re.compile(
    # time, status, lat, lon, speed, course, date, variation + E/W (both or neither), then
    # the optional mode (NMEA 2.3) and navigational status (4.1)
    rf"\${_TALKER}RMC,{_TIME},([AV]),{_LAT},{_LON},({_U}),({_U}),(\d{{6}}|),"
    rf"(?:([\d.]{{1,20}}),([EW])|,)(?:,([ADEFMNPRS]?)(?:,[SCUV]?)?)?{_END}",
    re.ASCII,
).fullmatch
_PSATS_MATCH = re.compile(
    # time, mode, lock, satellite id (any text), satellite longitude, relative azimuth, true
    # azimuth, heading used, elevation, signal
    rf"\$PSATS,{_TIME},([ISTBW]),([01]),([ -+\--~]*),({_S}),({_U}),({_U}),({_U}),({_S}),({_S})"
    + _END,
    re.ASCII,
).fullmatch

# conversions by table, for the short digit groups the patterns have already checked
_SMALL: dict[str, int] = {f"{i:0{w}d}": i for w in (1, 2, 3) for i in range(10**w)}
_HHMM: dict[str, int] = {f"{h:02d}{m:02d}": h * 3600 + m * 60 for h in range(24) for m in range(60)}
# ddmmyy -> (year, month, day): a bounded memo of the dates already read (a day's RMCs share one)
_DATES: dict[str, tuple[int, int, int]] = {}
_DATES_MAX = 4096


# hh -> what the XOR of a whole line ``$...*hh`` is when the checksum hh is right: hh's value
# with '$', '*' and hh's two characters XORed in (they are in the line, not in the sum)
_LINE_XOR: dict[str, int] = {
    hh: v ^ ord("$") ^ ord("*") ^ ord(hh[0]) ^ ord(hh[1]) for hh, v in _HEX.items()
}


def _xor_ok(line: str, given: str) -> bool:
    """The checksum ``given`` of a line the patterns matched (``*hh`` at its end) is right."""
    # the whole line's XOR: the body's, with "$", "*" and the two hex digits folded in
    return len(line) <= 128 and checksum_of(line) == _LINE_XOR[given]


def _fast_gga(line: str) -> GGA | None:
    m = _GGA_MATCH(line)
    if m is None:
        return None
    t, hm, ss, tf, la, lam, laf, ns, lo, lom, lof, ew, q, sats, hdop, alt, sep, age, cs = m.groups()
    if not _xor_ok(line, cs):
        return None
    try:
        if age:
            float(age)
        hdop_v = float(hdop) if hdop else None
        alt_v = None if alt is None else float(alt)
        sep_v = None if sep is None else float(sep)
    except ValueError:
        return None
    time_s, lat, lon = _fast_time_position(hm, ss, tf, la, lam, laf, ns, lo, lom, lof, ew)
    return _new_gga(
        t,
        time_s,
        lat,
        lon,
        _SMALL[q],
        _SMALL.get(sats),  # None if empty
        hdop_v,
        alt_v,
        sep_v,
    )


def _fast_time(hm: str, ss: str, tf: str | None) -> float:
    """A fast path's time of day from the pattern's hhmm, ss and fraction groups (the integers
    and the one division of _time())."""
    whole = _HHMM[hm] + _SMALL[ss]
    if tf is None:
        return float(whole)
    p = _P10[len(tf)]
    return (whole * p + _SMALL[tf]) / p


def _fast_time_position(
    hm: str, ss: str, tf: str | None, la: str, lam: str, laf: str, ns: str,
    lo: str, lom: str, lof: str, ew: str,
) -> tuple[float, float, float]:  # fmt: skip
    """A fast path's time of day, latitude and longitude from the pattern's groups: the
    integers and the one division of _time() and _coord(), so the values are bit-identical."""
    time_s = _fast_time(hm, ss, tf)
    p = _P10[len(laf)]
    lat = ((_SMALL[la] * 60 + _SMALL[lam]) * p + int(laf)) / (60 * p)
    p = _P10[len(lof)]
    lon = ((_SMALL[lo] * 60 + _SMALL[lom]) * p + int(lof)) / (60 * p)
    return time_s, -lat if ns == "S" else lat, -lon if ew == "W" else lon


def _fast_rmc(line: str) -> RMC | None:
    m = _RMC_MATCH(line)
    if m is None:
        return None
    t, hm, ss, tf, st, la, lam, laf, ns, lo, lom, lof, ew, sog, cog, dmy, var, vh, mode, cs = (
        m.groups()
    )
    if not _xor_ok(line, cs):
        return None
    try:
        sog_v = float(sog) if sog else None
        cog_v = float(cog) if cog else None
        var_v = None if var is None else float(var)
    except ValueError:
        return None
    if cog_v is not None and cog_v >= 360.0:
        return None
    if var_v is not None:
        if var_v > 180.0:
            return None
        if vh == "W":
            var_v = -var_v
    date = _DATES.get(dmy) if dmy else None
    if dmy and date is None:  # as _date()
        d = _SMALL[dmy[:2]]
        mo = _SMALL[dmy[2:4]]
        y = _SMALL[dmy[4:]]
        if not (1 <= mo <= 12 and 1 <= d <= _MONTH_DAYS[mo]):
            return None  # 29 February included: the decoder knows leap years
        date = (1900 + y if y >= 80 else 2000 + y, mo, d)
        if len(_DATES) < _DATES_MAX:
            _DATES[dmy] = date
    time_s, lat, lon = _fast_time_position(hm, ss, tf, la, lam, laf, ns, lo, lom, lof, ew)
    return _new_rmc(
        t,
        time_s,
        st == "A",
        lat,
        lon,
        sog_v,
        cog_v,
        date,
        var_v,
        mode or None,
    )


def _fast_psats(line: str) -> PSATS | None:
    m = _PSATS_MATCH(line)
    if m is None:
        return None
    hm, ss, tf, mode, lock, sat_id, sat_lon, az_rel, az_true, hdg_used, el, signal, cs = m.groups()
    if not _xor_ok(line, cs):
        return None
    try:
        lon = float(sat_lon) if sat_lon else None
        rel = float(az_rel) if az_rel else None
        true = float(az_true) if az_true else None
        used = float(hdg_used) if hdg_used else None
        elevation = float(el) if el else None
        signal_v = float(signal) if signal else None
    except ValueError:
        return None
    if (
        (lon is not None and not -180.0 <= lon <= 180.0)
        or (rel is not None and rel >= 360.0)
        or (true is not None and true >= 360.0)
        or (used is not None and used >= 360.0)
        or (elevation is not None and not -90.0 <= elevation <= 90.0)
    ):
        return None
    return _new_psats(
        _fast_time(hm, ss, tf),
        mode,
        lock == "1",
        sat_id or None,
        lon,
        rel,
        true,
        used,
        elevation,
        signal_v,
    )


# line[3:7] -> fast path ("$PSATS,..." gives "ATS,")
_FAST: dict[str, Callable[[str], ParseResult | None]] = {
    "GGA,": _fast_gga,
    "RMC,": _fast_rmc,
    "ATS,": _fast_psats,
}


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
        if addr[:1] == "P" and len(addr) > 4 and addr[1:4].isalpha() and addr[1:4].isupper():
            # P and a 3-letter maker's code, then the maker's own text (SiRF: "PSRFTXTWK:  1488")
            hit = ("P", addr[1:], None)
            if len(_ADDR) < _ADDR_MAX:
                _ADDR[addr] = hit
            return hit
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
    """XOR of the characters of ``body`` (everything between the start character and ``*``).

    Computed by folding the bytes as one integer onto itself (halving the width each step):
    seven big-integer operations instead of one Python-level XOR per character."""
    b = body.encode("ascii")
    n = len(b)
    x = int.from_bytes(b, "little")
    if n > 32:
        if n > 128:
            return reduce(xor, b, 0)
        x ^= x >> 512
        x ^= x >> 256
    x ^= x >> 128
    x ^= x >> 64
    x ^= x >> 32
    x ^= x >> 16
    x ^= x >> 8
    return x & 0xFF


def parse(line: str, *, allow_no_checksum: bool = False) -> ParseResult:
    """Decode one NMEA line (without CR LF). Never raises."""
    try:
        if not line:
            return Rejected("empty", "empty line", line)
        fast = _FAST.get(line[3:7])
        if fast is not None:
            value = fast(line)
            if value is not None:
                return value
        c = line[0]
        if c != "$" and c != "!":
            return Rejected("no_start", f"begins with {c!r}, not $ or !", line)
        if not (line.isascii() and line.isprintable()):
            return Rejected("non_ascii", "holds a character outside printable ASCII", line)
        if line[-3:-2] == "*":  # the usual place of the checksum field
            given = _HEX.get(line[-2:])
            body = line[1:-3]
        elif "*" in line:
            given = None
        elif allow_no_checksum:
            given = -1
            body = line[1:]
        else:
            return Rejected("no_checksum", "no *hh checksum", line)
        if given is None:
            cs = line[line.find("*") + 1 :]
            return Rejected("bad_checksum", f"checksum field {cs!r} is not two hex digits", line)
        if given >= 0:
            # checksum_of(body), inlined: the XOR of the bytes by folding them as one integer
            b = body.encode("ascii")
            x = int.from_bytes(b, "little")
            if len(b) > 32:
                if len(b) > 128:
                    x = reduce(xor, b, 0)
                x ^= x >> 512
                x ^= x >> 256
            x ^= x >> 128
            x ^= x >> 64
            x ^= x >> 32
            x ^= x >> 16
            x ^= x >> 8
            computed = x & 0xFF
            if computed != given:
                return Rejected(
                    "checksum", f"computed {computed:02X}, sentence says {line[-2:]}", line
                )
        fields = body.split(",")
        addr = _ADDR.get(fields[0]) or _address(fields[0])
        if addr is None:
            return Rejected("bad_address", f"address {fields[0]!r} is not ttSSS or P...", line)
        decoder = addr[2]
        if decoder is None:
            return Unknown(addr[0], addr[1])
        if c == "!":  # `!` starts encapsulated sentences (AIS VDM...), none of the types we decode
            return Rejected("bad_start", f"{addr[1]} begins with '!', not '$'", line)
        return decoder(addr[0], fields)
    except _Bad as e:
        return Rejected(e.reason, e.detail, line)
    except Exception as e:  # a defect, but bad input must never escape the codec
        return Rejected("internal", f"{type(e).__name__}: {e}", str(line))
