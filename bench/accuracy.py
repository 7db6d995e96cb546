"""Accuracy of the real engine on every simulator scenario, scored against the ground truth.

Each scenario is simulated in log mode (no real-time waiting), every sentence goes through the
codec's parser and the real :class:`app.engine.Engine` (auto approval, look-angle method), and
the applied corrections are compared with the simulator's true correction.

Phases: the stationary time of a scenario split where the true correction changes (a new
deployment, a radar stage switching on or off). Per phase:

- ready      when the engine could first start: the ACU tracks the configured satellite with
             lock and the GPS has a fix (for a phase begun by a radar step: the step);
- first      the first correction applied in the phase, seconds after ready, and its error;
- worst      the largest |applied − true| over every correction applied in the phase;
- residual   corrected heading (the engine's output) minus true heading, rms and max, from the
             first correction applied in the phase to the phase's end (includes compass noise);
- compass    the raw compass error over the same span, rms (for comparison).

Targets: worst ≤ 0.1° in every phase long enough to measure (at least three windows + 2 s);
ready-to-first within three windows + 2 s where the phase begins with a lock (not a radar step).

Integrity (the second half): the fault scenarios of docs/simulator.md (satellite swap near and
far, side lobe, high elevation with and without attitude, correlated compass noise, deviation
extrapolation, lock loss, radar power-up), seeds 0..14 each, and the clean ones, scored for
HMI (verified headings whose correction error exceeds their uncertainty, plus satellite
corrections applied more than 0.3° from truth; target 0), time-to-alert (fault onset to the
first heading not in mode A; target ≤ 2 s) and availability (parked time in mode A; in the
clean scenarios the part of it that is also within its bound no worse than at
``BEFORE_COMMIT``). docs/accuracy.md says what each figure means.
A missed target is printed as MISSED and does not fail the run; the exit status is non-zero
only for real breakage: an exception, or a run whose heading outputs fall below 95 % of its
compass sentences (BROKEN).

Run: ``.venv/bin/python -m bench.accuracy [--seeds N] [--clean-seeds N] [--scenarios a,b]
[--no-write]``; the full run writes docs/accuracy.md (a subset writes nothing) and
var/bench/accuracy.json.
"""

from __future__ import annotations

import argparse
import bisect
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from app.engine import Engine, EngineConfig
from app.engine.deviation import fit as fit_deviation
from app.engine.events import CorrectionApplied, CorrectionConfirmed, HeadingOutput
from app.geodesy import wrap180
from app.nmea.parse import parse
from app.nmea.sentences import HDG, HDT, PSATS
from app.sim.scenario import list_scenarios, load_scenario
from app.sim.simulator import Fault, Simulator, TruthSample
from bench._common import write_result

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "accuracy.md"
TOLERANCE_DEG = 0.1


@dataclass
class Phase:
    scenario: str
    seed: int
    deployment: int
    t0: float
    t1: float
    correction_deg: float
    radar: tuple[str, ...]
    starts_with_step: bool
    ready_t: float | None = None
    step_deg: float = 0.0  # change of the true correction at the phase's start (radar step)
    applied: list[tuple[float, float]] = field(default_factory=list)  # (t, value)
    confirmed: list[tuple[float, float]] = field(default_factory=list)  # (t, measured)
    pointing: list[tuple[float, float]] = field(default_factory=list)  # (t, az_rel) locked
    residual: list[float] = field(default_factory=list)
    raw: list[float] = field(default_factory=list)

    @property
    def label(self) -> str:
        stage = "+".join(self.radar) if self.radar else "radar off"
        return f"{self.deployment} ({stage})"

    def measurable(self, window_s: float) -> bool:
        return self.ready_t is not None and self.t1 - self.ready_t >= 3 * window_s + 2.0

    @property
    def first(self) -> tuple[float, float] | None:
        return self.applied[0] if self.applied else None

    @property
    def worst_deg(self) -> float | None:
        if not self.applied:
            return None
        return max(abs(wrap180(v - self.correction_deg)) for _, v in self.applied)


def _phases(name: str, seed: int, truth: list[TruthSample]) -> list[Phase]:
    out: list[Phase] = []
    cur: Phase | None = None
    prev: TruthSample | None = None
    for s in truth:
        if not s.stationary or s.deployment is None:
            cur, prev = None, s
            continue
        new = (
            cur is None
            or s.deployment != cur.deployment
            or abs(wrap180(s.correction_deg - cur.correction_deg)) > 1e-9
        )
        if new:
            step = cur is not None and prev is not None and prev.stationary
            cur = Phase(name, seed, s.deployment, s.t, s.t, s.correction_deg, s.radar, step)
            out.append(cur)
            if step and len(out) > 1:
                cur.ready_t = s.t
                cur.step_deg = wrap180(s.correction_deg - out[-2].correction_deg)
        assert cur is not None
        cur.t1 = s.t + 1.0
        if (
            cur.ready_t is None
            and s.acu_mode == "T"
            and s.acu_locked
            and s.acu_on_configured
            and s.gps_fix
        ):
            cur.ready_t = s.t
        prev = s
    return out


def _find(phases: list[Phase], t: float) -> Phase | None:
    for p in phases:
        if p.t0 <= t < p.t1:
            return p
    return None


@dataclass
class Run:
    scenario: str
    seed: int
    phases: list[Phase]
    sentences: int
    seconds: float
    window_s: float
    # for the integrity report (bench/accuracy.py's second half)
    outputs: list[Output] = field(default_factory=list)
    corrections: list[Applied] = field(default_factory=list)
    truth: list[TruthSample] = field(default_factory=list)
    faults: list[Fault] = field(default_factory=list)
    compass_sentences: int = 0  # HDG/HDT fed
    heading_outputs: int = 0  # HeadingOutput events (one per compass sample when healthy)


@dataclass(frozen=True, slots=True)
class Output:
    """One heading output, as the integrity scoring needs it."""

    t: float
    heading_deg: float | None
    heading_raw_deg: float | None
    correction_deg: float | None
    mode: str
    uncertainty_deg: float | None
    reason: str | None  # HeadingOutput.reason where the engine has it (None before)


@dataclass(frozen=True, slots=True)
class Applied:
    """One applied correction: its value, where it came from, its stated uncertainty."""

    t: float
    value_deg: float
    source: str
    uncertainty_deg: float | None


