"""The protection level: a bound on the heading's error at a stated coverage.

Theory of operation
===================

``uncertainty_deg`` (on :class:`~app.engine.events.HeadingOutput`,
:class:`~app.engine.events.CorrectionInputs`, :class:`~app.engine.events.DeviationEstimate`,
and so on ``/heading``) is a *protection level* in the sense of GNSS integrity monitoring
(RAIM/SBAS): the error of the heading is within ± the protection level with probability at
least :data:`COVERAGE` (99 %), provided the assumptions named below hold. It is not one
standard deviation.

The error of a measured correction has two kinds of part:

* random parts, each taken as normal with a standard deviation σᵢ that is *measured* (or, for
  what cannot be measured, configured): they add in quadrature, σ = √(Σ σᵢ²), and are bounded
  at the coverage by K·σ with K = 2.576, the two-sided 99 % point of the normal distribution
  (a Student-t point with few degrees of freedom, :func:`t_factor`, where σ is estimated from
  few values);
* biases that cannot be seen in the data, bounded by a worst case b: they add linearly.

so

    PL = K · σ + b.

If the random part is normal and |bias| ≤ b, then P(|error| > PL) ≤ P(|N(0, σ)| > K σ) = 1 %.

The terms
---------

1. **Tilt** (bias, :func:`tilt_bias_deg`). The ACU measures the antenna's azimuth in the deck
   plane; the reference azimuth is in the horizontal plane. For a tilt τ (the vector sum of
   pitch and roll) and a satellite at elevation ε the azimuth error is, to first order,
   tan ε · (φ cos α + θ sin α) (:mod:`app.engine.attitude`), whose largest value over all
   tilt directions is τ · tan ε: ~0.93° per degree of tilt at 43°, 7.1° per degree at 82°.
   Without an attitude source the tilt is unknown and bounded by an assumption,
   ``assumed_tilt_deg`` (0.2°: a vehicle parked on level ground). With an attitude source
   (XDR pitch/roll) the engine rotates every sample into the level frame and what remains is
   the attitude sensor's own error, ``attitude_accuracy_deg`` (0.05°), times tan ε. Above
   ``max_level_elevation_deg`` (75°: tan ε = 3.7, so 0.2° of tilt is 0.75°) without attitude
   the engine does not verify at all (gate ``elevation_too_high``).

2. **Compass noise with its correlation** (random, :func:`compass_standard_error`). A
   correction uses the compass's circular mean over the windows' time spans. A compass's
   noise is correlated over seconds (its own filter, the vehicle rocking): N samples at 10 Hz
   carry far less than N independent pieces of information, and σ/√N is far too small. The
   engine keeps the compass samples of every window that went into the correction and
   estimates, from all of them together:

   - the lag-1 autocorrelation r = Σ (xᵢ − x̄)(xᵢ₊₁ − x̄) / Σ (xᵢ − x̄)² over consecutive
     samples within each window, corrected for its small-sample bias (for an AR(1) process
     E[r̂] ≈ ρ − (1 + 4ρ)/N, Kendall), and clamped to [0, 0.999];
   - the effective sample size of an AR(1) process, N_eff = N (1 − r) / (1 + r);
   - the variance s² of the samples about their overall mean, which underestimates the
     process variance by the variance of the mean itself when the samples are correlated,
     E[s²] ≈ σ² (1 − 1/N_eff); so σ² = s² / (1 − 1/N_eff);
   - the standard error of the mean, σ / √N_eff, bounded with the Student-t point for
     N_eff − 1 degrees of freedom (σ itself is estimated from about N_eff independent
     values). With N_eff < 12 (:data:`MIN_EFFECTIVE_SAMPLES`) the standard error is taken as
     infinite (keep measuring): a wander slower than the data looks like a constant offset,
     and in 300 seeded AR(1) series (σ 0.3°, τ 8 s) accepting at fewer effective samples let
     2–3 % of the corrections land more than 0.3° off; at 12, 0.7 %.

   This is the textbook standard error of the mean of an AR(1) series (e.g. the "effective
   number of independent observations" of climatology); for white noise r ≈ 0 and it is
   σ/√N.

3. **The results' own scatter** (random). The sample standard deviation s_r of the n
   results, as s_r / √n (the figure of before), is kept as a floor: the random part is the
   larger of it and √(σ_c² + σ_p²), σ_c term 2 and σ_p the pointing samples' standard error
   (white: the ACU's tenths and tracking jitter). When the results scatter more than that
   model explains (s_r² beyond n (σ_c² + σ_p²) × χ²₀.₉₉(n − 1)/(n − 1): something the model
   does not see, such as a wander of the ACU or the reference), the scatter alone is trusted
   and taken with the Student-t point for n − 1 degrees of freedom (9.9 for three results).

4. **What the results cannot show** (random, configured): the reference method's systematic
   error (look angle 0.01°, the others 0.1°) and ``pointing_uncertainty_deg`` (0.1°: ACU
   resolution, beam-peak offset; tilt is term 1 now).

5. **The deviation curve's prediction interval** (for an estimated correction,
   :mod:`app.engine.deviation`): u(c) = √(s² + se(c)²) from a fit over *distinct* headings
   (10° bins), bounded with the Student-t point for the fit's degrees of freedom (bins − 5),
   so that an estimate from a curve fitted on few headings, or at a heading outside the arc
   they cover (where se(c) grows), is wide.

Of the correction:  PL_c = K √(σ_results² + σ_method² + σ_pointing²) + b_tilt.

Of each heading output sample the compass's short-term noise σ_n (the rms of the samples
about their mean in the last window) passes straight into the sample:
PL = K √(((PL_c − b)/K)² + σ_n²) + b (:func:`with_noise`). The other modes scale their
configured 1σ figures by K (docs/engine.md, "Protection level").

The limit: a correction is applied (or confirms the one in force) as satellite-verified only
when PL_c ≤ ``max_protection_deg`` (0.6°). Otherwise the engine keeps its results and measures
on: the next window adds a result and the correction is taken over all the results held (up
to ``protection_max_results``), whose standard error shrinks as they accumulate.

Pure arithmetic on floats; no state, no clock.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Final

from app.geodesy import wrap180 as _wrap180

COVERAGE: Final = 0.99
K: Final = 2.5758  # two-sided 99 % point of the standard normal distribution
_RAD: Final = math.pi / 180.0

# two-sided 99 % points of Student's t (one-sided 0.995), by degrees of freedom
_T99: Final[tuple[tuple[int, float], ...]] = (
    (1, 63.657),
    (2, 9.925),
    (3, 5.841),
    (4, 4.604),
    (5, 4.032),
    (6, 3.707),
    (7, 3.499),
    (8, 3.355),
    (9, 3.250),
    (10, 3.169),
    (12, 3.055),
    (15, 2.947),
    (20, 2.845),
    (25, 2.787),
    (30, 2.750),
    (40, 2.704),
    (60, 2.660),
    (120, 2.617),
)


def t_factor(dof: int) -> float:
    """The two-sided 99 % point of Student's t with ``dof`` degrees of freedom (inf for
    dof < 1; between tabulated values the next smaller dof's, which is the wider)."""
    if dof < 1:
        return math.inf
    best = K
    for d, v in _T99:
        if d <= dof:
            best = v
        else:
            break
    return best if dof <= _T99[-1][0] else K


