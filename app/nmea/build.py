"""Building sentences: typed values -> NMEA lines with correct checksums.

Every builder returns the line *without* CR LF (:func:`encode_line` adds it and gives bytes),
and every builder round-trips: for a value ``v`` held at the builder's precision,
``parse(build(v)) == v``. The precision (what the builder rounds to, half-even on the binary
value) is:

==========================  =====================================================================
HDT, HDM, THS heading       0.01° (``decimals=2``; pass ``decimals=1`` for x.x-only consumers)
HDG heading, dev., var.     0.1° (``decimals=1``, as a Maretron SSC200 sends it)
time (GGA RMC GNS GLL       0.01 s, ``hhmmss.ss``
PSATS)
latitude / longitude        0.00001 arc-minute (``ddmm.mmmmm`` / ``dddmm.mmmmm``, about 2 cm)
GGA/GNS HDOP                0.01
GGA/GNS altitude, geoid     0.1 m
RMC/VTG speeds              0.01 kn (VTG km/h 0.01)
RMC/VTG courses             0.01°
RMC magnetic variation      0.1°
PSATS sat_lon, az_*, el     0.01°
PSATS signal, XDR values    exact: the shortest decimal that reads back as the same float
==========================  =====================================================================

Angles that are directions (headings, courses, azimuths) are wrapped into [0, 360) *after*
rounding, so 359.996 goes out as ``0.00``. A value no sentence can carry (NaN, infinity, a
latitude beyond 90°, a negative speed, a mode letter outside the type's set) raises
:class:`ValueError`: that is the caller's defect, not bad input from the wire. Builders do not
enforce the 82-character line limit; with the precisions above every sentence fits, except
TXT and XDR, whose length is the caller's to keep short (TXT text at most 61 characters).
"""

from __future__ import annotations

import math
from decimal import Decimal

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
    Sentence,
)


def checksum(body: str) -> str:
    """XOR of the characters between `$` (or `!`) and `*`, as two upper-case hex digits."""
    x = 0
    for ch in body.encode("ascii"):
        x ^= ch
    return f"{x:02X}"


def sentence(body: str, start: str = "$") -> str:
    """`$<body>*hh` without CR LF. ``body`` is everything between the start character and `*`."""
    return f"{start}{body}*{checksum(body)}"


def encode_line(line: str) -> bytes:
    """A built line as it goes on the wire: ASCII bytes with CR LF."""
    return (line + "\r\n").encode("ascii")


# ----------------------------------------------------------------------------------------------
# field formatters


def _finite(v: float, name: str) -> float:
    if not math.isfinite(v):
        raise ValueError(f"{name} {v!r} is not a finite number")
    return float(v)


def _fixed(v: float | None, decimals: int, name: str) -> str:
    """Fixed-point decimal with exactly ``decimals`` places; None -> empty field."""
    if v is None:
        return ""
    scale = 10**decimals
    k = round(_finite(v, name) * scale)
    sign = "-" if k < 0 else ""
    whole, frac = divmod(abs(k), scale)
    if decimals == 0:
        return f"{sign}{whole}"
    return f"{sign}{whole}.{frac:0{decimals}d}"


def _nonneg(v: float | None, decimals: int, name: str) -> str:
    if v is not None and v < 0:
        raise ValueError(f"{name} {v!r} is negative")
    return _fixed(v, decimals, name)


def _angle(v: float | None, decimals: int, name: str) -> str:
    """A direction, rounded then wrapped into [0, 360)."""
    if v is None:
        return ""
    scale = 10**decimals
    k = round(_finite(v, name) * scale) % (360 * scale)
    whole, frac = divmod(k, scale)
    if decimals == 0:
        return str(whole)
    return f"{whole}.{frac:0{decimals}d}"


def _exact(v: float | None, name: str) -> str:
    """The shortest plain decimal (no exponent) that reads back as the same float."""
    if v is None:
        return ""
    r = repr(_finite(v, name))
    if "e" in r:
        r = format(Decimal(r), "f")
    return r


