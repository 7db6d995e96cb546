"""Attitude: the antenna's pointing rotated from the vehicle frame into the local-level frame.

The reference rotation here is built independently of app/engine/attitude.py: with unit
quaternions (numpy only, no scipy), composing "pitch about the vehicle's starboard axis, then
roll about its bow axis" as intrinsic rotations, and rotating vectors by q v q*.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine import attitude
from app.nmea.parse import parse
from app.nmea.sentences import XDR
from app.sim.models import vehicle_pointing


def _quat(axis: tuple[float, float, float], angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg) / 2.0
    x, y, z = axis
    return np.array([math.cos(a), x * math.sin(a), y * math.sin(a), z * math.sin(a)])


def _qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    qv = np.concatenate(([0.0], v))
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return _qmul(_qmul(q, qv), conj)[1:]


def _reference_level(az: float, el: float, pitch: float, roll: float) -> tuple[float, float]:
    """Vehicle-frame pointing -> level frame. Axes forward-right-down. The vehicle is the level
    frame turned by pitch about y (bow up positive), then by roll about the *new* x axis
    (starboard down positive): intrinsic y-x, i.e. q = q_pitch ⊗ q_roll."""
    q = _qmul(_quat((0.0, 1.0, 0.0), pitch), _quat((1.0, 0.0, 0.0), roll))
    e, a = math.radians(el), math.radians(az)
    v = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), -math.sin(e)])
    w = _rotate(q, v)
    return math.degrees(math.atan2(w[1], w[0])) % 360.0, math.degrees(math.asin(-w[2]))


def _d(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_the_sign_conventions_are_the_physical_ones() -> None:
    # bow up: a pointing straight ahead at the horizon of the deck looks up at the pitch angle
    assert attitude.to_level(0.0, 0.0, 5.0, 0.0) == pytest.approx((0.0, 5.0))
    # starboard down: a pointing to starboard along the deck looks down by the roll angle
    az, el = attitude.to_level(90.0, 0.0, 0.0, 5.0)
    assert az == pytest.approx(90.0) and el == pytest.approx(-5.0)
    # bow up, antenna to starboard at 43°: its top leans aft, the level azimuth grows
    shift = attitude.level_pointing(90.0, 43.0, 1.0, 0.0)
    assert shift is not None and 0.9 < shift[0] - 90.0 < 0.95


@pytest.mark.parametrize("seed", range(4))
def test_rotation_matches_an_independent_quaternion_rotation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(250):
        az, el = rng.uniform(0, 360), rng.uniform(5, 80)
        pitch, roll = rng.uniform(-15, 15), rng.uniform(-15, 15)
        got = attitude.to_level(az, el, pitch, roll)
        ref = _reference_level(az, el, pitch, roll)
        worst = max(worst, _d(got[0], ref[0]), abs(got[1] - ref[1]))
        # the matrix itself is a rotation
        m = np.array(attitude.level_from_vehicle(pitch, roll))
        assert np.allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0)
    assert worst < 1e-9


def test_deck_elevation_inverts_the_rotation() -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        az, el_deck = rng.uniform(0, 360), rng.uniform(5, 80)
        pitch, roll = rng.uniform(-10, 10), rng.uniform(-10, 10)
        az_level, el_level = _reference_level(az, el_deck, pitch, roll)
        got = attitude.level_pointing(az, el_level, pitch, roll)
        assert got is not None
        assert got[1] == pytest.approx(el_deck, abs=1e-9)
        assert _d(got[0], az_level) < 1e-9


def test_the_simulator_rotation_is_the_inverse_of_the_engine_one() -> None:
    rng = np.random.default_rng(11)
    for _ in range(300):
        az, el = rng.uniform(0, 360), rng.uniform(5, 80)
        pitch, roll = rng.uniform(-10, 10), rng.uniform(-10, 10)
        az_v, el_v = vehicle_pointing(az, el, pitch, roll)
        back = attitude.to_level(az_v, el_v, pitch, roll)
        assert _d(back[0], az) < 1e-9 and back[1] == pytest.approx(el, abs=1e-9)


def test_the_shift_is_about_tilt_times_tan_elevation() -> None:
    """At 43° elevation a 1° tilt across the line of sight moves the azimuth by ~0.93°; the
    first-order formula tan ε (φ cos α + θ sin α) holds to a few thousandths at 2°."""
    el = 43.0
    table = []
    for tilt in (0.5, 1.0, 2.0, 3.0):
        got = attitude.level_pointing(90.0, el, tilt, 0.0)  # tilt axis towards the satellite
        assert got is not None
        shift = got[0] - 90.0
        table.append((tilt, shift))
        assert shift == pytest.approx(tilt * math.tan(math.radians(el)), rel=0.02)
    for az in range(0, 360, 15):
        got = attitude.level_pointing(float(az), el, 2.0, -1.5)
        assert got is not None
        approx = attitude.tilt_shift_first_order(float(az), el, 2.0, -1.5)
        assert abs((got[0] - az + 180.0) % 360.0 - 180.0 - approx) < 0.06
    # a tilt about the line of sight's perpendicular changes the elevation, not the azimuth
    got = attitude.level_pointing(0.0, el, 2.0, 0.0)
    assert (
        got is not None and _d(got[0], 0.0) < 1e-9 and got[1] == pytest.approx(el - 2.0, abs=0.01)
    )


def test_xdr_attitude_names_and_bad_values() -> None:
    s = parse("$IIXDR,A,1.2,D,PTCH,A,-0.5,D,ROLL*" + _cs("IIXDR,A,1.2,D,PTCH,A,-0.5,D,ROLL"))
    assert isinstance(s, XDR)
    assert attitude.attitude_of(s) == (1.2, -0.5)
    assert attitude.attitude_of(XDR("II", (("A", 2.0, "D", "pitch"),))) == (2.0, None)
    assert attitude.attitude_of(XDR("II", (("A", 2.0, "", "Roll"),))) == (None, 2.0)
    # wrong type, wrong unit, missing, out of range, not finite, other transducers
    bad = XDR(
        "II",
        (
            ("C", 2.0, "C", "PTCH"),
            ("A", 2.0, "R", "ROLL"),
            ("A", None, "D", "PTCH"),
            ("A", 95.0, "D", "PITCH"),
            ("A", math.nan, "D", "ROLL"),
            ("P", 1.013, "B", "BARO"),
        ),
    )
    assert attitude.attitude_of(bad) == (None, None)


def test_impossible_geometry_is_none() -> None:
    # tilted 60° in pitch and in roll, no pointing at 45° from the bow reaches 60° elevation
    assert attitude.deck_elevation(45.0, 60.0, 60.0, 60.0) is None
    assert attitude.level_pointing(45.0, 60.0, 60.0, 60.0) is None


def _cs(body: str) -> str:
    x = 0
    for ch in body.encode():
        x ^= ch
    return f"{x:02X}"