@dataclass(frozen=True, slots=True)
class Protection:
    """A protection level split into its random part (σ, bounded by K σ) and its bias bound."""

    sigma_deg: float
    bias_deg: float
    k: float = K

    @property
    def level_deg(self) -> float:
        return self.k * self.sigma_deg + self.bias_deg


def tilt_bias_deg(elevation_deg: float | None, tilt_deg: float) -> float:
    """The largest azimuth error an unknown tilt of ``tilt_deg`` can cause at the satellite's
    elevation: tilt × tan(elevation), at most 180°. An unknown elevation: the tilt itself
    (45°)."""
    if tilt_deg <= 0.0:
        return 0.0
    el = 45.0 if elevation_deg is None or not math.isfinite(elevation_deg) else elevation_deg
    el = min(abs(el), 89.999)
    return min(180.0, tilt_deg * math.tan(el * _RAD))


MIN_EFFECTIVE_SAMPLES: Final = 12.0  # fewer: the compass's own scatter cannot be trusted


WindowStats = tuple[int, float, float, float, float, float, float]
"""Of one window's compass samples relative to a heading ``ref``: (n, Σx, Σx², Σ xᵢxᵢ₊₁,
first x, last x, ref)."""


def window_stats(headings: Sequence[float], ref_deg: float) -> WindowStats:
    """The sums :func:`compass_standard_error` needs of one window (a run of consecutive
    compass samples, degrees), taken relative to ``ref_deg`` (a heading near them)."""
    xs = [(h - ref_deg + 180.0) % 360.0 - 180.0 for h in headings]
    if not xs:
        return (0, 0.0, 0.0, 0.0, 0.0, 0.0, ref_deg)
    return (
        len(xs),
        sum(xs),
        sum(map(operator.mul, xs, xs)),
        sum(map(operator.mul, xs, xs[1:])),
        xs[0],
        xs[-1],
        ref_deg,
    )


