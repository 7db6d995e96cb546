"""The results part of the engine: the windows' results, the step test, the protection level.

Owns the results held towards the next correction, the suspect of the result step test, the
scatter of consecutive results at this site, the last result, and per result the window's
compass samples and pointing standard error (for the protection level). A new result: the
evidence model's baseline moves to it, the correction in use may go stale (``disagrees``),
the step test weighs it, and ``results_required`` results that agree (published) make a
correction with its inputs and protection level, handed to the correction's life
(:meth:`_decide`).

A mixin of :class:`app.engine.core.Engine`: what it uses of the other parts is declared at the
end of the class, under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING, Final

from app import geodesy
from app.engine import evidence as _evidence
from app.engine import protection as _protection
from app.engine.angles import _circ_mean_spread, _scatter, _wrap180
from app.engine.config import _SCATTER_RESULTS, EngineConfig
from app.engine.events import CorrectionInputs, Event, Result
from app.geodesy import Method
from app.satellites import Satellite

if TYPE_CHECKING:
    from app.engine.life import _Applied

_METHOD_UNCERTAINTY_DEG: Final[dict[str, float]] = {
    # systematic error of the reference azimuth as a pointing azimuth (docs/geodesy.md): the
    # look angle is the geometry itself; the geodesic/sphere azimuths to the sub-satellite
    # point differ from it by up to ~0.1° at mid latitudes.
    "look": 0.01,
    "geodesic": 0.1,
    "vincenty": 0.1,
    "sphere": 0.1,
}


class ResultsPart:
    """Results, the result step test and a correction's inputs (a part of :class:`Engine`)."""

    _results: list[Result]
    _step_suspect: Result | None
    _result_diffs: deque[float]
    _scatter_prev: Result | None
    _last_result: Result | None
    _noise: dict[float, tuple[_protection.WindowStats, float]]

    def _init_results(self) -> None:
        self._results = []
        self._step_suspect = None  # a held result apart from those before it
        # |difference| of consecutive results since the vehicle last moved (the last few)
        self._result_diffs = deque(maxlen=_SCATTER_RESULTS)
        self._scatter_prev = None  # the last result since the vehicle moved
        self._last_result = None
        # per result (by its t_start): the window's compass samples and pointing standard
        # error, for the protection level (app/engine/protection.py)
        self._noise = {}

    def _take_result(
        self,
        t: float,
        result: Result,
        stats: tuple[_protection.WindowStats, float],
        events: list[Event],
    ) -> None:
        """A full window's result (``stats``: its compass samples' statistics and pointing
        standard error): counted, weighed, and with the results before it perhaps a
        correction, decided on."""
        cfg = self.config
        t0 = result.t_start
        value = result.value_deg
        self._counts["windows"] += 1
        self._noise[t0] = stats
        if len(self._noise) > 2 * cfg.protection_max_results:  # results dropped since: forget
            keep = {r.t_start for r in self._results}
            self._noise = {k: v for k, v in self._noise.items() if k in keep or k == t0}
        prev, self._scatter_prev = self._scatter_prev, result
        self._last_result = result
        self._restart_window()  # windows never overlap
        self._evidence_result(result)
        a = self._applied
        if (
            a is not None
            and a.stale is None
            and a.source == "satellite"
            and a.deployment == self._deployment
            and abs(_wrap180(value - a.value_deg))
            > cfg.follow_threshold_deg + cfg.result_tolerance_deg
        ):
            a.stale = "disagrees"  # not verified any more: E until the next correction
        results = self._results
        hold = self._weigh_step(result)
        if prev is not None:  # the results' own window-to-window scatter, for _apart
            self._result_diffs.append(abs(_wrap180(value - prev.value_deg)))
        results.append(result)
        need = cfg.results_required
        if hold or len(results) < need:
            return
        # the newest `need` results must agree (published); while the protection level is too
        # wide, the older ones are kept and the correction is taken over all of them
        del results[: -cfg.protection_max_results]
        mean, rspread = _circ_mean_spread([r.value_deg for r in results[-need:]])
        if rspread > cfg.result_tolerance_deg:
            self._count("result_spread")
            del results[: len(results) - need + 1]
            return
        if len(results) > need:
            mean, rspread = _circ_mean_spread([r.value_deg for r in results])
        inputs = self._inputs(tuple(results), _wrap180(mean), rspread)
        if inputs.uncertainty_deg > cfg.max_protection_deg:
            self._count("protection_wide")  # not verified: the next window adds a result
            self._gate_values = {"protection_deg": inputs.uncertainty_deg}
            return
        results.clear()
        self._noise.clear()
        self._decide(t, _wrap180(mean), inputs, events)

    def _apart(self, a: Result, b: Result) -> bool:
        """The two results differ by more than max(result_step_deg, 4 standard deviations of
        the difference): not the same error measured twice. The standard deviation is the
        larger of the two windows' standard errors (independent samples) and the scatter of
        the last consecutive results at this site (median |difference| / 0.6745, once there
        are 3): a compass whose noise is correlated over seconds wanders from window to window
        more than its samples' rms shows, and that wander is no step."""
        sd = max(
            math.hypot(a.standard_error_deg, b.standard_error_deg), _scatter(self._result_diffs)
        )
        limit = max(self.config.result_step_deg, 4.0 * sd)
        return abs(_wrap180(a.value_deg - b.value_deg)) > limit

    def _weigh_step(self, new: Result) -> bool:
        """Whether the error changed between the held results and ``new``. A new result apart
        from a held one is a *suspect*: no correction is decided on it, and the next result
        tells. If that one agrees with the suspect and not with the results before it (or
        with both, but is nearer the suspect), the error stepped: those are dropped (counter
        ``result_step``), so no correction averages across the change. If it agrees with the
        results before the suspect (and is nearer them), the suspect was a wander and the
        published ±tolerance test decides as usual. True: hold the decision (``new`` is the
        suspect now)."""
        results = self._results
        suspect, self._step_suspect = self._step_suspect, None
        k = next((i for i, r in enumerate(results) if r is suspect), None)
        if k is not None:
            before = results[:k]
            apart_before = any(self._apart(new, r) for r in before)
            if not self._apart(new, results[k]) and (
                apart_before
                # agreeing with both (a window that straddled the step lies between the
                # levels): the nearer side tells
                or abs(_wrap180(new.value_deg - results[k].value_deg))
                < min(abs(_wrap180(new.value_deg - r.value_deg)) for r in before)
            ):
                self._count("result_step")
                del results[:k]
                self._end_verified("compass_jump")  # the error changed: not verified now
                return False
            if not apart_before:
                return False  # the suspect was a wander
        if any(self._apart(new, r) for r in results):
            self._step_suspect = new
            return True
        return False

    def _inputs(self, results: tuple[Result, ...], value: float, spread: float) -> CorrectionInputs:
        n = len(results)
        vals = [r.value_deg for r in results]
        cfg = self.config
        noise = [self._noise[r.t_start] for r in results if r.t_start in self._noise]
        if len(noise) == n:
            compass_se, n_eff = _protection.compass_standard_error_of(w[0] for w in noise)
            pointing_se = math.sqrt(sum(w[1] ** 2 for w in noise)) / n
        else:  # results made elsewhere (not by a window): as if independent
            compass_se = math.hypot(*(r.standard_error_deg for r in results)) / n
            n_eff, pointing_se = math.inf, 0.0
        sigma = _protection.results_sigma(vals, value, compass_se, n_eff, pointing_se)
        els = [r.expected_elevation_deg for r in results if r.expected_elevation_deg is not None]
        pl = _protection.correction_protection(
            sigma,
            _METHOD_UNCERTAINTY_DEG.get(self.method, 0.1),
            cfg.pointing_uncertainty_deg,
            sum(els) / len(els) if els else None,
            all(r.pitch_deg is not None for r in results),
            cfg.assumed_tilt_deg,
            cfg.attitude_accuracy_deg,
        )
        u = pl.level_deg
        lon0 = results[0].lon
        tilted = [r for r in results if r.pitch_deg is not None and r.roll_deg is not None]
        pitch = sum(r.pitch_deg or 0.0 for r in tilted) / len(tilted) if tilted else None
        roll = sum(r.roll_deg or 0.0 for r in tilted) / len(tilted) if tilted else None
        return CorrectionInputs(
            ref_az_deg=_circ_mean_spread([r.ref_az_deg for r in results])[0],
            pointing_az_deg=_circ_mean_spread([r.pointing_az_deg for r in results])[0],
            compass_deg=_circ_mean_spread([r.compass_deg for r in results])[0],
            lat=sum(r.lat for r in results) / n,
            lon=geodesy.wrap180(lon0 + sum(_wrap180(r.lon - lon0) for r in results) / n),
            alt_m=sum(r.alt_m for r in results) / n,
            satellite=self.satellite.name,
            sat_lon_deg=self.satellite.lon_deg,
            method=self.method,
            results=results,
            spread_deg=spread,
            uncertainty_deg=u,
            pitch_deg=pitch,
            roll_deg=roll,
            compass_noise_deg=(
                compass_se * math.sqrt(n_eff)
                if math.isfinite(n_eff) and math.isfinite(compass_se)
                else None
            ),
        )

    def _evidence_result(self, r: Result) -> None:
        """A window's result: the site's baseline now; a loss ends when it agrees with the
        correction in use."""
        ev = self._ev
        noise = self._compass_noise_deg
        ev.on_result(
            r.pointing_az_deg,
            r.compass_deg,
            noise / math.sqrt(max(1, r.compass_samples)),
            noise,
            r.compass_spread_deg,
            (r.t_start, self._noise[r.t_start][0]) if r.t_start in self._noise else None,
        )
        loss = ev.loss
        a = self._applied
        if loss is None or a is None or a.stale is not None:
            ev.loss = None  # nothing verified to hold
            return
        sd = max(r.standard_error_deg, _scatter(self._result_diffs))
        if abs(_wrap180(r.value_deg - a.value_deg)) <= max(self.config.result_step_deg, 4.0 * sd):
            ev.loss = None

    def _forget_results(self) -> None:
        """The vehicle moved: the results and this site's scatter of them are void."""
        self._results.clear()
        self._result_diffs.clear()
        self._scatter_prev = None

    if TYPE_CHECKING:  # of the other parts (they own it)
        _applied: _Applied | None
        _compass_noise_deg: float
        _counts: dict[str, int]
        _deployment: int
        _ev: _evidence.Evidence
        _gate_values: dict[str, float] | None
        config: EngineConfig
        method: Method
        satellite: Satellite

        def _count(self, gate: str) -> None: ...
        def _decide(
            self, t: float, value: float, inputs: CorrectionInputs, events: list[Event]
        ) -> None: ...
        def _end_verified(self, key: str) -> None: ...
        def _restart_window(self) -> None: ...
