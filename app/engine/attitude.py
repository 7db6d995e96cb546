"""Vehicle attitude (pitch, roll) and the antenna's pointing in the local-level frame.

Theory of operation
===================

The ACU reports where the antenna points *relative to the vehicle*: an azimuth measured from
the bow in the deck plane (``az_rel``) and an elevation above the deck. The reference azimuth is
measured in the *local-level* frame (from the bow's horizontal projection, in the horizontal
plane). On a level vehicle the two agree; on a tilted one they do not, by up to about
tilt × tan(elevation) of azimuth: ~0.93° per degree of tilt at Koreasat 5's 43° elevation.

Frames (right-handed, both "forward-right-down"):

    vehicle  x along the bow, y to starboard, z down through the deck (the ACU's pedestal axes,
             assumed fixed to the vehicle: a non-stabilised, vehicle-mounted antenna).
    level    x the bow's horizontal projection, y horizontal to starboard, z down (plumb).

A direction at azimuth α (clockwise from x, towards y) and elevation ε (above the x-y plane):

    v = (cos ε cos α,  cos ε sin α,  −sin ε)

Attitude, as Tait-Bryan angles in the order heading → pitch → roll (the aerospace z-y-x
convention):

    pitch θ   the bow's elevation above the horizontal: positive **bow up**; a rotation about
              the vehicle's starboard (y) axis.
    roll φ    the rotation about the bow (x) axis: positive **starboard side down** (port up).

These are the signs of the XDR attitude sentences of the common marine heading sensors, e.g.
Airmar's ``$YXXDR,A,<pitch>,D,PTCH,A,<roll>,D,ROLL`` ("bow moving up is positive", "roll to
starboard is positive", PB200 / LB150 manuals); a sensor with other signs needs its values
negated before they reach us (docs/engine.md says how to check on site).

The rotation from the vehicle frame to the level frame is

    v_level = R v_vehicle,   R = R_y(θ) · R_x(φ)

          ⎡ cos θ   sin θ sin φ   sin θ cos φ ⎤
      R = ⎢   0        cos φ         −sin φ    ⎥
          ⎣ −sin θ  cos θ sin φ   cos θ cos φ ⎦

with R_x(φ) = [[1, 0, 0], [0, cos φ, −sin φ], [0, sin φ, cos φ]] and
R_y(θ) = [[cos θ, 0, sin θ], [0, 1, 0], [−sin θ, 0, cos θ]]. The level azimuth relative to the
heading is atan2(v_level.y, v_level.x); the level elevation asin(−v_level.z).

The engine knows the antenna's *level* elevation exactly: it points at the satellite, whose
elevation from the GPS position is the look angle. So it solves for the deck elevation ε_d
that the reported azimuth α implies (closed form: the third row of R gives
a cos ε_d + b sin ε_d = sin ε_level with a = sin θ cos α − cos θ sin φ sin α, b = cos θ cos φ,
hence ε_d = asin(sin ε_level / √(a² + b²)) − atan2(a, b)), then rotates (α, ε_d) into the level
frame. The ACU's own elevation reading is used only for the elevation gate, against ε_d. For
small tilts the azimuth shift is, to first order,

    α_level − α ≈ tan ε · (φ cos α + θ sin α)

so it is largest when the tilt axis points at the satellite and vanishes for a target on
the horizon (ε = 0). Without attitude the engine assumes a level vehicle (no correction); its
residual error is then up to tilt × tan ε.

Pure functions of degrees; nothing here keeps state.
"""

from __future__ import annotations

import math
from typing import Final

from app.nmea.sentences import XDR

Vector = tuple[float, float, float]
Matrix = tuple[Vector, Vector, Vector]

PITCH_NAMES: Final = frozenset({"PTCH", "PITCH"})
ROLL_NAMES: Final = frozenset({"ROLL"})
MAX_PITCH_DEG: Final = 90.0
MAX_ROLL_DEG: Final = 180.0
_RAD: Final = math.pi / 180.0


def level_from_vehicle(pitch_deg: float, roll_deg: float) -> Matrix:
    """R = R_y(pitch) · R_x(roll): ``v_level = R v_vehicle`` (see the module docstring)."""
    th, ph = pitch_deg * _RAD, roll_deg * _RAD
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(ph), math.cos(ph)
    return (
        (ct, st * sp, st * cp),
        (0.0, cp, -sp),
        (-st, ct * sp, ct * cp),
    )


