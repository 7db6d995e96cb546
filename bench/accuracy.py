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

Run: ``.venv/bin/python -m bench.accuracy [--seeds N] [--no-write]`` (writes docs/accuracy.md).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from app.engine import Engine, EngineConfig
from app.engine.events import CorrectionApplied, CorrectionConfirmed, HeadingOutput
from app.geodesy import wrap180
from app.nmea.parse import parse
from app.nmea.sentences import PSATS
from app.sim.scenario import list_scenarios, load_scenario
from app.sim.simulator import Simulator, TruthSample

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


def run_scenario(name: str, seed: int = 0) -> Run:
    sc = load_scenario(name)
    sim = Simulator(sc, seed)
    config = EngineConfig()
    engine = Engine(config, sc.satellite, "look", "auto")
    applied: list[tuple[float, float]] = []
    confirmed: list[tuple[float, float]] = []
    pointing: list[tuple[float, float]] = []
    headings: list[tuple[float, float | None, float | None]] = []
    n = 0
    t_start = time.perf_counter()
    for t, channel, line in sim.iter_lines(sc.duration_s):
        n += 1
        value = parse(line)
        if isinstance(value, PSATS) and value.tracking_locked and value.az_rel_deg is not None:
            pointing.append((t, value.az_rel_deg))
        for ev in engine.feed(t, channel, value):  # type: ignore[arg-type]
            if isinstance(ev, CorrectionApplied):
                applied.append((ev.t, ev.value_deg))
            elif isinstance(ev, CorrectionConfirmed):
                confirmed.append((ev.t, ev.measured_deg))
            elif isinstance(ev, HeadingOutput):
                headings.append((ev.t, ev.heading_deg, ev.heading_raw_deg))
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
    return Run(name, seed, phases, n, elapsed, window_s)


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


def report(runs: list[Run], command: str, seeds: int) -> str:
    misses = table(runs, only_misses=True)
    n_miss = misses.count("\n") - 2
    return (
        "# Accuracy of the correction against the simulator's ground truth\n\n"
        "Generated by `bench/accuracy.py` (do not edit by hand). Every bundled scenario is\n"
        "simulated in log mode and fed through the codec's parser and the real engine\n"
        '(`Engine(EngineConfig(), satellite, "look", "auto")`, default thresholds: windows of\n'
        "10 ACU samples within ±0.3°, 3 results within ±0.3°, 0.5° follow threshold), with the\n"
        "simulator's default noise (compass 0.3° white, ACU 0.05° with 0.2 % spikes of\n"
        "0.75-1.5°, GPS 1.5 m). The true correction is\n"
        "`wrap180(true heading − noise-free compass heading)` (docs/simulator.md).\n\n"
        f"- command: `{command}` (seeds 0..{seeds - 1} of every scenario)\n"
        f"- machine: {_machine()}\n\n"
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
        "re-correct after it is reported, not targeted.\n\n"
        "## Summary (all seeds)\n\n"
        + summary(runs)
        + f"\n## Targets missed (all seeds): {n_miss}\n\n"
        + (misses if n_miss else "None.\n")
        + "\n## Per phase, seed 0\n\n"
        + table([r for r in runs if r.seed == 0])
    )


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench.accuracy", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 per scenario (5)")
    ap.add_argument("--scenario", action="append", help="only these scenarios (no doc written)")
    ap.add_argument("--no-write", action="store_true", help=f"do not write docs/{DOC.name}")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds must be at least 1")
    names = args.scenario or list_scenarios()
    runs = [run_scenario(n, s) for n in names for s in range(args.seeds)]
    command = ".venv/bin/python -m bench.accuracy" + (
        f" --seeds {args.seeds}" if args.seeds != 5 else ""
    )
    misses = table(runs, only_misses=True)
    out = "## accuracy\n\n" + summary(runs) + "\nmissed:\n" + misses + "\nseed 0:\n"
    sys.stdout.write(out + table([r for r in runs if r.seed == 0]))
    if not args.no_write and not args.scenario:
        DOC.parent.mkdir(exist_ok=True)
        DOC.write_text(report(runs, command, args.seeds), encoding="utf-8")
        sys.stdout.write(f"\nwritten {DOC.relative_to(ROOT)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
