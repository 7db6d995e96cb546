"""Geodesy core: angles, degree parsing, and the four reference-azimuth methods.

Reference values and where they come from:
- Vincenty (1975) / Geoscience Australia's worked example, Flinders Peak to Buninyong on the
  GRS80/WGS84 ellipsoid: forward azimuth 306°52'05.37". (GRS80 and WGS84 differ in f by ~1e-11;
  the azimuth is the same to the quoted 0.01".)
- pymap3d (an independent pure-Python implementation: `ecef2aer` for the topocentric look angle,
  `vincenty.vdist` for Vincenty's inverse).
- pyproj / PROJ (C implementation of Karney's geodesic algorithms) for the geodesic azimuth.
- The textbook spherical-Earth look angle to a geostationary satellite
  (az = 180° + atan2(tan Δλ, sin φ) in the northern hemisphere, Δλ = site − satellite longitude, el = atan((cos γ − R/r)/sin γ)
  with cos γ = cos φ cos Δλ), for the look angle computed with flattening 0.
"""

from __future__ import annotations

import math

import pymap3d
import pymap3d.vincenty
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pyproj import Geod

from app import geodesy
from app.geodesy import (
    ConvergenceError,
    circular_mean,
    circular_spread,
    look_angle,
    parse_degrees,
    reference_azimuth,
    wrap180,
    wrap360,
)

PROJ = Geod(ellps="WGS84")

# Sites over Korea (and one far away) with the Koreasat 5 slot.
SITES = [
    (37.5, 129.1, 113.0),  # east coast, Samcheok
    (35.1, 129.04, 113.0),  # Busan
    (37.75, 126.48, 113.0),  # Ganghwa, west coast
    (33.25, 126.56, 113.0),  # Jeju
    (38.6, 128.35, 113.0),  # Goseong
    (-33.9, 18.4, 0.0),  # Cape Town, a satellite due north
    (51.5, -0.1, -30.0),  # London to a slot at 30°W
]


def angdiff(a: float, b: float) -> float:
    return abs(wrap180(a - b))


# ----------------------------------------------------------------------------- angles


@pytest.mark.parametrize(
    ("x", "w360", "w180"),
    [
        (0.0, 0.0, 0.0),
        (360.0, 0.0, 0.0),
        (-0.0, 0.0, 0.0),
        (180.0, 180.0, 180.0),
        (-180.0, 180.0, 180.0),
        (540.0, 180.0, 180.0),
        (-1e-15, 0.0, 0.0),
        (359.5, 359.5, -0.5),
        (-90.0, 270.0, -90.0),
        (725.25, 5.25, 5.25),
    ],
)
def test_wrap_examples(x: float, w360: float, w180: float) -> None:
    assert wrap360(x) == pytest.approx(w360, abs=1e-12)
    assert wrap180(x) == pytest.approx(w180, abs=1e-12)


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(finite)
def test_wrap_ranges(x: float) -> None:
    assert 0.0 <= wrap360(x) < 360.0
    assert -180.0 < wrap180(x) <= 180.0
    # the wrapped angle names the same direction
    assert math.isclose(math.cos(math.radians(wrap360(x))), math.cos(math.radians(x)), abs_tol=1e-6)


def test_circular_mean_across_north() -> None:
    assert circular_mean([359.0, 1.0]) == pytest.approx(0.0, abs=1e-9) or circular_mean(
        [359.0, 1.0]
    ) == pytest.approx(360.0, abs=1e-9)
    assert circular_mean([350.0, 10.0, 0.0]) % 360.0 == pytest.approx(0.0, abs=1e-9)
    assert circular_mean([90.0, 90.2, 89.8]) == pytest.approx(90.0, abs=1e-9)
    assert circular_spread([359.8, 0.1, 0.3]) == pytest.approx(0.3, abs=0.05)


def test_circular_mean_refuses_undefined() -> None:
    with pytest.raises(ValueError, match="no angles"):
        circular_mean([])
    with pytest.raises(ValueError, match="cancel"):
        circular_mean([0.0, 180.0])


angle_lists = st.lists(st.floats(min_value=-20.0, max_value=20.0), min_size=1, max_size=30)


@given(angle_lists, st.floats(min_value=0.0, max_value=360.0), st.floats(0.0, 360.0))
def test_circular_mean_equivariant_under_rotation(
    offsets: list[float], centre: float, rotation: float
) -> None:
    angles = [centre + o for o in offsets]
    m = circular_mean(angles)
    rotated = circular_mean([a + rotation for a in angles])
    assert angdiff(rotated, m + rotation) < 1e-7
    # spread is rotation invariant and bounds every sample
    s = circular_spread(angles)
    assert circular_spread([a + rotation for a in angles]) == pytest.approx(s, abs=1e-7)
    assert all(angdiff(a, m) <= s + 1e-9 for a in angles)


# ----------------------------------------------------------------------------- parsing