def direction(azimuth_deg: float, elevation_deg: float) -> Vector:
    """Unit vector of a direction in a forward-right-down frame."""
    a, e = azimuth_deg * _RAD, elevation_deg * _RAD
    ce = math.cos(e)
    return (ce * math.cos(a), ce * math.sin(a), -math.sin(e))


def angles(v: Vector) -> tuple[float, float]:
    """(azimuth in [0, 360), elevation) of a vector in a forward-right-down frame."""
    x, y, z = v
    az = math.atan2(y, x) / _RAD % 360.0
    el = math.atan2(-z, math.hypot(x, y)) / _RAD
    return (0.0 if az >= 360.0 else az), el


def _apply(m: Matrix, v: Vector) -> Vector:
    return (
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    )


def to_level(
    az_rel_deg: float, el_deck_deg: float, pitch_deg: float, roll_deg: float
) -> tuple[float, float]:
    """A pointing in the vehicle frame (azimuth from the bow in the deck plane, elevation
    above the deck) as (azimuth from the heading in the horizontal plane, elevation above the
    horizon)."""
    return angles(
        _apply(level_from_vehicle(pitch_deg, roll_deg), direction(az_rel_deg, el_deck_deg))
    )


def deck_elevation(
    az_rel_deg: float, el_level_deg: float, pitch_deg: float, roll_deg: float
) -> float | None:
    """The elevation above the deck of the pointing at vehicle azimuth ``az_rel_deg`` whose
    elevation above the horizon is ``el_level_deg``; None when no such pointing exists (a tilt
    too large for that elevation)."""
    th, ph, al = pitch_deg * _RAD, roll_deg * _RAD, az_rel_deg * _RAD
    a = math.sin(th) * math.cos(al) - math.cos(th) * math.sin(ph) * math.sin(al)
    b = math.cos(th) * math.cos(ph)
    r = math.hypot(a, b)
    if r < 1e-12:
        return None
    q = math.sin(el_level_deg * _RAD) / r
    if not -1.0 <= q <= 1.0:
        return None
    return (math.asin(q) - math.atan2(a, b)) / _RAD


def level_pointing(
    az_rel_deg: float, el_level_deg: float, pitch_deg: float, roll_deg: float
) -> tuple[float, float] | None:
    """(level azimuth from the heading, deck elevation) of the antenna pointing at vehicle
    azimuth ``az_rel_deg`` towards a target at ``el_level_deg`` above the horizon; None when
    the tilt makes that impossible."""
    el_deck = deck_elevation(az_rel_deg, el_level_deg, pitch_deg, roll_deg)
    if el_deck is None:
        return None
    az_level, _ = to_level(az_rel_deg, el_deck, pitch_deg, roll_deg)
    return az_level, el_deck


def tilt_shift_first_order(
    az_rel_deg: float, el_deg: float, pitch_deg: float, roll_deg: float
) -> float:
    """α_level − α ≈ tan ε (φ cos α + θ sin α), degrees: the small-tilt approximation."""
    al = az_rel_deg * _RAD
    return math.tan(el_deg * _RAD) * (roll_deg * math.cos(al) + pitch_deg * math.sin(al))


def attitude_of(sentence: XDR) -> tuple[float | None, float | None]:
    """(pitch, roll) in degrees from an XDR sentence: angular-displacement quadruples (type
    ``A``, unit ``D`` or empty) named PTCH/PITCH and ROLL (case-insensitive). A value that is
    missing, not finite or out of range (|pitch| > 90°, |roll| > 180°) is None."""
    pitch: float | None = None
    roll: float | None = None
    for kind, value, unit, name in sentence.measurements:
        if kind != "A" or unit not in ("D", "") or value is None or not math.isfinite(value):
            continue
        key = name.strip().upper()
        if key in PITCH_NAMES and abs(value) <= MAX_PITCH_DEG:
            pitch = float(value)
        elif key in ROLL_NAMES and abs(value) <= MAX_ROLL_DEG:
            roll = float(value)
    return pitch, roll


__all__ = [
    "PITCH_NAMES",
    "ROLL_NAMES",
    "angles",
    "attitude_of",
    "deck_elevation",
    "direction",
    "level_from_vehicle",
    "level_pointing",
    "tilt_shift_first_order",
    "to_level",
]
