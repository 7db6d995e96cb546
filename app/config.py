"""Configuration: one TOML file, overridden by ``SATCOMPASS_*`` environment variables.

``load_config(path)`` reads the file (or nothing: every key has a default), applies the
environment (``SATCOMPASS_SERVER__PORT=9000``, ``SATCOMPASS_SATELLITE__NAME=KS6``,
``SATCOMPASS_ENGINE__WINDOW_SAMPLES=12``; lists such as ``SATCOMPASS_SOURCES`` only as a whole JSON
value) and validates everything up front. A bad configuration is one :class:`ConfigError`
whose message is a single line naming the key, e.g.
``sources[1].baudrate: 4801 is not a standard baud rate (...)`` (indices count from 0).

The annotated reference is ``docs/configuration.md``; ``docs/example.toml`` is a complete file.
``[engine]`` is an open table handed to the engine unchanged (it validates its own keys).
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import tomllib
from typing import TYPE_CHECKING, Annotated, Any, Literal, NamedTuple, Union

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_settings import (
    BaseSettings,
    EnvSettingsSource,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    SettingsError,
)

from app.configbase import NAME_PATTERN as _NAME
from app.configbase import STANDARD_BAUDRATES as STANDARD_BAUDRATES
from app.configbase import Port as Port
from app.configbase import Role as Role
from app.configbase import StrictModel as _Model
from app.configbase import check_baudrate as _check_baudrate
from app.configbase import check_stopbits as _check_stopbits

# the kinds' own models, under the names they have always been imported by
from app.devices.acu import SeaTelSourceConfig as SeaTelSourceConfig
from app.devices.acu_snmp import SnmpSourceConfig as SnmpSourceConfig
from app.devices.driver import SourceBase
from app.devices.factory import DRIVERS
from app.devices.gpsd import GpsdSourceConfig as GpsdSourceConfig
from app.devices.logreplay import LogSourceConfig as LogSourceConfig
from app.devices.serial_port import SerialSourceConfig as SerialSourceConfig
from app.devices.tcp import TcpServerSourceConfig as TcpServerSourceConfig
from app.devices.tcp import TcpSourceConfig as TcpSourceConfig
from app.devices.udp import UdpSourceConfig as UdpSourceConfig
from app.outputs.kinds import OUTPUT_KINDS, output_kind_problem
from app.satellites import Satellite, resolve

ENV_PREFIX = "SATCOMPASS_"

# the kinds come from the device table (app/devices/factory.py DRIVERS), in its order
SOURCE_KINDS = tuple(d.kind for d in DRIVERS)
WRITABLE_KINDS = tuple(d.kind for d in DRIVERS if d.writable)


class ConfigError(Exception):
    """A configuration that cannot be used; the message is one line naming the key."""


# -------------------------------------------------------------------------------------------------
# sections


class ServerConfig(_Model):
    host: str = "127.0.0.1"
    port: Port = 8000
    # proxies whose X-Forwarded-For / -Proto are believed (addresses or networks); none: the
    # client address is the socket's, whatever the headers say
    trusted_proxies: list[str] = []  # noqa: RUF012 (a pydantic model: defaults are copied)
    # connection limits (app/guard.py, docs/security.md)
    header_timeout_s: float = Field(default=10.0, ge=1.0, le=300.0)
    body_timeout_s: float = Field(default=30.0, ge=1.0, le=3600.0)
    keep_alive_s: float = Field(default=5.0, ge=1.0, le=300.0)
    max_header_bytes: int = Field(default=32 * 1024, ge=4096, le=1024 * 1024)
    max_headers: int = Field(default=100, ge=16, le=1000)
    max_connections: int = Field(default=1000, ge=16, le=100_000)
    max_connections_per_address: int = Field(default=200, ge=8, le=100_000)

    @field_validator("trusted_proxies")
    @classmethod
    def _proxies(cls, v: list[str]) -> list[str]:
        for item in v:
            try:
                ipaddress.ip_network(item, strict=False)
            except ValueError:
                raise ValueError(f"{item!r} is not an IP address or network") from None
        return v


class StoreConfig(_Model):
    db: str = "var/satcompass.db"


class SatelliteConfig(_Model):
    name: str = "Koreasat 5"  # a catalog name or id, or a longitude ("116.0", "116E", 116.0)

    @field_validator("name", mode="before")
    @classmethod
    def _name(cls, v: object) -> object:
        if isinstance(v, int | float) and not isinstance(v, bool):
            v = repr(float(v))
        if isinstance(v, str):
            resolve(v)  # raises ValueError naming what was not understood
        return v

    @property
    def satellite(self) -> Satellite:
        return resolve(self.name)


# -------------------------------------------------------------------------------------------------
# sources


# One [[sources]] entry: the model of its kind, chosen by ``kind`` (each kind's model lives in
# its device module and is listed in DRIVERS). For the type checker, the keys all kinds share.
if TYPE_CHECKING:
    SourceConfig = SourceBase
else:
    SourceConfig = Annotated[
        Union[tuple(d.config for d in DRIVERS)],  # noqa: UP007
        Field(discriminator="kind"),
    ]


# -------------------------------------------------------------------------------------------------
# outputs

HeadingSentence = Literal["HDT", "THS"]
PassThrough = Literal["GGA", "RMC", "VTG", "GNS", "GLL"]


# the output kinds come from the output table (app/outputs/kinds.py OUTPUT_KINDS)
OUTPUT_KIND_NAMES = tuple(k.kind for k in OUTPUT_KINDS)
if TYPE_CHECKING:
    OutputKindName = str
else:
    OutputKindName = Literal[OUTPUT_KIND_NAMES]


def _both_headings() -> list[HeadingSentence]:
    return ["HDT", "THS"]


class OutputConfig(_Model):
    """One consumer of the corrected heading."""

    name: str = Field(pattern=_NAME)
    kind: OutputKindName | None = None
    to_acu: str | None = None  # instead of kind: write back over the source of this name
    device: str | None = None  # serial
    baudrate: int = 4800
    bytesize: Literal[5, 6, 7, 8] = 8
    parity: Literal["N", "E", "O", "M", "S"] = "N"
    stopbits: float = 1
    host: str | None = None  # udp: destination; tcp-server: bind address
    port: Port | None = None
    rate_hz: float = Field(10.0, gt=0, le=50)
    talker: str = Field("HE", pattern=r"^[A-Z]{2}$")
    sentences: list[HeadingSentence] = Field(default_factory=_both_headings)
    pass_through: list[PassThrough] = Field(default_factory=list)
    decimals: Literal[1, 2] = 2

    @field_validator("baudrate")
    @classmethod
    def _baud(cls, v: int) -> int:
        return _check_baudrate(v)

    @field_validator("stopbits")
    @classmethod
    def _stop(cls, v: float) -> float:
        return _check_stopbits(v)

    @field_validator("sentences", "pass_through")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError("lists a sentence twice")
        return v

    @model_validator(mode="after")
    def _kind_fields(self) -> OutputConfig:
        if self.to_acu is not None:
            if self.kind is not None:
                raise ValueError("give either kind or to_acu, not both")
            return self
        if self.kind is None:
            raise ValueError(f"needs a kind ({', '.join(OUTPUT_KIND_NAMES)}) or to_acu")
        problem = output_kind_problem(self)
        if problem is not None:
            raise ValueError(problem)
        if not self.sentences and not self.pass_through:
            raise ValueError("sends nothing: sentences and pass_through are both empty")
        return self


# -------------------------------------------------------------------------------------------------
# the broker (docs/fleet.md)


class MqttConfig(_Model):
    """The MQTT broker this vehicle publishes to (and a fleet view subscribes to)."""

    url: str = Field(pattern=r"^mqtts?://[^\s/:]+(:\d{1,5})?/?$")  # mqtt://host[:1883], mqtts://
    vehicle: str = Field("vehicle", pattern=_NAME)
    prefix: str = Field("satcompass", pattern=r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$")
    username: str | None = Field(None, min_length=1, max_length=128)
    password: str | None = Field(None, min_length=1, max_length=256)
    ca_file: str | None = None  # TLS: the CA that signed the broker's certificate
    cert_file: str | None = None  # TLS client certificate (with key_file) instead of a password
    key_file: str | None = None
    client_id: str | None = Field(None, min_length=1, max_length=64)
    keepalive_s: int = Field(30, ge=5, le=600)
    heading_hz: float = Field(1.0, gt=0, le=10)
    max_backlog: int = Field(10_000, ge=10, le=1_000_000)  # events kept for a broker that is away
    offline_after_s: float = Field(10.0, gt=0, le=3600)  # fleet view: silent this long = offline

    @model_validator(mode="after")
    def _tls(self) -> MqttConfig:
        if (self.cert_file is None) != (self.key_file is None):
            raise ValueError("cert_file and key_file go together")
        if self.username is None and self.password is not None:
            raise ValueError("a password needs a username")
        return self

    @property
    def tls(self) -> bool:
        return self.url.startswith("mqtts://")

    @property
    def host(self) -> str:
        return _broker_address(self.url)[0]

    @property
    def port(self) -> int:
        port = _broker_address(self.url)[1]
        return port if port is not None else (8883 if self.tls else 1883)

    @field_validator("url")
    @classmethod
    def _port(cls, v: str) -> str:
        port = _broker_address(v)[1]
        if port is not None and not 0 < port <= 65535:
            raise ValueError(f"{v!r}: the port must be 1..65535")
        return v


def _broker_address(url: str) -> tuple[str, int | None]:
    """``mqtts://host:8883/`` -> ("host", 8883); no port given -> ("host", None)."""
    rest = url.split("://", 1)[1].rstrip("/")
    host, sep, port = rest.rpartition(":")
    return (host, int(port)) if sep else (rest, None)