@pytest.mark.parametrize(
    ("text", "axis", "value"),
    [
        ("37.5", "lat", 37.5),
        ("-12.5", "lat", -12.5),
        ("+12.5", "lat", 12.5),
        (".5", "lat", 0.5),
        ("37.5N", "lat", 37.5),
        ("37.5 S", "lat", -37.5),
        ("S37.5", "lat", -37.5),
        ("37-30-00", "lat", 37.5),
        ("37-30-00N", "lat", 37.5),
        ("37-30-00s", "lat", -37.5),
        ("-37-30-00", "lat", -37.5),
        ("129-06-36.5E", "lon", 129 + 6 / 60 + 36.5 / 3600),
        ("W 122-15-30.5", "lon", -(122 + 15 / 60 + 30.5 / 3600)),
        ("180", "lon", 180.0),
        ("-180", "lon", -180.0),
        ("90-00-00N", "lat", 90.0),
        ("0-0-0", "lon", 0.0),
        ("  113.0  ", "lon", 113.0),
    ],
)
def test_parse_degrees_accepts(text: str, axis: geodesy.Axis, value: float) -> None:
    assert parse_degrees(text, axis) == pytest.approx(value, abs=1e-12)


@pytest.mark.parametrize(
    ("text", "axis", "message"),
    [
        ("", "lat", "empty"),
        ("   ", "lon", "empty"),
        ("91", "lat", "out of range"),
        ("90-00-01N", "lat", "out of range"),
        ("180.0001", "lon", "out of range"),
        ("37-60-00", "lat", "minutes"),
        ("37-30-60", "lat", "seconds"),
        ("37.5E", "lat", "hemisphere must be N or S"),
        ("129N", "lon", "hemisphere must be E or W"),
        ("-37.5S", "lat", "minus sign and a hemisphere"),
        ("N37.5S", "lat", "twice"),
        ("37°30'", "lat", "not decimal degrees"),
        ("abc", "lon", "not decimal degrees"),
        ("37-30", "lat", "not decimal degrees"),
        ("1e3", "lon", "not decimal degrees"),
        ("nan", "lat", "not decimal degrees"),
        ("37--30-00", "lat", "not decimal degrees"),
    ],
)
def test_parse_degrees_rejects(text: str, axis: geodesy.Axis, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_degrees(text, axis)


# ----------------------------------------------------------------------------- azimuths


def test_vincenty_flinders_peak_to_buninyong() -> None:
    lat1 = -(37 + 57 / 60 + 3.72030 / 3600)
    lon1 = 144 + 25 / 60 + 29.52440 / 3600
    lat2 = -(37 + 39 / 60 + 10.15610 / 3600)
    lon2 = 143 + 55 / 60 + 35.38390 / 3600
    expected = 306 + 52 / 60 + 5.37 / 3600
    assert geodesy.vincenty_azimuth(lat1, lon1, lat2, lon2) == pytest.approx(
        expected, abs=0.01 / 3600
    )


@pytest.mark.parametrize(("lat", "lon", "sat_lon"), SITES)
def test_look_angle_matches_pymap3d(lat: float, lon: float, sat_lon: float) -> None:
    for alt in (0.0, 150.0):
        la = look_angle(lat, lon, sat_lon, alt)
        r = geodesy.GEO_RADIUS_M
        x, y = r * math.cos(math.radians(sat_lon)), r * math.sin(math.radians(sat_lon))
        az, el, rng = pymap3d.ecef2aer(x, y, 0.0, lat, lon, alt)
        assert angdiff(la.azimuth_deg, float(az)) < 1e-6
        assert la.elevation_deg == pytest.approx(float(el), abs=1e-6)
        assert la.range_m == pytest.approx(float(rng), rel=1e-9)


@pytest.mark.parametrize(("lat", "lon", "sat_lon"), SITES)
def test_geodesic_matches_proj(lat: float, lon: float, sat_lon: float) -> None:
    az, _, _ = PROJ.inv(lon, lat, sat_lon, 0.0)
    assert angdiff(geodesy.geodesic_azimuth(lat, lon, sat_lon), az) < 1e-6


@pytest.mark.parametrize(("lat", "lon", "sat_lon"), SITES)
def test_vincenty_matches_pymap3d(lat: float, lon: float, sat_lon: float) -> None:
    _, az = pymap3d.vincenty.vdist(lat, lon, 0.0, sat_lon)
    assert angdiff(geodesy.vincenty_azimuth(lat, lon, 0.0, sat_lon), float(az)) < 1e-6


@pytest.mark.parametrize(("lat", "lon", "sat_lon"), SITES)
def test_sphere_matches_great_circle_on_a_sphere(lat: float, lon: float, sat_lon: float) -> None:
    # Karney's algorithm on a sphere (f = 0) gives the great-circle bearing independently.
    sphere = Geod(a=6_371_000.0, f=0.0)
    az, _, _ = sphere.inv(lon, lat, sat_lon, 0.0)
    assert angdiff(geodesy.sphere_azimuth(lat, lon, sat_lon), az) < 1e-9


@pytest.mark.parametrize(("lat", "lon", "sat_lon"), [s for s in SITES if s[0] > 0])
def test_spherical_look_angle_matches_textbook(lat: float, lon: float, sat_lon: float) -> None:
    la = look_angle(lat, lon, sat_lon, f=0.0)
    phi, dlam = math.radians(lat), math.radians(lon - sat_lon)  # site minus satellite
    az = wrap360(180.0 + math.degrees(math.atan2(math.tan(dlam), math.sin(phi))))
    cos_g = math.cos(phi) * math.cos(dlam)
    sin_g = math.sqrt(1.0 - cos_g * cos_g)
    el = math.degrees(math.atan((cos_g - geodesy.WGS84_A_M / geodesy.GEO_RADIUS_M) / sin_g))
    assert angdiff(la.azimuth_deg, az) < 1e-9
    assert la.elevation_deg == pytest.approx(el, abs=1e-9)


def test_korea_method_differences_as_published() -> None:
    """Over Korea the geodesic to the sub-satellite point differs from the sphere by about
    0.1° (the published finding), and the look angle sits close to the sphere (our analysis)."""
    lat, lon = 37.5, 129.1
    look = reference_azimuth(lat, lon, 113.0, method="look").azimuth_deg
    geo = reference_azimuth(lat, lon, 113.0, method="geodesic").azimuth_deg
    vin = reference_azimuth(lat, lon, 113.0, method="vincenty").azimuth_deg
    sph = reference_azimuth(lat, lon, 113.0, method="sphere").azimuth_deg
    assert angdiff(geo, vin) < 1e-6
    assert 0.08 < angdiff(geo, sph) < 0.15
    assert 0.07 < angdiff(geo, look) < 0.12
    assert angdiff(look, sph) < 0.05


def test_reference_azimuth_elevation_only_for_look() -> None:
    assert reference_azimuth(37.5, 129.1, 113.0).elevation_deg == pytest.approx(43.37, abs=0.01)
    for m in ("geodesic", "vincenty", "sphere"):
        assert reference_azimuth(37.5, 129.1, 113.0, method=m).elevation_deg is None  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="method"):
        reference_azimuth(37.5, 129.1, 113.0, method="flat")  # type: ignore[arg-type]