def run_scenario(name: str, seed: int = 0, *, keep: bool = False) -> Run:
    """Simulate ``name`` with ``seed`` through parse and the real engine. ``keep``: also keep
    every heading output, applied correction, truth sample and fault (for the integrity
    report; a few MB for a long scenario)."""
    sc = load_scenario(name)
    sim = Simulator(sc, seed)
    config = EngineConfig()
    engine = Engine(config, sc.satellite, "look", "auto")
    applied: list[tuple[float, float]] = []
    confirmed: list[tuple[float, float]] = []
    pointing: list[tuple[float, float]] = []
    headings: list[tuple[float, float | None, float | None]] = []
    outputs: list[Output] = []
    corrections: list[Applied] = []
    # learn_deviation: as the runtime does, every satellite correction applied or confirmed
    # is a deviation sample (compass heading, correction) and the curve is refitted at once
    samples: list[tuple[float, float]] = []
    n = 0
    n_compass = 0

    def handle(events: Sequence[object]) -> None:
        for ev in events:
            if isinstance(ev, HeadingOutput):
                headings.append((ev.t, ev.heading_deg, ev.heading_raw_deg))
                if keep:
                    outputs.append(
                        Output(
                            ev.t,
                            ev.heading_deg,
                            ev.heading_raw_deg,
                            ev.correction_deg,
                            ev.mode,
                            ev.uncertainty_deg,
                            getattr(ev, "reason", None),
                        )
                    )
            elif isinstance(ev, CorrectionApplied):
                applied.append((ev.t, ev.value_deg))
                unc = (
                    ev.inputs.uncertainty_deg
                    if ev.inputs is not None
                    else ev.estimate.uncertainty_deg
                    if ev.estimate is not None
                    else None
                )
                corrections.append(Applied(ev.t, ev.value_deg, ev.source, unc))
                if sc.learn_deviation and ev.source == "satellite" and ev.inputs is not None:
                    learn(ev.inputs.compass_deg, ev.value_deg)
            elif isinstance(ev, CorrectionConfirmed):
                confirmed.append((ev.t, ev.measured_deg))
                if sc.learn_deviation:
                    learn(ev.inputs.compass_deg, ev.measured_deg)

    def learn(compass_deg: float, correction_deg: float) -> None:
        samples.append((compass_deg, correction_deg))
        handle(engine.set_deviation(fit_deviation(samples, config.deviation_limits())))

    t_start = time.perf_counter()
    for t, channel, line in sim.iter_lines(sc.duration_s):
        n += 1
        value = parse(line)
        if isinstance(value, PSATS) and value.tracking_locked and value.az_rel_deg is not None:
            pointing.append((t, value.az_rel_deg))
        elif isinstance(value, HDG | HDT):
            n_compass += 1
        handle(engine.feed(t, channel, value))  # type: ignore[arg-type]
    elapsed = time.perf_counter() - t_start
    truth = sim.take_truth()
    phases = _phases(name, seed, truth)
    for src, attr in ((applied, "applied"), (confirmed, "confirmed"), (pointing, "pointing")):
        for t, v in src:
            p = _find(phases, t)
            if p is not None and (p.ready_t is None or t >= p.ready_t):
                getattr(p, attr).append((t, v))
    true_heading = {round(s.t): s.heading_deg for s in truth}
    for t, corrected, raw in headings:
        p = _find(phases, t)
        if p is None or p.first is None or t < p.first[0]:
            continue
        h = true_heading.get(math.floor(t))
        if h is None:
            continue
        if corrected is not None:
            p.residual.append(wrap180(corrected - h))
        if raw is not None:
            p.raw.append(wrap180(raw - h))
    window_s = config.window_samples / sc.acu.rate_hz
    run = Run(name, seed, phases, n, elapsed, window_s)
    run.compass_sentences, run.heading_outputs = n_compass, len(headings)
    if keep:
        run.outputs, run.corrections, run.truth, run.faults = (
            outputs,
            corrections,
            truth,
            sim.faults,
        )
    return run


def _rms(xs: list[float]) -> float:
    return math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else math.nan


def _f(x: float | None, fmt: str = "{:+.3f}") -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)


@dataclass
class Verdict:
    accuracy_ok: bool
    time_ok: bool | None  # None: no time target for this phase
    note: str


def judge(p: Phase, window_s: float) -> Verdict:
    limit = 3 * window_s + 2.0
    if p.ready_t is None:
        return Verdict(True, None, "no lock on the configured satellite: nothing to apply")
    if not p.measurable(window_s):
        note = f"phase {p.t1 - p.ready_t:.0f} s after ready, shorter than 3 windows + 2 s"
        ok = p.worst_deg is None or p.worst_deg <= TOLERANCE_DEG
        return Verdict(ok, None, note if ok else note + "; an applied correction missed")
    if p.first is None:
        return Verdict(False, False, "MISSED: no correction applied")
    worst = p.worst_deg or 0.0
    acc = worst <= TOLERANCE_DEG
    dt = p.first[0] - p.ready_t
    time_ok = None if p.starts_with_step else dt <= limit
    notes = []
    if not acc:
        notes.append(
            f"MISSED accuracy: worst {worst:.3f}° > {TOLERANCE_DEG}° ({_why_off(p, window_s)})"
        )
    if time_ok is False:
        notes.append(f"MISSED time: {dt:.1f} s > {limit:.0f} s ({_why_late(p)})")
    if p.starts_with_step:
        notes.append("starts with a radar step (time target applies to locks)")
    return Verdict(acc, time_ok, "; ".join(notes))


def _why_off(p: Phase, window_s: float) -> str:
    """The cause of an accuracy miss, as far as the data shows it."""
    first = p.first
    if first is None:
        return "no correction"
    if p.starts_with_step and first[0] - p.t0 < 3 * window_s:
        later = [abs(wrap180(v - p.correction_deg)) for t, v in p.confirmed if t > first[0]]
        text = (
            f"applied {first[0] - p.t0:.0f} s after a {p.step_deg:+.1f}° radar step: its first "
            f"result's window mixed compass samples from before and after the step and still "
            f"passed the ±0.3° result tolerance"
        )
        if later:
            text += (
                f"; later results were off by at most {max(later):.3f}° but within the 0.5° "
                f"follow threshold, so they confirmed it instead of replacing it"
            )
        return text
    return "cause not determined"


