"""Replay speed: sentences through the codec and the engine, against ``pynmea2.parse`` alone.

The input is a deterministic log from the test suite's independent generator
(``tests/loggen.py``): three deployments of 5 minutes joined by drives, an HDG compass at
10 Hz whose variation field comes and goes, GGA + RMC at 1 Hz, the ACU's ``$PSATS`` at 1 Hz,
2 % damaged lines; the engine calibrates at every site, so it does all its work (windows,
results, corrections, gates). Figures, best of N interleaved repetitions in one process:

- ``pynmea2``         ``pynmea2.parse(sentence, check=True)`` on every sentence (in try/except:
                      it raises on bad lines); the baseline.
- ``codec+engine``    ``parse(sentence)`` then ``Engine.feed(t, channel, result)`` on every
                      record, a fresh engine per repetition.
- ``replay``          ``app.replay.replay(lines)``: what ``satcompass replay`` does: the log
                      reader (every line accounted for), ``parse`` (compass lines memoised) and
                      the serve wiring under the log's clock: the runtime with its engine
                      (headings emitted), deviation store and refit, field work, one output
                      (HDT + THS at 10 Hz) sent to a sink, the engine tick every second and
                      the output's ticks when due; its start (a fresh SQLite store,
                      migrations) and stop included.
- ``replay, started`` the same, without the runtime's start and stop (store, migrations,
                      first fit): what each further line costs (for information).
- ``floor``           the replay's own log reader, ``parse`` (compass lines memoised as the
                      replay does) and ``Engine.feed`` with headings emitted, nothing else:
                      what the replay would cost with no runtime, outputs or field work
                      around the engine (for information: the bound any replay of this
                      pipeline starts from).
- ``engine``          ``Engine.feed`` alone on pre-parsed values (for information).

Times are CPU times of this process (``time.process_time``), least of the repetitions.

Ratios are throughput against the baseline (higher is better). Target: ``replay`` >= 1.2,
aim 2.0. Run: ``.venv/bin/python -m bench.replay [--repeat N]``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import pynmea2

from app.engine import Engine
from app.nmea.logfile import LogRecord, iter_log
from app.nmea.parse import parse
from app.replay import _Reader, replay

TARGET = 1.2
_ROOT = Path(__file__).resolve().parent.parent


def make_log() -> list[str]:
    """The bench log (generated, deterministic)."""
    if str(_ROOT) not in sys.path:
        sys.path.insert(0, str(_ROOT))
    from tests.loggen import Deployment, Scenario, generate  # the test suite's generator

    def deviation(h: float) -> float:
        return 2.0 + 1.5 * math.sin(math.radians(h)) - 0.8 * math.cos(math.radians(2 * h))

    deps = [
        Deployment(38.2 + 0.004 * i, 128.6 + 0.003 * i, heading_deg=h, duration_s=300.0)
        for i, h in enumerate((30.0, 150.0, 270.0))
    ]
    sc = Scenario(
        deps,
        compass_kind="HDG",
        hdg_variation="flicker",
        deviation=deviation,
        corrupt_prob=0.02,
        seed=2026,
    )
    return generate(sc).lines


def _best(fn: Callable[[], object], repeat: int) -> float:
    """Least CPU time of this process over the repetitions (the machine may be shared: wall
    time would measure the neighbours)."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def measure(lines: list[str], repeat: int = 15) -> dict[str, float]:
    records = [r for r in iter_log(lines) if isinstance(r, LogRecord)]
    sentences = [r.sentence for r in records]
    parsed = [(r.t, r.channel, parse(r.sentence)) for r in records]

    def baseline() -> None:
        p = pynmea2.parse
        err = pynmea2.ParseError
        for s in sentences:
            try:  # noqa: SIM105 - contextlib.suppress would slow the baseline down
                p(s, check=True)
            except (err, ValueError, AttributeError, TypeError):
                pass

    def codec_engine() -> None:
        feed = Engine().feed
        for r in records:
            feed(r.t, r.channel, parse(r.sentence))

    def full() -> None:
        replay(lines)

    started_s = [math.inf]

    def started() -> None:  # the replay's own timer: from its first record to its last
        started_s[0] = min(started_s[0], replay(lines).timings["records_s"])

    def floor() -> None:
        memo: dict[str, object] = {}
        feed = Engine().feed
        for t, ch, line, _ in _Reader({}).records(lines):
            if ch == "compass":
                result = memo.get(line)
                if result is None:
                    result = memo[line] = parse(line)
            else:
                result = parse(line)
            feed(t, ch, result)  # type: ignore[arg-type]

    def engine_only() -> None:
        feed = Engine().feed
        for t, ch, v in parsed:
            feed(t, ch, v)

    fns = {
        "pynmea2": baseline,
        "codec+engine": codec_engine,
        "replay": full,
        "floor": floor,
        "engine": engine_only,
    }
    times = {k: math.inf for k in fns}
    for _ in range(repeat):  # interleaved, so a busy moment hurts every figure alike
        for k, fn in fns.items():
            times[k] = min(times[k], _best(fn, 1))
        started()
    times["replay, started"] = started_s[0]
    n = len(sentences)
    out = {f"{k}_per_s": n / v for k, v in times.items()}
    out["sentences"] = float(n)
    out["lines"] = float(len(lines))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.replay", description=__doc__)
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args(argv)
    lines = make_log()
    check = replay(lines)
    applied = [c for c in check.corrections if c["status"] == "applied"]
    r = measure(lines, args.repeat)
    base = r["pynmea2_per_s"]
    print(
        f"log: {int(r['lines'])} lines, {int(r['sentences'])} sentences, "
        f"{len(applied)} corrections applied"
    )
    for k in ("pynmea2", "codec+engine", "replay", "replay, started", "floor", "engine"):
        v = r[f"{k}_per_s"]
        print(f"  {k:<15} {v:>12,.0f} sentences/s   {v / base:5.2f}x")
    ratio = r["replay_per_s"] / base
    verdict = "ok" if ratio >= TARGET else "BELOW TARGET"
    print(f"replay / pynmea2 = {ratio:.2f}x (target >= {TARGET:.1f}x, aim 2.0x): {verdict}")
    return 0 if ratio >= TARGET else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