def test_vincenty_refuses_near_antipodal() -> None:
    # Observer near the antipode of the sub-satellite point: Vincenty's iteration fails.
    with pytest.raises(ConvergenceError, match="antipodal"):
        geodesy.vincenty_azimuth(0.5, 179.7, 0.0, 0.0)
    with pytest.raises(ValueError, match="coincide"):
        geodesy.vincenty_azimuth(0.0, 113.0, 0.0, 113.0)


def test_positions_out_of_range_are_refused() -> None:
    with pytest.raises(ValueError, match="latitude"):
        look_angle(91.0, 0.0, 113.0)
    with pytest.raises(ValueError, match="longitude"):
        geodesy.geodesic_azimuth(0.0, float("nan"), 113.0)


lats = st.floats(min_value=-80.0, max_value=80.0)
lons = st.floats(min_value=-180.0, max_value=180.0)


@settings(max_examples=300)
@given(lats, lons, lons)
def test_vincenty_agrees_with_karney_wherever_it_converges(
    lat: float, lon: float, sat_lon: float
) -> None:
    # within about a metre of the sub-satellite point the azimuth is ill-conditioned (the two
    # methods' sub-millimetre differences turn into 1e-6° there): not a place a vehicle can be
    # told to point anywhere, since the satellite is at the zenith
    assume(angdiff(lon, sat_lon) > 1e-5 or abs(lat) > 1e-5)
    try:
        v = geodesy.vincenty_azimuth(lat, lon, 0.0, sat_lon)
    except ConvergenceError:
        # only near-antipodal pairs may fail
        assert angdiff(lon, sat_lon + 180.0) < 2.0 and abs(lat) < 2.0
        return
    except ValueError:
        return
    k = geodesy.geodesic_azimuth(lat, lon, sat_lon)
    # on the equator towards a point on the equator the azimuth is 90/270 either way
    assert angdiff(v, k) < 1e-6


@given(lats, lons, st.floats(min_value=-60.0, max_value=60.0))
def test_look_angle_on_a_sphere_is_the_great_circle_bearing(
    lat: float, dlon: float, sat_offset: float
) -> None:
    sat_lon = wrap180(dlon + sat_offset)
    assume(abs(lat) > 1e-3 or abs(sat_offset) > 1e-3)
    la = look_angle(lat, dlon, sat_lon, f=0.0)
    assert angdiff(la.azimuth_deg, geodesy.sphere_azimuth(lat, dlon, sat_lon)) < 1e-6


@given(lats, lons, st.floats(min_value=-70.0, max_value=70.0))
def test_look_azimuth_sits_between_the_satellite_and_equator(
    lat: float, lon: float, sat_offset: float
) -> None:
    """Symmetry: mirroring the site across the equator mirrors the azimuth about east-west."""
    assume(abs(lat) > 1e-3)
    sat_lon = wrap180(lon + sat_offset)
    north = look_angle(lat, lon, sat_lon).azimuth_deg
    south = look_angle(-lat, lon, sat_lon).azimuth_deg
    assert angdiff(north, 180.0 - south) < 1e-7
