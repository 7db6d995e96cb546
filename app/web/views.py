"""Plain-language views of the runtime's dicts for the console templates.

No heading math lives here (the runtime does it); these functions only choose words, units and
number formats, and they never raise on a missing or odd field: the console shows "—" instead.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any, Final

from app.config import SETTING_INFO, SETTING_RANGES, setting_number, setting_range_text
from app.geodesy import wrap360

MILS_PER_CIRCLE: Final = 6400.0

MODE_WORDS: Final[dict[str, str]] = {
    "A": "satellite-verified",
    "E": "stale/estimated",
    "M": "manual",
    "V": "no heading",
}

# Fallback words for gates the runtime names without a reason.
GATE_WORDS: Final[dict[str, str]] = {
    "vehicle_moving": "vehicle moving",
    "moving": "vehicle moving",
    "acu_not_locked": "ACU not locked",
    "acu_not_tracking": "ACU not tracking",
    "acu_stale": "no recent ACU status",
    "acu_missing": "no ACU status",
    "wrong_satellite": "wrong satellite",
    "no_fix": "no GPS fix",
    "gps_stale": "GPS position stale",
    "compass_stale": "compass heading stale",
    "compass_missing": "no compass heading",
    "compass_disturbed": "compass disturbed",
    "pointing_unstable": "antenna pointing not steady (±0.3° window)",
    "results_spread": "results disagree (±0.3°)",
    "implausible_correction": "implausible correction size",
    "awaiting_approval": "waiting for an operator's approval",
}

ALARM_WORDS: Final[dict[str, str]] = {
    "compass_disturbed": "Compass disturbed",
    "wrong_satellite": "Wrong satellite",
    "implausible_correction": "Implausible correction",
    "satellite_lost": "Satellite lost",
    "pointing_jump": "Antenna re-pointed",
    "weak_signal": "Weak satellite signal",
}

# Short words for the gates (app/engine/core.py GATES has the full sentences), where a list of
# them is shown, e.g. how often each held the procedure at this site.
GATE_SHORT: Final[dict[str, str]] = {
    "acu_silent": "no antenna status",
    "acu_not_tracking": "antenna not tracking",
    "acu_not_locked": "antenna not locked",
    "wrong_satellite": "wrong satellite",
    "no_pointing": "no antenna azimuth",
    "no_fix": "no GPS fix",
    "fix_stale": "GPS fix old",
    "moving_sog": "vehicle moving",
    "moving_drift": "vehicle drifting",
    "moving_compass": "heading changing",
    "settling": "settling after a move",
    "elevation_mismatch": "antenna elevation off",
    "no_compass": "no compass heading",
    "no_variation": "no magnetic variation",
    "acu_gap": "antenna status paused",
    "reference_failed": "reference azimuth failed",
    "pointing_spread": "antenna pointing unsteady",
    "pointing_spike": "antenna pointing spike",
    "result_step": "results stepped",
    "result_spread": "results disagree",
    "correction_too_large": "correction too large",
    "compass_step": "compass shifted",
    "attitude_changed": "attitude changed",
    "attitude_invalid": "attitude implausible",
}

# Why a correction waits or went (the engine's reason keys), in words.
REASON_WORDS: Final[dict[str, str]] = {
    "compass_disturbed": "the compass error changed while the vehicle stood (compass disturbed)",
    "correction_too_large": "the correction is larger than the automatic limit",
    "manual": "approval is manual",
    "manual approval": "approval is manual",
    "override": "a manual correction is in force",
}

# What an operator did, in words (the action log, the recent actions).
ACTION_WORDS: Final[dict[str, str]] = {
    "accept": "accepted correction",
    "reject": "rejected correction",
    "override": "set a manual correction",
    "clear": "cleared the correction",
    "ack_alarm": "acknowledged the alarm",
    "settings": "changed the settings",
    "deviation_reset": "reset the deviation curve",
    "sim.drive": "drove to a new site (simulator)",
    "sim.radar": "switched the radar (simulator)",
    "sim.satellite": "changed the satellite (simulator)",
}

STATUS_WORDS: Final[dict[str, str]] = {
    "proposed": "waiting for approval",
    "applied": "applied",
    "rejected": "rejected",
    "superseded": "superseded",
}


def num(value: Any) -> float | None:
    """A finite float, or None (for anything missing, non-numeric, NaN or infinite)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    f = float(value)
    return f if math.isfinite(f) else None


def mode_word(mode: Any) -> str:
    return MODE_WORDS.get(str(mode), "no heading")


def mode_key(mode: Any) -> str:
    """A, E, M or V (anything else is V)."""
    return str(mode) if str(mode) in MODE_WORDS else "V"


