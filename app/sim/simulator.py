"""The simulator: a scenario's vehicle and devices stepped through simulated time.

``Simulator(scenario, seed).step_until(t)`` returns every line the devices send up to time
``t`` as ``(t, channel, sentence)`` (channel: ``compass``, ``gps``, ``acu``), in time order, and
records the ground truth every ``truth_interval_s`` (:meth:`Simulator.take_truth`). Nothing here
sleeps or reads a clock: :mod:`app.sim.serve` paces it in real time, ``satcompass simulate
--log`` runs it flat out. Same scenario, same seed, same calls -> the same lines.

``Simulator.controls`` are the demo's knobs (drive, radar, satellite, the heading fed to the
ACU); they act at the simulator's current time (the ``t`` of the last ``step_until``).

Why one file (for now): the ``Simulator`` (about 350 lines) steps one vehicle's truth and its three
devices' readings from the same state on every tick; split, each part would reach into the
others' state. The fault list, the truth sample and the operator ``Controls`` that drive it
sit beside it. Past 600 lines by one screen.
"""

from __future__ import annotations

import heapq
import math
import random
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from app import satellites
from app.geodesy import look_angle, wrap180, wrap360
from app.nmea import build
from app.nmea.sentences import HDT, Sentence
from app.sim.models import Acu, Compass, Gps, Radar, vehicle_pointing
from app.sim.scenario import Event, Scenario, load_scenario
from app.sim.vehicle import Driving, Parked, Pose, Segment, Vehicle, make_drive

ROLES = ("compass", "gps", "acu")
Line = tuple[float, str, str]

# Used when neither the scenario nor a World Magnetic Model helper gives the declination:
# the WMM2025 value on the Korean east coast for December 2026 (REFERENCES.md).
DEFAULT_DECLINATION_DEG = -9.3
_DRIVE_SPEED_MPS = 8.0
_MIN_DRIVE_S = 20.0
_TURN_IN_PLACE_S = 30.0


def _wmm_declination(scenario: Scenario) -> Callable[[float, float], float] | None:
    """The engine's World Magnetic Model (``app.engine.magnetic.MagneticModel``), if present."""
    try:
        from app.engine.magnetic import MagneticModel
    except ImportError:
        return None
    model = MagneticModel()
    d = scenario.start.date()
    date = (d.year, d.month, d.day)
    site = scenario.deployments[0].site
    if model.declination(site.lat_deg, site.lon_deg, site.alt_m, date) is None:
        return None  # outside the model's validity: use the default rather than guess

    def decl(lat: float, lon: float) -> float:
        v = model.declination(lat, lon, 0.0, date)
        return DEFAULT_DECLINATION_DEG if v is None else v.value_deg

    return decl


def declination_source(scenario: Scenario) -> tuple[Callable[[float, float], float], str]:
    """The declination the simulated world has, and where it comes from.

    The configured ``compass.variation_deg``, else the World Magnetic Model through the engine's
    helper (cached on a 0.01° grid), else :data:`DEFAULT_DECLINATION_DEG`. When the compass
    sends its variation field all the time, or the GPS sends RMC variation, the value is rounded
    to the field's 0.1° so that heading + variation on the wire is exactly the simulated
    compass's true reading (an engine falls back to RMC when the compass field is absent).
    """
    rounded = scenario.compass.variation_field == "always" or scenario.gps.rmc_variation
    if scenario.compass.variation_deg is not None:
        v = scenario.compass.variation_deg
        v = round(v, 1) if rounded else v
        return (lambda lat, lon: v), "configured"
    wmm = _wmm_declination(scenario)
    if wmm is None:
        v = DEFAULT_DECLINATION_DEG
        return (lambda lat, lon: v), "default"
    cache: dict[tuple[int, int], float] = {}

    def cached(lat: float, lon: float) -> float:
        key = (round(lat * 100), round(lon * 100))
        if key not in cache:
            d = wmm(key[0] / 100, key[1] / 100)
            cache[key] = round(d, 1) if rounded else d
        return cache[key]

    return cached, "wmm"


# Fault kinds recorded in Simulator.faults, by action. A fault begins at its event's time (the
# physical change; its first evidence on the wire is the device's next sentence) and ends at
# its end (None: still in force, or a step that stays).
FAULT_OF_ACTION = {
    "lock_loss": "lock_loss",
    "lose_satellite": "lock_loss",
    "blockage": "blockage",
    "wrong_satellite": "wrong_satellite",
    "repoint": "repoint",
    "side_lobe": "side_lobe",
    "gps_loss": "gps_loss",
}


