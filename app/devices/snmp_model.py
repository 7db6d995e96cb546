"""SNMP ACU models: a model's OIDs -> one ``$PSATS`` status (sans-I/O, no pysnmp).

Theory of operation
-------------------
Many antenna controllers (sat-nms ACU, Cobham SAILOR VSAT, Intellian via its NMS, ...) expose
their state through an SNMP agent with an enterprise MIB of their own. There is no common MIB,
so a *model* says, for each PSATS field, which OID carries it and how to read it:

==========  ========================================================================
field       meaning (DESIGN.md's ``$PSATS``)
==========  ========================================================================
mode        tracking mode; its raw values are mapped to ``I S T B W`` by ``values``
lock        tuner/modem lock; raw values mapped to true/false by ``values`` (default:
            a non-zero number is locked) — or, without a lock OID, derived from the
            signal and the source's ``lock_threshold`` as for a Sea Tel DAC
sat_id      the satellite's short name as the ACU knows it (a string)
sat_lon     its longitude, degrees east
az_rel      antenna azimuth relative to the bow, degrees
az_true     the absolute azimuth the ACU believes it points at
hdg_used    the heading the ACU is using
el          antenna elevation, degrees
signal      signal level, any number
heading     (write) where to SET the corrected heading, if the ACU takes one
==========  ========================================================================

A number is read as ``raw × scale + offset`` (an ACU that reports tenths of a degree has
``scale = 0.1``); a string that holds a decimal number is read the same way. Every field but
``mode`` is optional, but a status needs a pointing sample just as a ``$PSATS`` sentence does:
``az_rel``, or both ``az_true`` and ``hdg_used``.

Models are TOML files (``snmp_models/<name>.toml`` in this package, or any path); a source's
``oids`` table overrides single OIDs of its model. A value the model cannot read (an unmapped
mode, text where a number belongs, an angle out of range) makes the whole status a reject with
a reason key (``snmp.value``, ``snmp.mode``, ``snmp.missing``), counted in the source's health,
never a guess: a wrong "tracking" is worse than none.
"""

from __future__ import annotations

import functools
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final, cast

from app.nmea.sentences import PSATS, AcuMode

MODELS_DIR: Final = Path(__file__).resolve().parent / "snmp_models"
FIELDS: Final = (
    "mode",
    "lock",
    "sat_id",
    "sat_lon",
    "az_rel",
    "az_true",
    "hdg_used",
    "el",
    "signal",
    "heading",
)
MODES: Final = frozenset("ISTBW")
_OID = re.compile(r"\.?[0-2](?:\.\d+)+")


class ModelError(ValueError):
    """A model file or an OID override that cannot be used (the message names the key)."""


@dataclass(frozen=True, slots=True)
class FieldMap:
    """Where one field lives and how to read its raw value."""

    oid: str
    scale: float = 1.0
    offset: float = 0.0
    values: Mapping[str, str | bool] = field(default_factory=dict)  # raw text -> value

    def number(self, raw: object) -> float | None:
        """``raw × scale + offset``; None if raw is no finite number."""
        if isinstance(raw, bool):
            return None
        if isinstance(raw, int | float):
            v = float(raw)
        elif isinstance(raw, str | bytes):
            try:
                v = float(_text(raw).strip())
            except ValueError:
                return None
        else:
            return None
        v = v * self.scale + self.offset
        return v if math.isfinite(v) else None


@dataclass(frozen=True, slots=True)
class Rejected:
    """A status the model could not read: ``reason`` is a health counter key."""

    reason: str
    detail: str