class FleetConfig(_Model):
    """`satcompass fleet`: where its own database lives."""

    db: str = "var/fleet.db"


# -------------------------------------------------------------------------------------------------
# the whole configuration

EngineValue = bool | int | float | str


class Config(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX,
        env_nested_delimiter="__",
        extra="forbid",
        frozen=True,
    )

    method: Literal["look", "geodesic", "vincenty", "sphere"] = "look"
    approval: Literal["auto", "manual"] = "auto"
    server: ServerConfig = Field(default_factory=ServerConfig)
    store: StoreConfig = Field(default_factory=StoreConfig)
    satellite: SatelliteConfig = Field(default_factory=SatelliteConfig)
    engine: dict[str, EngineValue] = Field(default_factory=dict)
    sources: list[SourceConfig] = Field(default_factory=list)
    outputs: list[OutputConfig] = Field(default_factory=list)
    mqtt: MqttConfig | None = None  # publish to a broker (docs/fleet.md); None: do not
    fleet: FleetConfig = Field(default_factory=FleetConfig)

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        # the environment overrides the file (passed as init values); nothing else is read
        return (_EnvSource(settings_cls), init_settings)

    @model_validator(mode="after")
    def _references(self) -> Config:
        _check_names("sources", [s.name for s in self.sources])
        _check_names("outputs", [o.name for o in self.outputs])
        by_name = {s.name: s for s in self.sources}
        for i, o in enumerate(self.outputs):
            if o.to_acu is None:
                continue
            src = by_name.get(o.to_acu)
            if src is None:
                raise ValueError(f"outputs[{i}].to_acu: no source named {o.to_acu!r}")
            if src.kind not in WRITABLE_KINDS:
                raise ValueError(
                    f"outputs[{i}].to_acu: source {o.to_acu!r} ({src.kind}) cannot be written to"
                )
            if src.role != "acu":
                raise ValueError(
                    f"outputs[{i}].to_acu: source {o.to_acu!r} has role {src.role}, not acu"
                )
        return self

    def source(self, name: str) -> SourceConfig:
        for s in self.sources:
            if s.name == name:
                return s
        raise KeyError(name)