@dataclass(slots=True)
class Fault:
    """A fault's onset and end in simulated time, for time-to-alert (``end_t`` None: open)."""

    kind: str  # lock_loss, blockage, wrong_satellite, repoint, side_lobe, gps_loss,
    # compass_step (a radar stage on or off: the compass reading steps), or a mark's name
    t: float
    end_t: float | None = None
    detail: str = ""

    def active(self, t: float) -> bool:
        return self.t <= t and (self.end_t is None or t < self.end_t)

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "t": self.t, "end_t": self.end_t, "detail": self.detail}


@dataclass(frozen=True, slots=True)
class TruthSample:
    """What really is, at time ``t`` (the simulator's ground truth)."""

    t: float
    heading_deg: float  # true heading of the bow
    correction_deg: float  # wrap180(true heading − noise-free compass heading)
    deviation_deg: float  # δ(magnetic heading)
    disturbance_deg: float  # the radar's step shift
    stationary: bool
    deployment: int | None  # index of the deployment the vehicle is parked at; None driving
    lat_deg: float
    lon_deg: float
    reference_azimuth_deg: float  # look azimuth to the configured satellite, true position
    declination_deg: float
    acu_mode: str
    acu_locked: bool
    acu_sat_id: str
    acu_on_configured: bool
    acu_heading_deg: float | None  # the heading the ACU is using
    gps_fix: bool
    radar: tuple[str, ...]
    pitch_deg: float = 0.0  # the vehicle's attitude: bow up positive
    roll_deg: float = 0.0  # starboard side down positive
    # level − vehicle-frame azimuth of the configured satellite: what an engine that takes the
    # vehicle as level gets its correction wrong by
    tilt_shift_deg: float = 0.0
    # where the antenna really points (it may differ from what the ACU reports: a fault)
    acu_pointing_lon_deg: float | None = None  # longitude of the satellite physically tracked
    acu_reported_lon_deg: float | None = None  # the longitude the ACU reports
    acu_lobe_offset_deg: float = 0.0  # azimuth offset of a side lobe it sits on (0: main lobe)
    compass_noise_deg: float = 0.0  # the noise in the compass's latest reading
    fault: str | None = None  # the latest fault still in force (see Simulator.faults)
    fault_since_t: float | None = None  # when it began

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["radar"] = list(self.radar)
        return d


