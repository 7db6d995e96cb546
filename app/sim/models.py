"""Device models: what the compass, the GPS receiver and the ACU would send, given the truth.

Each model is driven by simulated time passed in and its own seeded ``random.Random``, so a
scenario with a seed always produces the same sentences. Sign conventions (also in
docs/simulator.md):

- compass error        e(t) = δ(h_mag) + disturbance(t) + noise; the compass reads h + e
- true correction      Δ = wrap180(h − compass) = −(δ(h_mag) + disturbance)  (noise-free)
- ACU relative azimuth = wrap360(look azimuth to the satellite it tracks − h) + noise, seen in
                         the vehicle frame when the vehicle is tilted (:func:`vehicle_pointing`)
- ACU absolute azimuth = wrap360(heading fed to the ACU + relative azimuth)

where h is the true heading, h_mag = h − declination the magnetic heading, and δ the compass's
heading-dependent deviation A + B sin h + C cos h + D sin 2h + E cos 2h.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timedelta

from app.geodesy import look_angle, wrap180, wrap360
from app.nmea.sentences import GGA, HDG, HDT, PSATS, RMC, XDR, AcuMode
from app.satellites import Satellite
from app.sim.scenario import RADAR_STAGES, AcuConfig, CompassConfig, GpsConfig
from app.sim.vehicle import Pose, Vehicle

_M_PER_DEG_LAT = 111_132.0
_KN_PER_MPS = 1.0 / 0.514444


def vehicle_pointing(
    az_level_deg: float, el_level_deg: float, pitch_deg: float, roll_deg: float
) -> tuple[float, float]:
    """A direction given in the local-level frame (azimuth from the bow's horizontal
    projection, elevation above the horizon) as the vehicle-mounted antenna sees it (azimuth
    from the bow in the deck plane, elevation above the deck).

    Frames forward-right-down; the vehicle is turned from level by pitch θ (about the
    starboard axis, bow up positive) and then roll φ (about the bow axis, starboard down
    positive), so a vehicle vector goes to level as R_y(θ) R_x(φ). Here the inverse: undo the
    pitch, then the roll. (Written on its own: the engine's app/engine/attitude.py goes the
    other way, and the tests check the two against each other.)
    """
    a, e = math.radians(az_level_deg), math.radians(el_level_deg)
    x, y, z = math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), -math.sin(e)
    th, ph = math.radians(pitch_deg), math.radians(roll_deg)
    x, z = x * math.cos(th) - z * math.sin(th), x * math.sin(th) + z * math.cos(th)
    y, z = y * math.cos(ph) + z * math.sin(ph), -y * math.sin(ph) + z * math.cos(ph)
    az = math.degrees(math.atan2(y, x)) % 360.0
    return (0.0 if az >= 360.0 else az), math.degrees(math.atan2(-z, math.hypot(x, y)))


def deviation_deg(coeffs: tuple[float, float, float, float, float], heading_deg: float) -> float:
    """δ(h) = A + B sin h + C cos h + D sin 2h + E cos 2h."""
    a, b, c, d, e = coeffs
    h = math.radians(heading_deg)
    return a + b * math.sin(h) + c * math.cos(h) + d * math.sin(2 * h) + e * math.cos(2 * h)


class Radar:
    """Which radar stages are on: ``power``, ``rotating``, ``radiating``."""

    def __init__(self) -> None:
        self.stages: set[str] = set()
        self.generation = 0  # bumped by radar_off, so a pending power-up sequence is dropped

    def disturbance_deg(self, shifts: dict[str, float]) -> float:
        return sum((shifts.get(s, 0.0) for s in RADAR_STAGES if s in self.stages), 0.0)


# --------------------------------------------------------------------------------------------
# Compass


@dataclass(frozen=True, slots=True)
class CompassTruth:
    deviation_deg: float
    disturbance_deg: float
    correction_deg: float  # wrap180(h − noise-free compass) = −(deviation + disturbance)


class Compass:
    def __init__(
        self,
        cfg: CompassConfig,
        rng: random.Random,
        radar: Radar,
        declination: Callable[[float, float], float],
    ) -> None:
        self.cfg = cfg
        self.rng = rng
        self.radar = radar
        self.declination = declination
        self.last_true_deg: float | None = None  # last reading, true-referenced (what ACU gets)
        self._var_present = cfg.variation_field != "never"
        self._var_toggle_t = 0.0 if cfg.variation_field == "flicker" else math.inf
        # correlated noise (noise_tau_s > 0): the Gauss-Markov state, started in its
        # stationary distribution
        self._gm_deg = rng.gauss(0.0, cfg.noise_deg) if cfg.noise_tau_s > 0 else 0.0
        self._gm_t: float | None = None
        self.last_noise_deg = 0.0  # the noise in the last reading (truth, for scoring)

    def truth(self, pose: Pose) -> CompassTruth:
        decl = self.declination(pose.lat_deg, pose.lon_deg)
        mag = wrap360(pose.heading_deg - decl)
        dev = deviation_deg(self.cfg.deviation, mag)
        f3, g3 = self.cfg.deviation3
        if f3 or g3:
            dev += f3 * math.sin(math.radians(3.0 * mag)) + g3 * math.cos(math.radians(3.0 * mag))
        dist = self.radar.disturbance_deg(self.cfg.disturbance_deg)
        return CompassTruth(dev, dist, wrap180(-(dev + dist)))

    def _variation_present(self, t: float) -> bool:
        while t >= self._var_toggle_t:
            self._var_present = not self._var_present
            mean = self.cfg.flicker_on_s if self._var_present else self.cfg.flicker_off_s
            self._var_toggle_t += mean * self.rng.uniform(0.5, 1.5)
        return self._var_present

    def _noise(self, t: float) -> float:
        cfg = self.cfg
        if cfg.noise_deg <= 0:
            return 0.0
        if cfg.noise_tau_s <= 0:
            return self.rng.gauss(0.0, cfg.noise_deg)
        # first-order Gauss-Markov: x' = a x + √(1 − a²) w, a = exp(−dt/τ); stationary σ
        dt = 1.0 / cfg.rate_hz if self._gm_t is None else max(0.0, t - self._gm_t)
        self._gm_t = t
        a = math.exp(-dt / cfg.noise_tau_s)
        self._gm_deg = a * self._gm_deg + math.sqrt(max(0.0, 1.0 - a * a)) * self.rng.gauss(
            0.0, cfg.noise_deg
        )
        return self._gm_deg

    def sample(self, t: float, pose: Pose) -> HDG | HDT:
        truth = self.truth(pose)
        noise = self._noise(t)
        self.last_noise_deg = noise
        reading = wrap360(pose.heading_deg - truth.correction_deg + noise)
        self.last_true_deg = reading
        if self.cfg.sentence == "HDT":
            return HDT(self.cfg.talker, reading)
        decl = self.declination(pose.lat_deg, pose.lon_deg)
        variation = decl if self._variation_present(t) else None
        return HDG(self.cfg.talker, wrap360(reading - decl), 0.0, variation)

    def attitude_sample(self, pose: Pose) -> XDR:
        """Pitch and roll as the compass's XDR sends them (0.1° resolution, some noise)."""
        n = self.cfg.attitude_noise_deg

        def noisy(v: float) -> float:
            return round(v + (self.rng.gauss(0.0, n) if n > 0 else 0.0), 1) + 0.0

        return XDR(
            self.cfg.talker,
            (
                ("A", noisy(pose.pitch_deg), "D", self.cfg.pitch_name),
                ("A", noisy(pose.roll_deg), "D", "ROLL"),
            ),
        )