@dataclass(frozen=True, slots=True)
class SnmpModel:
    name: str
    description: str
    fields: Mapping[str, FieldMap]

    @property
    def read_oids(self) -> list[str]:
        """The OIDs one poll GETs, in a fixed order (``heading`` is written, not read)."""
        return [f.oid for k, f in self.fields.items() if k != "heading"]

    @property
    def heading(self) -> FieldMap | None:
        return self.fields.get("heading")

    def with_oids(self, oids: Mapping[str, str]) -> SnmpModel:
        """This model with single OIDs replaced (a source's ``oids`` table)."""
        fields = dict(self.fields)
        for key, oid in oids.items():
            if key not in FIELDS:
                raise ModelError(f"oids.{key}: not a field (known: {', '.join(FIELDS)})")
            where = _oid(oid, f"oids.{key}")
            fields[key] = replace(fields[key], oid=where) if key in fields else FieldMap(where)
        return _checked(SnmpModel(self.name, self.description, fields))

    def status(
        self, values: Mapping[str, object], lock_threshold: float | None
    ) -> PSATS | Rejected:
        """The values of one GET (OID -> raw value; a missing OID: the agent had no such
        object) -> one PSATS status, or why not."""
        f = self.fields

        def raw(key: str) -> object:
            fm = f.get(key)
            return None if fm is None else values.get(fm.oid)

        def num(key: str) -> float | None:
            fm = f.get(key)
            if fm is None or fm.oid not in values or values[fm.oid] is None:
                return None
            v = fm.number(values[fm.oid])
            if v is None:
                raise _Bad("snmp.value", f"{key}: {values[fm.oid]!r} is not a number")
            return v

        try:
            mode_raw = raw("mode")
            if mode_raw is None:
                return Rejected("snmp.missing", "mode: no value")
            mode = _mapped(f["mode"], mode_raw)
            if not isinstance(mode, str) or mode not in MODES:
                return Rejected("snmp.mode", f"mode: raw value {_text(mode_raw)!r} is not mapped")
            signal = num("signal")
            if "lock" in f:
                lock_raw = raw("lock")
                if lock_raw is None:
                    return Rejected("snmp.missing", "lock: no value")
                locked = _lock(f["lock"], lock_raw)
            elif lock_threshold is not None:
                locked = signal is not None and signal >= lock_threshold
            else:  # pragma: no cover - the source's config refuses this combination
                locked = False
            az_rel = _angle360(num("az_rel"), "az_rel")
            az_true = _angle360(num("az_true"), "az_true")
            hdg_used = _angle360(num("hdg_used"), "hdg_used")
            el = num("el")
            if el is not None and not -90.0 <= el <= 90.0:
                raise _Bad("snmp.value", f"el: {el:g} is not an elevation")
            sat_lon = num("sat_lon")
            if sat_lon is not None:
                if not -360.0 <= sat_lon <= 360.0:
                    raise _Bad("snmp.value", f"sat_lon: {sat_lon:g} is not a longitude")
                sat_lon = (sat_lon + 180.0) % 360.0 - 180.0
        except _Bad as e:
            return Rejected(e.reason, e.detail)
        sat_raw = raw("sat_id")
        sat_id = _text(sat_raw).strip() if sat_raw is not None else ""
        sat_id = "".join(c for c in sat_id if c.isalnum() or c in "-_. ")[:16].strip()
        # a status without a pointing sample still tells mode and lock: the engine's
        # no_pointing gate then says why no window fills
        return PSATS(
            time_s=None,
            mode=cast(AcuMode, mode),
            locked=locked,
            sat_id=sat_id or None,
            sat_lon_deg=sat_lon,
            az_rel_deg=az_rel,
            az_true_deg=az_true,
            hdg_used_deg=hdg_used,
            el_deg=el,
            signal=signal,
        )

    def heading_value(self, heading_deg: float) -> int | None:
        """The integer to SET for a heading (``(heading − offset) / scale``), None without a
        heading OID."""
        fm = self.heading
        if fm is None:
            return None
        v = round(((heading_deg - fm.offset) % 360.0) / fm.scale)
        full = round(360.0 / abs(fm.scale))
        return v - full if v >= full else v


class _Bad(Exception):
    def __init__(self, reason: str, detail: str) -> None:
        self.reason, self.detail = reason, detail


def _text(raw: object) -> str:
    if isinstance(raw, bytes):
        return raw.decode("latin-1")
    return str(raw)


def _mapped(fm: FieldMap, raw: object) -> str | bool | None:
    key = _text(raw).strip()
    if key in fm.values:
        return fm.values[key]
    return None if fm.values else key


def _lock(fm: FieldMap, raw: object) -> bool:
    if fm.values:
        v = _mapped(fm, raw)
        if not isinstance(v, bool):
            raise _Bad("snmp.value", f"lock: raw value {_text(raw)!r} is not mapped")
        return v
    n = fm.number(raw)
    if n is None:
        raise _Bad("snmp.value", f"lock: {_text(raw)!r} is not a number")
    return n != 0.0