def _check_names(section: str, names: list[str]) -> None:
    seen: set[str] = set()
    for i, n in enumerate(names):
        if n in seen:
            raise ValueError(f"{section}[{i}].name: {n!r} is used twice")
        seen.add(n)


def _scalar(v: object) -> object:
    """An environment value for the open [engine] table: JSON numbers/booleans become values."""
    if isinstance(v, str):
        try:
            j = json.loads(v)
        except ValueError:
            return v
        if isinstance(j, bool | int | float):
            return j
    return v


class _EnvSource(EnvSettingsSource):
    def __call__(self) -> dict[str, Any]:
        data = super().__call__()
        engine = data.get("engine")
        if isinstance(engine, dict):
            data["engine"] = {k: _scalar(v) for k, v in engine.items()}
        return data


# -------------------------------------------------------------------------------------------------
# loading


def load_config(path: str | os.PathLike[str] | None) -> Config:
    """The configuration from ``path`` (TOML; None: defaults only) and the environment.
    Raises :class:`ConfigError` with a one-line message on any problem."""
    data: dict[str, Any] = {}
    if path is not None:
        try:
            with open(path, "rb") as f:
                data = tomllib.load(f)
        except FileNotFoundError:
            raise ConfigError(f"{os.fspath(path)}: no such file") from None
        except OSError as e:
            raise ConfigError(f"{os.fspath(path)}: {e.strerror or e}") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{os.fspath(path)}: not valid TOML: {e}") from None
        except UnicodeDecodeError as e:
            raise ConfigError(f"{os.fspath(path)}: not UTF-8 (byte {e.start})") from None
    try:
        return Config(**data)
    except ValidationError as e:
        raise ConfigError(format_errors(e)) from None
    except SettingsError as e:  # e.g. a SATCOMPASS_* list value that is not JSON
        raise ConfigError(f"environment: {str(e).splitlines()[0]}") from None