# --------------------------------------------------------------------------------------------
# GPS


class Gps:
    def __init__(
        self,
        cfg: GpsConfig,
        rng: random.Random,
        start: datetime,
        declination: Callable[[float, float], float],
    ) -> None:
        self.cfg = cfg
        self.rng = rng
        self.start = start
        self.declination = declination
        self.fix = True
        self._north_m = rng.gauss(0.0, cfg.noise_m)
        self._east_m = rng.gauss(0.0, cfg.noise_m)
        self._up_m = rng.gauss(0.0, cfg.noise_m * 1.5)
        self._last_t: float | None = None

    def _advance_noise(self, t: float) -> None:
        dt = 1.0 / self.cfg.rate_hz if self._last_t is None else max(0.0, t - self._last_t)
        self._last_t = t
        a = math.exp(-dt / self.cfg.noise_tau_s)
        k = math.sqrt(max(0.0, 1.0 - a * a))
        s = self.cfg.noise_m
        self._north_m = a * self._north_m + k * self.rng.gauss(0.0, s)
        self._east_m = a * self._east_m + k * self.rng.gauss(0.0, s)
        self._up_m = a * self._up_m + k * self.rng.gauss(0.0, s * 1.5)

    def sample(self, t: float, vehicle: Vehicle) -> tuple[GGA, RMC]:
        self._advance_noise(t)
        when = self.start + timedelta(seconds=t)
        tod = when.hour * 3600 + when.minute * 60 + when.second + when.microsecond / 1e6
        date = (when.year, when.month, when.day)
        c = self.cfg
        if not self.fix:
            gga = GGA(c.talker, tod, None, None, 0, self.rng.randint(0, 3), None, None, None)
            rmc = RMC(c.talker, tod, False, None, None, None, None, date, None, "N")
            return gga, rmc
        pose = vehicle.pose(t)
        lat = pose.lat_deg + self._north_m / _M_PER_DEG_LAT
        lon = pose.lon_deg + self._east_m / (_M_PER_DEG_LAT * math.cos(math.radians(pose.lat_deg)))
        speed_mps, cog = vehicle.velocity(t)
        if speed_mps > 0.0:
            sog = speed_mps * _KN_PER_MPS + self.rng.gauss(0.0, 0.05)
            sog = max(0.0, sog)
        else:
            sog = abs(self.rng.gauss(0.0, 0.05))
            cog = None
        sats = max(4, c.satellites + self.rng.choice((-1, 0, 0, 1)))
        hdop = round(max(0.5, c.hdop + self.rng.gauss(0.0, 0.05)), 1)
        gga = GGA(c.talker, tod, lat, lon, 1, sats, hdop, pose.alt_m + self._up_m, c.geoid_sep_m)
        variation = self.declination(pose.lat_deg, pose.lon_deg) if c.rmc_variation else None
        rmc = RMC(c.talker, tod, True, lat, lon, sog, cog, date, variation, "A")
        return gga, rmc