class Simulator:
    def __init__(
        self,
        scenario: Scenario | str | Path,
        seed: int = 0,
        *,
        truth_interval_s: float = 1.0,
        truth_limit: int = 86_400,
    ) -> None:
        """``scenario``: a :class:`Scenario`, a bundled name or a TOML path. The truth is
        recorded every ``truth_interval_s``; at most ``truth_limit`` samples are kept between
        :meth:`take_truth` calls (the oldest go first)."""
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.seed = seed
        sc = self.scenario
        self.now = 0.0
        self.declination, self.declination_source = declination_source(sc)
        self.vehicle = Vehicle(_plan(sc))
        self.radar = Radar()
        self.compass = Compass(sc.compass, self._rng("compass"), self.radar, self.declination)
        self.gps = Gps(sc.gps, self._rng("gps"), sc.start, self.declination)
        self._acu_heading: float | None = None
        self._acu_heading_until = math.inf
        self.acu = Acu(
            sc.acu,
            self._rng("acu"),
            sc.satellite,
            sc.acu_sat_id,
            sc.start,
            self.vehicle,
            self._heading_fed,
            sc.gps.geoid_sep_m,
        )
        self._rng_ctl = self._rng("controls")
        self._events: list[tuple[float, int, str, Event]] = []
        self._seq = 0
        for ev in sc.events:
            self._push(ev.at_s, ev)
        self._next_deployment = len(sc.deployments)
        self._k = {"compass": 0, "gps": 0, "acu": 0, "truth": 0}
        self.truth_interval_s = truth_interval_s
        self._truth: deque[TruthSample] = deque(maxlen=truth_limit)
        # XDR pitch/roll with every n-th compass sentence (0: none)
        self._attitude_every = (
            max(1, round(sc.compass.rate_hz / sc.compass.attitude_rate_hz))
            if sc.compass.attitude
            else 0
        )
        self.controls = Controls(self)
        self.faults: list[Fault] = []  # every fault's onset (and end), in time order

    def _fault_begin(
        self, kind: str, t: float, detail: str = "", end_t: float | None = None
    ) -> None:
        self.faults.append(Fault(kind, t, end_t, detail))

    def _fault_end(self, kinds: tuple[str, ...], t: float) -> None:
        for f in self.faults:
            if f.kind in kinds and f.end_t is None:
                f.end_t = t

    def _rng(self, name: str) -> random.Random:
        return random.Random(f"satcompass-sim/{self.seed}/{name}")

    # -- time ----------------------------------------------------------------------------

    def _device_t(self, role: str) -> float:
        sc = self.scenario
        phase, rate = {
            "compass": (sc.compass.phase_s, sc.compass.rate_hz),
            "gps": (sc.gps.phase_s, sc.gps.rate_hz),
            "acu": (sc.acu.phase_s, sc.acu.rate_hz),
        }[role]
        return round(phase + self._k[role] / rate, 6)

    def _push(self, t: float, ev: Event) -> None:
        heapq.heappush(self._events, (t, self._seq, ev.action, ev))
        self._seq += 1

    def step_until(self, t: float) -> list[Line]:
        """Every line sent in (now, t], in time order; the simulator's time becomes ``t``."""
        out: list[Line] = []
        while True:
            te = self._events[0][0] if self._events else math.inf
            tt = round(self._k["truth"] * self.truth_interval_s, 6)
            tc, tg, ta = self._device_t("compass"), self._device_t("gps"), self._device_t("acu")
            nxt = min(te, tt, tc, tg, ta)
            if nxt > t:
                break
            self.now = max(self.now, nxt)
            if te == nxt:
                _, _, _, ev = heapq.heappop(self._events)
                self._apply(nxt, ev)
            elif tt == nxt:
                self._truth.append(self.truth(nxt))
                self._k["truth"] += 1
            elif tc == nxt:
                k = self._k["compass"]
                self._k["compass"] += 1
                pose = self.vehicle.pose(nxt)
                out.append((nxt, "compass", self._format(self.compass.sample(nxt, pose))))
                if self._attitude_every and k % self._attitude_every == 0:
                    out.append((nxt, "compass", build.xdr(self.compass.attitude_sample(pose))))
            elif tg == nxt:
                self._k["gps"] += 1
                gga, rmc = self.gps.sample(nxt, self.vehicle)
                out.append((nxt, "gps", build.format_sentence(gga)))
                out.append((nxt, "gps", build.format_sentence(rmc)))
            else:
                self._k["acu"] += 1
                out.append((nxt, "acu", build.format_sentence(self.acu.sample(nxt))))
        self.now = max(self.now, t)
        return out

    def _format(self, value: Sentence) -> str:
        if isinstance(value, HDT):  # a magnetic compass's resolution is 0.1°
            return build.hdt(value.heading_deg, value.talker, decimals=1)
        return build.format_sentence(value)

    def take_truth(self) -> list[TruthSample]:
        """The truth samples recorded since the last call."""
        out = list(self._truth)
        self._truth.clear()
        return out

    def iter_lines(self, duration_s: float, chunk_s: float = 60.0) -> Iterator[Line]:
        """Lines from now to ``now + duration_s``, stepped in chunks (for writing logs)."""
        end = self.now + duration_s
        while self.now < end:
            yield from self.step_until(min(end, self.now + chunk_s))

    # -- truth ---------------------------------------------------------------------------

    def _heading_fed(self) -> float | None:
        if self._acu_heading is not None and self.now <= self._acu_heading_until:
            return self._acu_heading
        return self.compass.last_true_deg

    def truth(self, t: float) -> TruthSample:
        """The ground truth at ``t`` (device state as of the simulator's progress)."""
        pose = self.vehicle.pose(t)
        ct = self.compass.truth(pose)
        self.acu.update(t)
        sc = self.scenario
        look = look_angle(
            pose.lat_deg, pose.lon_deg, sc.satellite.lon_deg, pose.alt_m + sc.gps.geoid_sep_m
        )
        ref = look.azimuth_deg
        rel_level = wrap360(ref - pose.heading_deg)
        rel_vehicle, _ = vehicle_pointing(
            rel_level, look.elevation_deg, pose.pitch_deg, pose.roll_deg
        )
        current = [f for f in self.faults if f.active(t)]
        fault = current[-1] if current else None
        return TruthSample(
            t=t,
            heading_deg=pose.heading_deg,
            correction_deg=ct.correction_deg,
            deviation_deg=ct.deviation_deg,
            disturbance_deg=ct.disturbance_deg,
            stationary=self.vehicle.stationary(t),
            deployment=self.vehicle.deployment(t),
            lat_deg=pose.lat_deg,
            lon_deg=pose.lon_deg,
            reference_azimuth_deg=ref,
            declination_deg=self.declination(pose.lat_deg, pose.lon_deg),
            acu_mode=self.acu.phase,
            acu_locked=self.acu.locked,
            acu_sat_id=self.acu.target_id,
            acu_on_configured=self.acu.on_configured,
            acu_heading_deg=self._heading_fed(),
            gps_fix=self.gps.fix,
            radar=tuple(s for s in ("power", "rotating", "radiating") if s in self.radar.stages),
            pitch_deg=pose.pitch_deg,
            roll_deg=pose.roll_deg,
            tilt_shift_deg=wrap180(rel_level - rel_vehicle),
            acu_pointing_lon_deg=self.acu.physical.lon_deg,
            acu_reported_lon_deg=self.acu.target.lon_deg,
            acu_lobe_offset_deg=self.acu.lobe_offset_deg,
            compass_noise_deg=self.compass.last_noise_deg,
            fault=None if fault is None else fault.kind,
            fault_since_t=None if fault is None else fault.t,
        )

    # -- events --------------------------------------------------------------------------

    def _apply(self, t: float, ev: Event) -> None:
        a = ev.action
        self._record_fault(t, ev)
        if a == "radar_on":
            self.radar.stages.add("power")
            g = self.radar.generation
            rc = self.scenario.radar
            self._push(t + rc.rotate_after_s, Event(t + rc.rotate_after_s, f"_stage:rotating:{g}"))
            self._push(
                t + rc.radiate_after_s, Event(t + rc.radiate_after_s, f"_stage:radiating:{g}")
            )
        elif a.startswith("_stage:"):
            _, stage, gen = a.split(":")
            if int(gen) == self.radar.generation:
                self.radar.stages.add(stage)
        elif a == "radar_off":
            self.radar.stages.clear()
            self.radar.generation += 1
        elif a == "radar_power_on":
            self.radar.stages.add("power")
        elif a == "antenna_rotating":
            self.radar.stages.update(("power", "rotating"))
        elif a == "radiating":
            self.radar.stages.update(("power", "rotating", "radiating"))
        elif a == "gps_loss":
            self.gps.fix = False
            if ev.duration_s is not None:
                self._push(t + ev.duration_s, Event(t + ev.duration_s, "gps_restore"))
        elif a == "gps_restore":
            self.gps.fix = True
        elif a in ("lock_loss", "lose_satellite"):
            self.acu.lock_loss(t, ev.duration_s if a == "lock_loss" else None)
        elif a == "restore_satellite":
            self.acu.restore(t)
            self.acu.clear_faults(t)
            if not self.acu.on_configured:
                self.acu.retarget(t, self.scenario.satellite, self.scenario.acu_sat_id)
        elif a == "blockage":
            self.acu.blockage(t, ev.duration_s or 0.0)
        elif a == "wrong_satellite":
            sat = satellites.resolve(ev.satellite or "")
            self.acu.retarget(t, sat, sat.ids[0] if sat.ids else sat.name)
            if ev.duration_s is not None:
                self._push(t + ev.duration_s, Event(t + ev.duration_s, "_retarget"))
        elif a == "_retarget":
            if not self.acu.on_configured:
                self.acu.retarget(t, self.scenario.satellite, self.scenario.acu_sat_id)
        elif a == "repoint":
            self.acu.repoint(t, satellites.resolve(ev.satellite or ""))
            if ev.duration_s is not None:
                self._push(t + ev.duration_s, Event(t + ev.duration_s, "_clear_pointing"))
        elif a == "side_lobe":
            drop = 4.0 if ev.signal_drop_db is None else ev.signal_drop_db
            self.acu.side_lobe(t, ev.value_deg or 0.0, drop)
            if ev.duration_s is not None:
                self._push(t + ev.duration_s, Event(t + ev.duration_s, "_clear_pointing"))
        elif a == "_clear_pointing":
            self.acu.clear_faults(t)
        elif a == "mark":
            pass  # truth only (recorded above)
        elif a == "acu_heading":
            self._acu_heading = None if ev.value_deg is None else wrap360(ev.value_deg)
            self._acu_heading_until = math.inf
        else:  # pragma: no cover - scenario loading rejects unknown actions
            raise ValueError(f"unknown action {a!r}")

    def _record_fault(self, t: float, ev: Event) -> None:
        """Keep :attr:`faults` up to date with the event about to be applied at ``t``."""
        a = ev.action
        dur = ev.duration_s
        end = None if dur is None else t + dur
        if a in FAULT_OF_ACTION:
            kind = FAULT_OF_ACTION[a]
            if a == "lock_loss" and self.acu.phase != "T":
                return  # no lock to lose
            if a == "wrong_satellite":
                detail = f"tracks {ev.satellite} and reports it"
            elif a == "repoint":
                detail = f"tracks {ev.satellite}, reports {self.acu.target_id}"
            elif a == "side_lobe":
                drop = 4.0 if ev.signal_drop_db is None else ev.signal_drop_db
                detail = f"{ev.value_deg or 0.0:+g}° side lobe, {drop:g} dB lower"
            else:
                detail = ""
            if a == "blockage" and self.acu.phase not in ("T", "S"):
                return
            self._fault_begin(kind, t, detail, end)
        elif a == "mark":
            self._fault_begin(ev.fault or "mark", t, "", end)
        elif a in ("gps_restore",):
            self._fault_end(("gps_loss",), t)
        elif a == "restore_satellite":
            self._fault_end(("lock_loss", "wrong_satellite", "repoint", "side_lobe"), t)
        elif a in ("_retarget", "_clear_pointing"):
            kinds = ("wrong_satellite",) if a == "_retarget" else ("repoint", "side_lobe")
            self._fault_end(kinds, t)
        elif a in ("radar_on", "radar_power_on", "antenna_rotating", "radiating", "radar_off"):
            self._compass_step(t, a)
        elif a.startswith("_stage:"):
            _, stage, gen = a.split(":")
            if int(gen) == self.radar.generation and stage not in self.radar.stages:
                self._compass_step(t, f"radar {stage}")

    def _compass_step(self, t: float, what: str) -> None:
        """A radar stage switching changes the compass's disturbance: a compass step."""
        before = self.radar.disturbance_deg(self.scenario.compass.disturbance_deg)
        stages = set(self.radar.stages)
        if what == "radar_off":
            stages = set()
        elif what in ("radar_on", "radar_power_on"):
            stages.add("power")
        elif what == "antenna_rotating":
            stages.update(("power", "rotating"))
        elif what == "radiating":
            stages.update(("power", "rotating", "radiating"))
        else:
            stages.add(what.split()[-1])
        shifts = self.scenario.compass.disturbance_deg
        after = sum(shifts.get(s, 0.0) for s in stages)
        if abs(after - before) > 1e-9:
            self._fault_begin("compass_step", t, f"{after - before:+.2f}° ({what})")

    def apply_now(self, action: str, **params: Any) -> None:
        """Apply a scenario action (see :data:`app.sim.scenario.ACTIONS`) at the current time."""
        self.step_until(self.now)
        self._apply(self.now, Event(self.now, action, **params))

    # -- driving -------------------------------------------------------------------------

    def drive(
        self,
        heading_deg: float | None,
        distance_m: float,
        bearing_deg: float | None,
        duration_s: float | None,
    ) -> dict[str, Any]:
        t = self.now
        here = self.vehicle.pose(t)
        if heading_deg is None:
            heading_deg = self._rng_ctl.uniform(0.0, 360.0)
        if distance_m > 0.0:
            bearing = here.heading_deg if bearing_deg is None else bearing_deg
            g = _direct(here.lat_deg, here.lon_deg, bearing, distance_m)
            dur = duration_s or max(_MIN_DRIVE_S, distance_m / _DRIVE_SPEED_MPS)
        else:
            g = (here.lat_deg, here.lon_deg)
            dur = duration_s or _TURN_IN_PLACE_S
        end = Pose(g[0], g[1], here.alt_m, wrap360(heading_deg))
        idx = self._next_deployment
        self._next_deployment += 1
        site = f"site {idx}"
        self.vehicle.replace_from(
            t, [make_drive(t, t + dur, here, end, idx), Parked(t + dur, math.inf, end, idx, site)]
        )
        return {
            "deployment": idx,
            "arrive_t": t + dur,
            "lat_deg": end.lat_deg,
            "lon_deg": end.lon_deg,
            "heading_deg": end.heading_deg,
        }

    def set_acu_heading(self, heading_deg: float | None, hold_s: float | None = None) -> None:
        self._acu_heading = None if heading_deg is None else wrap360(heading_deg)
        self._acu_heading_until = math.inf if hold_s is None else self.now + hold_s