def deg(value: Any, digits: int = 1) -> str:
    """``201.3°`` or ``—``."""
    f = num(value)
    return "—" if f is None else f"{f:.{digits}f}°"


def bearing(value: Any, units: str = "deg") -> str:
    """A heading/azimuth in [0, 360): ``201.3°`` or, in mils, ``3579 mil``."""
    f = num(value)
    if f is None:
        return "—"
    f %= 360.0
    if units == "mil":
        return f"{round(f * MILS_PER_CIRCLE / 360.0) % 6400:04d} mil"
    return f"{f:05.1f}°"


def signed(value: Any, units: str = "deg") -> str:
    """A correction: ``+2.2°`` / ``-0.4°`` or ``+39 mil``."""
    f = num(value)
    if f is None:
        return "—"
    if units == "mil":
        return f"{f * MILS_PER_CIRCLE / 360.0:+.0f} mil"
    return f"{f:+.1f}°"


def age(value: Any) -> str:
    f = num(value)
    if f is None:
        return "—"
    if f < 10:
        return f"{f:.1f} s"
    if f < 3600:
        return f"{f:.0f} s"
    return f"{f / 3600:.1f} h"


def parse_time(value: Any) -> datetime | None:
    """An ISO-8601 string (``Z`` allowed) or UNIX seconds -> aware UTC datetime, else None."""
    if isinstance(value, str) and value:
        try:
            dt = datetime.fromisoformat(value.replace("Z", "+00:00"))
        except ValueError:
            return None
        return dt if dt.tzinfo else dt.replace(tzinfo=UTC)
    f = num(value)
    if f is None:
        return None
    try:
        return datetime.fromtimestamp(f, UTC)
    except (OverflowError, OSError, ValueError):
        return None


def clock(value: Any) -> str:
    """``2026-12-12 05:41:22`` UTC, or ``—``."""
    dt = parse_time(value)
    return "—" if dt is None else dt.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S")


def epoch(value: Any) -> float | None:
    dt = parse_time(value)
    return None if dt is None else dt.timestamp()


def gate_text(status: Mapping[str, Any]) -> str | None:
    """Why the procedure is held right now, in words, or None when nothing blocks."""
    blocking = status.get("blocking")
    if not isinstance(blocking, dict):
        return None
    gate = str(blocking.get("gate") or "")
    reason = blocking.get("reason")
    if gate == "wrong_satellite":
        got_acu, got_sat = status.get("acu"), status.get("satellite")
        acu: dict[str, Any] = got_acu if isinstance(got_acu, dict) else {}
        sat: dict[str, Any] = got_sat if isinstance(got_sat, dict) else {}
        reported = acu.get("sat_id") or (
            f"{acu['sat_lon_deg']:.1f}°E" if num(acu.get("sat_lon_deg")) is not None else None
        )
        configured = sat.get("name") or (
            f"{sat['lon_deg']:.1f}°E" if num(sat.get("lon_deg")) is not None else None
        )
        if reported and configured:
            return f"wrong satellite: ACU reports {reported}, configured {configured}"
    if isinstance(reason, str) and reason:
        return reason
    return GATE_WORDS.get(gate, gate.replace("_", " ") or "held")


def alarm_title(kind: Any) -> str:
    k = str(kind)
    return ALARM_WORDS.get(k, k.replace("_", " ").capitalize() or "Alarm")


def status_word(status: Any) -> str:
    return STATUS_WORDS.get(str(status), str(status or "—"))


def fill(part: Any, whole: Any) -> str:
    """``7/10`` or ``—``."""
    p, w = num(part), num(whole)
    if p is None or w is None:
        return "—"
    return f"{int(p)}/{int(w)}"


def percent(part: Any, whole: Any) -> int:
    p, w = num(part), num(whole)
    if p is None or not w:
        return 0
    return max(0, min(100, round(100 * p / w)))


# What an operator may type as a number: ASCII digits, one optional sign, one optional decimal
# point or comma. Not what Python's float() also takes: `1_0`, `1e2`, `inf`, fullwidth or
# Arabic-Indic digits.
_DECIMAL: Final = re.compile(r"[+-]?(?:[0-9]+(?:[.,][0-9]*)?|[.,][0-9]+)")


def decimal(text: str) -> float:
    """An ASCII decimal number (``12``, ``-1.5``, ``2,5``) as a float; ValueError otherwise."""
    s = text.strip()
    if len(s) > 40 or not _DECIMAL.fullmatch(s):
        raise ValueError(f"not a decimal number: {text!r}")
    return float(s.replace(",", "."))