def _angle360(v: float | None, key: str) -> float | None:
    if v is None:
        return None
    if not -360.0 <= v <= 720.0:
        raise _Bad("snmp.value", f"{key}: {v:g} is not an azimuth")
    return v % 360.0


def _oid(v: object, where: str) -> str:
    if not isinstance(v, str) or not _OID.fullmatch(v.strip()):
        raise ModelError(f"{where}: {v!r} is not a numeric OID such as 1.3.6.1.4.1.8072.1.0")
    return v.strip().lstrip(".")


def _checked(m: SnmpModel) -> SnmpModel:
    if "mode" not in m.fields:
        raise ModelError(f"model {m.name!r}: needs a mode OID")
    if "az_rel" not in m.fields and not {"az_true", "hdg_used"} <= m.fields.keys():
        raise ModelError(f"model {m.name!r}: needs az_rel, or both az_true and hdg_used")
    for key, fm in m.fields.items():
        if fm.scale == 0 or not math.isfinite(fm.scale) or not math.isfinite(fm.offset):
            raise ModelError(f"model {m.name!r}: {key}.scale must be a non-zero number")
        if key == "mode" and fm.values:
            bad = [v for v in fm.values.values() if v not in MODES]
            if bad:
                raise ModelError(f"model {m.name!r}: mode.values maps to {bad!r}, not one of ISTBW")
        if key == "lock" and fm.values:
            bad = [v for v in fm.values.values() if not isinstance(v, bool)]
            if bad:
                raise ModelError(f"model {m.name!r}: lock.values must map to true or false")
    return m


def parse_model(data: Mapping[str, Any], name: str) -> SnmpModel:
    """A model from its TOML table (see ``snmp_models/playpen.toml`` for the layout)."""
    unknown = set(data) - {"name", "description", *FIELDS}
    if unknown:
        raise ModelError(f"model {name!r}: unknown key {sorted(unknown)[0]!r}")
    fields: dict[str, FieldMap] = {}
    for key in FIELDS:
        spec = data.get(key)
        if spec is None:
            continue
        if isinstance(spec, str):
            spec = {"oid": spec}
        if not isinstance(spec, Mapping):
            raise ModelError(f"model {name!r}: {key} must be an OID or a table")
        extra = set(spec) - {"oid", "scale", "offset", "values"}
        if extra:
            raise ModelError(f"model {name!r}: {key}.{sorted(extra)[0]} is not a key")
        try:
            scale = float(spec.get("scale", 1.0))
            offset = float(spec.get("offset", 0.0))
        except (TypeError, ValueError):
            raise ModelError(f"model {name!r}: {key}.scale/offset must be numbers") from None
        values = spec.get("values", {})
        if not isinstance(values, Mapping):
            raise ModelError(f"model {name!r}: {key}.values must be a table")
        fields[key] = FieldMap(
            oid=_oid(spec.get("oid"), f"model {name!r}: {key}.oid"),
            scale=scale,
            offset=offset,
            values={str(k): v for k, v in values.items()},
        )
    return _checked(
        SnmpModel(str(data.get("name", name)), str(data.get("description", "")), fields)
    )


def builtin_models() -> list[str]:
    return sorted(p.stem for p in MODELS_DIR.glob("*.toml"))


@functools.lru_cache(maxsize=32)
def load_model(name_or_path: str) -> SnmpModel:
    """A built-in model by name, or a model file by path. Read once per process: the
    configuration's check and the source's build ask for the same model (models are frozen)."""
    p = Path(name_or_path)
    if p.suffix != ".toml" and "/" not in name_or_path:
        p = MODELS_DIR / f"{name_or_path}.toml"
        if not p.is_file():
            known = ", ".join(builtin_models())
            raise ModelError(f"no SNMP model {name_or_path!r} (built in: {known}; or a .toml path)")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(f"SNMP model {str(p)!r}: cannot read it ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise ModelError(f"SNMP model {str(p)!r}: {e}") from None
    return parse_model(data, p.stem)
