"""Magnetic variation (declination) for turning a magnetic compass heading into a true one.

Two parts:

- :class:`MagneticModel` wraps NOAA's World Magnetic Model package (``wmm-calculator``, import
  ``wmm``; WMM2025, valid 2025-01-01 .. 2029-12-31) behind a small cache keyed by the position
  rounded to 0.01° (about 1 km: the declination changes by well under 0.01° over that), the
  height rounded to 100 m and the date, so the per-sample cost is a dictionary look-up. The model
  is computation only (it reads its coefficient file once, on first use).
- :class:`VariationSelector` picks which variation a magnetic heading uses: the compass
  sentence's own field, else the GPS's RMC, else the model; and it holds its choice (source and
  value) for as long as a pointing window is open, so the compass's "variation lifetime" (the
  field appearing and disappearing) can never flip a window.

Declination uncertainty: NOAA's WMM2025 error model gives, for one standard deviation,
``sqrt(D_OFFSET**2 + (D_COEF / H)**2)`` degrees with D_OFFSET = 0.26°, D_COEF = 5417 nT·° and H
the horizontal field intensity in nT (about 0.32° on the Korean coast, where H ≈ 29,400 nT).
(The package's own ``get_uncertainty()`` truncates D_OFFSET to an integer and divides it by H,
which gives ~1e-5°; we compute the published formula from its ``err_model`` constants instead.)
"""

from __future__ import annotations

import datetime as _dt
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.engine.events import VariationSource

_UNIX_2000 = 946_684_800.0  # 2000-01-01T00:00:00Z: times below this are not UNIX time

Date = tuple[int, int, int]


def date_of_unix(t: float) -> Date | None:
    """The UTC calendar date of a UNIX time, or None when ``t`` is not plausibly UNIX time
    (a log with another time origin)."""
    if not (math.isfinite(t) and t >= _UNIX_2000):
        return None
    try:
        d = _dt.date(1970, 1, 1) + _dt.timedelta(days=int(t // 86400.0))
    except OverflowError:
        return None
    return (d.year, d.month, d.day)


def parse_date(text: str) -> Date:
    """``YYYY-MM-DD`` -> (year, month, day); ValueError otherwise."""
    d = _dt.date.fromisoformat(text)
    return (d.year, d.month, d.day)


@dataclass(frozen=True, slots=True)
class Declination:
    value_deg: float  # east positive
    uncertainty_deg: float  # one standard deviation (NOAA's error model)
    horizontal_nt: float  # horizontal field intensity


class MagneticModel:
    """WMM declination with a cache. ``declination()`` returns None where the model cannot
    answer (date outside the model's validity, bad position)."""

    def __init__(self, max_entries: int = 256) -> None:
        self._cache: dict[tuple[int, int, int, Date], Declination | None] = {}
        self._max = max_entries
        self._calc: Any = None
        self._err: dict[str, float] = {}
        self.computations = 0  # how many times the model itself ran (for tests and benches)

    def declination(
        self, lat_deg: float, lon_deg: float, alt_m: float, date: Date
    ) -> Declination | None:
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)):
            return None  # no model answer for a position that is not one
        key = (round(lat_deg * 100.0), round(lon_deg * 100.0), round(alt_m / 100.0), date)
        try:
            return self._cache[key]
        except KeyError:
            pass
        value = self._compute(key[0] / 100.0, key[1] / 100.0, key[2] * 100.0, date)
        if len(self._cache) >= self._max:
            self._cache.clear()
        self._cache[key] = value
        return value

    def _compute(self, lat: float, lon: float, alt_m: float, date: Date) -> Declination | None:
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 360.0 and math.isfinite(alt_m)):
            return None
        import wmm  # the package; imported on first use only

        if self._calc is None:
            self._calc = wmm.wmm_calc()
            self._err = {k: float(v) for k, v in wmm.err_model.items()}
        calc = self._calc
        self.computations += 1
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # altitude / blackout-zone notices
                calc.setup_env(lat, lon, max(alt_m, 0.0) / 1000.0, unit="km")
                calc.setup_time(*date)
                dec = float(calc.get_Bdec()[0])
                h = float(calc.get_Bh()[0])
        except (ValueError, TypeError, ArithmeticError):
            return None
        if not (math.isfinite(dec) and math.isfinite(h)):
            return None
        offset, coef = self._err.get("D_OFFSET", 0.26), self._err.get("D_COEF", 5417.0)
        unc = math.hypot(offset, coef / h) if h > 0.0 else 180.0
        return Declination(dec, min(unc, 180.0), h)


@dataclass(frozen=True, slots=True)
class Variation:
    value_deg: float
    source: VariationSource
    uncertainty_deg: float


class VariationSelector:
    """Chooses the variation for magnetic headings, and holds the choice while a window is open.

    Priority: the compass sentence's own variation field, else the GPS RMC's, else the World
    Magnetic Model at the last position and the current date. A source counts as available for
    ``hold_s`` after it was last seen (its last value is used), which bridges the compass's
    variation lifetime. While ``window_open`` the previous choice is returned unchanged.
    """

    def __init__(self, model: MagneticModel, hold_s: float) -> None:
        self.model = model
        self.hold_s = hold_s
        self.current: Variation | None = None
        self.sentence: tuple[float, float] | None = None  # last (t, value) of the HDG field
        self._rmc: tuple[float, float] | None = None
        # assumed uncertainty of a variation the compass or the GPS gives (their own model,
        # rounded to 0.1°): the same as the WMM's at mid latitudes
        self.given_uncertainty_deg = 0.35

    def seen_rmc(self, t: float, value_deg: float) -> None:
        self._rmc = (t, value_deg)

    def reset(self) -> None:
        self.current = None

    def select(
        self,
        t: float,
        sentence_var: float | None,
        window_open: bool,
        position: Callable[[], tuple[float, float, float] | None],
        date: Callable[[], Date | None],
    ) -> Variation | None:
        """The variation to use now. ``position`` and ``date`` are called only when the model
        is needed."""
        if sentence_var is not None:
            self.sentence = (t, sentence_var)
        cur = self.current
        if window_open and cur is not None:
            return cur
        new: Variation | None = None
        s = self.sentence
        if s is not None and t - s[0] <= self.hold_s:
            if cur is not None and cur.source == "sentence" and cur.value_deg == s[1]:
                return cur
            new = Variation(s[1], "sentence", self.given_uncertainty_deg)
        else:
            r = self._rmc
            if r is not None and t - r[0] <= self.hold_s:
                if cur is not None and cur.source == "rmc" and cur.value_deg == r[1]:
                    return cur
                new = Variation(r[1], "rmc", self.given_uncertainty_deg)
            else:
                pos, day = position(), date()
                if pos is not None and day is not None:
                    d = self.model.declination(pos[0], pos[1], pos[2], day)
                    if d is not None:
                        if cur is not None and cur.source == "wmm" and cur.value_deg == d.value_deg:
                            return cur
                        new = Variation(d.value_deg, "wmm", d.uncertainty_deg)
        if new is None and cur is not None and window_open:
            return cur
        self.current = new
        return new
