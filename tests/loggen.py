"""An independent generator of recorded logs with known truth, for the engine and replay tests.

A scenario is a list of deployments (a site, a true heading, how long the vehicle stands there,
what the ACU does) joined by drives. The generator writes what the three devices would send:

- compass at 10 Hz: HDT (true), or HDG / HDM (magnetic: true heading minus the declination, the
  HDG variation field present, absent, or flickering like a compass's "variation lifetime"),
  with a heading-dependent compass error ``deviation(h)``, noise, and optional steps;
- GPS at 1 Hz: GGA + RMC (position noise in metres, speed over ground, date, variation);
- ACU at 1 Hz: ``$PSATS`` (initialising, searching, tracking without lock, tracking locked),
  the antenna azimuth relative to the bow = look azimuth to the satellite it tracks − true
  heading, with noise, tenths rounding and optional spikes; its elevation; its satellite id.

The look angle is computed here on its own (vector form, WGS84), not with ``app.geodesy``, so
the tests check the engine against an independent reference. Sentences are formatted here too;
only the checksum comes from ``app.nmea.build.sentence``. Every line is also given as a typed
value (from the same rounded numbers), so engine tests can run without the text codec.

Truth per deployment: the true heading, and the correction the engine should find:
``correction = true heading − compass true reading = −(deviation(h) + steps)`` (for magnetic
compasses relative to the true declination; the HDG field may carry another value, see
``Truth.variation_field_deg``).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

from app.engine import (
    AlarmRaised,
    CorrectionApplied,
    CorrectionProposed,
    Engine,
    Event,
    HeadingOutput,
)
from app.nmea.build import sentence
from app.nmea.sentences import GGA, HDG, HDM, HDT, PSATS, RMC, ParseResult

_E = TypeVar("_E")

UNIX_2026_12_01 = 1_796_083_200.0  # 2026-12-01T00:00:00Z

_A = 6_378_137.0
_F = 1.0 / 298.257223563
_GEO_R = 42_164_170.0


def look(lat: float, lon: float, alt_m: float, sat_lon: float) -> tuple[float, float]:
    """(azimuth, elevation) from an observer to a geostationary slot: WGS84 observer, satellite
    at GEO radius on the equator, the line of sight projected on the local east/north/up."""
    e2 = _F * (2.0 - _F)
    p, lam = math.radians(lat), math.radians(lon)
    n = _A / math.sqrt(1.0 - e2 * math.sin(p) ** 2)
    obs = (
        (n + alt_m) * math.cos(p) * math.cos(lam),
        (n + alt_m) * math.cos(p) * math.sin(lam),
        (n * (1.0 - e2) + alt_m) * math.sin(p),
    )
    s = math.radians(sat_lon)
    los = (_GEO_R * math.cos(s) - obs[0], _GEO_R * math.sin(s) - obs[1], -obs[2])
    east_v = (-math.sin(lam), math.cos(lam), 0.0)
    north_v = (-math.sin(p) * math.cos(lam), -math.sin(p) * math.sin(lam), math.cos(p))
    up_v = (math.cos(p) * math.cos(lam), math.cos(p) * math.sin(lam), math.sin(p))

    def dot(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    e, nn, u = dot(los, east_v), dot(los, north_v), dot(los, up_v)
    return math.degrees(math.atan2(e, nn)) % 360.0, math.degrees(math.atan2(u, math.hypot(e, nn)))


def wmm_declination(lat: float, lon: float, date: tuple[int, int, int]) -> float:
    import wmm

    m = wmm.wmm_calc()
    m.setup_env(lat, lon, 0.0, unit="km")
    m.setup_time(*date)
    return float(m.get_Bdec()[0])


def _w360(a: float) -> float:
    return a % 360.0


def _w180(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


# --------------------------------------------------------------------------------------------
# Scenario


@dataclass
class AcuTarget:
    """What the ACU tracks and what it says about it."""

    sat_lon: float = 113.0  # where the antenna actually points
    report_id: str | None = "KS5"
    report_lon: float | None = 113.0
    report_el: bool = True


@dataclass
class Deployment:
    lat: float
    lon: float
    heading_deg: float  # true heading while parked
    duration_s: float = 150.0
    alt_m: float = 20.0  # above mean sea level
    acu_search_at: float = 3.0  # seconds after the stop
    acu_track_at: float = 15.0
    acu_lock_at: float = 20.0
    acu: AcuTarget = field(default_factory=AcuTarget)
    lock_drops: list[tuple[float, float]] = field(default_factory=list)  # (from, to) after stop
    compass_steps: list[tuple[float, float]] = field(default_factory=list)  # (at, delta deg)
    gps_silent: list[tuple[float, float]] = field(default_factory=list)
    # ACU samples at these seconds after the stop (within half a sample) carry a pointing spike
    # of +spike_deg (the scenario's), whatever spike_prob says
    pointing_spikes: list[float] = field(default_factory=list)
    # faults of the antenna with the lock kept, at seconds after the stop: from then on it
    # tracks the satellite at that longitude (still reporting its target's id and longitude),
    # its pointing is off by delta (a side lobe), its signal level is this
    swaps: list[tuple[float, float]] = field(default_factory=list)  # (at, actual sat lon)
    pointing_steps: list[tuple[float, float]] = field(default_factory=list)  # (at, delta)
    signal_steps: list[tuple[float, float]] = field(default_factory=list)  # (at, level)


@dataclass
class Scenario:
    deployments: list[Deployment]
    drive_s: float = 40.0
    t0: float = UNIX_2026_12_01
    date: tuple[int, int, int] = (2026, 12, 1)  # calendar date of t0 (for RMC)
    compass_kind: Literal["HDT", "HDG", "HDM"] = "HDT"
    hdg_variation: Literal["always", "never", "flicker"] = "always"
    variation_field_deg: float | None = None  # what the HDG field carries; None: WMM rounded
    rmc_variation: bool = False
    deviation: Callable[[float], float] = lambda h: 3.0
    compass_noise_deg: float = 0.08
    # a slow sinusoidal compass wander on top of the noise (a sensor beside a rotating antenna):
    # amplitude (degrees) and period (seconds); it averages out, it is no step
    compass_wave: tuple[float, float] = (0.0, 20.0)
    compass_decimals: int = 1
    pointing_noise_deg: float = 0.03
    spike_prob: float = 0.0
    spike_deg: float = 2.0
    gps_noise_m: float = 0.8
    elevation_noise_deg: float = 0.05
    corrupt_prob: float = 0.0
    acu_tracks_while_driving: bool = False
    drive_speed_kn: float | None = None  # None: whatever covers the distance in drive_s
    gps_rmc: bool = True
    round_values: bool = True  # False: typed values keep full precision (property tests)
    seed: int = 1
    compass_hz: float = 10.0
    acu_hz: float = 1.0
    gps_hz: float = 1.0


@dataclass(frozen=True)
class Truth:
    t_stop: float  # the vehicle stops here
    t_leave: float  # and drives off here
    lat: float
    lon: float
    heading_deg: float
    correction_deg: float  # before any compass step
    steps: tuple[tuple[float, float], ...]  # (absolute t, correction after it)
    declination_deg: float  # true (WMM) declination at the site
    variation_field_deg: float | None  # what the HDG field carries, if any

    def correction_at(self, t: float) -> float:
        c = self.correction_deg
        for ts, cs in self.steps:
            if t >= ts:
                c = cs
        return c


@dataclass
class Log:
    lines: list[str]  # "<t> <channel> <sentence>"
    records: list[tuple[float, str, ParseResult | None]]  # typed twin (None: corrupted line)
    truth: list[Truth]
    drives: list[tuple[float, float]]  # (start, end) of each drive
    unlocked_times: list[float]  # times of ACU samples that were not tracking+locked

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


# --------------------------------------------------------------------------------------------
# Formatting (independent of app.nmea.build's builders)


def _ew(v: float | None, decimals: int = 1) -> str:
    if v is None:
        return ","
    return f"{abs(v):.{decimals}f},{'E' if v >= 0 else 'W'}"


def _latlon(lat: float, lon: float) -> tuple[str, str, float, float]:
    """NMEA ddmm.mmmmm / dddmm.mmmmm fields, and the values they encode."""
    out = []
    vals = []
    for v, width, pos, neg in ((lat, 2, "N", "S"), (lon, 3, "E", "W")):
        a = abs(v)
        d = int(a)
        m = round((a - d) * 60.0, 5)
        if m >= 60.0:
            d, m = d + 1, 0.0
        out.append(f"{d:0{width}d}{m:08.5f},{pos if v >= 0 else neg}")
        vals.append((d + m / 60.0) * (1 if v >= 0 else -1))
    return out[0], out[1], vals[0], vals[1]


def _hms(t: float) -> tuple[str, float]:
    s = t % 86400.0
    s = round(s, 2)
    h = int(s // 3600)
    m = int((s - h * 3600) // 60)
    sec = s - h * 3600 - m * 60
    return f"{h:02d}{m:02d}{sec:05.2f}", s


# --------------------------------------------------------------------------------------------
# Generation


def generate(sc: Scenario) -> Log:
    rng = random.Random(sc.seed)
    events: list[tuple[float, int, str, str, ParseResult]] = []
    truth: list[Truth] = []
    drives: list[tuple[float, float]] = []
    unlocked: list[float] = []

    # timeline: deployment 0 starts at t0 (already parked), then drive, deployment 1, ...
    segs: list[tuple[str, float, float, int]] = []  # (kind, start, end, index)
    t = sc.t0
    for i, d in enumerate(sc.deployments):
        if i > 0:
            segs.append(("drive", t, t + sc.drive_s, i))
            drives.append((t, t + sc.drive_s))
            t += sc.drive_s
        segs.append(("park", t, t + d.duration_s, i))
        t += d.duration_s
    t_end = t

    decl_cache: dict[tuple[float, float], float] = {}

    def declination(lat: float, lon: float) -> float:
        key = (round(lat, 2), round(lon, 2))
        if key not in decl_cache:
            decl_cache[key] = wmm_declination(key[0], key[1], sc.date)
        return decl_cache[key]

    def state(tt: float) -> tuple[str, int, float, float, float, float, float]:
        """(kind, index, lat, lon, true heading, sog_kn, seconds since stop)."""
        for kind, a, b, i in segs:
            if a <= tt < b or (kind == "park" and tt >= b and i == len(sc.deployments) - 1):
                d = sc.deployments[i]
                if kind == "park":
                    return kind, i, d.lat, d.lon, d.heading_deg, 0.0, tt - a
                p = sc.deployments[i - 1]
                f = (tt - a) / (b - a)
                lat = p.lat + (d.lat - p.lat) * f
                lon = p.lon + (d.lon - p.lon) * f
                dist = math.hypot(
                    (d.lat - p.lat) * 111_132.0,
                    (d.lon - p.lon) * 111_320.0 * math.cos(math.radians(p.lat)),
                )
                sog = (
                    sc.drive_speed_kn
                    if sc.drive_speed_kn is not None
                    else (dist / (b - a) / 0.514444)
                )
                h = p.heading_deg + _w180(d.heading_deg - p.heading_deg) * f
                return kind, i, lat, lon, _w360(h), sog, -1.0
        raise AssertionError(tt)

    def compass_error(i: int, since: float, h: float) -> float:
        err = sc.deviation(h)
        if since >= 0.0:
            for at, delta in sc.deployments[i].compass_steps:
                if since >= at:
                    err += delta
        return err

    seq = 0

    def rnd(v: float, decimals: int) -> float:
        return round(v, decimals) if sc.round_values else v

    def emit(tt: float, channel: str, body: str, value: ParseResult) -> None:
        nonlocal seq
        seq += 1
        events.append((tt, seq, channel, sentence(body), value))

    # compass
    n = int((t_end - sc.t0) * sc.compass_hz)
    flick = 0
    for k in range(n):
        tt = sc.t0 + k / sc.compass_hz
        kind, i, lat, lon, h, _, since = state(tt)
        wave = sc.compass_wave[0] * math.sin(2.0 * math.pi * tt / sc.compass_wave[1])
        error = compass_error(i, since, h) + wave
        reading = _w360(h + error + rng.gauss(0.0, sc.compass_noise_deg))
        dec = sc.compass_decimals
        if sc.compass_kind == "HDT":
            v = rnd(reading, dec) % 360.0
            emit(tt, "compass", f"HCHDT,{v:.{dec}f},T", HDT("HC", v))
            continue
        decl = declination(lat, lon)
        mag = rnd(_w360(reading - decl), dec) % 360.0
        if sc.compass_kind == "HDM":
            emit(tt, "compass", f"HCHDM,{mag:.{dec}f},M", HDM("HC", mag))
            continue
        field_v = sc.variation_field_deg if sc.variation_field_deg is not None else round(decl, 1)
        present = sc.hdg_variation == "always" or (
            sc.hdg_variation == "flicker" and (flick % 250) < 50  # 5 s on, 20 s off
        )
        flick += 1
        var = round(field_v, 1) if present else None
        emit(
            tt,
            "compass",
            f"IIHDG,{mag:.{dec}f},0.0,E,{_ew(var)}",
            HDG("II", mag, 0.0, var),
        )

    # gps
    n = int((t_end - sc.t0) * sc.gps_hz)
    for k in range(n):
        tt = sc.t0 + k / sc.gps_hz
        kind, i, lat, lon, h, sog, since = state(tt)
        if kind == "park" and any(a <= since < b for a, b in sc.deployments[i].gps_silent):
            continue
        d = sc.deployments[i]
        nlat = lat + rng.gauss(0.0, sc.gps_noise_m) / 111_132.0
        nlon = lon + rng.gauss(0.0, sc.gps_noise_m) / (111_320.0 * math.cos(math.radians(lat)))
        flat, flon, vlat, vlon = _latlon(nlat, nlon)
        hms, tod = _hms(tt)
        alt = d.alt_m
        emit(
            tt,
            "gps",
            f"GPGGA,{hms},{flat},{flon},1,09,0.9,{alt:.1f},M,25.0,M,,",
            GGA("GP", tod, vlat, vlon, 1, 9, 0.9, alt, 25.0),
        )
        if sc.gps_rmc:
            day = sc.date
            ddmmyy = f"{day[2]:02d}{day[1]:02d}{day[0] % 100:02d}"
            sog_r = round(sog, 1)
            cog = round(h, 1) % 360.0
            var_v = round(declination(lat, lon), 1) if sc.rmc_variation else None
            emit(
                tt,
                "gps",
                f"GPRMC,{hms},A,{flat},{flon},{sog_r:.1f},{cog:.1f},{ddmmyy},{_ew(var_v)},A",
                RMC("GP", tod, True, vlat, vlon, sog_r, cog, day, var_v, "A"),
            )

    # acu
    n = int((t_end - sc.t0) * sc.acu_hz)
    for k in range(n):
        tt = sc.t0 + k / sc.acu_hz + 0.05  # a little after the compass sample
        kind, i, lat, lon, h, _, since = state(tt)
        d = sc.deployments[i]
        tgt = d.acu
        if kind == "drive":
            mode, lock = ("T", True) if sc.acu_tracks_while_driving else ("S", False)
        elif since < d.acu_search_at:
            mode, lock = "I", False
        elif since < d.acu_track_at:
            mode, lock = "S", False
        elif since < d.acu_lock_at:
            mode, lock = "T", False
        else:
            mode, lock = "T", True
            if any(a <= since < b for a, b in d.lock_drops):
                lock = False
        sat_lon = tgt.sat_lon
        for at, slon in d.swaps:
            if kind == "park" and since >= at:
                sat_lon = slon
        az, el = look(lat, lon, d.alt_m + 25.0, sat_lon)
        if kind == "park":
            az += sum(delta for at, delta in d.pointing_steps if since >= at)
        if mode == "T":
            rel = _w360(az - h + rng.gauss(0.0, sc.pointing_noise_deg))
            if sc.spike_prob and rng.random() < sc.spike_prob:
                rel = _w360(rel + rng.choice((-1.0, 1.0)) * sc.spike_deg)
            if any(abs(since - at) < 0.5 / sc.acu_hz for at in d.pointing_spikes):
                rel = _w360(rel + sc.spike_deg)
        else:
            rel = _w360(rng.uniform(0.0, 360.0))
        rel = rnd(rel, 1) % 360.0
        el_r = round(el + rng.gauss(0.0, sc.elevation_noise_deg), 1) if tgt.report_el else None
        if not (mode == "T" and lock):
            unlocked.append(tt)
        hms, tod = _hms(tt)
        sid = tgt.report_id or ""
        slon = f"{tgt.report_lon:.1f}" if tgt.report_lon is not None else ""
        sel = f"{el_r:.1f}" if el_r is not None else ""
        sig = 80 if lock else 20
        for at, level in d.signal_steps:
            if lock and kind == "park" and since >= at:
                sig = int(level)
        emit(
            tt,
            "acu",
            f"PSATS,{hms},{mode},{1 if lock else 0},{sid},{slon},{rel:.1f},,,{sel},{sig}",
            PSATS(
                tod,
                mode,  # type: ignore[arg-type]
                lock,
                tgt.report_id,
                tgt.report_lon,
                rel,
                None,
                None,
                el_r,
                float(sig),
            ),
        )

    # truth
    for kind, a, b, i in segs:
        if kind != "park":
            continue
        d = sc.deployments[i]
        decl = declination(d.lat, d.lon)
        base = -sc.deviation(d.heading_deg)
        steps = []
        acc = 0.0
        for at, delta in d.compass_steps:
            acc += delta
            steps.append((a + at, base - acc))
        field_v: float | None = None
        if sc.compass_kind == "HDG" and sc.hdg_variation != "never":
            field_v = round(
                sc.variation_field_deg if sc.variation_field_deg is not None else round(decl, 1),
                1,
            )
        truth.append(Truth(a, b, d.lat, d.lon, d.heading_deg, base, tuple(steps), decl, field_v))

    events.sort(key=lambda e: (e[0], e[1]))
    lines: list[str] = []
    records: list[tuple[float, str, ParseResult | None]] = []
    for tt, _, channel, line, value in events:
        ts = repr(round(tt, 3))
        if sc.corrupt_prob and rng.random() < sc.corrupt_prob:
            line = _corrupt(line, rng)
            records.append((tt, channel, None))
        else:
            records.append((tt, channel, value))
        lines.append(f"{ts} {channel} {line}")
    return Log(lines, records, truth, drives, unlocked)


def _corrupt(line: str, rng: random.Random) -> str:
    """Damage a line the way a noisy serial link does (the checksum no longer matches)."""
    choice = rng.randrange(4)
    if choice == 0:  # flip one character of the body
        i = rng.randrange(1, max(2, line.index("*")))
        c = line[i]
        repl = "7" if c != "7" else "3"
        return line[:i] + repl + line[i + 1 :]
    if choice == 1:  # truncated
        return line[: rng.randrange(3, len(line) - 1)]
    if choice == 2:  # a dropped character
        i = rng.randrange(1, max(2, line.index("*")))
        return line[:i] + line[i + 1 :]
    return line[:5] + "\x00\xff" + line[5:]  # line noise


def typed_events(log: Log) -> Iterator[tuple[float, str, ParseResult]]:
    """The typed twin of the log, without the corrupted lines."""
    for t, channel, value in log.records:
        if value is not None:
            yield t, channel, value


# --------------------------------------------------------------------------------------------
# Running the engine over a log (typed values: no text codec involved)


@dataclass
class Run:
    engine: Engine
    events: list[Event]

    def of(self, cls: type[_E]) -> list[_E]:
        return [e for e in self.events if isinstance(e, cls)]

    @property
    def applied(self) -> list[CorrectionApplied]:
        return self.of(CorrectionApplied)

    @property
    def proposed(self) -> list[CorrectionProposed]:
        return self.of(CorrectionProposed)

    @property
    def outputs(self) -> list[HeadingOutput]:
        return self.of(HeadingOutput)

    def alarms(self) -> set[str]:
        return {e.alarm for e in self.of(AlarmRaised)}


def run_engine(log: Log, engine: Engine | None = None, tick_s: float = 1.0, **kw: Any) -> Run:
    """Feed the typed twin of the log to an engine (ticking once per second), keep all events."""
    eng = engine if engine is not None else Engine(**kw)
    events: list[Event] = []
    next_tick: float | None = None
    for t, channel, value in typed_events(log):
        if next_tick is None:
            next_tick = t + tick_s
        elif t >= next_tick:
            events.extend(eng.tick(t))
            next_tick = t + tick_s
        events.extend(eng.feed(t, channel, value))  # type: ignore[arg-type]
    return Run(eng, events)


def truth_for(log: Log, t: float) -> Truth | None:
    """The deployment the vehicle stands at, at time t (None while driving)."""
    for tr in log.truth:
        if tr.t_stop <= t < tr.t_leave:
            return tr
    return None
