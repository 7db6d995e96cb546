"""Scenarios: what the simulated vehicle does, and how its devices behave (TOML files).

A scenario is a list of deployments (drive to a site, stop at a heading, stay), the models'
settings (compass, GPS, ACU, radar) and timed events. The format is documented in
docs/simulator.md; the bundled scenarios live next to this module in ``scenarios/``.

Loading validates everything and raises :class:`ScenarioError` naming the file and key, so a
typo is an error rather than a silently ignored setting.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from app import satellites
from app.geodesy import wrap360

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

CompassSentence = Literal["HDG", "HDT"]
VariationField = Literal["always", "never", "flicker"]
Mount = Literal["near_radar", "ceiling_centre", "none"]

# Step shifts of the compass reading (degrees, added to its error) per radar stage, by where
# the sensor is mounted. The published field work saw ~10.6° next to the radar units and ~1°
# at the shelter's ceiling centre with the radar powered, rotating and radiating.
MOUNT_DISTURBANCE_DEG: dict[str, dict[str, float]] = {
    "near_radar": {"power": 2.5, "rotating": 3.5, "radiating": 4.6},
    "ceiling_centre": {"power": 0.2, "rotating": 0.3, "radiating": 0.5},
    "none": {"power": 0.0, "rotating": 0.0, "radiating": 0.0},
}
RADAR_STAGES = ("power", "rotating", "radiating")

ACTIONS = (
    "radar_on",  # power, then rotating after radar.rotate_after_s, radiating after radiate_after_s
    "radar_off",
    "radar_power_on",
    "antenna_rotating",
    "radiating",
    "gps_loss",  # duration_s, or until gps_restore
    "gps_restore",
    "lock_loss",  # duration_s, or until restore_satellite
    "lose_satellite",
    "restore_satellite",
    "blockage",  # duration_s (required)
    "wrong_satellite",  # satellite (catalog name/id), duration_s or until restore_satellite
    "acu_heading",  # value_deg: the heading fed to the ACU (omit value_deg: back to raw compass)
    # faults for the integrity report (docs/simulator.md, "Fault scenarios"):
    "repoint",  # satellite: the antenna tracks it, locked, while the ACU reports the old id/lon
    "side_lobe",  # value_deg: azimuth offset onto a side lobe, locked, signal_drop_db lower
    "mark",  # fault: names a condition that begins here (truth only; no device changes)
)


class ScenarioError(ValueError):
    """A scenario file is missing, malformed or names something unknown."""


@dataclass(frozen=True, slots=True)
class Site:
    name: str
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0  # above mean sea level (the GPS's altitude)


@dataclass(frozen=True, slots=True)
class Deployment:
    """Drive to ``site`` for ``drive_s`` (0 for the first), stop at ``heading_deg``, stay."""

    site: Site
    heading_deg: float
    drive_s: float
    stay_s: float  # may be inf
    pitch_deg: float = 0.0  # the parked vehicle's attitude: bow up positive
    roll_deg: float = 0.0  # starboard side down positive


@dataclass(frozen=True, slots=True)
class CompassConfig:
    talker: str = "II"
    sentence: CompassSentence = "HDG"
    rate_hz: float = 10.0
    phase_s: float = 0.05
    noise_deg: float = 0.3  # standard deviation of the noise
    noise_tau_s: float = 0.0  # 0: white; > 0: first-order Gauss-Markov with this time constant
    # deviation δ(h) = A + B sin h + C cos h + D sin 2h + E cos 2h of the magnetic heading h
    deviation: tuple[float, float, float, float, float] = (0.8, 1.6, -1.1, 0.5, 0.3)
    # + F sin 3h + G cos 3h: a third harmonic, beyond the five terms a learned curve models
    deviation3: tuple[float, float] = (0.0, 0.0)
    mount: Mount = "ceiling_centre"
    disturbance_deg: dict[str, float] = field(default_factory=dict)  # per stage, from mount
    variation_field: VariationField = "always"
    variation_deg: float | None = None  # None: World Magnetic Model (engine helper) if present
    flicker_on_s: float = 6.0  # "flicker": variation present this long after an RMC...
    flicker_off_s: float = 20.0  # ...then absent about this long
    attitude: bool = False  # also send the vehicle's pitch and roll as $--XDR
    attitude_rate_hz: float = 1.0
    attitude_noise_deg: float = 0.05
    pitch_name: str = "PTCH"  # PTCH or PITCH (both are in use)


@dataclass(frozen=True, slots=True)
class GpsConfig:
    talker: str = "GP"
    rate_hz: float = 1.0
    phase_s: float = 0.2
    noise_m: float = 1.5  # horizontal, per axis, standard deviation (Gauss-Markov)
    noise_tau_s: float = 30.0
    satellites: int = 10
    hdop: float = 0.9
    geoid_sep_m: float = 25.0
    rmc_variation: bool = True


@dataclass(frozen=True, slots=True)
class AcuConfig:
    rate_hz: float = 1.0
    phase_s: float = 0.5
    sat_id: str | None = None  # None: the satellite's first id
    init_s: float = 8.0
    search_s: float = 20.0
    search_s_per_deg: float = 1.0  # extra search time per degree of error in the heading fed
    reacquire_s: float = 8.0  # search time after a lock loss, blockage or retarget
    lock_hold_s: float = 5.0  # after a lock loss, tracking unlocked this long before searching
    pointing_noise_deg: float = 0.05
    elevation_noise_deg: float = 0.05
    spike_probability: float = 0.002
    spike_deg: float = 1.5
    signal_locked: float = 72.0
    report_az_rel: bool = True
    report_az_true: bool = True


@dataclass(frozen=True, slots=True)
class RadarConfig:
    rotate_after_s: float = 20.0
    radiate_after_s: float = 40.0


@dataclass(frozen=True, slots=True)
class Event:
    at_s: float
    action: str
    duration_s: float | None = None
    satellite: str | None = None
    value_deg: float | None = None
    signal_drop_db: float | None = None  # side_lobe: signal this much lower (default 4)
    fault: str | None = None  # mark: the condition's name (e.g. "tilt_unreported")


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    description: str
    start: datetime  # UTC of simulated time 0
    duration_s: float  # default length of a recorded log
    satellite: satellites.Satellite
    deployments: tuple[Deployment, ...]
    compass: CompassConfig
    gps: GpsConfig
    acu: AcuConfig
    radar: RadarConfig
    events: tuple[Event, ...]
    interactive: bool = False
    path: str | None = None
    # for whoever runs the engine on it (bench/accuracy.py): the system learns a deviation
    # curve from this scenario's own corrections, as the runtime does. The simulator ignores it.
    learn_deviation: bool = False

    @property
    def arrivals_s(self) -> tuple[float, ...]:
        """Time each deployment begins (the vehicle stops), in simulated seconds."""
        out: list[float] = []
        t = 0.0
        for i, d in enumerate(self.deployments):
            if i > 0:
                t += d.drive_s
            out.append(t)
            t += d.stay_s
        return tuple(out)

    @property
    def acu_sat_id(self) -> str:
        if self.acu.sat_id:
            return self.acu.sat_id
        return self.satellite.ids[0] if self.satellite.ids else ""


# --------------------------------------------------------------------------------------------
# Loading


def list_scenarios() -> list[str]:
    """Names of the bundled scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A bundled scenario by name (``field-check``) or a TOML file by path."""
    p = Path(name_or_path)
    if p.suffix != ".toml" and not p.exists():
        p = SCENARIO_DIR / f"{name_or_path}.toml"
        if not p.exists():
            raise ScenarioError(
                f"scenario {name_or_path!r}: unknown (bundled: {', '.join(list_scenarios())})"
            )
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"scenario {str(p)!r}: {e.strerror or e}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{p}: {e}") from None
    return parse_scenario(data, source=str(p), default_name=p.stem)


class _Table:
    """Takes typed keys out of a TOML table and complains about the rest."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, dict):
            raise ScenarioError(f"{where}: must be a table")
        self.data: dict[str, Any] = dict(data)
        self.where = where

    def _err(self, key: str, msg: str) -> ScenarioError:
        return ScenarioError(f"{self.where}.{key}: {msg}")

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        inf_ok: bool = False,
    ) -> float:
        v = self.data.pop(key, default)
        if v is None:
            raise self._err(key, "required")
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self._err(key, f"must be a number, not {v!r}")
        f = float(v)
        if math.isnan(f) or (math.isinf(f) and not inf_ok):
            raise self._err(key, f"must be finite, not {v!r}")
        if (lo is not None and f < lo) or (hi is not None and f > hi):
            raise self._err(key, f"{v!r} out of range [{lo}, {hi}]")
        return f

    def opt_number(
        self, key: str, *, lo: float | None = None, hi: float | None = None
    ) -> float | None:
        if key not in self.data:
            return None
        return self.number(key, lo=lo, hi=hi)

    def string(self, key: str, default: str | None = None, choices: tuple[str, ...] = ()) -> str:
        v = self.data.pop(key, default)
        if v is None:
            raise self._err(key, "required")
        if not isinstance(v, str):
            raise self._err(key, f"must be a string, not {v!r}")
        if choices and v not in choices:
            raise self._err(key, f"{v!r}: must be one of {', '.join(choices)}")
        return v

    def opt_string(self, key: str) -> str | None:
        return self.string(key) if key in self.data else None

    def boolean(self, key: str, default: bool) -> bool:
        v = self.data.pop(key, default)
        if not isinstance(v, bool):
            raise self._err(key, f"must be true or false, not {v!r}")
        return v

    def sub(self, key: str) -> _Table:
        return _Table(self.data.pop(key, {}), f"{self.where}.{key}")

    def array(self, key: str) -> list[Any]:
        v = self.data.pop(key, [])
        if not isinstance(v, list):
            raise self._err(key, "must be an array of tables")
        return v

    def done(self) -> None:
        if self.data:
            raise ScenarioError(f"{self.where}: unknown key(s) {', '.join(sorted(self.data))}")


