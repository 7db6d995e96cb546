"""Angles in a small arc: circular means and spreads, running statistics, wrapping.

Pure functions and :class:`_Arc` (O(1) running mean, spread and rms of angles near one
another), used by the compass, the pointing window and the results.
"""

from __future__ import annotations

import math
import statistics
from bisect import bisect_left
from collections import deque
from collections.abc import Iterable
from operator import itemgetter


def _scatter(diffs: deque[float]) -> float:
    """The standard deviation of a difference, from the last |differences| at this site (their
    median / 0.6745, robust to a few real steps among them); 0.0 before there are 3."""
    return statistics.median(diffs) / 0.6745 if len(diffs) >= 3 else 0.0


_first = itemgetter(0)
_second = itemgetter(1)


def _circ_mean_spread(values: list[float]) -> tuple[float, float]:
    """(circular mean in [0, 360), largest deviation from it); values must not cancel out."""
    rs = list(map(math.radians, values))
    return _mean_spread_of(values, sum(map(math.sin, rs)), sum(map(math.cos, rs)))


def _mean_spread_of(values: list[float], s: float, c: float) -> tuple[float, float]:
    """(circular mean, largest deviation from it) of ``values`` given their sums of sines and
    cosines."""
    if math.hypot(s, c) < 1e-9 * len(values):
        return 0.0, 180.0
    m = _wrap360(math.degrees(math.atan2(s, c)))
    spread = max(abs((v - m + 180.0) % 360.0 - 180.0) for v in values)
    return m, spread


def _circ_halves(
    samples: deque[tuple[float, float]], arc: _Arc
) -> tuple[float, float, tuple[float, int, int] | None]:
    """Circular mean and spread of the headings of ``samples`` ((t, heading), t ascending), and,
    when each half of the time span holds at least 4 samples, (|difference of the two halves'
    circular means|, samples in the first half, in the second). One pass of sines and cosines
    serves both. ``arc`` holds the same headings: its lowest and highest deviation give the
    spread without another pass (exact for the small arcs a window admits)."""
    values = list(map(_second, samples))
    rs = list(map(math.radians, values))
    sins = list(map(math.sin, rs))
    coss = list(map(math.cos, rs))
    s, c = sum(sins), sum(coss)
    n = len(values)
    if arc.n == n and n and math.hypot(s, c) >= 1e-9 * n and arc.hi - arc.lo < 90.0:
        mean = _wrap360(math.degrees(math.atan2(s, c)))
        off = _wrap180(mean - arc.anchor)
        spread = max(arc.hi - off, off - arc.lo)
    else:
        mean, spread = _mean_spread_of(values, s, c)
    if n < 8:
        return mean, spread, None
    # first sample of the second half
    k = bisect_left(samples, (samples[0][0] + samples[-1][0]) / 2.0, key=_first)
    if k < 4 or n - k < 4:
        return mean, spread, None
    s1, c1 = sum(sins[:k]), sum(coss[:k])
    s2, c2 = s - s1, c - c1
    if math.hypot(s1, c1) < 1e-9 * k or math.hypot(s2, c2) < 1e-9 * (n - k):
        return mean, spread, (180.0, k, n - k)
    diff = abs(_wrap180(math.degrees(math.atan2(s1, c1) - math.atan2(s2, c2))))
    return mean, spread, (diff, k, n - k)


class _Arc:
    """Angles that lie in a small arc, with O(1) running statistics.

    Each angle is kept as its deviation from the first one, unwrapped (359.9° and 0.1° are 0.2°
    apart). Mean and spread (largest deviation from the mean) come from running sums and the
    running lowest and highest deviation: O(1) per sample, for the per-sample gates. The
    result of a window uses the exact circular mean and spread of its samples instead.
    """

    __slots__ = ("anchor", "hi", "lo", "n", "sd", "sd2")

    def __init__(self) -> None:
        self.anchor = 0.0
        self.n = 0
        self.sd = self.sd2 = self.lo = self.hi = 0.0

    def clear(self) -> None:
        self.n = 0

    def add(self, a: float) -> None:
        if self.n == 0:
            self.anchor = a
            self.n = 1
            self.sd = self.sd2 = self.lo = self.hi = 0.0
            return
        d = a - self.anchor
        if d > 180.0:
            d -= 360.0
        elif d < -180.0:
            d += 360.0
        self.n += 1
        self.sd += d
        self.sd2 += d * d
        if d < self.lo:
            self.lo = d
        elif d > self.hi:
            self.hi = d

    def rebuild(self, angles: Iterable[float]) -> None:
        self.n = 0
        for a in angles:
            self.add(a)

    def mean(self) -> float:
        """The first angle plus the mean deviation: within 1e-4° of the circular mean while the
        deviations stay within the gates (±2°); the results themselves use the exact
        circular mean (:func:`_circ_mean_spread`), computed once per window."""
        return _wrap360(self.anchor + self.sd / self.n)

    def spread(self) -> float:
        m = self.sd / self.n
        return max(self.hi - m, m - self.lo)

    def rms(self) -> float:
        """Standard deviation about the mean (n - 1 in the denominator)."""
        n = self.n
        if n < 2:
            return 0.0
        m = self.sd / n
        return math.sqrt(max(0.0, self.sd2 - n * m * m) / (n - 1))


def _wrap360(a: float) -> float:
    r = a % 360.0
    return 0.0 if r >= 360.0 else r  # -1e-17 % 360 is exactly 360.0 in floating point


def _wrap180(a: float) -> float:
    r = (a + 180.0) % 360.0 - 180.0
    return 180.0 if r == -180.0 else r