def compass_standard_error_of(stats: Iterable[WindowStats]) -> tuple[float, float]:
    """(standard error, N_eff) of the mean of the compass samples of several windows, from
    their :func:`window_stats`: term 2 of the module's theory. The standard error is inf when
    N_eff < :data:`MIN_EFFECTIVE_SAMPLES`."""
    ws = [w for w in stats if w[0] > 0]
    if not ws:
        return math.inf, 0.0
    ref = ws[0][6]
    n = s1 = s2 = s11 = 0.0
    pairs = 0
    for k, a, b, c, first, last, r in ws:
        d = (r - ref + 180.0) % 360.0 - 180.0  # shift to the common reference: x' = x + d
        n += k
        s1 += a + k * d
        s2 += b + 2.0 * d * a + k * d * d
        s11 += c + d * (2.0 * a - first - last) + (k - 1) * d * d
        pairs += k - 1
    if n < 2:
        return math.inf, n
    mean = s1 / n
    ss = s2 - n * mean * mean
    if ss <= 1e-18 * max(1.0, s2):
        return 0.0, n
    # Σ over the pairs within each window of (xᵢ − m)(xᵢ₊₁ − m)
    ends = 0.0
    for k, a, _b, _c, first, last, r in ws:
        d = (r - ref + 180.0) % 360.0 - 180.0
        ends += 2.0 * (a + k * d) - (first + d) - (last + d)
    lag = s11 - mean * ends + pairs * mean * mean
    var = ss / n
    r1 = (lag / pairs) / var if pairs else 0.0
    r1 += (1.0 + 4.0 * r1) / n  # small-sample bias of the lag-1 estimate (AR(1), Kendall)
    r1 = min(0.999, max(0.0, r1))
    n_eff = n * (1.0 - r1) / (1.0 + r1)
    if n_eff < MIN_EFFECTIVE_SAMPLES:
        return math.inf, n_eff
    sigma2 = var / (1.0 - 1.0 / n_eff)
    return math.sqrt(sigma2 / n_eff), n_eff


def compass_standard_error(
    windows: Iterable[Sequence[float]], ref_deg: float
) -> tuple[float, float]:
    """(standard error, N_eff) of the mean of the compass samples of several windows (each a
    run of consecutive samples, degrees), with their correlation (term 2). ``ref_deg`` is any
    heading near them."""
    return compass_standard_error_of(window_stats(w, ref_deg) for w in windows)


def chi2_99(dof: int) -> float:
    """The upper 1 % point of χ² with ``dof`` degrees of freedom (Wilson–Hilferty; within
    ~1 % of the tables from dof 2)."""
    if dof < 1:
        return math.inf
    a = 2.0 / (9.0 * dof)
    return dof * (1.0 - a + 2.3263 * math.sqrt(a)) ** 3