def _talker(t: _Table, default: str) -> str:
    talker = t.string("talker", default)
    if len(talker) != 2 or not talker.isalpha() or not talker.isupper():
        raise ScenarioError(f"{t.where}.talker: {talker!r} must be two upper-case letters")
    return talker


def _compass(t: _Table) -> CompassConfig:
    d = CompassConfig()
    sentence = t.string("sentence", d.sentence, ("HDG", "HDT"))
    mount = t.string("mount", d.mount, tuple(MOUNT_DISTURBANCE_DEG))
    dev = t.sub("deviation")
    deviation = tuple(dev.number(k, v) for k, v in zip("ABCDE", d.deviation, strict=True))
    deviation3 = (dev.number("F", 0.0, lo=-10.0, hi=10.0), dev.number("G", 0.0, lo=-10.0, hi=10.0))
    dev.done()
    dist = t.sub("disturbance")
    disturbance = dict(MOUNT_DISTURBANCE_DEG[mount])
    for stage in RADAR_STAGES:
        disturbance[stage] = dist.number(stage, disturbance[stage], lo=-45.0, hi=45.0)
    dist.done()
    cfg = CompassConfig(
        talker=_talker(t, d.talker),
        sentence=sentence,  # type: ignore[arg-type]
        rate_hz=t.number("rate_hz", d.rate_hz, lo=0.1, hi=50.0),
        phase_s=t.number("phase_s", d.phase_s, lo=0.0, hi=10.0),
        noise_deg=t.number("noise_deg", d.noise_deg, lo=0.0, hi=20.0),
        noise_tau_s=t.number("noise_tau_s", d.noise_tau_s, lo=0.0, hi=3600.0),
        deviation=deviation,  # type: ignore[arg-type]
        deviation3=deviation3,
        mount=mount,  # type: ignore[arg-type]
        disturbance_deg=disturbance,
        variation_field=t.string(  # type: ignore[arg-type]
            "variation_field", d.variation_field, ("always", "never", "flicker")
        ),
        variation_deg=t.opt_number("variation_deg", lo=-180.0, hi=180.0),
        flicker_on_s=t.number("flicker_on_s", d.flicker_on_s, lo=0.1),
        flicker_off_s=t.number("flicker_off_s", d.flicker_off_s, lo=0.1),
        attitude=t.boolean("attitude", d.attitude),
        attitude_rate_hz=t.number("attitude_rate_hz", d.attitude_rate_hz, lo=0.1, hi=50.0),
        attitude_noise_deg=t.number("attitude_noise_deg", d.attitude_noise_deg, lo=0.0, hi=5.0),
        pitch_name=t.string("pitch_name", d.pitch_name, ("PTCH", "PITCH")),
    )
    t.done()
    if cfg.attitude_rate_hz > cfg.rate_hz:
        raise ScenarioError(f"{t.where}.attitude_rate_hz: must not exceed rate_hz")
    return cfg


