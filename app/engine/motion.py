"""The motion and deployment part of the engine: position, speed, attitude, where it stands.

Owns the GPS state (the last fix with its ellipsoidal height, speed over ground, the RMC
date), the drift check's anchor (where the vehicle stopped), the motion evidence (when and
which gate last saw motion, whether the vehicle is moving or settling, whether this motion
ended the deployment) and the deployment counter; the attitude (last pitch and roll); the
satellite's expected elevation at the fix (cached). A move seen by the GPS ends the
deployment: windows, results, the evidence baseline and any proposal go, the applied
correction goes stale (``moved``).

A mixin of :class:`app.engine.core.Engine`: what it uses of the other parts is declared at the
end of the class, under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING, Any

from app import geodesy
from app.engine import attitude as _attitude
from app.engine import evidence as _evidence
from app.engine.config import MOVING_GATES, EngineConfig
from app.engine.events import Event
from app.engine.magnetic import Date, VariationSelector
from app.nmea.sentences import GGA, GLL, GNS, RMC, VTG, XDR
from app.satellites import Satellite

if TYPE_CHECKING:
    from app.engine.life import _Applied

_M_PER_DEG_LAT = 111_132.0
_M_PER_DEG_LON_EQ = 111_320.0
_INF = math.inf


class MotionPart:
    """GPS position and speed, motion and settling, deployments, attitude (a part of
    :class:`Engine`)."""

    _fix: tuple[float, float, float, float] | None
    _alt_m: float
    _sog: tuple[float, float] | None
    _rmc_date: Date | None
    _anchor: tuple[float, float, float] | None
    _last_motion_t: float | None
    _last_motion_gate: str | None
    _deployment: int
    _moving: bool
    _relocating: bool
    _pitch: tuple[float, float] | None
    _roll: tuple[float, float] | None
    _elev_cache: tuple[float, float, float, float] | None

    def _init_motion(self) -> None:
        self._fix = None  # (t, lat, lon, alt_m)
        self._alt_m = 0.0
        self._sog = None  # (t, kn)
        self._rmc_date = None
        self._anchor = None  # lat, lon, m per ° lon
        self._last_motion_t = None
        self._last_motion_gate = None
        self._deployment = 0
        self._moving = False  # between motion evidence and the end of settling
        self._relocating = False  # this motion was seen by the GPS (the deployment ended)
        # attitude: last (t, degrees) of each
        self._pitch = None
        self._roll = None
        self._elev_cache = None

    def _height(self, alt_m: float | None, geoid_sep_m: float | None) -> None:
        """Ellipsoidal height = altitude above MSL + geoid separation (each when finite)."""
        if alt_m is not None and -_INF < alt_m < _INF:
            sep = geoid_sep_m if geoid_sep_m is not None and -_INF < geoid_sep_m < _INF else 0.0
            self._alt_m = alt_m + sep

    def _on_gga(self, t: float, s: GGA) -> list[Event]:
        self._height(s.alt_m, s.geoid_sep_m)
        if s.quality <= 0 or s.lat_deg is None or s.lon_deg is None:
            return self._gps_update(t)
        return self._on_fix(t, s.lat_deg, s.lon_deg)

    def _on_rmc(self, t: float, s: RMC) -> list[Event]:
        if s.date is not None:
            self._rmc_date = s.date
        if s.variation_deg is not None and -180.0 <= s.variation_deg <= 180.0:
            self._variation.seen_rmc(t, s.variation_deg)
        if not s.valid:
            return self._gps_update(t)
        events: list[Event] = []
        if s.sog_kn is not None and -_INF < s.sog_kn < _INF:
            self._sog = (t, s.sog_kn)
            if s.sog_kn > self.config.max_sog_kn:
                self._motion(t, "moving_sog", events)
        if s.lat_deg is not None and s.lon_deg is not None:
            events.extend(self._on_fix(t, s.lat_deg, s.lon_deg))
        else:
            self._update(t, events)
        return events

    def _on_gns(self, t: float, s: GNS) -> list[Event]:
        self._height(s.alt_m, s.geoid_sep_m)
        if not s.valid or s.lat_deg is None or s.lon_deg is None:
            return self._gps_update(t)
        return self._on_fix(t, s.lat_deg, s.lon_deg)

    def _on_gll(self, t: float, s: GLL) -> list[Event]:
        if not s.valid or s.lat_deg is None or s.lon_deg is None:
            return self._gps_update(t)
        return self._on_fix(t, s.lat_deg, s.lon_deg)

    def _on_vtg(self, t: float, s: VTG) -> list[Event]:
        events: list[Event] = []
        sog = (
            s.sog_kn
            if s.sog_kn is not None
            else (s.sog_kmh / 1.852 if s.sog_kmh is not None else None)
        )
        if sog is not None and -_INF < sog < _INF:
            self._sog = (t, sog)
            if sog > self.config.max_sog_kn:
                self._motion(t, "moving_sog", events)
        self._update(t, events)
        return events

    def _gps_update(self, t: float) -> list[Event]:
        events: list[Event] = []
        self._update(t, events)
        return events

    def _on_fix(self, t: float, lat: float, lon: float) -> list[Event]:
        events: list[Event] = []
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 360.0):
            return events
        alt = self._alt_m
        self._fix = (t, lat, lon, alt)
        if self._win:
            self._fixq.append((t, lat, lon, alt))
        anchor = self._anchor
        if anchor is None:
            self._anchor = (lat, lon, math.cos(math.radians(lat)) * _M_PER_DEG_LON_EQ)
        else:
            dy = (lat - anchor[0]) * _M_PER_DEG_LAT
            dlon = lon - anchor[1]
            if dlon > 180.0:
                dlon -= 360.0
            elif dlon < -180.0:
                dlon += 360.0
            dx = dlon * anchor[2]
            if dx * dx + dy * dy > self.config.max_drift_m**2:
                self._anchor = (lat, lon, math.cos(math.radians(lat)) * _M_PER_DEG_LON_EQ)
                self._motion(t, "moving_drift", events)
        if self._gate == "no_fix" or self._gate == "fix_stale":
            self._alarm_off(t, "no_fix", events)
        if events or self._moving:  # otherwise a fix changes no derived state
            self._update(t, events)
        return events

    def _fix_position(self) -> tuple[float, float, float] | None:
        fix = self._fix
        return (fix[1], fix[2], fix[3]) if fix is not None else None

    def _settled(self) -> None:
        """The vehicle has stood ``settle_s`` since the last motion evidence. Drift is measured
        from here on: the drift check's last point may be up to ``max_drift_m`` behind the
        stop (it moves on only after each drift), and GPS noise there would look like one."""
        self._moving = False
        self._relocating = False
        self._anchor = None  # the next fix, where the vehicle stands

    def _motion(self, t: float, gate: str, events: list[Event]) -> None:
        """Evidence that the vehicle moves (or, for moving_compass, that the heading changed)."""
        self._count(gate)
        first = not self._moving
        self._moving = True
        self._last_motion_t = t
        self._estimate_due = True  # a new heading (or site): a new estimate once it stands
        self._restart_window()
        self._forget_results()
        self._half_diffs.clear()
        if first or self._gate not in MOVING_GATES:
            self._gate = gate
            self._last_motion_gate = gate
        a = self._applied
        if gate == "moving_compass":
            # the heading changed but the GPS saw no move (yet): the same site, the applied
            # correction stays (stale) and is compared with the next one
            if first and a is not None and a.source != "override" and a.stale is None:
                a.stale = "compass_jump"
            self._ev.compass_changed()
            return
        if self._relocating:
            return  # this motion already ended the deployment
        self._ev.reset()
        # the GPS saw the vehicle move: a new deployment, calibrate afresh
        self._relocating = True
        self._deployment += 1
        self._anchor = None
        self._variation.reset()
        if a is not None and a.source != "override":
            a.stale = "moved"
        self._withdraw(t, "withdrawn: vehicle moved", events)

    def _on_xdr(self, t: float, s: XDR) -> list[Event]:
        pitch, roll = _attitude.attitude_of(s)
        if pitch is None and roll is None:
            return []  # an XDR of other transducers
        if pitch is not None:
            self._pitch = (t, pitch)
        if roll is not None:
            self._roll = (t, roll)
        return []

    def _attitude_at(self, t: float) -> tuple[float, float] | None:
        """(pitch, roll) when both are fresh at t, else None (the vehicle taken as level)."""
        p, r = self._pitch, self._roll
        if p is None or r is None:
            return None
        age = self.config.attitude_max_age_s
        if t - p[0] > age or t - r[0] > age or p[0] > t + age or r[0] > t + age:
            return None
        return p[1], r[1]

    def _attitude_dict(self) -> dict[str, Any] | None:
        p, r = self._pitch, self._roll
        if p is None and r is None:
            return None
        t = self._t if self._t is not None else 0.0
        return {
            "pitch_deg": p[1] if p is not None else None,
            "roll_deg": r[1] if r is not None else None,
            "t_pitch": p[0] if p is not None else None,
            "t_roll": r[0] if r is not None else None,
            "fresh": self._attitude_at(t) is not None,
        }

    def _expected_elevation(self, fix: tuple[float, float, float, float]) -> float:
        """Look-angle elevation at the fix, cached per ~100 m (it changes by ~0.001° there)."""
        c = self._elev_cache
        lat, lon = fix[1], fix[2]
        if c is not None and abs(c[0] - lat) < 1e-3 and abs(c[1] - lon) < 1e-3:
            return c[3]
        el = geodesy.expected_elevation(lat, lon, self.satellite.lon_deg, fix[3])
        self._elev_cache = (lat, lon, self.satellite.lon_deg, el)
        return el

    def _position_dict(self) -> dict[str, Any] | None:
        """The last fix and speed over ground, for the snapshot."""
        fix = self._fix
        if fix is None:
            return None
        return {
            "t": fix[0],
            "lat": fix[1],
            "lon": fix[2],
            "alt_m": fix[3],
            "sog_kn": self._sog[1] if self._sog is not None else None,
        }

    if TYPE_CHECKING:  # of the other parts (they own it)
        _applied: _Applied | None
        _estimate_due: bool
        _ev: _evidence.Evidence
        _fixq: deque[tuple[float, float, float, float]]
        _gate: str | None
        _half_diffs: deque[float]
        _t: float | None
        _variation: VariationSelector
        _win: deque[tuple[float, float, float | None, tuple[float, float, float, float] | None]]
        config: EngineConfig
        satellite: Satellite

        def _alarm_off(self, t: float, key: str, events: list[Event]) -> None: ...
        def _count(self, gate: str) -> None: ...
        def _forget_results(self) -> None: ...
        def _restart_window(self) -> None: ...
        def _update(self, t: float, events: list[Event]) -> None: ...
        def _withdraw(self, t: float, reason: str, events: list[Event]) -> None: ...
