"""The pointing-window part of the engine: ACU samples, the safety gates, the window.

Owns the ACU state (the last status and its time), the open pointing window (its samples,
their running statistics ``_parc``, the isolated spikes dropped from it, the fixes over its
span, whether its azimuths are level-frame), the level conversion of the last sample, the
satellite identity cache, and the gates: the blocking gate, the last one shown, the measured
values for its words, and every gate's count. Each ACU status is gated (motion, tracking,
lock, identity, pointing, fix, elevation, compass; then the evidence model's per-sample
rules); a sample that passes enters the window; a full window within tolerance becomes one
:class:`Result`, handed to the results part.

A mixin of :class:`app.engine.core.Engine`: what it uses of the other parts is declared at the
end of the class, under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from app import geodesy
from app.engine import attitude as _attitude
from app.engine import evidence as _evidence
from app.engine import protection as _protection
from app.engine.angles import _Arc, _circ_halves, _circ_mean_spread, _second, _wrap180
from app.engine.config import _MOVING_HOLD_S, NOT_A_LOSS, EngineConfig
from app.engine.events import Event, Result
from app.geodesy import Method
from app.nmea.sentences import PSATS
from app.satellites import Satellite, is_other_satellite

if TYPE_CHECKING:
    from app.engine.alarms import _Alarm

_INF = math.inf


class WindowPart:
    """ACU samples, gates and the pointing window (a part of :class:`Engine`)."""

    _acu: PSATS | None
    _acu_t: float | None
    _win: deque[tuple[float, float, float | None, tuple[float, float, float, float] | None]]
    _parc: _Arc
    _win_spikes: list[float]
    _fixq: deque[tuple[float, float, float, float]]
    _identity_cache: dict[tuple[str | None, float | None], str | None]
    _level: tuple[float, float, float, float] | None
    _win_level: bool
    _gate: str | None
    _last_gate: str | None
    _gate_values: dict[str, float] | None
    _gate_counts: dict[str, int]

    def _init_window(self) -> None:
        self._acu = None
        self._acu_t = None
        # (t, pointing, el, (level az, pitch, roll, shift) or None)
        self._win = deque()
        self._parc = _Arc()  # statistics of the pointing samples in _win
        # times of the isolated pointing spikes dropped from the open window (those after its
        # first sample count against max_pointing_spikes: a window that slid past one may
        # drop another)
        self._win_spikes = []
        self._fixq = deque()  # the fixes over the open window's span
        self._identity_cache = {}
        self._level = None  # the level conversion of the last ACU sample: az, pitch, roll, shift
        self._win_level = False  # the open window's samples are level-frame azimuths
        self._gate = "acu_silent"  # no ACU status yet
        self._last_gate = self._gate
        self._gate_values = None  # measured values for gate_text
        self._gate_counts = {}

    def _on_psats(self, t: float, s: PSATS) -> list[Event]:
        events: list[Event] = []
        el, slon = s.el_deg, s.sat_lon_deg
        if (el is not None and not -90.0 <= el <= 90.0) or (
            slon is not None and not -_INF < slon < _INF
        ):  # a non-finite or impossible field is no field
            s = replace(
                s,
                el_deg=el if el is not None and -90.0 <= el <= 90.0 else None,
                sat_lon_deg=slon if slon is not None and -_INF < slon < _INF else None,
            )
        prev_t = self._acu_t
        self._acu = s
        self._acu_t = t
        if self._ev.blocked is not None:
            self._ev.acu_status(s.mode == "T" and s.locked)
        gate = self._acu_gate(t, s, events)
        if gate is not None:
            self._count(gate)
            self._restart_window()
            self._gate = gate
            if gate not in NOT_A_LOSS:
                self._ev.lose(t, gate)  # a verified correction is held from here
            self._update(t, events)
            return events
        pointing = s.pointing_rel_deg
        assert pointing is not None  # checked by the gate
        level = self._level
        gate = self._evidence_sample(t, s, pointing % 360.0 if level is None else level[0], events)
        if gate is not None:
            self._update(t, events)
            return events
        win = self._win
        if win and prev_t is not None and t - prev_t > self.config.acu_gap_s:
            self._count("acu_gap")
            self._restart_window()
        if win and (level is not None) != self._win_level:
            self._count("attitude_changed")  # one window, one frame
            self._restart_window()
        if not win:
            self._start_window(t)
            self._win_level = level is not None
        self._gate = None
        p = pointing % 360.0 if level is None else level[0]
        win.append((t, p, s.el_deg, level))
        if len(win) > self.config.window_samples:
            win.popleft()
            self._parc.rebuild(w[1] for w in win)
            self._trim_span(win[0][0])
        else:
            self._parc.add(p)
        if not self._compass_spread_ok(t, events):
            self._update(t, events)
            return events
        if len(win) == self.config.window_samples:
            self._window_full(t, events)
        self._update(t, events)
        return events

    def _acu_gate(self, t: float, s: PSATS, events: list[Event]) -> str | None:
        cfg = self.config
        if self._moving:
            lm = self._last_motion_t
            if lm is not None and t - lm < cfg.settle_s:
                self._alarms_off(t, events)
                if t - lm <= _MOVING_HOLD_S and self._last_motion_gate is not None:
                    return self._last_motion_gate
                return "settling"
            self._settled()
        if s.mode != "T":
            self._alarms_off(t, events)
            return "acu_not_tracking"
        if not s.locked:
            self._alarms_off(t, events)
            return "acu_not_locked"
        key = (s.sat_id, s.sat_lon_deg)
        try:
            other = self._identity_cache[key]
        except KeyError:
            other = is_other_satellite(self.satellite, s.sat_id, s.sat_lon_deg)
            if len(self._identity_cache) > 64:
                self._identity_cache.clear()
            self._identity_cache[key] = other
        if other is not None:
            self._raise(t, "wrong_satellite", events, detail=other)
            return "wrong_satellite"
        if self._alarms:
            self._alarm_off(t, "wrong_satellite", events)
        pointing = s.pointing_rel_deg
        if pointing is None or not math.isfinite(pointing):
            return "no_pointing"
        fix = self._fix
        if fix is None:
            self._raise(t, "no_fix", events)
            return "no_fix"
        if t - fix[0] > cfg.fix_max_age_s:
            self._raise(t, "no_fix", events)
            return "fix_stale"
        if self._alarms:
            self._alarm_off(t, "no_fix", events)
        att = self._attitude_at(t)
        self._level = None
        deck_el: float | None = None
        sat_el = self._expected_elevation(fix)
        if att is None and sat_el > cfg.max_level_elevation_deg:
            # tilt × tan(el) unbounded enough that a level assumption verifies nothing
            self._gate_values = {"elevation_deg": sat_el}
            return "elevation_too_high"
        if att is not None:
            lp = _attitude.level_pointing(pointing % 360.0, sat_el, att[0], att[1])
            if lp is None:
                return "attitude_invalid"
            deck_el = lp[1]
            self._level = (lp[0], att[0], att[1], _wrap180(lp[0] - pointing))
        if s.el_deg is not None:
            # with attitude, the ACU's elevation (above the deck) against the deck elevation
            # that the satellite's look-angle elevation implies at this azimuth
            expected = sat_el if deck_el is None else deck_el
            if abs(s.el_deg - expected) > cfg.max_elevation_error_deg:
                self._raise(
                    t,
                    "elevation_mismatch",
                    events,
                    detail=f"ACU reports {s.el_deg:.1f}°, expected {expected:.1f}°",
                )
                return "elevation_mismatch"
        if self._alarms:
            self._alarm_off(t, "elevation_mismatch", events)
        if self._compass_lost or self._heading_raw is None:
            return self._compass_invalid or "no_compass"
        ct = self._compass_t
        if ct is None or t - ct > cfg.compass_timeout_s:
            return "no_compass"
        return None

    def _start_window(self, t: float) -> None:
        cq = self._cq
        while cq and cq[0][0] < t:
            cq.popleft()
        self._carc.rebuild(h for _, h in cq)
        self._fixq.clear()
        fix = self._fix
        if fix is not None:
            self._fixq.append(fix)

    def _trim_span(self, t0: float) -> None:
        cq = self._cq
        if cq and cq[0][0] < t0:
            while cq and cq[0][0] < t0:
                cq.popleft()
            self._carc.rebuild(h for _, h in cq)
        fq = self._fixq
        # keep the last fix at or before t0: it is the position at the window's start
        while len(fq) > 1 and fq[1][0] <= t0:
            fq.popleft()

    def _restart_window(self) -> None:
        self._win.clear()
        self._win_spikes.clear()
        self._parc.n = 0
        self._cq.clear()
        self._carc.n = 0
        self._fixq.clear()

    def _drop_spike(self) -> bool:
        """Drop the full window's one sample farthest from the mean of the others when those
        others are within the tolerance of their own mean and it is beyond it (an isolated
        pointing spike), at most ``max_pointing_spikes`` per window and always fewer than half
        of its samples. True if one was dropped."""
        cfg = self.config
        win = self._win
        t0 = win[0][0]
        spikes = self._win_spikes
        if spikes and spikes[0] < t0:
            spikes[:] = [ts for ts in spikes if ts >= t0]
        if len(spikes) >= min(cfg.max_pointing_spikes, (cfg.window_samples - 1) // 2):
            return False
        values = [w[1] for w in win]
        m, _ = _circ_mean_spread(values)
        i = max(range(len(values)), key=lambda k: abs(_wrap180(values[k] - m)))
        others = values[:i] + values[i + 1 :]
        m_others, spread_others = _circ_mean_spread(others)
        if spread_others > cfg.window_tolerance_deg:
            return False
        if abs(_wrap180(values[i] - m_others)) <= cfg.window_tolerance_deg:
            return False  # not isolated: the spread is the samples', not one spike's
        spikes.append(win[i][0])
        del win[i]
        self._parc.rebuild(others)
        if i == 0:
            self._trim_span(win[0][0])
        return True

    def _window_full(self, t: float, events: list[Event]) -> None:
        cfg = self.config
        win = self._win
        parc = self._parc
        spread = parc.spread()
        if spread <= cfg.window_tolerance_deg:
            pointing, spread = _circ_mean_spread([w[1] for w in win])  # exact, once per window
        if spread > cfg.window_tolerance_deg:
            if self._drop_spike():
                self._count("pointing_spike")
            else:
                self._count("pointing_spread")
            return  # slides on (or refills) with the next sample
        t0, t1 = win[0][0], win[-1][0]
        carc = self._carc  # the compass samples since t0 (the span is trimmed to it)
        if carc.n == 0:
            self._count("no_compass")
            self._restart_window()
            self._gate = "no_compass"
            return
        compass, cspread, halves = _circ_halves(self._cq, carc)
        if cspread > cfg.max_compass_spread_deg:
            self._motion(t, "moving_compass", events)
            return
        if self._compass_stepped(halves):
            # the compass shifted inside the window (the radar powering up): a result from
            # it would mix two compass errors; start a clean window after the step
            self._count("compass_step")
            self._restart_window()
            self._results.clear()  # results from before the step measured another error
            self._end_verified("compass_jump")  # a step test saw it: no longer verified
            return
        fixes = [f for f in self._fixq if f[0] <= t1] or ([self._fix] if self._fix else [])
        assert fixes
        lon0 = fixes[0][2]
        lat = sum(f[1] for f in fixes) / len(fixes)
        lon = geodesy.wrap180(lon0 + sum(_wrap180(f[2] - lon0) for f in fixes) / len(fixes))
        alt = sum(f[3] for f in fixes) / len(fixes)
        try:
            ref = geodesy.reference_azimuth(lat, lon, self.satellite.lon_deg, alt, self.method)
            expected_el = (
                ref.elevation_deg  # the look angle gives both
                if ref.elevation_deg is not None
                else geodesy.expected_elevation(lat, lon, self.satellite.lon_deg, alt)
            )
        except ValueError:
            self._count("reference_failed")
            self._restart_window()
            self._gate = "reference_failed"
            return
        els = [w[2] for w in win if w[2] is not None]
        levels = [w[3] for w in win if w[3] is not None]
        nl = len(levels)
        pitch_m = sum(lv[1] for lv in levels) / nl if nl else None
        roll_m = sum(lv[2] for lv in levels) / nl if nl else None
        shift_m = sum(lv[3] for lv in levels) / nl if nl else None
        self._compass_noise_deg = carc.rms()
        # as if the samples were independent: a window straddling a step must not look
        # uncertain for it (correlated noise is the step tests' site scatter's business)
        se = math.hypot(
            self._compass_noise_deg / math.sqrt(carc.n), parc.rms() / math.sqrt(len(win))
        )
        value = _wrap180(ref.azimuth_deg - pointing - compass)
        if not -_INF < value < _INF:  # cannot happen with finite inputs; never apply garbage
            self._count("reference_failed")
            self._restart_window()
            self._gate = "reference_failed"
            return
        result = Result(
            t_start=t0,
            t_end=t1,
            value_deg=value,
            ref_az_deg=ref.azimuth_deg,
            pointing_az_deg=pointing,
            compass_deg=compass,
            compass_samples=carc.n,
            compass_spread_deg=cspread,
            pointing_spread_deg=spread,
            lat=lat,
            lon=lon,
            alt_m=alt,
            acu_elevation_deg=sum(els) / len(els) if els else None,
            expected_elevation_deg=expected_el,
            pitch_deg=pitch_m,
            roll_deg=roll_m,
            attitude_shift_deg=shift_m,
            standard_error_deg=se,
        )
        stats = (
            _protection.window_stats(list(map(_second, self._cq)), compass),
            parc.rms() / math.sqrt(len(win)),
        )
        self._take_result(t, result, stats, events)

    def _evidence_sample(self, t: float, s: PSATS, p: float, events: list[Event]) -> str | None:
        """Walk the evidence rules on an ACU sample that passed the gates; the gate that blocks
        it, or None when it may enter the window."""
        ev = self._ev
        was_blocked = ev.blocked is not None
        identity = ev.identity
        hit = ev.on_acu(
            t, p, s.signal, s.sat_id, s.sat_lon_deg, self._carc, self._cq if self._win else None
        )
        if identity is not None and ev.identity != identity:
            self._count("identity_changed")  # one window, one satellite identity
            self._restart_window()
            self._results.clear()
        if hit is None:
            if self._alarms:
                self._alarm_off(t, "weak_signal", events)
            return None
        rule, change = hit
        text = _evidence.rule_text(rule, change)
        gate: str
        if rule.action == "weak":
            gate = "weak_signal"
            self._raise(t, "weak_signal", events, detail=text)
            ev.lose(t, "weak_signal")
        elif rule.action == "new_deployment":
            gate = "moving_drift" if rule.key == "position_jump" else "moving_turned"
            self._motion(t, gate, events)
            return gate
        else:  # reject: the antenna re-pointed
            gate = "pointing_jump"
            if not was_blocked or ev.fresh:
                self._reject_repointing(t, text, events)
        self._count(gate)
        self._restart_window()
        self._gate = gate
        return gate

    def _count(self, gate: str) -> None:
        self._gate_counts[gate] = self._gate_counts.get(gate, 0) + 1

    def _block(self, t: float, gate: str) -> None:
        self._count(gate)
        self._gate = gate

    def _acu_dict(self) -> dict[str, Any] | None:
        """The last ACU status, for the snapshot."""
        s = self._acu
        if s is None:
            return None
        return {
            "t": self._acu_t,
            "mode": s.mode,
            "locked": s.locked,
            "sat_id": s.sat_id,
            "sat_lon_deg": s.sat_lon_deg,
            "pointing_deg": s.pointing_rel_deg,
            "elevation_deg": s.el_deg,
            "signal": s.signal,
        }

    if TYPE_CHECKING:  # of the other parts (they own it)
        _alarms: dict[str, _Alarm]
        _carc: _Arc
        _compass_invalid: str | None
        _compass_lost: bool
        _compass_noise_deg: float
        _compass_t: float | None
        _cq: deque[tuple[float, float]]
        _ev: _evidence.Evidence
        _fix: tuple[float, float, float, float] | None
        _heading_raw: float | None
        _last_motion_gate: str | None
        _last_motion_t: float | None
        _moving: bool
        _results: list[Result]
        config: EngineConfig
        method: Method
        satellite: Satellite

        def _alarm_off(self, t: float, key: str, events: list[Event]) -> None: ...
        def _alarms_off(self, t: float, events: list[Event]) -> None: ...
        def _attitude_at(self, t: float) -> tuple[float, float] | None: ...
        def _compass_spread_ok(self, t: float, events: list[Event]) -> bool: ...
        def _compass_stepped(self, halves: tuple[float, int, int] | None) -> bool: ...
        def _end_verified(self, key: str) -> None: ...
        def _expected_elevation(self, fix: tuple[float, float, float, float]) -> float: ...
        def _motion(self, t: float, gate: str, events: list[Event]) -> None: ...
        def _raise(
            self, t: float, key: str, events: list[Event], detail: str | None = None
        ) -> None: ...
        def _reject_repointing(self, t: float, text: str, events: list[Event]) -> None: ...
        def _settled(self) -> None: ...
        def _take_result(
            self,
            t: float,
            result: Result,
            stats: tuple[_protection.WindowStats, float],
            events: list[Event],
        ) -> None: ...
        def _update(self, t: float, events: list[Event]) -> None: ...
