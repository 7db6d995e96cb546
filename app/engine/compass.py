"""The compass part of the engine: its samples, its true heading, its step tests.

Owns the compass state: the last true heading and whether it is valid, the samples of the
open pointing window's time span (``_cq``, with running statistics ``_carc``), the magnetic
variation in use (``VariationSelector``), the split-half step test's scatter at this site
(``_half_diffs``) and the last window's compass noise. Every compass sentence becomes a true
heading here (HDT/THS as they are; HDG/HDM with the variation: sentence, RMC, WMM) and emits
a :class:`HeadingOutput` with the engine's current output.

A mixin of :class:`app.engine.core.Engine`: what it uses of the other parts is declared at the
end of the class, under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING, Any

from app.engine import evidence as _evidence
from app.engine.angles import _Arc, _scatter, _wrap360
from app.engine.config import _SCATTER_RESULTS, EngineConfig, Step, gate_text
from app.engine.events import Event, HeadingOutput, Mode, Result
from app.engine.magnetic import Date, MagneticModel, VariationSelector, date_of_unix, parse_date
from app.nmea.sentences import HDG, HDM, HDT, THS

_INF = math.inf


class CompassPart:
    """Compass samples, true headings and the step tests (a part of :class:`Engine`)."""

    _magnetic: MagneticModel
    _variation: VariationSelector
    _wmm_date: Date | None
    _heading_raw: float | None
    _compass_t: float | None
    _compass_seen_t: float | None
    _compass_kind: str | None
    _compass_invalid: str | None
    _compass_lost: bool
    _day_key: float
    _day_date: Date | None
    _cq: deque[tuple[float, float]]
    _carc: _Arc
    _half_diffs: deque[float]
    _compass_noise_deg: float

    def _init_compass(self, magnetic: MagneticModel | None) -> None:
        self._magnetic = magnetic if magnetic is not None else MagneticModel()
        self._variation = VariationSelector(self._magnetic, self.config.variation_hold_s)
        self._wmm_date = parse_date(self.config.wmm_date) if self.config.wmm_date else None
        self._heading_raw = None
        self._compass_t = None  # last valid compass sample
        self._compass_seen_t = None  # last compass sentence, valid or not
        self._compass_kind = None
        self._compass_invalid = None  # gate key when the last sample was invalid
        self._compass_lost = False
        self._day_key = -1.0
        self._day_date = None
        self._cq = deque()  # compass (t, true heading) in the span
        self._carc = _Arc()  # statistics of the compass samples in _cq
        # |difference| of the compass means of each window's halves since the vehicle moved
        self._half_diffs = deque(maxlen=_SCATTER_RESULTS)
        self._compass_noise_deg = 0.0  # rms of compass samples about their mean, last window

    def _on_hdt(self, t: float, s: HDT) -> list[Event]:
        self._compass_kind = "HDT"
        return self._compass(t, s.heading_deg)

    def _on_ths(self, t: float, s: THS) -> list[Event]:
        self._compass_kind = "THS"
        if s.mode == "V" or s.heading_deg is None:
            return self._compass_bad(t, "no_compass")
        return self._compass(t, s.heading_deg)

    def _on_hdg(self, t: float, s: HDG) -> list[Event]:
        self._compass_kind = "HDG"
        dev = s.deviation_deg
        mag = s.heading_deg + dev if dev and -_INF < dev < _INF else s.heading_deg
        var = s.variation_deg
        if var is not None and not -180.0 <= var <= 180.0:  # also NaN
            var = None
        sel = self._variation
        cur = sel.current
        if cur is not None:
            # fast path: the choice cannot change (a window holds it, or the sentence repeats
            # the variation in use)
            if var is not None:
                sel.sentence = (t, var)
                if self._win or (cur.source == "sentence" and cur.value_deg == var):
                    return self._compass(t, mag + cur.value_deg)
            elif self._win:
                return self._compass(t, mag + cur.value_deg)
            elif cur.source == "sentence":
                # no field this time: the sentence's last one stays in use within its hold
                # (what the selector would answer, without the call)
                last = sel.sentence
                if last is not None and t - last[0] <= sel.hold_s and cur.value_deg == last[1]:
                    return self._compass(t, mag + cur.value_deg)
        return self._magnetic_heading(t, mag, var)

    def _on_hdm(self, t: float, s: HDM) -> list[Event]:
        self._compass_kind = "HDM"
        cur = self._variation.current
        if cur is not None and self._win:
            return self._compass(t, s.heading_deg + cur.value_deg)
        return self._magnetic_heading(t, s.heading_deg, None)

    def _magnetic_heading(self, t: float, mag: float, sentence_var: float | None) -> list[Event]:
        v = self._variation.select(
            t, sentence_var, bool(self._win), self._fix_position, lambda: self._date(t)
        )
        if v is None:
            return self._compass_bad(t, "no_variation")
        return self._compass(t, mag + v.value_deg)

    def _date(self, t: float) -> Date | None:
        day = t // 86400.0
        if day == self._day_key:
            d = self._day_date
        else:
            d = date_of_unix(t)
            self._day_key, self._day_date = day, d
        if d is not None:
            return d
        return self._rmc_date if self._rmc_date is not None else self._wmm_date

    def _compass_bad(self, t: float, gate: str) -> list[Event]:
        self._compass_seen_t = t
        self._compass_invalid = gate
        self._heading_raw = None
        events: list[Event] = []
        if not self._compass_lost:
            self._compass_lost = True
            self._raise(t, "compass_lost", events, detail=gate_text(gate, self.config))
            self._update(t, events)
        if self._emit_headings:
            corr, _, _, cid = self._out
            events.append(
                HeadingOutput(
                    t,
                    None,
                    None,
                    corr,
                    "V",
                    None,
                    cid,
                    self._step,
                    self._last_gate,
                    len(self._win),
                    len(self._results),
                    "invalid",
                    self._ev.since_t if self._ev.reason == "invalid" else t,
                )
            )
        return events

    def _compass(self, t: float, heading: float) -> list[Event]:
        if not 0.0 <= heading < 360.0:
            if not math.isfinite(heading):
                return self._compass_bad(t, "no_compass")
            heading = _wrap360(heading)
        self._compass_t = self._compass_seen_t = t
        self._heading_raw = heading
        if self._ev.ref is not None:  # the CUSUM watches a verified correction's compass
            self._ev.add_compass(heading)
        cq = self._cq
        if self._win:
            cq.append((t, heading))
            self._carc.add(heading)
        else:  # only the latest sample matters until a window starts (it rebuilds _carc)
            cq.clear()
            cq.append((t, heading))
        events: list[Event] | None = None
        if t >= self._ev.next_t:  # the fast compass test, against the last window
            jump = self._ev.check_compass(t, self._carc, cq[0][0] if self._win else None)
            if jump is not None:
                events = []
                self._compass_jumped(t, jump, events)
        if self._compass_lost:
            events = events if events is not None else []
            self._compass_lost = False
            self._compass_invalid = None
            self._clear_alarm(t, "compass_lost", "compass heading back", None, events)
            self._update(t, events)
        if t > self._ages_at:
            events = events if events is not None else []
            self._check_age(t)
            self._update(t, events)
        if not self._emit_headings:
            return events if events is not None else []
        corr, mode, unc, cid = self._out
        if corr is None:
            h = heading
        else:
            h = heading + corr
            if h >= 360.0:
                h -= 360.0
            elif h < 0.0:
                h += 360.0
                if h >= 360.0:  # a tiny negative sum rounds to exactly 360.0
                    h = 0.0
        out = HeadingOutput(
            t,
            heading,
            h,
            corr,
            mode,
            unc,
            cid,
            self._step,
            self._last_gate,
            len(self._win),
            len(self._results),
            self._ev.reason,
            self._ev.since_t,
        )
        if events is None:
            return [out]
        events.append(out)
        return events

    def _compass_stepped(self, halves: tuple[float, int, int] | None) -> bool:
        """True when the compass means of the window's first and second halves (in time)
        differ by more than chance allows: max(compass_step_deg, 4 standard deviations of the
        difference). The standard deviation is the larger of the samples' own (their rms, as
        if independent) and the scatter of the last windows' half differences at this site
        (median / 0.6745, once there are 3): a compass whose noise is correlated over seconds,
        or that wanders slowly, differs between halves more than its rms shows, and that is
        no step. ``halves`` is from :func:`_circ_halves`."""
        if halves is None:
            return False
        diff, n1, n2 = halves
        sd = max(self._carc.rms() * math.sqrt(1.0 / n1 + 1.0 / n2), _scatter(self._half_diffs))
        self._half_diffs.append(diff)
        return diff > max(self.config.compass_step_deg, 4.0 * sd)

    def _compass_spread_ok(self, t: float, events: list[Event]) -> bool:
        """Motion check on the compass samples of the window so far (exact, O(1))."""
        if self._carc.n > 1 and self._carc.spread() > self.config.max_compass_spread_deg:
            self._motion(t, "moving_compass", events)
            return False
        return True

    def _compass_jumped(self, t: float, jump: float, events: list[Event]) -> None:
        """The fast compass test saw a step while the vehicle stands: not verified now. The
        window and the results go on: the split-half and the result step tests keep a step
        out of the next correction, which confirms or re-corrects as before."""
        self._count("compass_jump")
        if self._moving:
            return
        self._end_verified("compass_jump")
        self._update(t, events)

    def _compass_dict(self) -> dict[str, Any]:
        """The compass and the variation in use, for the snapshot."""
        var = self._variation.current
        return {
            "kind": self._compass_kind,
            "t": self._compass_t,
            "variation_deg": var.value_deg if var is not None else None,
            "variation_source": var.source if var is not None else None,
            "variation_uncertainty_deg": var.uncertainty_deg if var is not None else None,
            "invalid_reason": self._compass_invalid,
        }

    if TYPE_CHECKING:  # of the other parts (they own it)
        _ages_at: float
        _emit_headings: bool
        _ev: _evidence.Evidence
        _last_gate: str | None
        _moving: bool
        _out: tuple[float | None, Mode, float | None, int | None]
        _results: list[Result]
        _rmc_date: Date | None
        _step: Step
        _win: deque[tuple[float, float, float | None, tuple[float, float, float, float] | None]]
        config: EngineConfig

        def _check_age(self, t: float) -> None: ...
        def _clear_alarm(
            self, t: float, key: str, reason: str, author: str | None, events: list[Event]
        ) -> None: ...
        def _count(self, gate: str) -> None: ...
        def _end_verified(self, key: str) -> None: ...
        def _fix_position(self) -> tuple[float, float, float] | None: ...
        def _motion(self, t: float, gate: str, events: list[Event]) -> None: ...
        def _raise(
            self, t: float, key: str, events: list[Event], detail: str | None = None
        ) -> None: ...
        def _update(self, t: float, events: list[Event]) -> None: ...
