"""The compass's heading-dependent deviation, learned from satellite-verified corrections.

Theory of operation
===================

Every satellite-verified correction (applied, or a confirmation of the one in use) is one
*sample*: ``(c, Δ)`` with

    c = the compass heading: the circular mean of the (true-referenced) compass over the
        correction's windows (``CorrectionInputs.compass_deg``), degrees [0, 360);
    Δ = the correction measured there: true heading − compass heading, wrapped to (−180, 180].

The curve models the correction as a function of the compass heading:

    Δ(c) = A + B sin c + C cos c + D sin 2c + E cos 2c

so that at compass heading ``c`` the predicted true heading is ``c + Δ(c)``. (The classical
deviation card tabulates the compass *error*, compass − true = −Δ; this curve is its negative,
in the sign of SPEC.md's correction.) A is the constant part (a mounting offset, an error in
the variation), B/C the semicircular part (hard iron), D/E the quadrantal part (soft iron).

The five coefficients come from an ordinary least-squares fit of the samples. Whether the fit
can be trusted is decided by :func:`fit`, in this order (the first that fails names the
reason; :class:`FitLimits` holds the thresholds):

    insufficient   fewer than ``min_samples`` (5) samples; or the samples cover fewer than
                   ``min_quadrants`` (3) of the four 90° quadrants of compass heading; or the
                   design matrix is ill-conditioned (its 2-norm condition number is above
                   ``max_condition``, 10). A count is not enough: at the cardinal headings
                   sin 2c is zero (D is not observable), at the intercardinal ones cos 2c is
                   (E is not), and samples bunched in one half of the circle leave the other
                   half to extrapolation. Headings spread evenly give the ideal √2.
    poor           no redundancy (as many samples as coefficients: the fit goes through every
                   sample and cannot be checked); or the residual standard error is above
                   ``max_rms_deg`` (0.5°).
    good           otherwise. Only a good curve gives estimated corrections.

The prediction at a heading ``c`` carries the standard error of the fitted mean there,
``se(c) = s √(xᵀ (XᵀX)⁻¹ x)`` with ``x = (1, sin c, cos c, sin 2c, cos 2c)`` and ``s`` the
residual standard error (``√(SSR / (n − 5))``), and the uncertainty of one new deployment's
correction, ``u(c) = √(s² + se(c)²)`` (the usual prediction interval, one standard deviation).

Pure: the fit uses numpy (imported when a fit is made); the curve itself evaluates in plain
Python, so predicting costs a few microseconds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final, Literal

Quality = Literal["good", "poor", "insufficient"]
QUALITIES: Final[tuple[Quality, ...]] = ("good", "poor", "insufficient")
N_COEFFICIENTS: Final = 5
COEFFICIENT_NAMES: Final = ("A", "B", "C", "D", "E")
_RAD: Final = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class FitLimits:
    """When a fit counts as good (see the module's theory of operation)."""

    min_samples: int = 5
    min_quadrants: int = 3
    max_condition: float = 10.0
    max_rms_deg: float = 0.5
    min_headings: int = 8  # distinct headings (10° bins) of a good curve

    def __post_init__(self) -> None:
        if isinstance(self.min_samples, bool) or not isinstance(self.min_samples, int):
            raise ValueError(f"min_samples {self.min_samples!r}: must be an integer")
        if self.min_samples < N_COEFFICIENTS:
            raise ValueError(f"min_samples {self.min_samples!r}: must be >= {N_COEFFICIENTS}")
        if (
            isinstance(self.min_quadrants, bool)
            or not isinstance(self.min_quadrants, int)
            or not 1 <= self.min_quadrants <= 4
        ):
            raise ValueError(f"min_quadrants {self.min_quadrants!r}: must be an integer 1..4")
        if not (math.isfinite(self.max_condition) and self.max_condition >= 1.0):
            raise ValueError(f"max_condition {self.max_condition!r}: must be >= 1")
        if not (math.isfinite(self.max_rms_deg) and self.max_rms_deg > 0.0):
            raise ValueError(f"max_rms_deg {self.max_rms_deg!r}: must be > 0")
        if (
            isinstance(self.min_headings, bool)
            or not isinstance(self.min_headings, int)
            or not N_COEFFICIENTS <= self.min_headings <= 36
        ):
            raise ValueError(
                f"min_headings {self.min_headings!r}: must be an integer {N_COEFFICIENTS}..36"
            )


def design_row(compass_deg: float) -> tuple[float, float, float, float, float]:
    """x(c) = (1, sin c, cos c, sin 2c, cos 2c)."""
    r = compass_deg * _RAD
    s, c = math.sin(r), math.cos(r)
    return (1.0, s, c, 2.0 * s * c, c * c - s * s)


def quadrant(compass_deg: float) -> int:
    """0 for [0, 90), 1 for [90, 180), 2 for [180, 270), 3 for [270, 360)."""
    return int((compass_deg % 360.0) // 90.0) % 4


def quadrants_covered(headings: Iterable[float]) -> int:
    return len({quadrant(h) for h in headings})


BIN_DEG: Final = 10.0


def heading_bin(compass_deg: float) -> int:
    """The 10° bin of a compass heading: 0 for [0, 10), ..., 35 for [350, 360)."""
    return int((compass_deg % 360.0) // BIN_DEG) % 36


def distinct_headings(headings: Iterable[float]) -> int:
    """How many distinct headings (10° bins) the samples lie at."""
    return len({heading_bin(h) for h in headings})


@dataclass(frozen=True, slots=True)
class DeviationCurve:
    """A fitted (or refused) deviation curve. ``coefficients`` is None when the samples do
    not determine the five coefficients (quality ``insufficient`` before the fit)."""

    quality: Quality
    reason: str  # plain language: why the quality is what it is
    n: int  # samples used
    quadrants: int  # quadrants of compass heading they cover
    condition: float | None  # 2-norm condition number of the design matrix (inf: singular)
    coefficients: tuple[float, float, float, float, float] | None = None  # A, B, C, D, E
    rms_deg: float | None = None  # √(SSR / n): the residuals' root mean square
    sigma_deg: float | None = None  # √(SSR / (n − 5)): the residual standard error
    residuals: tuple[float, ...] = ()  # sample − curve, in the order of the samples given
    # (XᵀX)⁻¹ (unscaled covariance of the coefficients), row by row
    inverse_normal: tuple[tuple[float, ...], ...] | None = field(default=None, repr=False)
    headings: int = 0  # distinct headings (10° bins) the samples lie at
    dof: int = 0  # degrees of freedom of the residual standard error: headings − 5

    def interval(self, compass_deg: float) -> float:
        """The 99 % prediction interval (half-width) of a new deployment's correction at c:
        t(dof) √(s² + se(c)²), the t point for the fit's degrees of freedom (distinct headings
        − 5). inf when the curve cannot be checked (dof < 1)."""
        from app.engine.protection import t_factor

        if self.sigma_deg is None or self.inverse_normal is None:
            return math.inf
        return t_factor(self.dof) * self.uncertainty(compass_deg)

    @property
    def good(self) -> bool:
        return self.quality == "good" and self.coefficients is not None

    def predict(self, compass_deg: float) -> float:
        """The correction Δ(c) at compass heading c (ValueError when there is no curve)."""
        k = self.coefficients
        if k is None:
            raise ValueError(f"no deviation curve ({self.reason})")
        x = design_row(compass_deg)
        return k[0] + k[1] * x[1] + k[2] * x[2] + k[3] * x[3] + k[4] * x[4]

    def prediction_se(self, compass_deg: float) -> float:
        """Standard error of the fitted curve at c: s √(xᵀ (XᵀX)⁻¹ x)."""
        m, s = self.inverse_normal, self.sigma_deg
        if m is None or s is None:
            raise ValueError(f"no deviation curve ({self.reason})")
        x = design_row(compass_deg)
        q = 0.0
        for i in range(N_COEFFICIENTS):
            row = m[i]
            q += x[i] * sum(row[j] * x[j] for j in range(N_COEFFICIENTS))
        return s * math.sqrt(max(0.0, q))

    def uncertainty(self, compass_deg: float) -> float:
        """One standard deviation of a new deployment's correction at c: √(s² + se(c)²)."""
        s = self.sigma_deg
        if s is None:
            raise ValueError(f"no deviation curve ({self.reason})")
        return math.hypot(s, self.prediction_se(compass_deg))

    def sampled(self, step_deg: float = 5.0) -> list[dict[str, float]]:
        """The curve every ``step_deg`` from 0 to 360 (inclusive, so a plot closes)."""
        if self.coefficients is None or step_deg <= 0.0:
            return []
        out = []
        n = round(360.0 / step_deg)
        for i in range(n + 1):
            h = min(360.0, i * step_deg)
            item = {"compass_deg": h, "correction_deg": self.predict(h)}
            if self.sigma_deg is not None and self.inverse_normal is not None:
                item["uncertainty_deg"] = self.uncertainty(h)
                iv = self.interval(h)
                if math.isfinite(iv):
                    item["interval_deg"] = iv
            out.append(item)
        return out

    def as_dict(self) -> dict[str, Any]:
        k = self.coefficients
        return {
            "quality": self.quality,
            "reason": self.reason,
            "n": self.n,
            "quadrants": self.quadrants,
            "condition": self.condition
            if self.condition is None or math.isfinite(self.condition)
            else None,
            "coefficients": dict(zip(COEFFICIENT_NAMES, k, strict=True)) if k else None,
            "rms_deg": self.rms_deg,
            "sigma_deg": self.sigma_deg,
            "headings": self.headings,
            "dof": self.dof,
        }


def _angle_ok(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def fit(samples: Sequence[tuple[float, float]], limits: FitLimits | None = None) -> DeviationCurve:
    """Fit Δ(c) to ``(compass_deg, correction_deg)`` samples. Never raises on bad samples: a
    non-finite one is left out (its residual is NaN)."""
    lim = limits if limits is not None else FitLimits()
    keep = [i for i, s in enumerate(samples) if len(s) == 2 and _angle_ok(s[0]) and _angle_ok(s[1])]
    hs = [float(samples[i][0]) % 360.0 for i in keep]
    vs = [_wrap180(float(samples[i][1])) for i in keep]
    n = len(hs)
    nq = quadrants_covered(hs)
    if n < lim.min_samples:
        return DeviationCurve(
            "insufficient",
            f"{n} sample{'' if n == 1 else 's'}; at least {lim.min_samples} are needed",
            n,
            nq,
            None,
        )
    import numpy as np

    x = np.array([design_row(h) for h in hs], dtype=float)
    cond = float(np.linalg.cond(x))
    if not math.isfinite(cond):
        cond = math.inf
    if nq < lim.min_quadrants:
        return DeviationCurve(
            "insufficient",
            f"the samples cover {nq} of the 4 quadrants of compass heading; at least "
            f"{lim.min_quadrants} are needed",
            n,
            nq,
            cond,
        )
    if cond > lim.max_condition:
        return DeviationCurve(
            "insufficient",
            f"the headings do not determine all five coefficients (condition number "
            f"{_cond_text(cond)} > {lim.max_condition:g}): "
            f"{_missing_text(hs)}",
            n,
            nq,
            cond,
        )
    # one point per distinct heading (10° bin: the mean heading and the mean correction of
    # its samples): repeated corrections at one heading are one piece of evidence about the
    # curve there, not many (the same deployment's tilt, variation and pointing errors)
    bins: dict[int, list[int]] = {}
    for j, h in enumerate(hs):
        bins.setdefault(heading_bin(h), []).append(j)
    nb = len(bins)
    if nb < N_COEFFICIENTS:
        return DeviationCurve(
            "insufficient",
            f"the samples lie at {nb} distinct headings (10° bins); at least "
            f"{max(N_COEFFICIENTS, lim.min_headings)} are needed",
            n,
            nq,
            cond,
            headings=nb,
        )
    bh = [
        math.degrees(
            math.atan2(
                sum(math.sin(hs[j] * _RAD) for j in js), sum(math.cos(hs[j] * _RAD) for j in js)
            )
        )
        % 360.0
        for js in bins.values()
    ]
    bv = [sum(vs[j] for j in js) / len(js) for js in bins.values()]
    xb = np.array([design_row(h) for h in bh], dtype=float)
    cond_b = float(np.linalg.cond(xb))
    if not math.isfinite(cond_b) or cond_b > 1e12:
        return DeviationCurve(
            "insufficient",
            f"the {nb} distinct headings (10° bins) do not determine all five coefficients: "
            f"{_missing_text(bh)}",
            n,
            nq,
            cond,
            headings=nb,
        )
    coef, *_ = np.linalg.lstsq(xb, np.array(bv, dtype=float), rcond=None)
    y = np.array(vs, dtype=float)
    resid = y - x @ coef
    ssr = float(resid @ resid)
    rms = math.sqrt(ssr / n)
    dof = nb - N_COEFFICIENTS
    resid_b = np.array(bv, dtype=float) - xb @ coef
    ssr_b = float(resid_b @ resid_b)
    inv = np.linalg.inv(xb.T @ xb)
    k = tuple(float(c) for c in coef)
    res_by_sample = [math.nan] * len(samples)
    for j, i in enumerate(keep):
        res_by_sample[i] = float(resid[j])
    common: dict[str, Any] = {
        "n": n,
        "quadrants": nq,
        "condition": cond,
        "coefficients": (k[0], k[1], k[2], k[3], k[4]),
        "rms_deg": rms,
        "residuals": tuple(res_by_sample),
        "inverse_normal": tuple(tuple(float(v) for v in row) for row in inv),
        "headings": nb,
        "dof": max(0, dof),
    }
    if dof < 1:
        return DeviationCurve(
            "poor",
            f"{n} samples at {nb} distinct headings (10° bins) for {N_COEFFICIENTS} "
            "coefficients: no redundancy, the fit cannot be checked",
            sigma_deg=None,
            **common,
        )
    # the scatter of the per-heading means about the curve, or of single samples if larger
    sigma = max(math.sqrt(ssr_b / dof), math.sqrt(ssr / max(1, n - N_COEFFICIENTS)))
    if nb < lim.min_headings:
        return DeviationCurve(
            "poor",
            f"{n} samples at only {nb} distinct headings (10° bins); at least "
            f"{lim.min_headings} are needed before the curve is trusted",
            sigma_deg=sigma,
            **common,
        )
    if sigma > lim.max_rms_deg:
        return DeviationCurve(
            "poor",
            f"the samples scatter about the curve by {sigma:.2f}° (residual standard error), "
            f"more than {lim.max_rms_deg:g}°",
            sigma_deg=sigma,
            **common,
        )
    return DeviationCurve(
        "good",
        f"{n} samples at {nb} distinct headings over {nq} quadrants, residual standard error "
        f"{sigma:.2f}°",
        sigma_deg=sigma,
        **common,
    )


def _cond_text(cond: float) -> str:
    return "infinite" if not math.isfinite(cond) or cond > 1e12 else f"{cond:.0f}"


def _missing_text(hs: Sequence[float]) -> str:
    """Plain words for why the design is ill-conditioned."""
    s2 = max((abs(math.sin(2 * h * _RAD)) for h in hs), default=0.0)
    c2 = max((abs(math.cos(2 * h * _RAD)) for h in hs), default=0.0)
    if s2 < 0.2:
        return "all samples lie near the cardinal headings, where sin 2c vanishes (D unknown)"
    if c2 < 0.2:
        return "all samples lie near the intercardinal headings, where cos 2c vanishes (E unknown)"
    return "the headings are bunched; add samples at headings far from the ones there are"


def _wrap180(a: float) -> float:
    r = (a + 180.0) % 360.0 - 180.0
    return 180.0 if r == -180.0 else r


__all__ = [
    "COEFFICIENT_NAMES",
    "QUALITIES",
    "DeviationCurve",
    "FitLimits",
    "Quality",
    "design_row",
    "distinct_headings",
    "fit",
    "heading_bin",
    "quadrant",
    "quadrants_covered",
]