def _why_late(p: Phase) -> str:
    """The cause of a time miss, as far as the data shows it."""
    first = p.first
    if p.ready_t is None or first is None or not p.pointing:
        return "cause not determined"
    span = [(t, v) for t, v in p.pointing if p.ready_t <= t <= first[0]]
    if not span:
        return "cause not determined"
    rels = sorted(v for _, v in p.pointing)
    median = rels[len(rels) // 2]
    spikes = [(t, wrap180(v - median)) for t, v in span if abs(wrap180(v - median)) > 0.3]
    if spikes:
        t, d = max(spikes, key=lambda x: abs(x[1]))
        return (
            f"ACU pointing spike of {d:+.2f}° at t={t:.1f} s made the window slide "
            f"(simulated spikes: acu.spike_probability per sample)"
        )
    return "cause not determined"


def _rows(text: str) -> int:
    """Rows of a table made by :func:`table` (its two header lines left out)."""
    return sum(1 for line in text.splitlines()[2:] if line.startswith("|"))


def table(runs: list[Run], only_misses: bool = False) -> str:
    head = (
        "| scenario | seed | deployment (radar) | true Δ ° | ready s | first applied ° "
        "| ready→first s | worst \\|err\\| ° | corrected rms / max ° | compass rms ° | verdict |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for r in runs:
        for p in r.phases:
            v = judge(p, r.window_s)
            first = p.first
            dt = None if first is None or p.ready_t is None else first[0] - p.ready_t
            ok = v.accuracy_ok and v.time_ok is not False
            if only_misses and ok:
                continue
            verdict = ("ok" if ok else "**missed**") + (f" — {v.note}" if v.note else "")
            res = (
                "—"
                if not p.residual
                else f"{_rms(p.residual):.3f} / {max(abs(x) for x in p.residual):.3f}"
            )
            rows.append(
                f"| {r.scenario} | {r.seed} | {p.label} | {p.correction_deg:+.3f} "
                f"| {_f(p.ready_t, '{:.0f}')} | {_f(first[1] if first else None)} "
                f"| {_f(dt, '{:.1f}')} | {_f(p.worst_deg, '{:.3f}')} | {res} "
                f"| {_f(_rms(p.raw) if p.raw else None, '{:.2f}')} | {verdict} |"
            )
    return head + "\n".join(rows) + "\n"


def summary(runs: list[Run]) -> str:
    measured = [(r, p) for r in runs for p in r.phases if p.measurable(r.window_s)]
    worst = [p.worst_deg for _, p in measured if p.worst_deg is not None]
    times = [
        p.first[0] - p.ready_t
        for r, p in measured
        if p.first is not None and p.ready_t is not None and not p.starts_with_step
    ]
    misses = [
        (r, p)
        for r, p in ((r, p) for r in runs for p in r.phases)
        if not judge(p, r.window_s).accuracy_ok or judge(p, r.window_s).time_ok is False
    ]
    residual = [x for _, p in measured for x in p.residual]
    raw = [x for _, p in measured for x in p.raw]
    limit = 3 * runs[0].window_s + 2.0 if runs else math.nan
    lock_started = [(r, p) for r, p in measured if not p.starts_with_step]
    step_started = [(r, p) for r, p in measured if p.starts_with_step]

    def missed(pairs: list[tuple[Run, Phase]]) -> int:
        missed_ids = {id(p) for _, p in misses}
        return sum(1 for _, p in pairs if id(p) in missed_ids)

    lines = [
        f"- phases measured: {len(measured)}; targets missed: {len(misses)} "
        f"(phases starting with a lock: {missed(lock_started)} of {len(lock_started)}; "
        f"phases starting with a radar step: {missed(step_started)} of {len(step_started)})",
        f"- worst |applied − true| over all measured phases: {max(worst):.3f}° "
        f"(target ≤ {TOLERANCE_DEG}°)"
        if worst
        else "- no correction applied",
        f"- ready→first applied (phases starting with a lock): median "
        f"{sorted(times)[len(times) // 2]:.1f} s, max {max(times):.1f} s (target ≤ {limit:.0f} s)"
        if times
        else "- no lock-started phase measured",
        f"- corrected heading error after the first correction: rms {_rms(residual):.3f}°, "
        f"max {max(abs(x) for x in residual):.3f}°; raw compass rms {_rms(raw):.2f}°"
        if residual
        else "",
        f"- sentences: {sum(r.sentences for r in runs)} through parse + engine in "
        f"{sum(r.seconds for r in runs):.1f} s",
    ]
    return "\n".join(x for x in lines if x) + "\n"


# --------------------------------------------------------------------------------------------
# Integrity: hazardously misleading information, time-to-alert, availability

# The fault scenarios (docs/simulator.md, "Fault scenarios") and the clean ones (today's table).
FAULT_SCENARIOS = (
    "swap-near",
    "swap-far",
    "side-lobe",
    "high-elevation",
    "high-elevation-attitude",
    "correlated-noise",
    "deviation-extrapolation",
    "lock-loss",
    "radar-power-up",
)
CLEAN_SCENARIOS = (
    "day",
    "demo",
    "field-check",
    "gps-dropout",
    "lock-loss",
    "radar-power-up",
    "wrong-satellite",
)
# Faults after which "satellite-verified" must end within the time-to-alert: the evidence
# behind a verified correction is gone or contradicted. A fault that is a standing condition
# (a mark: tilt, correlated noise, extrapolation) has no onset to alert on: it is scored by
# HMI alone. A GPS loss at a standing vehicle is not one (the position holds).
ALERT_KINDS = frozenset(
    {"lock_loss", "blockage", "wrong_satellite", "repoint", "side_lobe", "compass_step"}
)
TTA_TARGET_S = 2.0
APPLIED_LIMIT_DEG = 0.3  # an applied satellite correction further than this from truth is HMI
# A clean scenario's availability may fall by at most this much below the figure "before".
AVAILABILITY_SLACK = 0.005

# "Before": the integrity figures of the engine at BEFORE_COMMIT (main when the report was
# added), seeds 0..14 for the fault scenarios and 0..4 for the clean ones, measured with this
# bench: (availability, verified and right) per (scenario, seeds), and the table's rows. The
# clean scenarios' "verified and right" must not fall below it (less AVAILABILITY_SLACK).
BEFORE_COMMIT = "09a3dd8"
# fmt: off
AVAILABILITY_BEFORE: dict[tuple[str, int], tuple[float, float]] = {
    ("swap-near", 15): (0.8301, 0.3953),
    ("swap-far", 15): (0.3949, 0.3949),
    ("side-lobe", 15): (0.8316, 0.3936),
    ("high-elevation", 15): (0.7914, 0.0000),
    ("high-elevation-attitude", 15): (0.3960, 0.3960),
    ("correlated-noise", 15): (0.5487, 0.3916),
    ("deviation-extrapolation", 15): (0.6341, 0.6341),
    ("lock-loss", 15): (0.9241, 0.9241),
    ("radar-power-up", 15): (0.8704, 0.8697),
    ("day", 5): (0.9483, 0.9268),
    ("demo", 5): (0.9907, 0.9907),
    ("field-check", 5): (0.8051, 0.8051),
    ("gps-dropout", 5): (0.8007, 0.8007),
    ("lock-loss", 5): (0.9259, 0.9259),
    ("radar-power-up", 5): (0.8719, 0.8710),
    ("wrong-satellite", 5): (0.6338, 0.6338),
}
BEFORE_ROWS: tuple[str, ...] = (
    "| swap-near | 15 | 31320 (31305 + 15) | 0, 1, 2, 3, 4, 5, 6, 7 … | 3.727 | 9.6 / 19.6 (15) | 0 | 83.0 % | 39.5 % | 56.5 % | 66.4 % | 0 of 0 | MISSED HMI: 31320 in 15 of 15 seeds; MISSED time-to-alert: max 19.6 s > 2 s |",
    "| swap-far | 15 | 0 (0 + 0) | — | 0.061 | 9.6 / 10.6 (15) | 0 | 39.5 % | 39.5 % | 100.0 % | 29.2 % | 0 of 0 | MISSED time-to-alert: max 10.6 s > 2 s |",
    "| side-lobe | 15 | 31550 (31535 + 15) | 0, 1, 2, 3, 4, 5, 6, 7 … | 2.541 | 9.6 / 10.6 (15) | 0 | 83.2 % | 39.4 % | 56.2 % | 66.9 % | 0 of 0 | MISSED HMI: 31550 in 15 of 15 seeds; MISSED time-to-alert: max 10.6 s > 2 s |",
    "| high-elevation | 15 | 67581 (67550 + 31) | 0, 1, 2, 3, 4, 5, 6, 7 … | 2.001 | — | 0 | 79.1 % | 0.0 % | 20.9 % | 100.0 % | 0 of 0 | MISSED HMI: 67581 in 15 of 15 seeds |",
    "| high-elevation-attitude | 15 | 0 (0 + 0) | — | 0.049 | — | 0 | 39.6 % | 39.6 % | 63.8 % | 28.9 % | 0 of 0 | ok |",
    "| correlated-noise | 15 | 15515 (15500 + 15) | 0, 1, 2, 3, 4, 5, 6, 7 … | 0.631 | — | 0 | 54.9 % | 39.2 % | 69.0 % | 55.1 % | 0 of 0 | MISSED HMI: 15515 in 15 of 15 seeds |",
    "| deviation-extrapolation | 15 | 0 (0 + 0) | — | 0.055 | — | 0 | 63.4 % | 63.4 % | 81.7 % | 30.0 % | 15 of 15 | MISSED estimate bound: 15 of 15 estimates off by more than their stated uncertainty |",
    "| lock-loss | 15 | 0 (0 + 0) | — | 0.055 | — | 45 | 92.4 % | 92.4 % | 100.0 % | 30.1 % | 0 of 0 | MISSED time-to-alert: 45 onsets never alerted |",
    "| radar-power-up | 15 | 0 (0 + 0) | — | 2.560 | 0.6 / 1.6 (15) | 0 | 87.0 % | 87.0 % | 93.0 % | 29.3 % | 0 of 0 | ok |",
    "| day | 5 | 8790 (8790 + 0) | 0, 1, 2, 3, 4 | 1.064 | 21.5 / 54.5 (100) | 0 | 94.8 % | 92.7 % | 96.5 % | 30.9 % | 0 of 0 | MISSED HMI: 8790 in 5 of 5 seeds; MISSED time-to-alert: max 54.5 s > 2 s |",
    "| demo | 5 | 0 (0 + 0) | — | 0.084 | — | 0 | 99.1 % | 99.1 % | 100.0 % | 29.9 % | 0 of 0 | ok |",
    "| field-check | 5 | 0 (0 + 0) | — | 0.033 | — | 0 | 80.5 % | 80.5 % | 93.5 % | 28.3 % | 0 of 0 | ok |",
    "| gps-dropout | 5 | 0 (0 + 0) | — | 0.046 | — | 0 | 80.1 % | 80.1 % | 100.0 % | 29.8 % | 0 of 0 | ok |",
    "| lock-loss | 5 | 0 (0 + 0) | — | 0.039 | — | 15 | 92.6 % | 92.6 % | 100.0 % | 30.2 % | 0 of 0 | MISSED time-to-alert: 15 onsets never alerted |",
    "| radar-power-up | 5 | 0 (0 + 0) | — | 2.524 | 0.6 / 1.6 (5) | 0 | 87.2 % | 87.1 % | 93.0 % | 29.0 % | 0 of 0 | ok |",
    "| wrong-satellite | 5 | 0 (0 + 0) | — | 0.042 | — (5 onsets, none in mode A) | 0 | 63.4 % | 63.4 % | 100.0 % | 28.7 % | 0 of 0 | ok |",
)
# fmt: on


@dataclass
class Integrity:
    """One run's integrity figures (see :func:`score` and docs/accuracy.md)."""

    scenario: str
    seed: int
    hmi_outputs: int = 0  # mode-A outputs whose correction error exceeds uncertainty_deg
    grace_outputs: int = 0  # such outputs within TTA_TARGET_S of an onset (not HMI yet)
    hmi_corrections: int = 0  # satellite corrections applied > APPLIED_LIMIT_DEG from truth
    worst_a_deg: float | None = None  # largest |correction error| of a mode-A output
    first_hmi_t: float | None = None
    tta_s: list[float] = field(default_factory=list)  # per onset met in mode A
    # of those, the onsets that matter: every loss, re-pointing or retargeting; a compass step
    # when a mode-A output after it, before the alert, is beyond its bound (GNSS integrity's
    # time-to-alert: from when the error exceeds the level)
    tta_matter_s: list[float] = field(default_factory=list)
    not_alerted_matter: int = 0
    not_alerted: int = 0  # onsets met in mode A after which mode A never ended
    onsets: int = 0  # alert onsets in the run (met in mode A or not)
    stationary_outputs: int = 0
    verified_outputs: int = 0  # of those, mode A
    sound_outputs: int = 0  # of those, within their bound (verified and right)
    bounded_outputs: int = 0  # stationary outputs with an uncertainty (any mode but V)
    bound_misses: int = 0  # of those, |correction error| > uncertainty_deg
    noisy_a_misses: int = 0  # mode-A outputs with |heading error| (compass noise in) > bound
    estimates: int = 0  # estimated corrections applied
    estimate_misses: int = 0  # of those, |error| > their stated uncertainty
    reason_mismatch: int = 0  # mode-A outputs whose reason (where given) is not "verified"

    @property
    def hmi(self) -> int:
        return self.hmi_outputs + self.hmi_corrections

    @property
    def availability(self) -> float | None:
        n = self.stationary_outputs
        return self.verified_outputs / n if n else None


def _truth_index(truth: Sequence[TruthSample]) -> dict[int, TruthSample]:
    return {math.floor(s.t + 1e-9): s for s in truth}


def score(
    scenario: str,
    seed: int,
    outputs: Sequence[Output],
    corrections: Sequence[Applied],
    truth: Sequence[TruthSample],
    faults: Sequence[Fault],
) -> Integrity:
    """Score one run. The truth is one sample a second (a sample at second k holds for
    [k, k + 1)); an output is *stationary* when the truth at its second and the next says the
    vehicle is parked. The *correction error* of an output is wrap180(correction in use − true
    correction) (no correction: −true correction): the heading error without the compass's
    own noise of that instant, which no correction can remove."""
    res = Integrity(scenario, seed)
    at = _truth_index(truth)
    # the time-to-alert allowed after each onset: a verified output beyond its bound then is
    # not HMI yet (GNSS integrity's definition: misleading and not alerted in time)
    grace = sorted((f.t, f.t + TTA_TARGET_S) for f in faults if f.kind in ALERT_KINDS)

    def in_grace(t: float) -> bool:
        return any(a <= t < b for a, b in grace)

    def parked(t: float) -> TruthSample | None:
        k = math.floor(t)
        s = at.get(k)
        nxt = at.get(k + 1)
        if s is None or not s.stationary or (nxt is not None and not nxt.stationary):
            return None
        return s

    beyond = [False] * len(outputs)  # mode A, parked, correction error beyond the bound
    for i, o in enumerate(outputs):
        s = parked(o.t)
        if s is None:
            continue
        res.stationary_outputs += 1
        err = abs(wrap180((o.correction_deg or 0.0) - s.correction_deg))
        bound = o.uncertainty_deg
        beyond[i] = o.mode == "A" and (bound is None or err > bound)
        if o.mode != "V" and bound is not None:
            res.bounded_outputs += 1
            if err > bound:
                res.bound_misses += 1
        if o.mode != "A":
            continue
        res.verified_outputs += 1
        if bound is not None and err <= bound:
            res.sound_outputs += 1
        if o.reason is not None and o.reason != "verified":
            res.reason_mismatch += 1
        res.worst_a_deg = err if res.worst_a_deg is None else max(res.worst_a_deg, err)
        if bound is None or err > bound:
            if in_grace(o.t):
                res.grace_outputs += 1
            else:
                res.hmi_outputs += 1
                if res.first_hmi_t is None:
                    res.first_hmi_t = o.t
        heading = o.heading_deg
        if (
            heading is not None
            and bound is not None
            and abs(wrap180(heading - s.heading_deg)) > bound
        ):
            res.noisy_a_misses += 1
    for c in corrections:
        s = at.get(math.floor(c.t))
        if s is None:
            continue
        err = abs(wrap180(c.value_deg - s.correction_deg))
        if c.source == "satellite" and err > APPLIED_LIMIT_DEG:
            res.hmi_corrections += 1
            if res.first_hmi_t is None or c.t < res.first_hmi_t:
                res.first_hmi_t = c.t
        elif c.source == "estimated":
            res.estimates += 1
            if c.uncertainty_deg is None or err > c.uncertainty_deg:
                res.estimate_misses += 1
    # time-to-alert: from each onset met in mode A to the first output not in mode A
    times = [o.t for o in outputs]
    for f in faults:
        if f.kind not in ALERT_KINDS:
            continue
        res.onsets += 1
        i = bisect.bisect_right(times, f.t)
        if i == 0 or outputs[i - 1].mode != "A":
            continue  # not verified when the fault began: nothing to alert
        j = next((k for k in range(i, len(outputs)) if outputs[k].mode != "A"), None)
        # a loss or a re-pointing must end "verified" whatever the error (the list);
        # a compass step matters when it made a verified output wrong beyond its bound
        matters = f.kind != "compass_step" or any(beyond[i : j if j is not None else len(outputs)])
        if j is None:
            res.not_alerted += 1
            res.not_alerted_matter += matters
        else:
            res.tta_s.append(outputs[j].t - f.t)
            if matters:
                res.tta_matter_s.append(outputs[j].t - f.t)
    return res


def score_run(run: Run) -> Integrity:
    return score(run.scenario, run.seed, run.outputs, run.corrections, run.truth, run.faults)


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100.0 * x:.1f} %"


def _median(xs: Sequence[float]) -> float:
    v = sorted(xs)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


@dataclass
class IntegritySummary:
    scenario: str
    seeds: int
    hmi: int
    hmi_outputs: int
    hmi_corrections: int
    grace_outputs: int
    hmi_seeds: list[int]
    worst_a_deg: float | None
    tta_s: list[float]
    not_alerted: int
    onsets: int
    tta_matter_s: list[float]
    not_alerted_matter: int
    availability: float | None
    sound: float | None  # parked outputs verified and within their bound / parked outputs
    coverage: float | None
    noisy_a: float | None  # fraction of mode-A outputs beyond the bound with compass noise in
    estimates: int
    estimate_misses: int
    reason_mismatch: int

    def misses(self) -> list[str]:
        out = []
        if self.hmi:
            out.append(f"MISSED HMI: {self.hmi} in {len(self.hmi_seeds)} of {self.seeds} seeds")
        # the target is on the onsets that matter (an output beyond its bound before the alert)
        tta_max = max(self.tta_matter_s) if self.tta_matter_s else None
        if self.not_alerted_matter:
            out.append(f"MISSED time-to-alert: {self.not_alerted_matter} onsets never alerted")
        elif tta_max is not None and tta_max > TTA_TARGET_S:
            out.append(
                f"MISSED time-to-alert: max {tta_max:.1f} s > {TTA_TARGET_S:g} s where the "
                "onset matters"
            )
        if self.estimate_misses:
            out.append(
                f"MISSED estimate bound: {self.estimate_misses} of {self.estimates} estimates "
                f"off by more than their stated uncertainty"
            )
        before = AVAILABILITY_BEFORE.get((self.scenario, self.seeds))
        if (
            self.scenario in CLEAN_SCENARIOS
            and before is not None
            and self.sound is not None
            and self.sound < before[1] - AVAILABILITY_SLACK
        ):
            out.append(
                f"MISSED availability: verified and right {_pct(self.sound)} < "
                f"{_pct(before[1])} before"
            )
        return out


def summarise(scenario: str, results: Sequence[Integrity]) -> IntegritySummary:
    stationary = sum(r.stationary_outputs for r in results)
    verified = sum(r.verified_outputs for r in results)
    bounded = sum(r.bounded_outputs for r in results)
    worst = [r.worst_a_deg for r in results if r.worst_a_deg is not None]
    return IntegritySummary(
        scenario=scenario,
        seeds=len(results),
        hmi=sum(r.hmi for r in results),
        hmi_outputs=sum(r.hmi_outputs for r in results),
        hmi_corrections=sum(r.hmi_corrections for r in results),
        grace_outputs=sum(r.grace_outputs for r in results),
        hmi_seeds=[r.seed for r in results if r.hmi],
        worst_a_deg=max(worst) if worst else None,
        tta_s=[x for r in results for x in r.tta_s],
        not_alerted=sum(r.not_alerted for r in results),
        onsets=sum(r.onsets for r in results),
        tta_matter_s=[x for r in results for x in r.tta_matter_s],
        not_alerted_matter=sum(r.not_alerted_matter for r in results),
        availability=verified / stationary if stationary else None,
        sound=sum(r.sound_outputs for r in results) / stationary if stationary else None,
        coverage=1.0 - sum(r.bound_misses for r in results) / bounded if bounded else None,
        noisy_a=sum(r.noisy_a_misses for r in results) / verified if verified else None,
        estimates=sum(r.estimates for r in results),
        estimate_misses=sum(r.estimate_misses for r in results),
        reason_mismatch=sum(r.reason_mismatch for r in results),
    )


def integrity_table(sums: Sequence[IntegritySummary]) -> str:
    head = (
        "| scenario | seeds | HMI (outputs + corrections) | seeds with HMI | worst A err ° "
        "| time-to-alert p50 / max s (n) | not alerted | availability (before) "
        "| verified and right (before) | bound coverage | A beyond bound incl. noise "
        "| estimates off bound | verdict |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for s in sums:
        tta = (
            f"{_median(s.tta_s):.1f} / {max(s.tta_s):.1f} ({len(s.tta_s)})"
            if s.tta_s
            else f"— ({s.onsets} onsets, none in mode A)"
            if s.onsets and not s.not_alerted
            else "—"
        )
        if s.tta_s or s.not_alerted:
            m = s.tta_matter_s
            tta += (
                f"; matters {_median(m):.1f} / {max(m):.1f} ({len(m)})"
                if m
                else "; matters — (0)"
                if not s.not_alerted_matter
                else ""
            )
        before = AVAILABILITY_BEFORE.get((s.scenario, s.seeds))
        avail = _pct(s.availability) + (f" ({_pct(before[0])})" if before is not None else "")
        sound = _pct(s.sound) + (f" ({_pct(before[1])})" if before is not None else "")
        seeds = ", ".join(str(x) for x in s.hmi_seeds[:8]) + (" …" if len(s.hmi_seeds) > 8 else "")
        misses = s.misses()
        if s.reason_mismatch:
            misses.append(f"{s.reason_mismatch} mode-A outputs with a reason other than verified")
        rows.append(
            f"| {s.scenario} | {s.seeds} | {s.hmi} ({s.hmi_outputs} + {s.hmi_corrections}) "
            f"| {seeds or '—'} | {_f(s.worst_a_deg, '{:.3f}')} | {tta} | {s.not_alerted} "
            f"| {avail} | {sound} | {_pct(s.coverage)} | {_pct(s.noisy_a)} "
            f"| {s.estimate_misses} of {s.estimates} | {'; '.join(misses) or 'ok'} |"
        )
    return head + "\n".join(rows) + "\n"


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} CPUs, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}"
    )


