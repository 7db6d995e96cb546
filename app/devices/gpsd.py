"""gpsd transport: a client of gpsd's JSON protocol (TCP, port 2947 by default).

After connecting we send ``?WATCH={"enable":true,"json":true}`` (with ``"device"`` if one is
configured) and read one JSON object per line. The objects are mapped to the *same typed values
the NMEA codec gives*, by building the equivalent NMEA sentence and parsing it back, so a gpsd
source records, replays and feeds the engine exactly like a serial GPS:

=============  ==============================================================================
gpsd object    delivered as (role ``gps``)
=============  ==============================================================================
``TPV``        ``$GNGGA`` (time, lat, lon, quality from mode/status, satellites and HDOP from
               the latest ``SKY``, altitude ``altMSL`` (else ``alt``), ``geoidSep``) and
               ``$GNRMC`` (time, valid = mode >= 2, lat, lon, speed m/s -> knots, ``track``
               -> course, date, ``magvar`` east positive, mode letter)
``SKY``        nothing (remembered for GGA's satellites and HDOP)
=============  ==============================================================================

=============  ==============================================================================
gpsd object    delivered as (role ``compass``)
=============  ==============================================================================
``ATT``        ``$GNHDT`` from ``heading`` (true); ``$GNHDG`` from ``mheading`` (magnetic,
               gpsd >= 3.23) with deviation and variation empty
=============  ==============================================================================

Quality: mode < 2 -> 0; else by ``status``: 2 DGPS -> 2, 3 RTK fixed -> 4, 4 RTK float -> 5,
5/6 dead reckoning -> 6, 8 simulated -> 8, otherwise 1. RMC mode letter: N (no fix), D, R, F, E,
S likewise, otherwise A. Times: TPV ``time`` (ISO 8601 UTC) -> seconds of day and date.

Verified against gpsd 3.22 (Debian): it reports ``HDT`` as ``ATT.heading`` only for talkers its
lexer knows (``GP``/``HC``... work; ``HE`` is not recognised at all), and it folds ``HDG`` into
``TPV.magtrack`` (a magnetic *course*), which we do not treat as a heading: read a magnetic
compass directly, not through gpsd.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any, Literal

from pydantic import field_validator

from app.configbase import Port
from app.devices.base import Link, Role, Sink, Source
from app.devices.driver import Driver, SourceBase
from app.devices.tcp import open_tcp
from app.nmea.build import format_sentence
from app.nmea.parse import parse
from app.nmea.sentences import GGA, HDG, HDT, RMC, Sentence

KNOTS_PER_M_S = 3600.0 / 1852.0
MAX_JSON_LINE = 256 * 1024
TALKER = "GN"

_QUALITY = {2: 2, 3: 4, 4: 5, 5: 6, 6: 6, 8: 8}
_RMC_MODE = {2: "D", 3: "R", 4: "F", 5: "E", 6: "E", 8: "S"}


def _num(obj: dict[str, Any], key: str) -> float | None:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _time_date(iso: object) -> tuple[float | None, tuple[int, int, int] | None]:
    """'2026-03-12T12:35:19.000Z' -> (45319.0, (2026, 3, 12)); anything else -> (None, None)."""
    if not isinstance(iso, str) or len(iso) < 19 or iso[10] != "T":
        return None, None
    try:
        y, mo, d = int(iso[0:4]), int(iso[5:7]), int(iso[8:10])
        hh, mm = int(iso[11:13]), int(iso[14:16])
        rest = iso[17:].rstrip("Z")
        ss = float(rest) if rest else 0.0
    except ValueError:
        return None, None
    if not (0 <= hh < 24 and 0 <= mm < 60 and 0 <= ss < 61 and 1 <= mo <= 12 and 1 <= d <= 31):
        return None, None
    return hh * 3600 + mm * 60 + ss, (y, mo, d)


class GpsdMapper:
    """Sans-I/O: gpsd JSON objects in, typed sentence values out (see the module table)."""

    def __init__(self, role: Role) -> None:
        self.role = role
        self.hdop: float | None = None
        self.satellites_used: int | None = None
        self.version: str | None = None
        self.devices: list[str] = []

    def map(self, obj: dict[str, Any]) -> list[Sentence]:
        cls = obj.get("class")
        if cls == "SKY":
            self._sky(obj)
        elif cls == "VERSION":
            self.version = str(obj.get("release", "")) or None
        elif cls == "DEVICES":
            devs = obj.get("devices")
            if isinstance(devs, list):
                self.devices = [str(d.get("path")) for d in devs if isinstance(d, dict)]
        elif cls == "TPV" and self.role == "gps":
            return self._tpv(obj)
        elif cls == "ATT" and self.role == "compass":
            return self._att(obj)
        return []

    def _sky(self, obj: dict[str, Any]) -> None:
        hdop = _num(obj, "hdop")
        if hdop is not None and hdop >= 0:
            self.hdop = hdop
        u = obj.get("uSat")
        if isinstance(u, int) and not isinstance(u, bool):
            self.satellites_used = u
        else:
            sats = obj.get("satellites")
            if isinstance(sats, list):
                self.satellites_used = sum(
                    1 for s in sats if isinstance(s, dict) and s.get("used") is True
                )

    def _tpv(self, obj: dict[str, Any]) -> list[Sentence]:
        mode = obj.get("mode")
        mode = mode if isinstance(mode, int) and not isinstance(mode, bool) else 0
        status = obj.get("status")
        status = status if isinstance(status, int) and not isinstance(status, bool) else 1
        fix = mode >= 2
        time_s, date = _time_date(obj.get("time"))
        lat = _num(obj, "lat") if fix else None
        lon = _num(obj, "lon") if fix else None
        if lat is None or lon is None:
            lat = lon = None
        alt = _num(obj, "altMSL")
        if alt is None:
            alt = _num(obj, "alt")
        speed = _num(obj, "speed")
        quality = (_QUALITY.get(status, 1)) if fix and lat is not None else 0
        gga = GGA(
            talker=TALKER,
            time_s=time_s,
            lat_deg=lat,
            lon_deg=lon,
            quality=quality,
            satellites=self.satellites_used,
            hdop=self.hdop,
            alt_m=alt if mode >= 3 else None,
            geoid_sep_m=_num(obj, "geoidSep"),
        )
        rmc = RMC(
            talker=TALKER,
            time_s=time_s,
            valid=fix and lat is not None,
            lat_deg=lat,
            lon_deg=lon,
            sog_kn=None if speed is None else abs(speed) * KNOTS_PER_M_S,
            cog_deg=_num(obj, "track"),
            date=date,
            variation_deg=_num(obj, "magvar"),
            mode=_RMC_MODE.get(status, "A") if fix and lat is not None else "N",
        )
        return [gga, rmc]

    def _att(self, obj: dict[str, Any]) -> list[Sentence]:
        out: list[Sentence] = []
        heading = _num(obj, "heading")
        if heading is not None:
            out.append(HDT(TALKER, heading % 360.0))
        mheading = _num(obj, "mheading")
        if mheading is not None:
            out.append(HDG(TALKER, mheading % 360.0, None, None))
        return out


class GpsdSource(Source):
    """Positions (role ``gps``) or headings (role ``compass``) from a gpsd daemon."""

    kind = "gpsd"

    def __init__(
        self,
        name: str,
        role: Role,
        sink: Sink,
        *,
        host: str = "127.0.0.1",
        port: int = 2947,
        device: str | None = None,
        **kw: Any,
    ) -> None:
        super().__init__(name, role, sink, **kw)
        self.host = host
        self.port = port
        self.device = device
        self.mapper = GpsdMapper(role)
        self._buf = b""
        self._health.detail.update({"address": f"{host}:{port}", "device": device})

    async def write(self, data: bytes) -> bool:
        """gpsd is not a way to the device: nothing is written (counted as dropped)."""
        self._health.writes_dropped += 1
        return False

    def watch_command(self) -> bytes:
        watch: dict[str, object] = {"enable": True, "json": True}
        if self.device:
            watch["device"] = self.device
        return b"?WATCH=" + json.dumps(watch, separators=(",", ":")).encode() + b"\n"

    async def _open(self) -> Link:
        link = await open_tcp(self.host, self.port)
        try:
            await link.write(self.watch_command())
        except BaseException:
            await link.close()
            raise
        return link

    def _session_started(self) -> None:
        self._buf = b""

    def _on_data(self, data: bytes, key: str) -> None:
        buf = self._buf + data
        *lines, self._buf = buf.split(b"\n")
        if len(self._buf) > MAX_JSON_LINE:
            self._health.drop("too_long", 1)
            self._buf = b""
        for raw in lines:
            if raw.strip():
                self._object(raw)

    def _object(self, raw: bytes) -> None:
        try:
            obj = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            self._health.drop("bad_json", 1)
            return
        if not isinstance(obj, dict):
            self._health.drop("bad_json", 1)
            return
        if obj.get("class") == "ERROR":
            self._health.error(f"gpsd: {obj.get('message')}")
            return
        values = self.mapper.map(obj)
        if obj.get("class") in ("VERSION", "DEVICES"):
            self._health.detail.update(
                {"gpsd_version": self.mapper.version, "gpsd_devices": self.mapper.devices}
            )
        for value in values:
            try:
                line = format_sentence(value)
            except ValueError as e:
                self._health.drop("gpsd_value", 1)
                self._health.error(f"gpsd value not representable: {e}")
                continue
            self._deliver(line, parse(line))


# ------------------------------------------------------------------------------------------------
# the kind


class GpsdSourceConfig(SourceBase):
    kind: Literal["gpsd"]
    host: str = "127.0.0.1"
    port: Port = 2947
    device: str | None = None  # watch only this gpsd device (its path)

    @field_validator("role")
    @classmethod
    def _role(cls, v: Role) -> Role:
        if v == "acu":
            raise ValueError("a gpsd source gives positions (gps) or headings (compass), not acu")
        return v


def _from_config(cfg: GpsdSourceConfig, sink: Sink, overrides: Mapping[str, Any]) -> GpsdSource:
    assert cfg.role != "acu"
    return GpsdSource(
        cfg.name,
        cfg.role,
        sink,
        host=cfg.host,
        port=cfg.port,
        device=cfg.device,
        **({"no_data_timeout_s": cfg.no_data_timeout_s} | dict(overrides)),
    )


DRIVER = Driver("gpsd", GpsdSourceConfig, _from_config, writable=False)
