"""The vehicle: where it is and which way its bow points, as a function of simulated time.

A timeline of segments: parked (stationary at a site and heading, one deployment) and driving
(from one pose to the next). Driving between distinct sites follows the WGS84 geodesic with a
smooth speed profile: the truck turns onto the road in the first 15 % of the drive, wanders a
few degrees on the road and turns to its parking heading in the last 15 %. Repositioning at the
same site (``distance_m`` 0) is a slow turn on a small loop that ends where it started.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from geographiclib.geodesic import Geodesic

from app.geodesy import wrap180, wrap360

_TURN_FRACTION = 0.15
_ROAD_WANDER_DEG = 4.0
_ROAD_WANDER_PERIOD_S = 40.0
_LOOP_RADIUS_M = 15.0


@dataclass(frozen=True, slots=True)
class Pose:
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    # attitude (Tait-Bryan heading -> pitch -> roll): bow up and starboard down positive
    pitch_deg: float = 0.0
    roll_deg: float = 0.0


@dataclass(frozen=True, slots=True)
class Parked:
    t0: float
    t1: float  # may be inf
    pose: Pose
    deployment: int
    site: str


@dataclass(frozen=True, slots=True)
class Driving:
    t0: float
    t1: float
    start: Pose
    end: Pose
    to_deployment: int
    distance_m: float
    path_az_deg: float  # initial azimuth of the geodesic start -> end


Segment = Parked | Driving


def _smoother(u: float) -> float:
    """0 -> 0, 1 -> 1 with zero first and second derivatives at both ends."""
    u = min(1.0, max(0.0, u))
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


def _blend_heading(a_deg: float, b_deg: float, u: float) -> float:
    return wrap360(a_deg + wrap180(b_deg - a_deg) * _smoother(u))


def make_drive(t0: float, t1: float, start: Pose, end: Pose, to_deployment: int) -> Driving:
    g = Geodesic.WGS84.Inverse(start.lat_deg, start.lon_deg, end.lat_deg, end.lon_deg)
    return Driving(t0, t1, start, end, to_deployment, float(g["s12"]), wrap360(float(g["azi1"])))


def _drive_pose(d: Driving, t: float) -> Pose:
    u = (t - d.t0) / (d.t1 - d.t0)
    f = _smoother(u)
    alt = d.start.alt_m + (d.end.alt_m - d.start.alt_m) * f
    pitch = d.start.pitch_deg + (d.end.pitch_deg - d.start.pitch_deg) * f
    roll = d.start.roll_deg + (d.end.roll_deg - d.start.roll_deg) * f
    if d.distance_m < 1.0:
        # turning on a small loop: out sideways and back, heading swinging round
        side = _LOOP_RADIUS_M * math.sin(math.pi * f)
        g = Geodesic.WGS84.Direct(
            d.start.lat_deg, d.start.lon_deg, wrap360(d.start.heading_deg + 90.0), side
        )
        heading = _blend_heading(d.start.heading_deg, d.end.heading_deg, u)
        return Pose(float(g["lat2"]), float(g["lon2"]), alt, heading, pitch, roll)
    g = Geodesic.WGS84.Direct(d.start.lat_deg, d.start.lon_deg, d.path_az_deg, d.distance_m * f)
    road = wrap360(
        float(g["azi2"]) + _ROAD_WANDER_DEG * math.sin(2 * math.pi * t / _ROAD_WANDER_PERIOD_S)
    )
    if u < _TURN_FRACTION:
        heading = _blend_heading(d.start.heading_deg, road, u / _TURN_FRACTION)
    elif u > 1.0 - _TURN_FRACTION:
        heading = _blend_heading(
            road, d.end.heading_deg, (u - 1.0 + _TURN_FRACTION) / _TURN_FRACTION
        )
    else:
        heading = road
    return Pose(float(g["lat2"]), float(g["lon2"]), alt, heading, pitch, roll)


class Vehicle:
    """Segments in time order; the last one is open-ended (parked until ``inf`` or a drive)."""

    def __init__(self, segments: list[Segment]) -> None:
        if not segments:
            raise ValueError("a vehicle needs at least one segment")
        self.segments = segments
        self._starts = [s.t0 for s in segments]

    def segment_at(self, t: float) -> Segment:
        i = bisect.bisect_right(self._starts, t) - 1
        return self.segments[max(0, i)]

    def pose(self, t: float) -> Pose:
        s = self.segment_at(t)
        if isinstance(s, Parked):
            return s.pose
        return _drive_pose(s, min(max(t, s.t0), s.t1))

    def velocity(self, t: float) -> tuple[float, float | None]:
        """Speed over ground (m/s) and course over ground (degrees, None when not moving)."""
        s = self.segment_at(t)
        if isinstance(s, Parked):
            return 0.0, None
        a, b = self.pose(max(s.t0, t - 0.25)), self.pose(min(s.t1, t + 0.25))
        dt = min(s.t1, t + 0.25) - max(s.t0, t - 0.25)
        g = Geodesic.WGS84.Inverse(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)
        dist = float(g["s12"])
        if dt <= 0.0 or dist < 1e-3:
            return 0.0, None
        return dist / dt, wrap360(float(g["azi1"]))

    def stationary(self, t: float) -> bool:
        return isinstance(self.segment_at(t), Parked)

    def deployment(self, t: float) -> int | None:
        s = self.segment_at(t)
        return s.deployment if isinstance(s, Parked) else None

    def replace_from(self, t: float, new: list[Segment]) -> None:
        """Cut the timeline at ``t`` and continue with ``new`` (which must start at ``t``)."""
        keep: list[Segment] = []
        for s in self.segments:
            if s.t0 >= t and keep:
                break
            if s.t0 >= t:
                continue
            keep.append(s)
        if keep and isinstance(keep[-1], Parked):
            last = keep[-1]
            keep[-1] = Parked(last.t0, t, last.pose, last.deployment, last.site)
        # a drive cut short keeps its own profile for the past; the new segments take over at t
        self.segments = keep + new
        self._starts = [s.t0 for s in self.segments]