def _time(t: float | None) -> str:
    """UTC seconds of day -> hhmmss.ss (a leap second 86400.xx goes out as 235960.xx)."""
    if t is None:
        return ""
    k = round(_finite(t, "time") * 100)
    if not 8_640_000 <= k < 8_640_100:
        k %= 8_640_000
    s, cs = divmod(k, 100)
    h, s = divmod(s, 3600)
    m, s = divmod(s, 60)
    if h == 24:  # the leap second
        h, m, s = 23, 59, 60
    return f"{h:02d}{m:02d}{s:02d}.{cs:02d}"


def _date(d: tuple[int, int, int] | None) -> str:
    if d is None:
        return ""
    year, month, day = d
    if not 1980 <= year <= 2079:
        raise ValueError(f"year {year} cannot be sent as two digits (1980-2079)")
    return f"{day:02d}{month:02d}{year % 100:02d}"


_MIN_SCALE = 100_000  # five decimals of arc-minute
_DEG_UNITS = 60 * _MIN_SCALE


def _coord(v: float | None, ndeg: int, pos: str, neg: str, maxdeg: int, name: str) -> str:
    """Signed degrees -> ``(d)ddmm.mmmmm,H``; None -> two empty fields."""
    if v is None:
        return ","
    x = _finite(v, name)
    if abs(x) > maxdeg:
        raise ValueError(f"{name} {v!r} is beyond {maxdeg}°")
    k = round(abs(x) * _DEG_UNITS)
    deg, rem = divmod(k, _DEG_UNITS)
    mins, frac = divmod(rem, _MIN_SCALE)
    hemi = neg if x < 0 and k else pos
    return f"{deg:0{ndeg}d}{mins:02d}.{frac:05d},{hemi}"


def _lat(v: float | None) -> str:
    return _coord(v, 2, "N", "S", 90, "latitude")


def _lon(v: float | None) -> str:
    return _coord(v, 3, "E", "W", 180, "longitude")


def _signed_ew(v: float | None, decimals: int, name: str) -> str:
    """Signed, east positive -> ``magnitude,E|W``; None -> two empty fields."""
    if v is None:
        return ","
    x = _finite(v, name)
    if abs(x) > 180:
        raise ValueError(f"{name} {v!r} is beyond 180°")
    text = _fixed(abs(x), decimals, name)
    return f"{text},{'W' if x < 0 and text.strip('0.') else 'E'}"


def _talker(talker: str) -> str:
    if len(talker) != 2 or not (talker.isascii() and talker.isalnum() and talker.isupper()):
        raise ValueError(f"talker {talker!r} is not two upper-case letters/digits")
    return talker


def _letter(v: str | None, allowed: str, name: str, required: bool = False) -> str:
    if v is None or v == "":
        if required:
            raise ValueError(f"{name} is required")
        return ""
    if len(v) != 1 or v not in allowed:
        raise ValueError(f"{name} {v!r} is not one of {allowed}")
    return v


_POS_MODES = "ADEFMNPRS"

# ----------------------------------------------------------------------------------------------
# heading sentences


def hdt(heading_deg: float, talker: str = "HC", *, decimals: int = 2) -> str:
    """``$ttHDT,x.xx,T`` — true heading."""
    return sentence(f"{_talker(talker)}HDT,{_angle(heading_deg, decimals, 'heading')},T")


def hdm(heading_deg: float, talker: str = "HC", *, decimals: int = 2) -> str:
    """``$ttHDM,x.xx,M`` — magnetic heading."""
    return sentence(f"{_talker(talker)}HDM,{_angle(heading_deg, decimals, 'heading')},M")


def ths(heading_deg: float | None, mode: str, talker: str = "HC", *, decimals: int = 2) -> str:
    """``$ttTHS,x.xx,m`` — true heading and mode (A autonomous/satellite-verified, E estimated,
    M manual, S simulator, V not valid). ``None`` heading is allowed only with mode V."""
    m = _letter(mode, "AEMSV", "THS mode", required=True)
    if heading_deg is None and m != "V":
        raise ValueError("THS heading may be empty only with mode V")
    return sentence(f"{_talker(talker)}THS,{_angle(heading_deg, decimals, 'heading')},{m}")