def _gps(t: _Table) -> GpsConfig:
    d = GpsConfig()
    cfg = GpsConfig(
        talker=_talker(t, d.talker),
        rate_hz=t.number("rate_hz", d.rate_hz, lo=0.1, hi=20.0),
        phase_s=t.number("phase_s", d.phase_s, lo=0.0, hi=10.0),
        noise_m=t.number("noise_m", d.noise_m, lo=0.0, hi=1000.0),
        noise_tau_s=t.number("noise_tau_s", d.noise_tau_s, lo=0.1),
        satellites=int(t.number("satellites", d.satellites, lo=4, hi=40)),
        hdop=t.number("hdop", d.hdop, lo=0.5, hi=50.0),
        geoid_sep_m=t.number("geoid_sep_m", d.geoid_sep_m, lo=-150.0, hi=150.0),
        rmc_variation=t.boolean("rmc_variation", d.rmc_variation),
    )
    t.done()
    return cfg


def _acu(t: _Table) -> AcuConfig:
    d = AcuConfig()
    cfg = AcuConfig(
        rate_hz=t.number("rate_hz", d.rate_hz, lo=0.1, hi=20.0),
        phase_s=t.number("phase_s", d.phase_s, lo=0.0, hi=10.0),
        sat_id=t.opt_string("sat_id"),
        init_s=t.number("init_s", d.init_s, lo=0.0),
        search_s=t.number("search_s", d.search_s, lo=0.0),
        search_s_per_deg=t.number("search_s_per_deg", d.search_s_per_deg, lo=0.0),
        reacquire_s=t.number("reacquire_s", d.reacquire_s, lo=0.0),
        lock_hold_s=t.number("lock_hold_s", d.lock_hold_s, lo=0.0),
        pointing_noise_deg=t.number("pointing_noise_deg", d.pointing_noise_deg, lo=0.0, hi=10.0),
        elevation_noise_deg=t.number("elevation_noise_deg", d.elevation_noise_deg, lo=0.0, hi=10.0),
        spike_probability=t.number("spike_probability", d.spike_probability, lo=0.0, hi=1.0),
        spike_deg=t.number("spike_deg", d.spike_deg, lo=0.0, hi=90.0),
        signal_locked=t.number("signal_locked", d.signal_locked),
        report_az_rel=t.boolean("report_az_rel", d.report_az_rel),
        report_az_true=t.boolean("report_az_true", d.report_az_true),
    )
    t.done()
    if not (cfg.report_az_rel or cfg.report_az_true):
        raise ScenarioError(f"{t.where}: report_az_rel or report_az_true must be true")
    return cfg