def format_errors(e: ValidationError) -> str:
    """pydantic errors -> one line: ``key.path: message; other.key: message``."""
    out = []
    for err in e.errors(include_url=False):
        raw_loc = err["loc"]
        if raw_loc and raw_loc[0] == "engine" and raw_loc[-1] in ("bool", "int", "float", "str"):
            out.append(f"{_loc(raw_loc[:-1])}: must be a number, a string or a boolean")
            continue
        loc = _loc(raw_loc)
        msg = _message(err)
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            loc += ".kind"
        out.append(f"{loc}: {msg}" if loc else msg)
    return "; ".join(dict.fromkeys(out))


def _loc(loc: tuple[int | str, ...]) -> str:
    parts: list[str] = []
    for i, item in enumerate(loc):
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif (
            i >= 2
            and loc[i - 2] == "sources"
            and isinstance(loc[i - 1], int)
            and item in SOURCE_KINDS
        ):
            continue  # the discriminator tag pydantic inserts
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts)


def _message(err: Any) -> str:
    kind = err["type"]
    msg = str(err["msg"])
    ctx = err.get("ctx") or {}
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        tag = ctx.get("tag")
        got = f"{tag!r} is" if tag is not None else "required; it is"
        return f"{got} not one of {', '.join(SOURCE_KINDS)}"
    if kind == "missing":
        return "required"
    if kind == "extra_forbidden":
        return "unknown key"
    msg = re.sub(r"^(Value|Assertion) error, ", "", msg)
    if kind not in ("value_error", "assertion_error") and "input" in err:
        shown = repr(err["input"])
        if len(shown) <= 40 and not isinstance(err["input"], dict | list):
            msg = f"{msg} (got {shown})"
    return msg.splitlines()[0]