def hdg(
    heading_deg: float,
    deviation_deg: float | None = None,
    variation_deg: float | None = None,
    talker: str = "HC",
    *,
    decimals: int = 1,
) -> str:
    """``$ttHDG,x.x,d.d,E|W,v.v,E|W`` — sensor heading, deviation, variation (signed, east
    positive; None -> empty fields)."""
    return sentence(
        f"{_talker(talker)}HDG,{_angle(heading_deg, decimals, 'heading')},"
        f"{_signed_ew(deviation_deg, decimals, 'deviation')},"
        f"{_signed_ew(variation_deg, decimals, 'variation')}"
    )


# ----------------------------------------------------------------------------------------------
# position sentences


def _sats(n: int | None) -> str:
    if n is None:
        return ""
    if not 0 <= n <= 999:
        raise ValueError(f"satellites {n!r} not in [0, 999]")
    return f"{n:02d}"


def gga(v: GGA) -> str:
    """``$ttGGA`` (14 fields; age of differential data and station id left empty)."""
    if not (isinstance(v.quality, int) and 0 <= v.quality <= 9):
        raise ValueError(f"GGA quality {v.quality!r} is not one digit")
    alt = _fixed(v.alt_m, 1, "altitude")
    sep = _fixed(v.geoid_sep_m, 1, "geoid separation")
    return sentence(
        f"{_talker(v.talker)}GGA,{_time(v.time_s)},{_lat(v.lat_deg)},{_lon(v.lon_deg)},"
        f"{v.quality},{_sats(v.satellites)},{_nonneg(v.hdop, 2, 'HDOP')},"
        f"{alt},{'M' if alt else ''},{sep},{'M' if sep else ''},,"
    )


def rmc(v: RMC) -> str:
    """``$ttRMC``: 12 fields (NMEA 2.3, with mode) when ``mode`` is set, else the 11 of 2.0."""
    body = (
        f"{_talker(v.talker)}RMC,{_time(v.time_s)},{'A' if v.valid else 'V'},"
        f"{_lat(v.lat_deg)},{_lon(v.lon_deg)},{_nonneg(v.sog_kn, 2, 'speed')},"
        f"{_angle(v.cog_deg, 2, 'course')},{_date(v.date)},"
        f"{_signed_ew(v.variation_deg, 1, 'variation')}"
    )
    if v.mode is not None:
        body += "," + _letter(v.mode, _POS_MODES, "RMC mode")
    return sentence(body)


def gns(v: GNS) -> str:
    """``$ttGNS`` (12 fields; age and station id left empty)."""
    if not v.mode or len(v.mode) > 8 or any(c not in _POS_MODES for c in v.mode):
        raise ValueError(f"GNS mode {v.mode!r} is not 1-8 letters of {_POS_MODES}")
    return sentence(
        f"{_talker(v.talker)}GNS,{_time(v.time_s)},{_lat(v.lat_deg)},{_lon(v.lon_deg)},"
        f"{v.mode},{_sats(v.satellites)},{_nonneg(v.hdop, 2, 'HDOP')},"
        f"{_fixed(v.alt_m, 1, 'altitude')},{_fixed(v.geoid_sep_m, 1, 'geoid separation')},,"
    )


def gll(v: GLL) -> str:
    """``$ttGLL``: 7 fields with ``mode``, else 6."""
    body = (
        f"{_talker(v.talker)}GLL,{_lat(v.lat_deg)},{_lon(v.lon_deg)},{_time(v.time_s)},"
        f"{'A' if v.valid else 'V'}"
    )
    if v.mode is not None:
        body += "," + _letter(v.mode, _POS_MODES, "GLL mode")
    return sentence(body)


def vtg(v: VTG) -> str:
    """``$ttVTG``: 9 fields with ``mode``, else 8. Unit letters are sent only with a value."""
    ct = _angle(v.cog_true_deg, 2, "true course")
    cm = _angle(v.cog_mag_deg, 2, "magnetic course")
    kn = _nonneg(v.sog_kn, 2, "speed (knots)")
    kmh = _nonneg(v.sog_kmh, 2, "speed (km/h)")
    body = (
        f"{_talker(v.talker)}VTG,{ct},{'T' if ct else ''},{cm},{'M' if cm else ''},"
        f"{kn},{'N' if kn else ''},{kmh},{'K' if kmh else ''}"
    )
    if v.mode is not None:
        body += "," + _letter(v.mode, _POS_MODES, "VTG mode")
    return sentence(body)


# ----------------------------------------------------------------------------------------------
# ACU status, transducers, text


