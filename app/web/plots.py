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


def y_range(values: Sequence[float]) -> tuple[float, float]:
    lo, hi = min(values, default=-1.0), max(values, default=1.0)
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    if hi - lo < 1.0:
        mid = (hi + lo) / 2
        lo, hi = mid - 0.5, mid + 0.5
    pad = (hi - lo) * 0.08
    return lo - pad, hi + pad


def svg_num(v: float) -> str:
    return f"{v:.1f}"


def frame(title: str, xlabel: str, ylabel: str) -> list[str]:
    return [
        f'<svg class="plot" viewBox="0 0 {W:.0f} {H:.0f}" role="img" aria-label="{escape(title)}"'
        ' xmlns="http://www.w3.org/2000/svg" preserveAspectRatio="xMidYMid meet">',
        f"<title>{escape(title)}</title>",
        f'<text class="plot-axis-label" x="{svg_num(LEFT + (W - LEFT - RIGHT) / 2)}" y="{svg_num(H - 4)}"'
        f' text-anchor="middle">{escape(xlabel)}</text>',
        f'<text class="plot-axis-label" x="12" y="{svg_num(TOP + (H - TOP - BOTTOM) / 2)}"'
        f' text-anchor="middle" transform="rotate(-90 12 {svg_num(TOP + (H - TOP - BOTTOM) / 2)})">'
        f"{escape(ylabel)}</text>",
    ]


def y_axis(out: list[str], lo: float, hi: float) -> None:
    ph = H - TOP - BOTTOM
    step = _nice_step(hi - lo)
    v = math.ceil(lo / step) * step
    while v <= hi + 1e-9:
        y = TOP + ph * (1 - (v - lo) / (hi - lo))
        cls = "plot-zero" if abs(v) < 1e-9 else "plot-grid"
        out.append(
            f'<line class="{cls}" x1="{svg_num(LEFT)}" x2="{svg_num(W - RIGHT)}" y1="{svg_num(y)}" y2="{svg_num(y)}"/>'
        )
        out.append(
            f'<text class="plot-tick" x="{svg_num(LEFT - 6)}" y="{svg_num(y + 4)}" text-anchor="end">'
            f"{v:+.1f}°</text>"
        )
        v += step


def marks(out: list[str], pts: Sequence[tuple[float, float, Point]]) -> None:
    for x, y, p in pts:
        cls = f"plot-pt plot-{escape(p.status)}"
        tip = f"<title>{escape(p.label)}</title>"
        if p.status == "manual":  # a square: set by hand, not measured
            out.append(
                f'<rect class="{cls}" x="{svg_num(x - 3.5)}" y="{svg_num(y - 3.5)}" width="7" height="7">'
                f"{tip}</rect>"
            )
        else:
            out.append(
                f'<circle class="{cls}" cx="{svg_num(x)}" cy="{svg_num(y)}" r="3.5">{tip}</circle>'
            )


def empty(out: list[str], message: str) -> str:
    out.append(
        f'<text class="plot-empty" x="{svg_num(W / 2)}" y="{svg_num(H / 2)}" text-anchor="middle">'
        f"{escape(message)}</text></svg>"
    )
    return "".join(out)


def correction_over_time(points: Sequence[Point]) -> str:
    """Correction (y, degrees) against time (x, UNIX seconds)."""
    out = frame("Correction over time", "time (UTC)", "correction")
    if not points:
        return empty(out, "no corrections in this range")
    xs = [p.x for p in points]
    x0, x1 = min(xs), max(xs)
    if x1 - x0 < 60:
        x0, x1 = x0 - 30, x1 + 30
    lo, hi = y_range([p.y for p in points])
    pw, ph = W - LEFT - RIGHT, H - TOP - BOTTOM
    y_axis(out, lo, hi)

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
            f'<line class="plot-grid" x1="{svg_num(x)}" x2="{svg_num(x)}" y1="{svg_num(TOP)}" y2="{svg_num(H - BOTTOM)}"/>'
        )
        anchor = "start" if i == 0 else "end" if i == 4 else "middle"
        out.append(
            f'<text class="plot-tick" x="{svg_num(x)}" y="{svg_num(H - BOTTOM + 14)}" text-anchor="{anchor}">'
            f"{label}</text>"
        )
    applied = sorted((p for p in points if p.status in ("applied", "manual")), key=lambda p: p.x)
    if len(applied) > 1:
        path = " ".join(f"{svg_num(sx(p.x))},{svg_num(sy(p.y))}" for p in applied)
        out.append(f'<polyline class="plot-line" points="{path}"/>')
    marks(out, [(sx(p.x), sy(p.y), p) for p in points])
    out.append("</svg>")
    return "".join(out)


def deviation_picture(points: Sequence[Point]) -> str:
    """Correction (y, degrees) against compass heading (x, 0-360°): the deviation picture."""
    out = frame("Correction against compass heading", "compass heading", "correction")
    if not points:
        return empty(out, "no corrections in this range")
    lo, hi = y_range([p.y for p in points])
    pw, ph = W - LEFT - RIGHT, H - TOP - BOTTOM
    y_axis(out, lo, hi)

    def sx(x: float) -> float:
        return LEFT + pw * (x % 360.0) / 360.0

    def sy(y: float) -> float:
        return TOP + ph * (1 - (y - lo) / (hi - lo))

    for h in range(0, 361, 45):
        x = LEFT + pw * h / 360.0
        out.append(
            f'<line class="plot-grid" x1="{svg_num(x)}" x2="{svg_num(x)}" y1="{svg_num(TOP)}" y2="{svg_num(H - BOTTOM)}"/>'
        )
        out.append(
            f'<text class="plot-tick" x="{svg_num(x)}" y="{svg_num(H - BOTTOM + 14)}" text-anchor="middle">'
            f"{h:03d}°</text>"
        )
    marks(out, [(sx(p.x), sy(p.y), p) for p in points])
    out.append("</svg>")
    return "".join(out)