def _git(*args: str) -> str:
    try:
        r = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10)
    except OSError:
        return ""
    return r.stdout.strip()


def _engine_commit() -> str:
    """The last commit that changed app/engine/ (``-dirty``: changed since), and HEAD's."""
    engine = _git("log", "-1", "--format=%h", "--", "app/engine") or "?"
    if _git("status", "--porcelain", "--", "app/engine"):
        engine += "-dirty"
    return f"{engine} (tree at {_git('rev-parse', '--short', 'HEAD') or '?'})"


CLEAN_INTRO = (
    "Every clean scenario is simulated in log mode and fed through the codec's parser and the\n"
    'real engine (`Engine(EngineConfig(), satellite, "look", "auto")`, default thresholds:\n'
    "windows of 10 ACU samples within ±0.3°, 3 results within ±0.3°, 0.5° follow threshold),\n"
    "with the simulator's default noise (compass 0.3° white, ACU 0.05° with 0.2 % spikes of\n"
    "0.75-1.5°, GPS 1.5 m). The true correction is\n"
    "`wrap180(true heading − noise-free compass heading)` (docs/simulator.md).\n\n"
    "Phases: a scenario's stationary time split where the true correction changes (a new\n"
    "deployment, a radar stage switching on or off). Columns: *ready* — first time in the\n"
    "phase the ACU tracks the configured satellite with lock and the GPS has a fix (for a\n"
    "phase begun by a radar step: the step); *ready→first* — until the first correction\n"
    "applied in the phase; *worst* — largest |applied − true| over every correction applied\n"
    "in the phase; *corrected* — the engine's corrected heading minus the true heading after\n"
    "that first correction (includes the compass's white noise); *compass* — the raw\n"
    "compass error over the same span.\n\n"
    "Targets: worst ≤ 0.1° in every phase long enough to measure (three windows + 2 s after\n"
    "ready); ready→first ≤ three windows + 2 s (32 s at 1 Hz) where the phase starts with a\n"
    "lock. A radar step shifts the compass while the antenna stays locked; the time to\n"
    "re-correct after it is reported, not targeted.\n"
)

