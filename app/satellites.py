"""Catalog of geostationary slots a user in the region meets, with the ids ACUs report.

Longitudes are the operators' published nominal slots, signed degrees east. The ids are what an
ACU's satellite table typically shows (short names); matching is case-insensitive. A custom
longitude is always allowed (`resolve("113.0")`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from app.geodesy import wrap180

# The ACU is on the wrong satellite when it reports a longitude further than this from ours.
LONGITUDE_TOLERANCE_DEG = 0.2


@dataclass(frozen=True, slots=True)
class Satellite:
    name: str
    lon_deg: float  # signed degrees east
    ids: tuple[str, ...] = ()  # what an ACU may call it

    def known_as(self, sat_id: str) -> bool:
        key = _norm(sat_id)
        return key == _norm(self.name) or any(key == _norm(i) for i in self.ids)

    def as_dict(self) -> dict[str, object]:
        return {"name": self.name, "lon_deg": self.lon_deg, "ids": list(self.ids)}


def _norm(s: str) -> str:
    return re.sub(r"[\s_\-]+", "", s).upper()


CATALOG: tuple[Satellite, ...] = (
    Satellite("Koreasat 5", 113.0, ("KS5", "KOREASAT5", "K5")),
    Satellite("Koreasat 5A", 113.0, ("KS5A", "KOREASAT5A", "K5A")),
    Satellite("Koreasat 6", 116.0, ("KS6", "KOREASAT6", "K6")),
    Satellite("Koreasat 6A", 116.0, ("KS6A", "KOREASAT6A", "K6A")),
    Satellite("Koreasat 7", 116.0, ("KS7", "KOREASAT7", "K7")),
    Satellite("Koreasat 116E", 116.0, ("KS116E", "KS116")),
    Satellite("Koreasat 8", 113.0, ("KS8",)),
    Satellite("JCSAT-1C", 150.0, ("JCSAT1C", "JC1C")),
    Satellite("JCSAT-2B", 154.0, ("JCSAT2B", "JC2B")),
    Satellite("Superbird-C2", 144.0, ("SBC2", "SUPERBIRDC2")),
    Satellite("AsiaSat 5", 100.5, ("AS5", "ASIASAT5")),
    Satellite("AsiaSat 7", 105.5, ("AS7", "ASIASAT7")),
    Satellite("AsiaSat 9", 122.0, ("AS9", "ASIASAT9")),
    Satellite("Apstar 6C", 134.0, ("AP6C", "APSTAR6C")),
    Satellite("ChinaSat 11", 98.0, ("CS11", "CHINASAT11")),
    Satellite("Intelsat 19", 166.0, ("IS19", "INTELSAT19")),
    Satellite("Thaicom 4", 119.5, ("TC4", "THAICOM4", "IPSTAR")),
    Satellite("MEASAT-3b", 91.5, ("M3B", "MEASAT3B")),
)

DEFAULT_SATELLITE = CATALOG[0]  # Koreasat 5 at 113.0°E, the published work's


def by_name(name: str) -> Satellite | None:
    """A catalog satellite by its name or any of its ids (case-insensitive), else None."""
    for sat in CATALOG:
        if sat.known_as(name):
            return sat
    return None


def resolve(spec: str) -> Satellite:
    """A satellite from a catalog name/id or a longitude (``113``, ``113.0E``, ``-97W`` is an
    error, ``97W`` is -97). Raises ValueError naming what was not understood."""
    sat = by_name(spec)
    if sat is not None:
        return sat
    from app.geodesy import parse_degrees

    try:
        lon = parse_degrees(spec, "lon")
    except ValueError:
        raise ValueError(
            f"satellite {spec!r}: not a catalog name or id, nor a longitude "
            f"(catalog: {', '.join(s.name for s in CATALOG)})"
        ) from None
    return custom(lon)


def custom(lon_deg: float) -> Satellite:
    """A slot at a longitude that is not in the catalog."""
    lon = wrap180(lon_deg)
    return Satellite(f"Custom {abs(lon):g}°{'E' if lon >= 0 else 'W'}", lon, ())


def is_other_satellite(
    configured: Satellite, sat_id: str | None, sat_lon_deg: float | None
) -> str | None:
    """Why an ACU report names a satellite other than the configured one, or None.

    Per the wire contract: wrong when ``sat_id`` names a *different* catalog satellite, or
    ``sat_lon`` differs from the configured longitude by more than 0.2°. An id the catalog does
    not know is not held against the ACU.
    """
    if sat_id:
        reported = by_name(sat_id)
        if reported is not None and not configured.known_as(sat_id):
            in_catalog = any(s == configured for s in CATALOG)
            # a custom slot has no ids: a catalog satellite at its longitude is not "other"
            if in_catalog or abs(wrap180(reported.lon_deg - configured.lon_deg)) > (
                LONGITUDE_TOLERANCE_DEG
            ):
                return f"ACU reports {sat_id}, configured {configured.name}"
    if sat_lon_deg is not None:
        diff = abs(wrap180(sat_lon_deg - configured.lon_deg))
        if diff > LONGITUDE_TOLERANCE_DEG:
            return (
                f"ACU reports longitude {sat_lon_deg:.1f}°, configured {configured.name} "
                f"at {configured.lon_deg:.1f}°"
            )
    return None