def psats(v: PSATS) -> str:
    """``$PSATS`` exactly as DESIGN.md specifies (10 fields)."""
    mode = _letter(v.mode, "ISTBW", "PSATS mode", required=True)
    if v.sat_lon_deg is not None and abs(v.sat_lon_deg) > 180:
        raise ValueError(f"satellite longitude {v.sat_lon_deg!r} is beyond 180°")
    if v.el_deg is not None and abs(v.el_deg) > 90:
        raise ValueError(f"elevation {v.el_deg!r} is beyond 90°")
    sat_id = v.sat_id or ""
    if any(c in _RESERVED or not (" " <= c <= "~") for c in sat_id):
        raise ValueError(f"satellite id {sat_id!r} holds a reserved or non-printable character")
    return sentence(
        f"PSATS,{_time(v.time_s)},{mode},{'1' if v.locked else '0'},{sat_id},"
        f"{_fixed(v.sat_lon_deg, 2, 'satellite longitude')},"
        f"{_angle(v.az_rel_deg, 2, 'relative azimuth')},{_angle(v.az_true_deg, 2, 'true azimuth')},"
        f"{_angle(v.hdg_used_deg, 2, 'heading used')},{_fixed(v.el_deg, 2, 'elevation')},"
        f"{_exact(v.signal, 'signal')}"
    )


_RESERVED = frozenset("\r\n$*,!\\^~\x7f")


def xdr(v: XDR) -> str:
    """``$ttXDR`` with one quadruple (type, value, unit, name) per measurement."""
    if not v.measurements:
        raise ValueError("XDR needs at least one measurement")
    parts = []
    for kind, value, unit, name in v.measurements:
        if len(kind) != 1 or not ("A" <= kind <= "Z"):
            raise ValueError(f"XDR type {kind!r} is not one upper-case letter")
        if len(unit) > 1 or (unit and not (unit.isascii() and unit.isalpha())):
            raise ValueError(f"XDR unit {unit!r} is not one letter")
        if any(c in _RESERVED or not (" " <= c <= "~") for c in name):
            raise ValueError(f"XDR name {name!r} holds a reserved or non-printable character")
        parts.append(f"{kind},{_exact(value, 'XDR value')},{unit},{name}")
    return sentence(f"{_talker(v.talker)}XDR," + ",".join(parts))


def _escape(text: str) -> str:
    out = []
    for c in text:
        if c in _RESERVED or not (" " <= c <= "~"):
            if ord(c) > 0xFF:
                raise ValueError(f"TXT text character {c!r} cannot be sent (beyond 0xFF)")
            out.append(f"^{ord(c):02X}")
        else:
            out.append(c)
    return "".join(out)


def txt(v: TXT) -> str:
    """``$ttTXT,nn,nn,nn,text``; reserved and non-printable characters go out as ``^hh``."""
    if not (1 <= v.number <= v.total <= 99 and 0 <= v.ident <= 99):
        raise ValueError(f"TXT total/number/identifier {v.total}/{v.number}/{v.ident} invalid")
    return sentence(
        f"{_talker(v.talker)}TXT,{v.total:02d},{v.number:02d},{v.ident:02d},{_escape(v.text)}"
    )


def format_sentence(value: Sentence) -> str:
    """Any typed sentence value -> its line, with each builder's default precision."""
    if isinstance(value, HDG):
        return hdg(value.heading_deg, value.deviation_deg, value.variation_deg, value.talker)
    if isinstance(value, HDT):
        return hdt(value.heading_deg, value.talker)
    if isinstance(value, HDM):
        return hdm(value.heading_deg, value.talker)
    if isinstance(value, THS):
        return ths(value.heading_deg, value.mode, value.talker)
    if isinstance(value, GGA):
        return gga(value)
    if isinstance(value, RMC):
        return rmc(value)
    if isinstance(value, GNS):
        return gns(value)
    if isinstance(value, GLL):
        return gll(value)
    if isinstance(value, VTG):
        return vtg(value)
    if isinstance(value, PSATS):
        return psats(value)
    if isinstance(value, XDR):
        return xdr(value)
    if isinstance(value, TXT):
        return txt(value)
    raise TypeError(f"not a sentence value: {value!r}")