def _radar(t: _Table) -> RadarConfig:
    d = RadarConfig()
    cfg = RadarConfig(
        rotate_after_s=t.number("rotate_after_s", d.rotate_after_s, lo=0.0),
        radiate_after_s=t.number("radiate_after_s", d.radiate_after_s, lo=0.0),
    )
    t.done()
    return cfg


def _site(t: _Table, name: str) -> Site:
    site = Site(
        name=name,
        lat_deg=t.number("lat", lo=-89.0, hi=89.0),
        lon_deg=t.number("lon", lo=-180.0, hi=180.0),
        alt_m=t.number("alt_m", 0.0, lo=-500.0, hi=9000.0),
    )
    t.done()
    return site


def parse_scenario(
    data: dict[str, Any], source: str = "<scenario>", default_name: str = "scenario"
) -> Scenario:
    """A :class:`Scenario` from a parsed TOML document."""
    top = _Table(data, source)
    name = top.string("name", default_name)
    description = top.string("description", "")
    start_text = top.data.pop("start", "2026-12-01T01:00:00Z")
    if isinstance(start_text, datetime):
        start = start_text
    elif isinstance(start_text, str):
        try:
            start = datetime.fromisoformat(start_text.replace("Z", "+00:00"))
        except ValueError:
            raise ScenarioError(f"{source}.start: {start_text!r} is not an ISO 8601 time") from None
    else:
        raise ScenarioError(f"{source}.start: must be a date-time")
    start = start.replace(tzinfo=UTC) if start.tzinfo is None else start.astimezone(UTC)
    duration_s = top.number("duration_s", 600.0, lo=1.0)
    sat_spec = top.string("satellite", satellites.DEFAULT_SATELLITE.name)
    try:
        satellite = satellites.resolve(sat_spec)
    except ValueError as e:
        raise ScenarioError(f"{source}.satellite: {e}") from None
    interactive = top.boolean("interactive", False)
    learn_deviation = top.boolean("learn_deviation", False)

    sites_t = top.sub("sites")
    sites = {key: _site(_Table(v, f"{source}.sites.{key}"), key) for key, v in sites_t.data.items()}
    sites_t.data.clear()

    deployments: list[Deployment] = []
    for i, raw in enumerate(top.array("deployment")):
        t = _Table(raw, f"{source}.deployment[{i}]")
        site_name = t.string("site")
        if site_name not in sites:
            raise ScenarioError(f"{t.where}.site: {site_name!r} is not in [sites]")
        drive_s = t.number("drive_s", 0.0 if i == 0 else 120.0, lo=0.0)
        if i == 0 and drive_s != 0.0:
            raise ScenarioError(f"{t.where}.drive_s: the first deployment starts parked (0)")
        if i > 0 and drive_s < 1.0:
            raise ScenarioError(f"{t.where}.drive_s: must be at least 1 s between deployments")
        deployments.append(
            Deployment(
                site=sites[site_name],
                heading_deg=wrap360(t.number("heading_deg", lo=-360.0, hi=720.0)),
                drive_s=drive_s,
                stay_s=t.number("stay_s", lo=1.0, inf_ok=True),
                pitch_deg=t.number("pitch_deg", 0.0, lo=-30.0, hi=30.0),
                roll_deg=t.number("roll_deg", 0.0, lo=-30.0, hi=30.0),
            )
        )
        t.done()
    if not deployments:
        raise ScenarioError(f"{source}: at least one [[deployment]] is required")
    for d in deployments[:-1]:
        if math.isinf(d.stay_s):
            raise ScenarioError(f"{source}: only the last deployment may stay forever (inf)")

    compass = _compass(top.sub("compass"))
    gps = _gps(top.sub("gps"))
    acu = _acu(top.sub("acu"))
    radar = _radar(top.sub("radar"))

    arrivals = Scenario(
        name,
        description,
        start,
        duration_s,
        satellite,
        tuple(deployments),
        compass,
        gps,
        acu,
        radar,
        (),
    ).arrivals_s
    events: list[Event] = []
    for i, raw in enumerate(top.array("event")):
        t = _Table(raw, f"{source}.event[{i}]")
        action = t.string("action", choices=ACTIONS)
        at = t.opt_number("at_s", lo=0.0)
        if "deployment" in t.data:
            idx = int(t.number("deployment", lo=0, hi=len(deployments) - 1))
            after = t.number("after_s", 0.0, lo=0.0)
            if at is not None:
                raise ScenarioError(f"{t.where}: give at_s or deployment + after_s, not both")
            at = arrivals[idx] + after
        if at is None:
            raise ScenarioError(f"{t.where}: at_s (or deployment + after_s) is required")
        ev = Event(
            at_s=at,
            action=action,
            duration_s=t.opt_number("duration_s", lo=0.0),
            satellite=t.opt_string("satellite"),
            value_deg=t.opt_number("value_deg", lo=-360.0, hi=720.0),
            signal_drop_db=t.opt_number("signal_drop_db", lo=0.0, hi=60.0),
            fault=t.opt_string("fault"),
        )
        t.done()
        if action == "blockage" and ev.duration_s is None:
            raise ScenarioError(f"{t.where}.duration_s: required for blockage")
        if action == "side_lobe" and ev.value_deg is None:
            raise ScenarioError(f"{t.where}.value_deg: required for side_lobe (the offset)")
        if action == "mark" and not ev.fault:
            raise ScenarioError(f"{t.where}.fault: required for mark (the condition's name)")
        if action in ("wrong_satellite", "repoint"):
            if ev.satellite is None:
                raise ScenarioError(f"{t.where}.satellite: required for {action}")
            try:
                satellites.resolve(ev.satellite)
            except ValueError as e:
                raise ScenarioError(f"{t.where}.satellite: {e}") from None
        events.append(ev)
    top.done()
    events.sort(key=lambda e: e.at_s)
    return Scenario(
        name=name,
        description=description,
        start=start,
        duration_s=duration_s,
        satellite=satellite,
        deployments=tuple(deployments),
        compass=compass,
        gps=gps,
        acu=acu,
        radar=radar,
        events=tuple(events),
        interactive=interactive,
        path=source,
        learn_deviation=learn_deviation,
    )