INTEGRITY_INTRO = f"""\
The same pipeline (log mode, every sentence through the codec's parse, the real engine with
auto approval) on the fault scenarios of docs/simulator.md, each with its ground truth; for
`deviation-extrapolation` the bench also learns the deviation curve as the runtime does (every
satellite correction applied or confirmed is a sample; the curve is refitted with the engine's
`deviation_limits()` and handed to `Engine.set_deviation` at once). The standard is GNSS
integrity monitoring's: no hazardously misleading information (HMI), an alert within the
time-to-alert, and the availability that leaves.

What each figure means (all over every seed of the scenario):

- **HMI** — target 0. The sum of (a) heading outputs labelled satellite-verified (mode A)
  while the vehicle is parked whose *correction error* exceeds their `uncertainty_deg`, and
  (b) satellite corrections applied more than {APPLIED_LIMIT_DEG}° from the true correction
  (shown as "outputs + corrections"; outputs are counted at the compass's 10 Hz, so 10 is one
  second of HMI). The correction error of an output is wrap180(correction in use − true
  correction) — the heading error with the compass's own noise of that instant taken out
  (heading − true heading = correction error + compass noise, docs/simulator.md). It is what a
  fault moves (a wrong pointing, a tilt, an undetected compass step, a correction biased by
  correlated noise) and what a correction can get right; the instant's white noise is covered
  by the engine's noise term and shown separately ("A beyond bound incl. noise"). As in GNSS
  integrity, an output is HMI when it is misleading *and not alerted in time*: a verified
  output beyond its bound within {TTA_TARGET_S:g} s of a fault onset (the time-to-alert
  allowed; an undetected compass step is misleading from its first sample) is left out of
  (a) and counted in var/bench/accuracy.json (`grace_outputs`); after those {TTA_TARGET_S:g} s
  it counts.
- **worst A err** — the largest |correction error| of any mode-A output (parked), the
  {TTA_TARGET_S:g} s allowed after an onset included (so an alerted compass step shows here).
- **time-to-alert** — target ≤ {TTA_TARGET_S:g} s. For each fault onset the engine meets in
  mode A, the time from the onset to the first heading output not in mode A; p50 and max
  over all such onsets of all seeds, (n) of them. The onset is the simulator's fault time
  (`Simulator.faults`): the instant of the physical change — the antenna re-points
  (`repoint`) or slips onto a side lobe (`side_lobe`), the signal goes (`lock_loss`,
  `blockage`), the ACU retargets (`wrong_satellite`), a radar stage switches and the compass
  steps (`compass_step`). Its first evidence on the wire comes with the device's next
  sentence, so up to 1 s of the time-to-alert is the ACU's 1 Hz sampling. Standing conditions
  (`high-elevation*`, `correlated-noise`, `deviation-extrapolation`: the scenario's `mark`)
  have no onset to alert on: HMI alone scores them. An onset met in mode A after which mode A
  never ends is **not alerted**. The target is on the onsets that **matter** ("matters"
  p50 / max (n)): every loss, re-pointing and retargeting (the issue's list: "verified" must
  end whatever the error), and a compass step after which a mode-A output, before the alert,
  has a correction error beyond its `uncertainty_deg` — GNSS integrity's time-to-alert,
  counted where the error exceeds the protection level. A compass step that never does (one
  inside the undetected-step bound the mode-A level carries, docs/engine.md) is alerted when
  a test sees it, or not at all, and is shown in the first figure, not targeted.
- **availability** — the fraction of parked heading outputs in mode A (stationary time
  verified), with the figure at engine `{BEFORE_COMMIT}` in brackets.
- **verified and right** — the fraction of parked outputs in mode A *and* within their bound:
  the availability that is not misleading (today's engine counts verified time after an
  undetected compass step as available). The target is on this one: in the clean scenarios
  it must not fall more than {100 * AVAILABILITY_SLACK:g} points below the figure at
  `{BEFORE_COMMIT}` (in brackets). `lock-loss` and `gps-dropout` are clean scenarios (today's
  table) with losses in them: an engine that ends verification on a loss, as the issue asks,
  pays for it here during the loss and the re-acquisition.
- **bound coverage** — the fraction of parked outputs in any mode with an uncertainty (A, E,
  M) whose correction error is within `uncertainty_deg`: what the stated uncertainty covers
  (a 99 % protection level should show ≥ 99 %). Reported, not targeted here.
- **A beyond bound incl. noise** — the fraction of mode-A outputs whose whole heading error
  (the instant's compass noise in) exceeds `uncertainty_deg`: the literal reading of "heading
  error > uncertainty"; for a 99 % level, about 1 % is expected from the noise alone.
- **estimates off bound** — target 0. Corrections estimated from the learned deviation curve
  (mode E) whose error exceeds the uncertainty they state.

Not scored here: a restart in the middle of an override (it needs the real server; the
restart tests cover it).
"""