# --------------------------------------------------------------------------------------------
# ACU

_SEARCH_SWEEP_DEG = 12.0
_SEARCH_PERIOD_S = 9.0


class Acu:
    """The satellite antenna's controller.

    Phases (the ``mode`` letter of ``$PSATS``): ``W`` stowed while the vehicle moves; ``I``
    initialising for ``init_s`` after it stops; ``S`` searching (pointing wanders, no lock);
    ``T`` tracking (locked, unless the tuner lost lock); ``B`` blocked. The search starts where
    the ACU believes the satellite is (from the heading it is fed), so a wrong heading makes
    the search longer (``search_s_per_deg``). A signal outage (lock loss, lost satellite) keeps
    the tracking antenna unlocked for ``lock_hold_s``, then searching until the signal is back.
    """

    def __init__(
        self,
        cfg: AcuConfig,
        rng: random.Random,
        configured: Satellite,
        sat_id: str,
        start: datetime,
        vehicle: Vehicle,
        heading_fed: Callable[[], float | None],
        ellipsoid_offset_m: float,
    ) -> None:
        self.cfg = cfg
        self.rng = rng
        self.configured = configured
        self.configured_id = sat_id
        self.start = start
        self.vehicle = vehicle
        self.heading_fed = heading_fed  # the heading the system (or raw compass) feeds the ACU
        self.ellipsoid_offset_m = ellipsoid_offset_m  # geoid separation: MSL -> ellipsoid
        self.target: Satellite = configured  # the slot the ACU believes it tracks (reports)
        self.target_id: str = sat_id
        # faults: the antenna really tracks another satellite (repoint) while reporting the
        # target's id and longitude; or it sits on a side lobe, this far off in azimuth
        self.pointing_sat: Satellite | None = None
        self.lobe_offset_deg = 0.0
        self.lobe_drop_db = 0.0
        self.phase: AcuMode = "I"
        self.locked = False
        self.phase_start = 0.0
        self.phase_end: float | None = cfg.init_s
        self.outage_until = -math.inf  # no signal from the satellite until then (inf: lost)
        self._search_from_deg = 0.0
        self._search_el_deg = 0.0
        self._last_rel_deg = 0.0
        self._last_el_deg = 90.0
        if not vehicle.stationary(0.0):
            self.phase, self.phase_end = "W", None

    # -- physics -------------------------------------------------------------------------

    def _look(self, t: float, sat: Satellite) -> tuple[float, float, Pose]:
        pose = self.vehicle.pose(t)
        la = look_angle(
            pose.lat_deg, pose.lon_deg, sat.lon_deg, pose.alt_m + self.ellipsoid_offset_m
        )
        return la.azimuth_deg, la.elevation_deg, pose

    @property
    def physical(self) -> Satellite:
        """The satellite the antenna really points at (the target, unless re-pointed)."""
        return self.pointing_sat if self.pointing_sat is not None else self.target

    def true_relative_deg(self, t: float) -> float:
        """Where the antenna points relative to the bow, as the (vehicle-mounted) antenna
        sees it: at the satellite it physically tracks, plus a side lobe's offset."""
        az, el, pose = self._look(t, self.physical)
        if not (pose.pitch_deg or pose.roll_deg):
            return wrap360(az - pose.heading_deg + self.lobe_offset_deg)
        rel, _ = vehicle_pointing(wrap360(az - pose.heading_deg), el, pose.pitch_deg, pose.roll_deg)
        return wrap360(rel + self.lobe_offset_deg)

    @property
    def on_configured(self) -> bool:
        """The antenna's main lobe is on the configured satellite (what it reports aside)."""
        return self.physical == self.configured and self.lobe_offset_deg == 0.0

    # -- phase machine -------------------------------------------------------------------

    def _enter(self, t: float, phase: AcuMode, duration: float | None) -> None:
        self.phase, self.phase_start = phase, t
        self.phase_end = None if duration is None else t + duration
        self.locked = phase == "T"
        if phase == "S":
            az, el, pose = self._look(t, self.target)
            fed = self.heading_fed()
            believed = pose.heading_deg if fed is None else fed
            self._search_from_deg = wrap360(az - believed)
            self._search_el_deg = el

    def _search_s(self, t: float, base: float) -> float:
        fed = self.heading_fed()
        err = 0.0 if fed is None else abs(wrap180(fed - self.vehicle.pose(t).heading_deg))
        return (base + self.cfg.search_s_per_deg * err) * self.rng.uniform(0.8, 1.2)

    def _next_internal(self) -> float | None:
        times = [] if self.phase_end is None else [self.phase_end]
        if self.phase == "T" and not self.locked and math.isfinite(self.outage_until):
            times.append(self.outage_until)
        return min(times) if times else None

    def update(self, t: float) -> None:
        """Advance the phase machine to time ``t``."""
        moving = not self.vehicle.stationary(t)
        if moving and self.phase != "W":
            self._enter(max(self.phase_start, self.vehicle.segment_at(t).t0), "W", None)
        elif not moving and self.phase == "W":
            self._enter(self.vehicle.segment_at(t).t0, "I", self.cfg.init_s)
        while (nxt := self._next_internal()) is not None and nxt <= t:
            if self.phase == "T" and not self.locked and self.outage_until <= nxt:
                self.locked, self.phase_end = True, None  # the signal came back in time
            elif self.phase == "I":
                self._enter(nxt, "S", self._search_s(nxt, self.cfg.search_s))
            elif self.phase == "B" or (self.phase == "T" and not self.locked):
                self._enter(nxt, "S", self._search_s(nxt, self.cfg.reacquire_s))
            elif self.phase == "S":
                if self.outage_until > nxt:  # nothing to lock on yet
                    self.phase_end = (
                        self.outage_until + self._search_s(nxt, self.cfg.reacquire_s)
                        if math.isfinite(self.outage_until)
                        else None
                    )
                else:
                    self._enter(nxt, "T", None)
            else:
                self.phase_end = None

    # -- events --------------------------------------------------------------------------

    def lock_loss(self, t: float, duration_s: float | None) -> None:
        """The signal is gone for ``duration_s`` (None: until :meth:`restore`)."""
        self.update(t)
        self.outage_until = math.inf if duration_s is None else t + duration_s
        if self.phase == "T":
            self.locked = False
            self.phase_end = t + self.cfg.lock_hold_s

    def restore(self, t: float) -> None:
        """The signal is back (after :meth:`lock_loss` without a duration)."""
        self.update(t)
        self.outage_until = min(self.outage_until, t)
        if self.phase == "S" and self.phase_end is None:
            self.phase_end = t + self._search_s(t, self.cfg.reacquire_s)
        elif self.phase == "T" and not self.locked:
            self.locked, self.phase_end = True, None

    def blockage(self, t: float, duration_s: float) -> None:
        self.update(t)
        if self.phase in ("T", "S"):
            self._enter(t, "B", duration_s)
            self.outage_until = max(self.outage_until, t + duration_s)

    def repoint(self, t: float, sat: Satellite) -> None:
        """The antenna jumps to ``sat`` and tracks it, locked, while the ACU goes on reporting
        the target's id and longitude (a fault of the ACU's satellite table or its tracking)."""
        self.update(t)
        self.pointing_sat = sat

    def side_lobe(self, t: float, offset_deg: float, drop_db: float) -> None:
        """The antenna slips ``offset_deg`` in azimuth onto a side lobe and keeps its lock,
        the signal ``drop_db`` lower."""
        self.update(t)
        self.lobe_offset_deg, self.lobe_drop_db = offset_deg, drop_db

    def clear_faults(self, t: float) -> bool:
        """Back on the main lobe of the target; True when there was a fault to clear."""
        self.update(t)
        had = self.pointing_sat is not None or self.lobe_offset_deg != 0.0
        self.pointing_sat, self.lobe_offset_deg, self.lobe_drop_db = None, 0.0, 0.0
        return had

    def retarget(self, t: float, sat: Satellite, sat_id: str) -> None:
        """Point at another slot (a wrong one, or back to the configured one)."""
        self.update(t)
        self.target, self.target_id = sat, sat_id
        self.pointing_sat, self.lobe_offset_deg, self.lobe_drop_db = None, 0.0, 0.0
        if self.phase in ("T", "S"):
            self._enter(t, "S", self._search_s(t, self.cfg.reacquire_s))

    # -- output --------------------------------------------------------------------------

    def sample(self, t: float) -> PSATS:
        self.update(t)
        cfg = self.cfg
        when = self.start + timedelta(seconds=t)
        tod = when.hour * 3600 + when.minute * 60 + when.second + when.microsecond / 1e6
        fed = self.heading_fed()
        rel: float
        el: float
        signal: float | None
        if self.phase in ("W", "I"):  # stowed: pointing along the bow, elevation up
            rel, el = 0.0, 90.0
            signal = None if self.phase == "W" else 0.0
        elif self.phase == "B":
            rel, el = self._last_rel_deg, self._last_el_deg
            signal = round(max(0.0, 4.0 + self.rng.gauss(0.0, 1.0)), 1)
        elif self.phase == "S":
            # a sweep around where it believes the satellite is, narrowing onto it
            true_rel = self.true_relative_deg(t)
            age = t - self.phase_start
            span = (self.phase_end - self.phase_start) if self.phase_end is not None else 60.0
            p = min(1.0, age / span) if span > 0 else 1.0
            if self.outage_until > t:
                p = 0.0
            centre = self._search_from_deg + wrap180(true_rel - self._search_from_deg) * p
            amp = _SEARCH_SWEEP_DEG * (1.0 - p) + 2.0
            wave = math.sin(2 * math.pi * age / _SEARCH_PERIOD_S)
            rel = wrap360(centre + amp * wave + self.rng.gauss(0.0, 0.3))
            el = self._search_el_deg + 2.0 * math.cos(2 * math.pi * age / _SEARCH_PERIOD_S)
            signal = round(max(0.0, 18.0 + self.rng.gauss(0.0, 4.0)), 1)
        else:  # T
            az, elev, pose = self._look(t, self.physical)
            noise = self.rng.gauss(0.0, cfg.pointing_noise_deg) if cfg.pointing_noise_deg else 0.0
            if cfg.spike_probability and self.rng.random() < cfg.spike_probability:
                noise += self.rng.choice((-1.0, 1.0)) * self.rng.uniform(0.5, 1.0) * cfg.spike_deg
            rel = az - pose.heading_deg
            if pose.pitch_deg or pose.roll_deg:
                # the pedestal is fixed to the vehicle: azimuth in the deck plane, elevation
                # above the deck
                rel, elev = vehicle_pointing(wrap360(rel), elev, pose.pitch_deg, pose.roll_deg)
            rel = wrap360(rel + self.lobe_offset_deg + noise)
            el = elev
            if cfg.elevation_noise_deg:
                el += self.rng.gauss(0.0, cfg.elevation_noise_deg)
            level = cfg.signal_locked - self.lobe_drop_db if self.locked else 20.0
            signal = round(level + self.rng.gauss(0.0, 1.0), 1)
        self._last_rel_deg, self._last_el_deg = rel, el
        report_true = cfg.report_az_true and fed is not None
        return PSATS(
            time_s=tod,
            mode=self.phase,
            locked=self.locked,
            sat_id=self.target_id or None,
            sat_lon_deg=self.target.lon_deg,
            az_rel_deg=rel if cfg.report_az_rel else None,
            az_true_deg=wrap360(fed + rel) if report_true and fed is not None else None,
            hdg_used_deg=fed if report_true else None,
            el_deg=el,
            signal=signal,
        )