def parse_heading_value(text: str) -> tuple[float | None, str | None]:
    """An operator-typed correction in (-180, 180] -> (value, None) or (None, message)."""
    s = text.strip().replace("°", "")
    if not s:
        return None, "Enter a correction in degrees, e.g. 2.5 or -1.2."
    try:
        value = decimal(s)
    except ValueError:
        return None, f"“{text.strip()}” is not a number of degrees."
    if not math.isfinite(value):
        return None, "The correction must be a finite number of degrees."
    if not -180.0 < value <= 180.0:
        return None, "The correction must be greater than −180° and at most 180°."
    return value, None


def gate_short(key: Any) -> str:
    k = str(key)
    return GATE_SHORT.get(k) or GATE_WORDS.get(k) or k.replace("_", " ")


def reason_words(reason: Any) -> str:
    """An engine reason key in words; a reason that already is words stays as it is."""
    if reason is None:
        return "—"
    r = str(reason)
    return REASON_WORDS.get(r) or (ALARM_WORDS.get(r, "").lower() or r.replace("_", " "))


def action_words(action: Any, target: Any = None) -> str:
    """``ack_alarm`` + ``compass_disturbed`` -> "acknowledged the alarm Compass disturbed"."""
    a = str(action)
    text = ACTION_WORDS.get(a) or a.replace("_", " ").replace(".", " ")
    if target in (None, ""):
        return text
    t = str(target)
    if a == "ack_alarm":
        return f"{text} “{alarm_title(t)}”"
    return f"{text} #{t}" if t.isdigit() else f"{text} {t}"


def setting_groups(thresholds: Any) -> list[tuple[str, list[dict[str, Any]]]]:
    """The engine settings for the Settings page, in the order and groups of
    ``app.config.SETTING_INFO``, each with its words, unit, range and kind (number, flag or
    text); a setting the table does not know comes last, under its key."""
    values: dict[str, Any] = thresholds if isinstance(thresholds, dict) else {}
    order = {k: i for i, k in enumerate(SETTING_INFO)}
    groups: dict[str, list[dict[str, Any]]] = {}
    for key in sorted(values, key=lambda k: (order.get(k, len(order)), k)):
        v = values[key]
        info = SETTING_INFO.get(key)
        unit = info.unit if info else ""
        kind = "flag" if isinstance(v, bool) else "number" if num(v) is not None else "text"
        groups.setdefault(info.group if info else "Other", []).append(
            {
                "key": key,
                "label": info.label if info else key.replace("_", " "),
                "unit": unit,
                "help": info.help if info else "",
                "range": setting_range_text(key),
                "kind": kind,
                "value": v,
                "shown": setting_number(v, unit) if kind == "number" else ("—" if v is None else v),
            }
        )
    return list(groups.items())


def heading_after(h: Any, correction: Any, units: str = "deg") -> str:
    """What a confirmation box says will be sent once it is confirmed: the compass heading now
    with ``correction`` (None: uncorrected), the sum the engine itself makes (raw + correction,
    wrapped), e.g. "Heading after Confirm: 203.4° (compass 201.2° +2.2°)."""
    hd: dict[str, Any] = h if isinstance(h, dict) else {}
    raw = num(hd.get("heading_raw_deg"))
    if raw is None:
        return "Heading after Confirm: none while there is no compass heading."
    c = num(correction)
    if c is None:
        return f"Heading after Confirm: {bearing(raw, units)} (the compass, uncorrected)."
    after = wrap360(raw + c)
    return (
        f"Heading after Confirm: {bearing(after, units)} "
        f"(compass {bearing(raw, units)} {signed(c, units)})."
    )


def arrival_words(answer: Any) -> str:
    """`` Arrives in about 62 s (20:31:12 UTC).`` for a simulator drive's answer (its
    ``arrive_in_s`` is wall-clock seconds, converted from simulated ones), else ``""``."""
    res = answer.get("result") if isinstance(answer, dict) else None
    left = num(res.get("arrive_in_s")) if isinstance(res, dict) else None
    if left is None or not isinstance(res, dict):
        return ""
    at = parse_time(res.get("arrive_at"))
    when = f" ({at.strftime('%H:%M:%S')} UTC)" if at is not None else ""
    return f" Arrives in about {left:.0f} s{when}."


def range_words(key: str, value: float) -> str | None:
    """A refused run-time setting in words for the page, e.g. "Samples per pointing window
    must be between 2 and 1000 samples; 1 is outside." (the key is in the field's tooltip)."""
    info, bounds = SETTING_INFO.get(key), SETTING_RANGES.get(key)
    if info is None or bounds is None:
        return None
    return (
        f"{info.label} must be between {setting_number(bounds[0])} and "
        f"{setting_number(bounds[1], info.unit)}; {setting_number(value)} is outside."
    )
