"""Angles and the reference azimuth to a geostationary satellite.

Pure functions, degrees everywhere, no I/O. Four ways to compute the azimuth from an observer
to a geostationary slot (see docs/geodesy.md for when each is right and how far apart they are):

- ``look``     topocentric look angle: observer on the WGS84 ellipsoid (geodetic latitude,
               ellipsoidal height), satellite at geostationary radius in the equatorial plane,
               the ECEF difference rotated into local East-North-Up. The physically correct
               pointing azimuth; the default.
- ``geodesic`` azimuth of the WGS84 geodesic to the sub-satellite point (0, lon), by Karney's
               algorithm (geographiclib).
- ``vincenty`` the same geodesic by Vincenty's inverse iteration (the published method); raises
               :class:`ConvergenceError` where it does not converge (near-antipodal points).
- ``sphere``   great-circle initial bearing to the sub-satellite point (the published simplified
               formula).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

from geographiclib.geodesic import Geodesic

Method = Literal["look", "geodesic", "vincenty", "sphere"]
METHODS: tuple[Method, ...] = ("look", "geodesic", "vincenty", "sphere")

WGS84_A_M = 6_378_137.0
WGS84_F = 1.0 / 298.257223563
GEO_RADIUS_M = 42_164_170.0  # geostationary orbit radius from the Earth's centre

# A circular mean is undefined when the samples cancel out; below this resultant length
# (mean of unit vectors) we refuse rather than return a direction picked by rounding.
_MIN_RESULTANT = 1e-9


class ConvergenceError(ValueError):
    """An iterative method did not converge; its answer would be garbage."""


# --------------------------------------------------------------------------------------------
# Angles


def wrap360(angle_deg: float) -> float:
    """Wrap an angle to [0, 360). ValueError for an angle that is not finite."""
    if not math.isfinite(angle_deg):
        raise ValueError(f"angle {angle_deg!r}: not a finite number")
    r = math.fmod(angle_deg, 360.0)
    if r < 0.0:
        r += 360.0
    # fmod of a tiny negative number plus 360 can round to exactly 360.0
    return 0.0 if r >= 360.0 else r


def wrap180(angle_deg: float) -> float:
    """Wrap an angle to (-180, 180]."""
    r = wrap360(angle_deg)
    return r - 360.0 if r > 180.0 else r


def circular_mean(angles_deg: Iterable[float]) -> float:
    """Circular mean of angles, in [0, 360).

    Raises ValueError for no angles or angles whose unit vectors cancel out (no mean direction).
    """
    s = c = 0.0
    n = 0
    for a in angles_deg:
        r = math.radians(a)
        s += math.sin(r)
        c += math.cos(r)
        n += 1
    if n == 0:
        raise ValueError("circular mean of no angles")
    if math.hypot(s, c) / n < _MIN_RESULTANT:
        raise ValueError("circular mean undefined: the angles cancel out")
    return wrap360(math.degrees(math.atan2(s, c)))


def circular_spread(angles_deg: Iterable[float], mean_deg: float | None = None) -> float:
    """Largest absolute deviation of the angles from their circular mean, in degrees [0, 180]."""
    values = list(angles_deg)
    m = circular_mean(values) if mean_deg is None else mean_deg
    return max(abs(wrap180(a - m)) for a in values)


# --------------------------------------------------------------------------------------------
# Parsing degrees

_DMS_RE = re.compile(
    r"""^\s*
    (?P<pre>[NSEWnsew])?\s*
    (?P<sign>[-+])?
    (?P<deg>\d{1,3})-(?P<min>\d{1,2})-(?P<sec>\d{1,2}(?:\.\d+)?)
    \s*(?P<post>[NSEWnsew])?\s*$""",
    re.VERBOSE,
)
_DEC_RE = re.compile(
    r"""^\s*
    (?P<pre>[NSEWnsew])?\s*
    (?P<num>[-+]?(?:\d+(?:\.\d*)?|\.\d+))
    \s*(?P<post>[NSEWnsew])?\s*$""",
    re.VERBOSE,
)

Axis = Literal["lat", "lon"]


def parse_degrees(text: str, axis: Axis) -> float:
    """Parse decimal degrees (``-12.5``, ``37.5N``) or ``DD-MM-SS(.s)`` with an optional
    hemisphere letter before or after (``37-30-00N``, ``W 122-15-30.5``).

    ``S`` and ``W`` negate. Latitude must lie in [-90, 90], longitude in [-180, 180].
    Raises ValueError with a message saying what is wrong.
    """
    name = "latitude" if axis == "lat" else "longitude"
    letters = "NS" if axis == "lat" else "EW"
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"{name}: empty value")
    m = _DMS_RE.match(text)
    sign = 1.0
    if m:
        deg, minutes, sec = int(m["deg"]), int(m["min"]), float(m["sec"])
        if minutes >= 60:
            raise ValueError(f"{name} {text!r}: minutes must be below 60")
        if sec >= 60.0:
            raise ValueError(f"{name} {text!r}: seconds must be below 60")
        value = deg + minutes / 60.0 + sec / 3600.0
        if m["sign"] == "-":
            sign = -1.0
    else:
        m = _DEC_RE.match(text)
        if not m:
            raise ValueError(
                f"{name} {text!r}: not decimal degrees or DD-MM-SS(.s) with an optional "
                f"{letters[0]}/{letters[1]} letter"
            )
        value = float(m["num"])
        if value < 0:
            sign, value = -1.0, -value
    pre, post = m["pre"], m["post"]
    if pre and post:
        raise ValueError(f"{name} {text!r}: hemisphere letter given twice")
    letter = (pre or post or "").upper()
    if letter:
        if letter not in letters:
            raise ValueError(f"{name} {text!r}: hemisphere must be {letters[0]} or {letters[1]}")
        if sign < 0:
            raise ValueError(f"{name} {text!r}: both a minus sign and a hemisphere letter")
        if letter in "SW":
            sign = -1.0
    result = sign * value
    limit = 90.0 if axis == "lat" else 180.0
    if not -limit <= result <= limit:
        raise ValueError(f"{name} {text!r}: out of range [-{limit:g}, {limit:g}]")
    return result


def _check_position(lat_deg: float, lon_deg: float) -> None:
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise ValueError(f"latitude {lat_deg!r}: out of range [-90, 90]")
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 360.0):
        raise ValueError(f"longitude {lon_deg!r}: out of range [-180, 360]")


# --------------------------------------------------------------------------------------------
# Reference azimuth


@dataclass(frozen=True, slots=True)
class LookAngle:
    """Where to point an antenna at a geostationary satellite."""

    azimuth_deg: float  # true azimuth, [0, 360)
    elevation_deg: float  # above the local horizontal (negative: below the horizon)
    range_m: float  # slant range
    skew_deg: float  # polarisation skew (linear feed rotation), positive clockwise seen from behind


def geodetic_to_ecef(
    lat_deg: float, lon_deg: float, alt_m: float = 0.0, a_m: float = WGS84_A_M, f: float = WGS84_F
) -> tuple[float, float, float]:
    """Geodetic latitude, longitude, ellipsoidal height -> Earth-centred, Earth-fixed metres."""
    phi, lam = math.radians(lat_deg), math.radians(lon_deg)
    e2 = f * (2.0 - f)
    sin_phi = math.sin(phi)
    n = a_m / math.sqrt(1.0 - e2 * sin_phi * sin_phi)
    x = (n + alt_m) * math.cos(phi) * math.cos(lam)
    y = (n + alt_m) * math.cos(phi) * math.sin(lam)
    z = (n * (1.0 - e2) + alt_m) * sin_phi
    return x, y, z


def look_angle(
    lat_deg: float,
    lon_deg: float,
    sat_lon_deg: float,
    alt_m: float = 0.0,
    *,
    a_m: float = WGS84_A_M,
    f: float = WGS84_F,
    orbit_radius_m: float = GEO_RADIUS_M,
) -> LookAngle:
    """Topocentric look angle from an observer to a geostationary satellite.

    ``a_m``/``f`` select the ellipsoid (WGS84 by default; ``f=0`` gives a sphere).
    """
    _check_position(lat_deg, lon_deg)
    ox, oy, oz = geodetic_to_ecef(lat_deg, lon_deg, alt_m, a_m, f)
    slam = math.radians(sat_lon_deg)
    dx = orbit_radius_m * math.cos(slam) - ox
    dy = orbit_radius_m * math.sin(slam) - oy
    dz = -oz
    phi, lam = math.radians(lat_deg), math.radians(lon_deg)
    sp, cp, sl, cl = math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)
    east = -sl * dx + cl * dy
    north = -sp * cl * dx - sp * sl * dy + cp * dz
    up = cp * cl * dx + cp * sl * dy + sp * dz
    az = wrap360(math.degrees(math.atan2(east, north)))
    el = math.degrees(math.atan2(up, math.hypot(east, north)))
    rng = math.sqrt(dx * dx + dy * dy + dz * dz)
    # Polarisation skew of a linear feed for a satellite whose polarisation plane contains the
    # Earth's axis (the usual approximation; positive: rotate the feed clockwise facing the
    # satellite).
    dlam = math.radians(wrap180(sat_lon_deg - lon_deg))
    skew = math.degrees(math.atan2(math.sin(dlam), math.tan(phi))) if phi != 0.0 else 90.0
    if skew > 90.0:
        skew -= 180.0
    elif skew < -90.0:
        skew += 180.0
    return LookAngle(az, el, rng, skew)


def geodesic_azimuth(lat_deg: float, lon_deg: float, sat_lon_deg: float) -> float:
    """Initial azimuth of the WGS84 geodesic to the sub-satellite point, by Karney."""
    _check_position(lat_deg, lon_deg)
    g = Geodesic.WGS84.Inverse(lat_deg, lon_deg, 0.0, sat_lon_deg, Geodesic.AZIMUTH)
    return wrap360(float(g["azi1"]))


def vincenty_azimuth(
    lat1_deg: float,
    lon1_deg: float,
    lat2_deg: float,
    lon2_deg: float,
    *,
    a_m: float = WGS84_A_M,
    f: float = WGS84_F,
    tol: float = 1e-12,
    max_iter: int = 200,
) -> float:
    """Initial azimuth of the geodesic from point 1 to point 2, by Vincenty's inverse (1975).

    Raises ConvergenceError where the iteration does not converge (nearly antipodal points)
    and ValueError for coincident points (no direction).
    """
    _check_position(lat1_deg, lon1_deg)
    _check_position(lat2_deg, lon2_deg)
    b_m = a_m * (1.0 - f)
    big_l = math.radians(wrap180(lon2_deg - lon1_deg))
    u1 = math.atan((1.0 - f) * math.tan(math.radians(lat1_deg)))
    u2 = math.atan((1.0 - f) * math.tan(math.radians(lat2_deg)))
    su1, cu1, su2, cu2 = math.sin(u1), math.cos(u1), math.sin(u2), math.cos(u2)
    lam = big_l
    for _ in range(max_iter):
        sl, cl = math.sin(lam), math.cos(lam)
        sin_sigma = math.hypot(cu2 * sl, cu1 * su2 - su1 * cu2 * cl)
        if sin_sigma == 0.0:
            raise ValueError("vincenty: the two points coincide, no azimuth")
        cos_sigma = su1 * su2 + cu1 * cu2 * cl
        sigma = math.atan2(sin_sigma, cos_sigma)
        sin_alpha = cu1 * cu2 * sl / sin_sigma
        cos2_alpha = 1.0 - sin_alpha * sin_alpha
        cos_2sm = cos_sigma - 2.0 * su1 * su2 / cos2_alpha if cos2_alpha != 0.0 else 0.0
        c = f / 16.0 * cos2_alpha * (4.0 + f * (4.0 - 3.0 * cos2_alpha))
        lam_prev = lam
        lam = big_l + (1.0 - c) * f * sin_alpha * (
            sigma + c * sin_sigma * (cos_2sm + c * cos_sigma * (-1.0 + 2.0 * cos_2sm * cos_2sm))
        )
        if abs(lam) > math.pi:
            raise ConvergenceError(
                "vincenty: no convergence (points nearly antipodal); use the geodesic method"
            )
        if abs(lam - lam_prev) < tol:
            break
    else:
        raise ConvergenceError(
            f"vincenty: no convergence in {max_iter} iterations (points nearly antipodal); "
            "use the geodesic method"
        )
    del b_m  # the distance is not needed for the azimuth
    sl, cl = math.sin(lam), math.cos(lam)
    alpha1 = math.atan2(cu2 * sl, cu1 * su2 - su1 * cu2 * cl)
    return wrap360(math.degrees(alpha1))


def sphere_azimuth(lat_deg: float, lon_deg: float, sat_lon_deg: float) -> float:
    """Great-circle initial bearing to the sub-satellite point (0, sat_lon)."""
    _check_position(lat_deg, lon_deg)
    phi = math.radians(lat_deg)
    dlam = math.radians(sat_lon_deg - lon_deg)
    # general bearing formula with the destination latitude 0
    return wrap360(math.degrees(math.atan2(math.sin(dlam), -math.sin(phi) * math.cos(dlam))))


@dataclass(frozen=True, slots=True)
class ReferenceAzimuth:
    azimuth_deg: float
    elevation_deg: float | None  # only the look angle gives one
    method: Method


def reference_azimuth(
    lat_deg: float, lon_deg: float, sat_lon_deg: float, alt_m: float = 0.0, method: Method = "look"
) -> ReferenceAzimuth:
    """True azimuth from the observer to a geostationary slot, by the chosen method."""
    if method == "look":
        la = look_angle(lat_deg, lon_deg, sat_lon_deg, alt_m)
        return ReferenceAzimuth(la.azimuth_deg, la.elevation_deg, method)
    if method == "geodesic":
        return ReferenceAzimuth(geodesic_azimuth(lat_deg, lon_deg, sat_lon_deg), None, method)
    if method == "vincenty":
        return ReferenceAzimuth(vincenty_azimuth(lat_deg, lon_deg, 0.0, sat_lon_deg), None, method)
    if method == "sphere":
        return ReferenceAzimuth(sphere_azimuth(lat_deg, lon_deg, sat_lon_deg), None, method)
    raise ValueError(f"method {method!r}: must be one of {', '.join(METHODS)}")


def expected_elevation(
    lat_deg: float, lon_deg: float, sat_lon_deg: float, alt_m: float = 0.0
) -> float:
    """Elevation of the satellite above the local horizontal (look angle)."""
    return look_angle(lat_deg, lon_deg, sat_lon_deg, alt_m).elevation_deg


def azimuth_and_distance(
    lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float
) -> tuple[float, float]:
    """(initial true azimuth in [0, 360), distance in metres) from one position to another
    along the WGS84 geodesic (Karney)."""
    _check_position(lat1_deg, lon1_deg)
    _check_position(lat2_deg, lon2_deg)
    g = Geodesic.WGS84.Inverse(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    return wrap360(float(g["azi1"])), float(g["s12"])


def horizontal_distance_m(
    lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float
) -> float:
    """Geodesic distance between two positions on WGS84 (Karney), metres."""
    g = Geodesic.WGS84.Inverse(lat1_deg, lon1_deg, lat2_deg, lon2_deg, Geodesic.DISTANCE)
    return float(g["s12"])


def destination(
    lat_deg: float, lon_deg: float, azimuth_deg: float, distance_m: float
) -> tuple[float, float]:
    """Position reached along the WGS84 geodesic (Karney direct problem)."""
    g = Geodesic.WGS84.Direct(lat_deg, lon_deg, azimuth_deg, distance_m)
    return float(g["lat2"]), float(g["lon2"])
