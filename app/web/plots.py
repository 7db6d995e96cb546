"""Server-side SVG plots for the history page (no chart library, no script, no inline style).

Colours come from CSS classes (``plot-*``) so each palette styles the plots; the SVG carries only
geometry and presentation-free attributes, which a strict Content-Security-Policy allows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from html import escape

W, H = 560.0, 240.0
LEFT, RIGHT, TOP, BOTTOM = 52.0, 12.0, 14.0, 34.0


@dataclass(frozen=True, slots=True)
class Point:
    x: float
    y: float
    status: str  # applied | proposed | rejected | superseded | manual
    label: str


def _nice_step(span: float, target: int = 5) -> float:
    if span <= 0 or not math.isfinite(span):
        return 1.0
    raw = span / target
    mag = float(10.0 ** math.floor(math.log10(raw)))
    for m in (1, 2, 2.5, 5, 10):
        if raw <= m * mag:
            return float(m * mag)
    return float(10 * mag)


def _y_range(values: Sequence[float]) -> tuple[float, float]:
    lo, hi = min(values, default=-1.0), max(values, default=1.0)
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    if hi - lo < 1.0:
        mid = (hi + lo) / 2
        lo, hi = mid - 0.5, mid + 0.5
    pad = (hi - lo) * 0.08
    return lo - pad, hi + pad


def _f(v: float) -> str:
    return f"{v:.1f}"


def _frame(title: str, xlabel: str, ylabel: str) -> list[str]:
    return [
        f'<svg class="plot" viewBox="0 0 {W:.0f} {H:.0f}" role="img" aria-label="{escape(title)}"'
        ' xmlns="http://www.w3.org/2000/svg" preserveAspectRatio="xMidYMid meet">',
        f"<title>{escape(title)}</title>",
        f'<text class="plot-axis-label" x="{_f(LEFT + (W - LEFT - RIGHT) / 2)}" y="{_f(H - 4)}"'
        f' text-anchor="middle">{escape(xlabel)}</text>',
        f'<text class="plot-axis-label" x="12" y="{_f(TOP + (H - TOP - BOTTOM) / 2)}"'
        f' text-anchor="middle" transform="rotate(-90 12 {_f(TOP + (H - TOP - BOTTOM) / 2)})">'
        f"{escape(ylabel)}</text>",
    ]


def _y_axis(out: list[str], lo: float, hi: float) -> None:
    ph = H - TOP - BOTTOM
    step = _nice_step(hi - lo)
    v = math.ceil(lo / step) * step
    while v <= hi + 1e-9:
        y = TOP + ph * (1 - (v - lo) / (hi - lo))
        cls = "plot-zero" if abs(v) < 1e-9 else "plot-grid"
        out.append(
            f'<line class="{cls}" x1="{_f(LEFT)}" x2="{_f(W - RIGHT)}" y1="{_f(y)}" y2="{_f(y)}"/>'
        )
        out.append(
            f'<text class="plot-tick" x="{_f(LEFT - 6)}" y="{_f(y + 4)}" text-anchor="end">'
            f"{v:+.1f}°</text>"
        )
        v += step


def _points(out: list[str], pts: Sequence[tuple[float, float, Point]]) -> None:
    for x, y, p in pts:
        cls = f"plot-pt plot-{escape(p.status)}"
        tip = f"<title>{escape(p.label)}</title>"
        if p.status == "manual":  # a square: set by hand, not measured
            out.append(
                f'<rect class="{cls}" x="{_f(x - 3.5)}" y="{_f(y - 3.5)}" width="7" height="7">'
                f"{tip}</rect>"
            )
        else:
            out.append(f'<circle class="{cls}" cx="{_f(x)}" cy="{_f(y)}" r="3.5">{tip}</circle>')


def _empty(out: list[str], message: str) -> str:
    out.append(
        f'<text class="plot-empty" x="{_f(W / 2)}" y="{_f(H / 2)}" text-anchor="middle">'
        f"{escape(message)}</text></svg>"
    )
    return "".join(out)


def correction_over_time(points: Sequence[Point]) -> str:
    """Correction (y, degrees) against time (x, UNIX seconds)."""
    out = _frame("Correction over time", "time (UTC)", "correction")
    if not points:
        return _empty(out, "no corrections in this range")
    xs = [p.x for p in points]
    x0, x1 = min(xs), max(xs)
    if x1 - x0 < 60:
        x0, x1 = x0 - 30, x1 + 30
    lo, hi = _y_range([p.y for p in points])
    pw, ph = W - LEFT - RIGHT, H - TOP - BOTTOM
    _y_axis(out, lo, hi)

    def sx(x: float) -> float:
        return LEFT + pw * (x - x0) / (x1 - x0)

    def sy(y: float) -> float:
        return TOP + ph * (1 - (y - lo) / (hi - lo))

    span = x1 - x0
    fmt = "%H:%M:%S" if span < 600 else "%H:%M" if span < 2 * 86400 else "%m-%d"
    for i in range(5):
        t = x0 + span * i / 4
        x = sx(t)
        label = datetime.fromtimestamp(t, UTC).strftime(fmt)
        out.append(
            f'<line class="plot-grid" x1="{_f(x)}" x2="{_f(x)}" y1="{_f(TOP)}" y2="{_f(H - BOTTOM)}"/>'
        )
        anchor = "start" if i == 0 else "end" if i == 4 else "middle"
        out.append(
            f'<text class="plot-tick" x="{_f(x)}" y="{_f(H - BOTTOM + 14)}" text-anchor="{anchor}">'
            f"{label}</text>"
        )
    applied = sorted((p for p in points if p.status in ("applied", "manual")), key=lambda p: p.x)
    if len(applied) > 1:
        path = " ".join(f"{_f(sx(p.x))},{_f(sy(p.y))}" for p in applied)
        out.append(f'<polyline class="plot-line" points="{path}"/>')
    _points(out, [(sx(p.x), sy(p.y), p) for p in points])
    out.append("</svg>")
    return "".join(out)


def deviation_picture(points: Sequence[Point]) -> str:
    """Correction (y, degrees) against compass heading (x, 0-360°): the deviation picture."""
    out = _frame("Correction against compass heading", "compass heading", "correction")
    if not points:
        return _empty(out, "no corrections in this range")
    lo, hi = _y_range([p.y for p in points])
    pw, ph = W - LEFT - RIGHT, H - TOP - BOTTOM
    _y_axis(out, lo, hi)

    def sx(x: float) -> float:
        return LEFT + pw * (x % 360.0) / 360.0

    def sy(y: float) -> float:
        return TOP + ph * (1 - (y - lo) / (hi - lo))

    for h in range(0, 361, 45):
        x = LEFT + pw * h / 360.0
        out.append(
            f'<line class="plot-grid" x1="{_f(x)}" x2="{_f(x)}" y1="{_f(TOP)}" y2="{_f(H - BOTTOM)}"/>'
        )
        out.append(
            f'<text class="plot-tick" x="{_f(x)}" y="{_f(H - BOTTOM + 14)}" text-anchor="middle">'
            f"{h:03d}°</text>"
        )
    _points(out, [(sx(p.x), sy(p.y), p) for p in points])
    out.append("</svg>")
    return "".join(out)