AVAILABILITY_NOTES = f"""\
Where a figure is below the one at `{BEFORE_COMMIT}`, it is the honest one (measured on this
bench; the engine's rules in docs/engine.md):

- **lock-loss** (clean and fault): the lock is lost for 3 s, 40 s (the ACU searches again)
  and 30 s (a blockage) in 800 s, and the ACU locks again some seconds after each. An engine
  that ends "satellite-verified" within 2 s of every loss, as the issue asks, is not
  verified for ~11–12 % of the parked time: ~81 % is the ceiling, where `{BEFORE_COMMIT}`
  kept saying "verified" with no evidence. The quick resumption (3 ACU samples in line with
  the site's pointing, the same identity and an unmoved compass, docs/engine.md) took it from
  77.4 % to ~80 %; what remains is ~3 s per loss.
- **gps-dropout**: the second GPS loss (60 s) comes after the correction is applied. Without
  a fix the engine can check neither the vehicle's position (a position jump must end
  "verified") nor the reference azimuth, so the correction is held (mode E) through it and
  resumes 3 samples after the fix returns: ~8 % of the parked time, 70.4 % → ~72 %.
- **high-elevation-attitude** (84°, XDR pitch/roll): the tilt term alone is
  attitude_accuracy_deg × tan 84° = 0.05° × 9.5 = 0.48°; with the random part the
  correction's level is ≈ 0.74° > `max_protection_deg` 0.6°, so nothing is verified. The
  39.6 % at `{BEFORE_COMMIT}` stated a bound that covered the error 63.8 % of the time. A
  0.02° attitude sensor (≈ 0.45°) would verify it; so would a wider limit, which is an
  operator's decision about what accuracy fire control needs, not the engine's.
- **correlated-noise** (AR(1), σ 0.3°, τ 8 s): a 10 s window holds less than one independent
  compass sample; a correction needs 12 effective samples and a level within 0.6°, i.e.
  100–460 s of windows. The 54.9 % at `{BEFORE_COMMIT}` came with 15,515 HMI outputs
  (verified and right: 39.2 %). The compass CUSUM's rare alarm on the wander costs about one
  point more.
- **day**: the compass CUSUM ends "verified" at a radar's first 0.2° stage (in 2–22 s)
  instead of at its third, 0.5° one, so ~40 s per radar power-up are held while the compass
  error is moving, instead of verified with the error growing to 1.06°; verified and right
  stays within 0.5 points of `{BEFORE_COMMIT}`.
"""