def results_sigma(
    values: Sequence[float],
    mean_deg: float,
    compass_se_deg: float,
    compass_n_eff: float,
    pointing_se_deg: float,
) -> float:
    """The random part of a correction from its n results, as a σ to be bounded at K: the
    larger of their own scatter, s_r / √n, and the modelled standard error, the compass's
    (with its correlation) at t(N_eff − 1) and the pointing's. When the scatter is more than
    the model explains (s_r² above the model's per-result variance × χ²₀.₉₉(n − 1)/(n − 1):
    something the model does not see), the scatter is taken at t(n − 1) instead. Each t point
    is folded into σ as t/K, so that K σ is the 99 % bound."""
    n = len(values)
    if n == 0 or not math.isfinite(compass_se_deg):
        return math.inf
    dof = int(min(compass_n_eff, 1e6)) - 1
    compass = t_factor(dof) / K * compass_se_deg if compass_se_deg > 0.0 else 0.0
    model = math.hypot(compass, pointing_se_deg)
    if n == 1:
        return model
    sd = math.sqrt(sum(_wrap180(v - mean_deg) ** 2 for v in values) / (n - 1))
    per_result2 = n * (compass_se_deg**2 + pointing_se_deg**2)  # the model's, per result
    scatter = sd / math.sqrt(n)
    if sd * sd > per_result2 * chi2_99(n - 1) / (n - 1):
        scatter *= t_factor(n - 1) / K
    return max(scatter, model)


def correction_protection(
    sigma_results_deg: float,
    method_sigma_deg: float,
    pointing_sigma_deg: float,
    elevation_deg: float | None,
    attitude: bool,
    assumed_tilt_deg: float,
    attitude_accuracy_deg: float,
) -> Protection:
    """PL_c = K √(σ_results² + σ_method² + σ_pointing²) + tilt bound × tan(elevation)."""
    sigma = math.sqrt(sigma_results_deg**2 + method_sigma_deg**2 + pointing_sigma_deg**2)
    tilt = attitude_accuracy_deg if attitude else assumed_tilt_deg
    return Protection(sigma, tilt_bias_deg(elevation_deg, tilt))


def estimate_protection(sigma_deg: float, se_deg: float, dof: int, bias_deg: float) -> Protection:
    """Of an estimate from the deviation curve: t(dof) √(s² + se(c)²) + the tilt bound."""
    return Protection(math.hypot(sigma_deg, se_deg), bias_deg, t_factor(dof))


def with_noise(level_deg: float, bias_deg: float, *sigmas_deg: float) -> float:
    """A protection level with more random parts (1σ each) added in quadrature to its random
    part: K √(((PL − b)/K)² + Σ σᵢ²) + b. Its random part is taken at K even when it came from
    a wider t point: √(x² + (K σ)²) ≤ x + K σ keeps the t part whole."""
    random = level_deg - bias_deg if level_deg > bias_deg else 0.0
    e2 = 0.0
    for s in sigmas_deg:  # (called on every state update: no generator)
        e2 += s * s
    return math.sqrt(random * random + K * K * e2) + bias_deg


def one_sigma_level(sigma_deg: float, *more_deg: float) -> float:
    """K × the root-sum-square of 1σ figures (the configured, unmeasured uncertainties)."""
    e2 = sigma_deg * sigma_deg
    for s in more_deg:
        e2 += s * s
    return K * math.sqrt(e2)


__all__ = [
    "COVERAGE",
    "MIN_EFFECTIVE_SAMPLES",
    "K",
    "Protection",
    "WindowStats",
    "chi2_99",
    "compass_standard_error",
    "compass_standard_error_of",
    "correction_protection",
    "estimate_protection",
    "one_sigma_level",
    "results_sigma",
    "t_factor",
    "tilt_bias_deg",
    "window_stats",
    "with_noise",
]