# --------------------------------------------------------------------------------------------
# bounds of the engine settings an admin may change at run time (PUT /api/v1/settings and the
# console's settings page; docs/configuration.md lists them). The config file's [engine]
# table is checked only by EngineConfig (the file is the operator's own, and a replay may need
# values no shelter would use); a change over the network must also stay inside these ranges.

SETTING_RANGES: dict[str, tuple[float, float]] = {
    "window_samples": (2, 1000),
    "window_tolerance_deg": (0.01, 10.0),
    "results_required": (1, 100),
    "result_tolerance_deg": (0.01, 10.0),
    "fix_max_age_s": (0.1, 600.0),
    "max_sog_kn": (0.01, 50.0),
    "max_drift_m": (0.1, 10_000.0),
    "max_compass_spread_deg": (0.01, 90.0),
    "settle_s": (0.0, 3600.0),
    "max_elevation_error_deg": (0.01, 90.0),
    "max_correction_deg": (0.1, 180.0),
    "follow_threshold_deg": (0.01, 45.0),
    "refine_threshold_deg": (0.001, 45.0),
    "compass_step_deg": (0.01, 45.0),
    "max_pointing_spikes": (0, 100),
    "result_step_deg": (0.01, 45.0),
    "max_correction_age_s": (1.0, 604_800.0),
    "compass_timeout_s": (0.1, 600.0),
    "acu_gap_s": (0.1, 600.0),
    "variation_hold_s": (1.0, 86_400.0),
    "pointing_uncertainty_deg": (0.001, 45.0),
    "stale_uncertainty_deg": (0.01, 90.0),
    "uncorrected_uncertainty_deg": (0.01, 180.0),
    "override_uncertainty_deg": (0.01, 90.0),
    "deviation_max_age_days": (1.0, 3650.0),
    "deviation_min_samples": (5, 10_000),
    "deviation_min_quadrants": (1, 4),
    "deviation_max_condition": (1.0, 1_000_000.0),
    "deviation_max_rms_deg": (0.01, 45.0),
    "attitude_max_age_s": (0.1, 600.0),
    "assumed_tilt_deg": (0.0, 10.0),
    "attitude_accuracy_deg": (0.0, 5.0),
    "max_level_elevation_deg": (1.0, 90.0),
    "max_protection_deg": (0.01, 10.0),
    "protection_max_results": (1, 1000),
    "deviation_min_headings": (5, 36),
    "hold_s": (1.0, 3600.0),
    "pointing_jump_deg": (0.01, 45.0),
    "pointing_step_deg": (0.01, 45.0),
    "compass_jump_deg": (0.01, 45.0),
    "compass_fast_s": (0.1, 60.0),
    "signal_drop": (0.01, 10_000.0),
    "resume_samples": (1, 600),
}


class SettingInfo(NamedTuple):
    """What an engine setting is, in words: the Settings page, the settings errors of the API
    and the table in docs/configuration.md all read it from :data:`SETTING_INFO`."""

    group: str
    label: str  # a plain name, without the unit
    unit: str  # "°", "s", "m", "kn", "days", or a count's noun; "" for a plain number
    help: str  # one line


_PROC, _GATES, _WATCH = "Windows and results", "Safety gates", "Following and ageing"
_UNC, _DEV, _PROT, _EVID = "Uncertainty", "Deviation curve", "Attitude and protection", "Evidence"

