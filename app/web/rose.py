"""Static geometry of the compass rose drawn in templates/index.html (ticks and labels).

Computed once at import; the live needles are rotated in the browser by static/console.js.
North is up, bearings grow clockwise: SVG's ``rotate(θ)`` turns clockwise on screen, so a
needle drawn towards (0, -r) and rotated by a bearing points at that bearing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

RING_R = 100.0


@dataclass(frozen=True, slots=True)
class Tick:
    x1: float
    y1: float
    x2: float
    y2: float
    major: bool


@dataclass(frozen=True, slots=True)
class Label:
    x: float
    y: float
    text: str
    cardinal: bool


def _xy(bearing_deg: float, r: float) -> tuple[float, float]:
    a = math.radians(bearing_deg)
    return round(r * math.sin(a), 2), round(-r * math.cos(a), 2)


def _ticks() -> tuple[Tick, ...]:
    out = []
    for b in range(0, 360, 5):
        major = b % 30 == 0
        inner = RING_R - (12.0 if major else 7.0 if b % 10 == 0 else 4.0)
        x1, y1 = _xy(b, inner)
        x2, y2 = _xy(b, RING_R)
        out.append(Tick(x1, y1, x2, y2, major))
    return tuple(out)


def _labels() -> tuple[Label, ...]:
    out = []
    names = {0: "N", 90: "E", 180: "S", 270: "W"}
    for b in range(0, 360, 30):
        x, y = _xy(b, RING_R - 22.0)
        out.append(Label(x, round(y + 4.0, 2), names.get(b, f"{b:03d}"), b in names))
    return tuple(out)


TICKS = _ticks()
LABELS = _labels()
