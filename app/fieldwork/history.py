"""The heading history of the field-work service: the last minute of corrected headings, and
the heading at any time inside it (the sample, interpolated on the circle, held, or none).

Pure (time is passed in); the service (app/fieldwork/service.py) feeds it every heading the
engine emits and asks it for the bearing service and the verification entries.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections import deque
from dataclasses import dataclass
from typing import Final

from app.engine import HeadingOutput
from app.engine.fieldwork import interpolate_deg
from app.isotime import iso

HISTORY_S: Final = 60.0  # heading history kept for the bearing service
HISTORY_MAX_SAMPLES: Final = 6000  # 100 Hz for 60 s: a bound, whatever the compass rate
SNAP_S: Final = 0.001  # a time this close to a sample takes the sample (ISO time precision)
FUTURE_SKEW_S: Final = 0.5  # a requested time this far ahead of the clock is still "now"


@dataclass(frozen=True, slots=True)
class HeadingSample:
    t: float
    heading_deg: float | None  # None: no valid heading (mode V)
    heading_raw_deg: float | None
    correction_deg: float | None
    mode: str
    uncertainty_deg: float | None
    correction_id: int | None

    @classmethod
    def of(cls, h: HeadingOutput) -> HeadingSample:
        return cls(
            h.t, h.heading_deg, h.heading_raw_deg, h.correction_deg, h.mode, h.uncertainty_deg,
            h.correction_id,
        )  # fmt: skip


@dataclass(frozen=True, slots=True)
class HeadingAt:
    """The heading at a requested time: ``source`` is ``sample`` (within 1 ms of one),
    ``interpolated``, ``held`` (after the newest sample, within the compass timeout) or
    ``none`` (no valid heading then: ``sample.heading_deg`` is None)."""

    t: float
    sample: HeadingSample
    source: str


@dataclass(frozen=True, slots=True)
class EntryHeading:
    """The heading a verification entry is computed with."""

    t: float  # the time of the measurement (the window's end)
    heading_deg: float
    heading_raw_deg: float
    average_s: float  # 0: the single heading at t
    samples: int
    mode: str
    correction_deg: float | None
    correction_id: int | None
    uncertainty_deg: float | None


class OutOfHistory(ValueError):
    """The requested time is not covered by the heading history."""


class HeadingRing:
    """The recent headings, oldest first, at most ``span_s`` seconds and ``max_samples``."""

    def __init__(self, span_s: float = HISTORY_S, max_samples: int = HISTORY_MAX_SAMPLES) -> None:
        self.span_s = span_s
        self._t: deque[float] = deque(maxlen=max_samples)
        # the heading events as they came (the runtime's, read-only: no copy per sample), each
        # made a HeadingSample when it is read
        self._s: deque[HeadingSample | HeadingOutput] = deque(maxlen=max_samples)

    def __len__(self) -> int:
        return len(self._t)

    @property
    def oldest_t(self) -> float | None:
        return self._t[0] if self._t else None

    @property
    def newest_t(self) -> float | None:
        return self._t[-1] if self._t else None

    def add(self, s: HeadingSample | HeadingOutput) -> None:
        """Append a sample (or a heading event, kept as it is); one at the newest time replaces
        it (a heading re-sent after an operator action), an older one is dropped (time never
        runs backwards here). O(1), nothing allocated: it runs at every compass sample."""
        t = s.t
        if not -math.inf < t < math.inf:  # math.isfinite, without the call
            return
        ts = self._t
        if ts:
            last = ts[-1]
            if t <= last:
                if t == last:
                    self._s[-1] = s
                return
        ts.append(t)
        self._s.append(s)
        if ts[0] < t - self.span_s:
            horizon = t - self.span_s
            while ts[0] < horizon:
                ts.popleft()
                self._s.popleft()

    def window(self, t0: float, t1: float) -> list[HeadingSample]:
        """The samples with t0 <= t <= t1, oldest first."""
        i = bisect.bisect_left(self._t, t0)
        j = bisect.bisect_right(self._t, t1)
        return [_sample(s) for s in itertools.islice(self._s, i, max(i, j))]

    def at(self, t: float, *, now: float, gap_s: float) -> HeadingAt:
        """The heading at ``t``. Raises :class:`OutOfHistory` for a time before the oldest
        sample or after ``now`` (+ a little clock skew). Samples further apart than ``gap_s``
        (the compass timeout) are not interpolated across: that time had no heading."""
        if not math.isfinite(t):
            raise OutOfHistory("time must be a finite time")
        if t > now + FUTURE_SKEW_S:
            raise OutOfHistory(f"time {iso(t)} is in the future (now {iso(now)})")
        n = len(self._t)
        if n == 0:
            raise OutOfHistory("no heading has been recorded yet")
        if t < self._t[0] - SNAP_S:
            raise OutOfHistory(
                f"time {iso(t)} is older than the heading history "
                f"(the last {self.span_s:g} s: from {iso(self._t[0])})"
            )
        i = bisect.bisect_left(self._t, t)
        if i < n and self._t[i] - t <= SNAP_S:
            return HeadingAt(
                t, _sample(self._s[i]), "sample" if self._s[i].heading_deg is not None else "none"
            )
        if i > 0 and t - self._t[i - 1] <= SNAP_S:
            s = _sample(self._s[i - 1])
            return HeadingAt(t, s, "sample" if s.heading_deg is not None else "none")
        if i >= n:
            newest = _sample(self._s[-1])
            if t - newest.t <= gap_s and newest.heading_deg is not None:
                return HeadingAt(t, newest, "held")
            return HeadingAt(t, _invalid(t), "none")
        a, b = _sample(self._s[i - 1]), _sample(self._s[i])
        if b.t - a.t > gap_s:
            return HeadingAt(t, _invalid(t), "none")
        nearer = a if t - a.t <= b.t - t else b
        if nearer.heading_deg is None:
            return HeadingAt(t, _invalid(t), "none")
        if a.heading_deg is None or b.heading_deg is None:
            return HeadingAt(t, nearer, "held")
        frac = (t - a.t) / (b.t - a.t)
        raw = None
        if a.heading_raw_deg is not None and b.heading_raw_deg is not None:
            raw = interpolate_deg(a.heading_raw_deg, b.heading_raw_deg, frac)
        s = HeadingSample(
            t, interpolate_deg(a.heading_deg, b.heading_deg, frac), raw, nearer.correction_deg,
            nearer.mode, nearer.uncertainty_deg, nearer.correction_id,
        )  # fmt: skip
        return HeadingAt(t, s, "interpolated")


def _sample(s: HeadingSample | HeadingOutput) -> HeadingSample:
    return s if isinstance(s, HeadingSample) else HeadingSample.of(s)


def _invalid(t: float) -> HeadingSample:
    return HeadingSample(t, None, None, None, "V", None, None)