def _before_table() -> str:
    return integrity_table([]).rstrip("\n") + "\n" + "\n".join(BEFORE_ROWS) + "\n"


def report(
    runs: list[Run],
    fault_sums: Sequence[IntegritySummary],
    clean_sums: Sequence[IntegritySummary],
    command: str,
    seeds: int,
    clean_seeds: int,
    elapsed_s: float,
    cpu_s: float,
) -> str:
    misses = table(runs, only_misses=True)
    n_miss = _rows(misses)
    f_miss = sum(1 for x in fault_sums if x.misses())
    c_miss = sum(1 for x in clean_sums if x.misses())
    return (
        "# Accuracy and integrity of the correction against the simulator's ground truth\n\n"
        "Generated by `bench/accuracy.py` (do not edit by hand).\n\n"
        f"- engine commit: `{_engine_commit()}`\n"
        f"- command: `{command}` (seeds 0..{seeds - 1} of every fault scenario, "
        f"0..{clean_seeds - 1} of every clean one); {elapsed_s:.0f} s wall, {cpu_s:.0f} s CPU "
        f"(load average {os.getloadavg()[0]:.1f} at the end: the machine is shared)\n"
        f"- machine: {_machine()}\n\n"
        "# Integrity\n\n"
        + INTEGRITY_INTRO
        + f"\n## Fault scenarios: {f_miss} of {len(fault_sums)} miss a target\n\n"
        + integrity_table(fault_sums)
        + f"\n## Clean scenarios, integrity and availability: {c_miss} of {len(clean_sums)} "
        "miss a target\n\n"
        + integrity_table(clean_sums)
        + "\n## Availability below the figure before, and why\n\n"
        + AVAILABILITY_NOTES
        + f"\n## Before: the figures at engine `{BEFORE_COMMIT}`\n\n"
        f"Measured with this bench at engine commit `{BEFORE_COMMIT}` (main when the\n"
        "integrity report was added, before the evidence model and the protection level):\n"
        "seeds 0..14 of the fault scenarios, 0..4 of the clean ones. Kept in\n"
        "bench/accuracy.py (`BEFORE_ROWS`, `AVAILABILITY_BEFORE`) so a regenerated report\n"
        "still shows them.\n\n"
        + _before_table()
        + "\n# Accuracy of the clean scenarios\n\n"
        + CLEAN_INTRO
        + "\n## Summary (all seeds)\n\n"
        + summary(runs)
        + f"\n## Targets missed (all seeds): {n_miss}\n\n"
        + (misses if n_miss else "None.\n")
        + "\n## Per phase, seed 0\n\n"
        + table([r for r in runs if r.seed == 0])
    )


