"""The one rule for times and numbers in the API's JSON, applied where a value leaves the server
(REST answers and stream events), not field by field.

Times: ISO 8601 UTC with milliseconds and ``Z`` (``2026-12-12T05:41:22.123Z``). A time the
runtime holds as UNIX seconds is written as ISO under the same key, except where the answer
carries its ISO twin ``<key>_iso`` next to it (the corrections and actions lists: ``t``,
``decided_at``, ``created_at`` stay UNIX seconds for the readers that have them, rounded to the
millisecond). A time is a number under ``t``, ``time``, ``since``, ``last_sent``, or a key ending
in ``_t`` or ``_at`` or starting ``t_`` (``t_start``, ``t_end``, ``last_error_t``, ``decided_at``).

Numbers are rounded to the precision they have:
- latitudes and longitudes (``lat``, ``lon``, ``…_lat``, ``…_lon``, ``…_lat_deg``,
  ``…_lon_deg``): 1e-7° (about 1 cm);
- other angles (``…_deg``): 0.001°;
- durations and rates in seconds (``…_s``): 0.001; lengths (``…_m``) and speeds (``…_kn``):
  0.001;
- any other number: 6 decimals (enough to drop binary noise such as ``44.099999999999994``).

The simulator's truth (``truth``) counts simulated seconds, not UNIX time: its numbers are
rounded but its ``t`` stays a number. The replay JSON of ``satcompass replay`` is not made
here (its contract in DESIGN.md is unchanged).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Final

from app.isotime import iso

POSITION_DECIMALS: Final = 7
ANGLE_DECIMALS: Final = 3
SECONDS_DECIMALS: Final = 3
OTHER_DECIMALS: Final = 6

_TIME_KEYS: Final = frozenset({"t", "time", "since", "last_sent"})
_POSITION_KEYS: Final = frozenset({"lat", "lon"})
_NO_TIMES: Final = frozenset({"truth"})


def is_time_key(key: str) -> bool:
    return key in _TIME_KEYS or key.endswith(("_t", "_at")) or key.startswith("t_")


def decimals_for(key: str) -> int:
    """How many decimals a number under ``key`` keeps."""
    if key in _POSITION_KEYS or key.endswith(("_lat", "_lon", "lat_deg", "lon_deg")):
        return POSITION_DECIMALS
    if key.endswith("_deg"):
        return ANGLE_DECIMALS
    if key.endswith(("_s", "_m", "_kn")):
        return SECONDS_DECIMALS
    return OTHER_DECIMALS


_RULES: dict[str, tuple[bool, int]] = {}


def _rule(key: str) -> tuple[bool, int]:
    """(is a time, decimals) for ``key``, worked out once per key name."""
    rule = _RULES.get(key)
    if rule is None:
        rule = (is_time_key(key), decimals_for(key))
        if len(_RULES) < 4096:  # keys come from our code, but bound it anyway
            _RULES[key] = rule
    return rule


def _number(decimals: int, v: float) -> float | None:
    if v != v or v in (math.inf, -math.inf):
        return None  # JSON has no NaN or infinity
    r = round(v, decimals)
    return 0.0 if r == 0 else r  # no "-0.0"


def wire(value: Any, key: str = "", times: bool = True) -> Any:
    """``value`` (a JSON-able dict, list or scalar) with times as ISO strings and numbers rounded
    by the rule above. Returns new containers; the input is not changed."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        inner_times = times and key not in _NO_TIMES
        for k, v in value.items():
            tv = type(v)
            if tv is float or (tv is int and inner_times):
                is_time, decimals = _rule(k)
                if is_time:
                    if inner_times and f"{k}_iso" not in value:
                        out[k] = iso(float(v)) if math.isfinite(v) else None
                    else:
                        out[k] = round(v, SECONDS_DECIMALS) if tv is float else v
                elif tv is float:
                    out[k] = _number(decimals, v)
                else:
                    out[k] = v
            elif tv is dict or tv is list or tv is tuple or isinstance(v, dict | list | tuple):
                out[k] = wire(v, k, inner_times)
            else:
                out[k] = v
        return out
    if isinstance(value, list | tuple):
        return [wire(v, key, times) for v in value]
    if type(value) is float:
        return _number(_rule(key)[1], value)
    return value


def wired(data: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`wire` for one JSON object (typed for the routes)."""
    out: dict[str, Any] = wire(data)
    return out