SETTING_INFO: dict[str, SettingInfo] = {
    "window_samples": SettingInfo(_PROC, "Samples per pointing window", "samples", "ACU samples averaged into one measurement of where the antenna points."),
    "window_tolerance_deg": SettingInfo(_PROC, "Window tolerance", "°", "Every sample of a window must lie within ± this of the window's mean."),
    "results_required": SettingInfo(_PROC, "Results per correction", "results", "Agreeing window results needed before a correction is proposed or applied."),
    "result_tolerance_deg": SettingInfo(_PROC, "Result tolerance", "°", "Every result must lie within ± this of the results' mean."),
    "fix_max_age_s": SettingInfo(_GATES, "Oldest usable GPS fix", "s", "An older position holds the procedure (GPS fix old)."),
    "max_sog_kn": SettingInfo(_GATES, "Top speed counted as parked", "kn", "Faster over ground and the vehicle counts as moving."),
    "max_drift_m": SettingInfo(_GATES, "Largest drift counted as parked", "m", "Further from where it stopped and the vehicle counts as moving."),
    "max_compass_spread_deg": SettingInfo(_GATES, "Largest compass spread in a window", "°", "A wider spread of the compass in one window means the heading is changing."),
    "settle_s": SettingInfo(_GATES, "Settling time after a move", "s", "Time standing still after motion before a window may start."),
    "max_elevation_error_deg": SettingInfo(_GATES, "Largest antenna elevation error", "°", "The ACU's elevation must be within this of the expected one (else: wrong satellite or tilt)."),
    "max_correction_deg": SettingInfo(_GATES, "Largest automatic correction", "°", "A larger correction is only proposed, with an alarm, and waits for an operator."),
    "follow_threshold_deg": SettingInfo(_WATCH, "Change that counts as a new correction", "°", "A new correction further than this from the applied one is re-applied or proposed, with an alarm."),
    "refine_threshold_deg": SettingInfo(_WATCH, "Quiet refinement step", "°", "Automatic approval: a confirming correction further than this replaces the applied one quietly (no alarm)."),
    "compass_step_deg": SettingInfo(_WATCH, "Compass step inside a window", "°", "A window whose two halves' compass means differ by more is discarded (the compass shifted)."),
    "max_pointing_spikes": SettingInfo(_WATCH, "Pointing spikes a window may drop", "samples", "Isolated out-of-line ACU samples a full window drops instead of sliding on (0: slide as published)."),
    "result_step_deg": SettingInfo(_WATCH, "Step between results", "°", "A result further than this from the ones before it drops them (the error changed)."),
    "max_correction_age_s": SettingInfo(_WATCH, "Longest time without re-verification", "s", "A correction not verified again for longer becomes stale."),
    "compass_timeout_s": SettingInfo(_WATCH, "Compass silence before no heading", "s", "No compass sentence for longer: the output is no heading (mode V)."),
    "acu_gap_s": SettingInfo(_WATCH, "ACU silence that restarts a window", "s", "ACU samples further apart than this restart the pointing window."),
    "variation_hold_s": SettingInfo(_WATCH, "Magnetic variation kept for", "s", "How long a variation source counts as available after it was last seen."),
    "pointing_uncertainty_deg": SettingInfo(_UNC, "Antenna pointing uncertainty", "°", "One standard deviation: the ACU's resolution and beam-peak offset."),
    "stale_uncertainty_deg": SettingInfo(_UNC, "Stale correction uncertainty", "°", "One standard deviation of a correction nothing verifies now."),
    "uncorrected_uncertainty_deg": SettingInfo(_UNC, "Uncorrected compass uncertainty", "°", "One standard deviation of the bare installed compass, with no correction."),
    "override_uncertainty_deg": SettingInfo(_UNC, "Manual correction uncertainty", "°", "One standard deviation of an operator's manual correction."),
    "deviation_max_age_days": SettingInfo(_DEV, "Oldest deviation sample used", "days", "Older samples are left out of the deviation curve's fit."),
    "deviation_min_samples": SettingInfo(_DEV, "Samples for a good curve", "samples", "A deviation curve needs at least this many samples."),
    "deviation_min_quadrants": SettingInfo(_DEV, "Compass quadrants for a good curve", "quadrants", "The samples must cover this many 90° quadrants of compass heading."),
    "deviation_max_condition": SettingInfo(_DEV, "Worst fit conditioning", "", "The fit's design matrix may be no worse conditioned than this (1 is perfect)."),
    "deviation_max_rms_deg": SettingInfo(_DEV, "Largest curve residual", "°", "A good curve's residual standard error is no larger."),
    "deviation_min_headings": SettingInfo(_DEV, "Distinct headings for a good curve", "headings", "A good curve needs samples at this many distinct 10° headings."),
    "attitude_max_age_s": SettingInfo(_PROT, "Oldest usable pitch and roll", "s", "Older attitude and the vehicle is taken as level."),
    "assumed_tilt_deg": SettingInfo(_PROT, "Assumed unreported tilt", "°", "Without attitude the tilt is taken as at most this; its error (tilt × tan elevation) is in the bound."),
    "attitude_accuracy_deg": SettingInfo(_PROT, "Attitude sensor accuracy", "°", "The pitch/roll source's own error, used with fresh attitude."),
    "max_level_elevation_deg": SettingInfo(_PROT, "Highest satellite without attitude", "°", "Above this elevation, without attitude, nothing is satellite-verified."),
    "max_protection_deg": SettingInfo(_PROT, "Widest protection level applied", "°", "A correction with a wider 99 % bound is not applied or confirmed; the engine measures on."),
    "protection_max_results": SettingInfo(_PROT, "Results pooled while measuring on", "results", "A correction may be taken over at most this many results (at least the results per correction)."),
    "hold_s": SettingInfo(_EVID, "Hold after evidence is lost", "s", "A verified correction is held (estimated) this long after its evidence ends, then goes stale."),
    "pointing_jump_deg": SettingInfo(_EVID, "Antenna pointing jump", "°", "An ACU sample this far from the site's pointing is out of line; two in a row are a jump."),
    "pointing_step_deg": SettingInfo(_EVID, "Antenna pointing moved", "°", "A new correction whose pointing is this far from the applied one's: the antenna moved."),
    "compass_jump_deg": SettingInfo(_EVID, "Compass jump", "°", "Floor of the fast compass test; a new correction's compass this far off: the compass moved."),
    "compass_fast_s": SettingInfo(_EVID, "Fast compass test span", "s", "The fast compass test compares the last this-many seconds with the window."),
    "signal_drop": SettingInfo(_EVID, "Signal drop that is suspect", "", "A lock this far below the site's signal level (the ACU's own units, dB or counts) is suspect."),
    "resume_samples": SettingInfo(_EVID, "ACU samples to resume after a brief loss", "samples", "After a brief loss, this many ACU samples in line (same satellite, compass unmoved) verify again."),
    "wmm_date": SettingInfo(_WATCH, "Magnetic model date", "", "YYYY-MM-DD for logs whose times are not UNIX time; set in the configuration file."),
}  # fmt: skip