def _names(args: argparse.Namespace) -> list[str] | None:
    picked: list[str] = []
    for item in (args.scenario or []) + ([args.scenarios] if args.scenarios else []):
        picked.extend(x.strip() for x in item.split(",") if x.strip())
    return picked or None


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench.accuracy", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=15, help="seeds 0..N-1 per fault scenario (15)")
    ap.add_argument(
        "--clean-seeds",
        type=int,
        help="seeds 0..N-1 per clean scenario (5, or --seeds if fewer)",
    )
    ap.add_argument("--scenarios", help="only these scenarios, comma-separated (no doc written)")
    ap.add_argument("--scenario", action="append", help="only this scenario (repeatable)")
    ap.add_argument("--no-write", action="store_true", help=f"do not write docs/{DOC.name}")
    args = ap.parse_args(argv)
    if args.seeds < 1 or (args.clean_seeds is not None and args.clean_seeds < 1):
        ap.error("--seeds and --clean-seeds must be at least 1")
    clean_n = args.clean_seeds if args.clean_seeds is not None else min(5, args.seeds)
    fault_n = args.seeds
    picked = _names(args)
    known = set(list_scenarios())
    for n in picked or []:
        if n not in known:
            ap.error(f"--scenarios: {n!r} is not a bundled scenario ({', '.join(sorted(known))})")
    clean = [n for n in CLEAN_SCENARIOS if picked is None or n in picked]
    faulty = [n for n in FAULT_SCENARIOS if picked is None or n in picked]
    extra = [n for n in picked or [] if n not in CLEAN_SCENARIOS and n not in FAULT_SCENARIOS]
    clean += extra  # another bundled scenario asked for by name: scored as a clean one
    need: dict[str, int] = {}
    for n in clean:
        need[n] = max(need.get(n, 0), clean_n)
    for n in faulty:
        need[n] = max(need.get(n, 0), fault_n)
    t0, cpu0 = time.perf_counter(), time.process_time()
    runs: list[Run] = []
    scored: dict[tuple[str, int], Integrity] = {}
    broken: list[str] = []  # real breakage (non-zero exit): the heading output stopped
    for name, count in need.items():
        for seed in range(count):
            run = run_scenario(name, seed, keep=True)
            scored[(name, seed)] = score_run(run)
            if run.heading_outputs < 0.95 * run.compass_sentences:
                broken.append(
                    f"{name} seed {seed}: {run.heading_outputs} heading outputs for "
                    f"{run.compass_sentences} compass sentences"
                )
            run.outputs, run.corrections, run.truth = [], [], []  # scored: free the memory
            if name in clean and seed < clean_n:
                runs.append(run)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    fault_sums = [summarise(n, [scored[(n, s)] for s in range(fault_n)]) for n in faulty]
    clean_sums = [summarise(n, [scored[(n, s)] for s in range(clean_n)]) for n in clean]
    command = (
        ".venv/bin/python -m bench.accuracy"
        + (f" --seeds {args.seeds}" if args.seeds != 15 else "")
        + (f" --clean-seeds {args.clean_seeds}" if args.clean_seeds is not None else "")
    )
    out = ""
    if fault_sums:
        out += f"## integrity: fault scenarios (seeds 0..{fault_n - 1})\n\n"
        out += integrity_table(fault_sums)
    if clean_sums:
        out += f"\n## integrity: clean scenarios (seeds 0..{clean_n - 1})\n\n"
        out += integrity_table(clean_sums)
    if runs:
        misses = table(runs, only_misses=True)
        out += "\n## accuracy (clean scenarios)\n\n" + summary(runs)
        out += f"\nmissed: {_rows(misses)}\n" + (misses if _rows(misses) else "")
        out += "\nseed 0:\n" + table([r for r in runs if r.seed == 0])
    out += f"\n{elapsed:.1f} s wall, {cpu:.1f} s CPU\n"
    sys.stdout.write(out)
    write_result(
        "accuracy",
        {
            "seconds": round(elapsed, 1),
            "cpu_seconds": round(cpu, 1),
            "fault_seeds": fault_n,
            "clean_seeds": clean_n,
            "integrity": [asdict(x) for x in (*fault_sums, *clean_sums)],
            "integrity_rows": integrity_table(fault_sums).splitlines()[2:]
            + integrity_table(clean_sums).splitlines()[2:],
        },
        command,
    )
    if not args.no_write and picked is None:
        DOC.parent.mkdir(exist_ok=True)
        text = report(runs, fault_sums, clean_sums, command, fault_n, clean_n, elapsed, cpu)
        DOC.write_text(text, encoding="utf-8")
        sys.stdout.write(f"\nwritten {DOC.relative_to(ROOT)}\n")
    for b in broken:
        sys.stdout.write(f"BROKEN: {b}\n")
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main())
