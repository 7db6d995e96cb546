"""Typed values of the sentences satcompass understands.

These are the one vocabulary shared by the codec (which produces them), the device sources,
the engine and the simulator. Angles in degrees, speeds in knots, times as the sentence gives
them (UTC time of day in seconds, dates as (year, month, day)). A field the sentence left empty
is ``None``.

The codec never raises: ``parse`` returns one of these, or :class:`Rejected` with a reason,
:class:`NoData` for a null sentence (a type we decode, every data field empty), or
:class:`Unknown` for a well-framed sentence of a type we do not decode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

AcuMode = Literal["I", "S", "T", "B", "W"]  # initialising, searching, tracking, blocked, stowed
ThsMode = Literal["A", "E", "M", "S", "V"]


@dataclass(frozen=True, slots=True)
class HDG:
    """Sensor heading (magnetic, after the sensor's own deviation), deviation, variation.

    ``deviation_deg`` and ``variation_deg`` are signed: east positive, west negative.
    """

    talker: str
    heading_deg: float
    deviation_deg: float | None
    variation_deg: float | None

    @property
    def magnetic_deg(self) -> float:
        """Magnetic heading: the sensor heading plus its deviation (if given)."""
        from app.geodesy import wrap360

        return wrap360(self.heading_deg + (self.deviation_deg or 0.0))


@dataclass(frozen=True, slots=True)
class HDM:
    talker: str
    heading_deg: float  # magnetic


@dataclass(frozen=True, slots=True)
class HDT:
    talker: str
    heading_deg: float  # true


@dataclass(frozen=True, slots=True)
class THS:
    talker: str
    heading_deg: float | None  # true; None when mode V with an empty field
    mode: ThsMode


@dataclass(frozen=True, slots=True)
class GGA:
    talker: str
    time_s: float | None  # UTC seconds of day
    lat_deg: float | None
    lon_deg: float | None
    quality: int  # 0 invalid, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, 6 dead reckoning, ...
    satellites: int | None
    hdop: float | None
    alt_m: float | None  # antenna altitude above mean sea level
    geoid_sep_m: float | None  # geoid separation (ellipsoid height = alt_m + geoid_sep_m)


@dataclass(frozen=True, slots=True)
class RMC:
    talker: str
    time_s: float | None
    valid: bool  # status A
    lat_deg: float | None
    lon_deg: float | None
    sog_kn: float | None
    cog_deg: float | None
    date: tuple[int, int, int] | None  # (year, month, day)
    variation_deg: float | None  # signed, east positive
    mode: str | None  # NMEA 2.3+ mode indicator (A, D, E, N, ...)


@dataclass(frozen=True, slots=True)
class GNS:
    talker: str
    time_s: float | None
    lat_deg: float | None
    lon_deg: float | None
    mode: str  # one letter per constellation, e.g. "AA"; all "N" = no fix
    satellites: int | None
    hdop: float | None
    alt_m: float | None
    geoid_sep_m: float | None

    @property
    def valid(self) -> bool:
        return any(c not in "N" for c in self.mode)


@dataclass(frozen=True, slots=True)
class GLL:
    talker: str
    lat_deg: float | None
    lon_deg: float | None
    time_s: float | None
    valid: bool
    mode: str | None


@dataclass(frozen=True, slots=True)
class VTG:
    talker: str
    cog_true_deg: float | None
    cog_mag_deg: float | None
    sog_kn: float | None
    sog_kmh: float | None
    mode: str | None


@dataclass(frozen=True, slots=True)
class PSATS:
    """ACU status (the `$PSATS` wire contract in DESIGN.md)."""

    time_s: float | None
    mode: AcuMode
    locked: bool
    sat_id: str | None
    sat_lon_deg: float | None
    az_rel_deg: float | None
    az_true_deg: float | None
    hdg_used_deg: float | None
    el_deg: float | None
    signal: float | None

    @property
    def pointing_rel_deg(self) -> float | None:
        """Antenna azimuth relative to the bow: az_rel, else wrap360(az_true - hdg_used)."""
        if self.az_rel_deg is not None:
            return self.az_rel_deg if math.isfinite(self.az_rel_deg) else None
        if self.az_true_deg is not None and self.hdg_used_deg is not None:
            from app.geodesy import wrap360

            d = self.az_true_deg - self.hdg_used_deg
            return wrap360(d) if math.isfinite(d) else None
        return None

    @property
    def tracking_locked(self) -> bool:
        return self.mode == "T" and self.locked


@dataclass(frozen=True, slots=True)
class XDR:
    """Transducer measurements: (type, value, unit, name) quadruples, e.g. ("A", 1.2, "D", "PTCH")."""

    talker: str
    measurements: tuple[tuple[str, float | None, str, str], ...]


@dataclass(frozen=True, slots=True)
class TXT:
    talker: str
    total: int
    number: int
    ident: int
    text: str


@dataclass(frozen=True, slots=True)
class NoData:
    """A null sentence: a type we decode whose data fields are all empty, as a receiver without a
    fix or a compass without a heading sends it (``$GPHDT,,T``, ``$GPGGA,,,,,,,,,,,,,,``). Not
    malformed: well-formed, checksummed, and saying there is nothing to say. Counted apart from
    rejections; the engine takes no sample from it."""

    talker: str
    kind: str


@dataclass(frozen=True, slots=True)
class Unknown:
    """A well-formed sentence of a type we do not decode: counted and ignored."""

    talker: str
    kind: str


@dataclass(frozen=True, slots=True)
class Rejected:
    """A line that failed checksum or field validation; ``reason`` is a short stable key
    (e.g. ``checksum``, ``no_checksum``, ``field_count``, ``bad_time``), ``detail`` human text."""

    reason: str
    detail: str
    line: str


Sentence = HDG | HDM | HDT | THS | GGA | RMC | GNS | GLL | VTG | PSATS | XDR | TXT
ParseResult = Sentence | NoData | Unknown | Rejected