def setting_number(value: float, unit: str = "") -> str:
    """``10``, ``0.3°``, ``3600 s``: a setting's value as the page and the errors write it."""
    text = str(int(value)) if float(value).is_integer() and abs(value) < 1e15 else f"{value:g}"
    if not unit:
        return text
    return text + unit if unit == "°" else f"{text} {unit}"


def setting_range_text(key: str) -> str | None:
    """``2 – 1000 samples``, or None for a setting without a run-time range."""
    bounds = SETTING_RANGES.get(key)
    if bounds is None:
        return None
    info = SETTING_INFO.get(key)
    unit = info.unit if info else ""
    return f"{setting_number(bounds[0])} – {setting_number(bounds[1], unit)}"


def setting_range_problem(key: str, value: object) -> str | None:
    """Why a run-time change of engine setting `key` to `value` is refused, or None. Keys
    without a range (flags, text) are left to EngineConfig."""
    bounds = SETTING_RANGES.get(key)
    if bounds is None or isinstance(value, bool) or not isinstance(value, int | float):
        return None
    low, high = bounds
    if not low <= value <= high:
        info = SETTING_INFO.get(key)
        unit, label = (info.unit, f" ({info.label.lower()})") if info else ("", "")
        return (
            f"{key} {value!r}: must be between {setting_number(low)} and "
            f"{setting_number(high, unit)}{label}"
        )
    return None