def _direct(lat: float, lon: float, az: float, dist: float) -> tuple[float, float]:
    from app.geodesy import destination

    return destination(lat, lon, az, dist)


def _plan(sc: Scenario) -> list[Segment]:
    segs: list[Segment] = []
    t = 0.0
    prev: Pose | None = None
    for i, d in enumerate(sc.deployments):
        pose = Pose(
            d.site.lat_deg, d.site.lon_deg, d.site.alt_m, d.heading_deg, d.pitch_deg, d.roll_deg
        )
        if prev is not None:
            segs.append(make_drive(t, t + d.drive_s, prev, pose, i))
            t += d.drive_s
        segs.append(Parked(t, t + d.stay_s, pose, i, d.site.name))
        t += d.stay_s
        prev = pose
    last = segs[-1]
    if isinstance(last, Parked) and math.isfinite(last.t1):
        # after the plan the vehicle stays where it is (the scenario's duration may be longer)
        segs[-1] = Parked(last.t0, math.inf, last.pose, last.deployment, last.site)
    return segs


class Controls:
    """The demo's knobs (simulate mode only). Each acts at the simulator's current time."""

    def __init__(self, sim: Simulator) -> None:
        self._sim = sim

    def drive_to(
        self,
        heading_deg: float | None = None,
        distance_m: float = 500.0,
        *,
        bearing_deg: float | None = None,
        duration_s: float | None = None,
    ) -> dict[str, Any]:
        """Drive ``distance_m`` (along ``bearing_deg``, default straight ahead), then park at
        ``heading_deg`` (default: a random heading). ``distance_m`` 0 turns at the same site.
        Returns the new deployment's index, arrival time, position and heading."""
        if not (math.isfinite(distance_m) and 0.0 <= distance_m <= 200_000.0):
            raise ValueError(f"distance_m {distance_m!r}: must be in [0, 200000]")
        if heading_deg is not None and not math.isfinite(heading_deg):
            raise ValueError(f"heading_deg {heading_deg!r}: must be finite")
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s >= 1.0):
            raise ValueError(f"duration_s {duration_s!r}: must be at least 1")
        self._sim.step_until(self._sim.now)
        return self._sim.drive(heading_deg, distance_m, bearing_deg, duration_s)

    def radar(self, on: bool) -> None:
        """Power the radar up (power, rotating, radiating in sequence) or down."""
        self._sim.apply_now("radar_on" if on else "radar_off")

    def lose_satellite(self) -> None:
        """The satellite's signal goes (lock lost, then searching) until :meth:`restore_satellite`."""
        self._sim.apply_now("lose_satellite")

    def restore_satellite(self) -> None:
        """The signal is back (and the ACU returns to the configured satellite)."""
        self._sim.apply_now("restore_satellite")

    def set_acu_heading(self, heading_deg: float | None, hold_s: float | None = None) -> None:
        """The heading this system feeds the ACU (None: the raw compass again). With
        ``hold_s`` the value lapses back to the raw compass unless renewed in time."""
        if heading_deg is not None and not math.isfinite(heading_deg):
            raise ValueError(f"heading_deg {heading_deg!r}: must be finite")
        self._sim.set_acu_heading(heading_deg, hold_s)

    def status(self) -> dict[str, Any]:
        """The truth now, plus the scenario, seed and where the declination comes from."""
        sim = self._sim
        d = sim.truth(sim.now).as_dict()
        seg = sim.vehicle.segment_at(sim.now)
        d.update(
            scenario=sim.scenario.name,
            seed=sim.seed,
            declination_source=sim.declination_source,
            driving_until=seg.t1 if isinstance(seg, Driving) else None,
        )
        return d
