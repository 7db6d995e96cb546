"""Codec speed: our ``parse()`` against ``pynmea2.parse(line, check=True)`` on the same lines.

The input is a recorded mixed log generated deterministically (seeded): the compass's
``$IIHDG`` at 10 Hz, ``$GPGGA`` and ``$GPRMC`` at 1 Hz, the ACU's ``$PSATS`` at 1 Hz, and about
2 % damaged lines (bit flips, truncations, junk, shifted fields). Its sentences are read back
through :func:`app.nmea.logfile.iter_log`, then each parser runs over the same list, in the
same process, best of N repetitions, interleaved. Both are called the way a caller must:
pynmea2 inside ``try/except`` (it raises on bad lines), ours plainly (it never raises).

A second figure frames and parses the same traffic as one byte stream: ``Framer`` + ``parse``
against ``pynmea2.NMEAStreamReader(errors="ignore")``.

Note that the two do different work: ours validates every field and converts to typed values;
pynmea2 checks the checksum and splits fields (conversion happens lazily on attribute access,
which this bench does not trigger, to pynmea2's advantage).

Run: ``.venv/bin/python -m bench.parse [--seconds N] [--repeat N] [--write LOG]``.
Target: ratio >= 1.0 (aim 2.0).
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pynmea2

from app.nmea import GGA, PSATS, RMC, Framer, Rejected, parse
from app.nmea.build import gga, hdg, psats, rmc, sentence
from app.nmea.logfile import LogRecord, format_log_line, iter_log

TARGET = 1.0


def generate_log(seconds: int = 600, seed: int = 0) -> list[str]:
    """A deterministic recorded log (DESIGN.md format) of mixed traffic with some damage."""
    rng = random.Random(seed)
    t0 = 1767225600.0
    lat, lon = 37.4511, 129.1652
    heading = 72.0
    out = ["# bench.parse: generated mixed traffic"]

    def damage(line: str) -> str:
        kind = rng.randrange(4)
        if kind == 0:  # one character changed: checksum mismatch
            i = rng.randrange(1, len(line) - 3)
            return line[:i] + chr(rng.randrange(0x30, 0x5B)) + line[i + 1 :]
        if kind == 1:  # truncated (a lost tail)
            return line[: rng.randrange(2, len(line) - 1)]
        if kind == 2:  # junk
            return "".join(chr(rng.randrange(0x21, 0x7F)) for _ in range(rng.randrange(5, 60)))
        body = line[1 : line.index("*")].split(",")  # a field doubled, checksum recomputed
        i = rng.randrange(1, len(body))
        return sentence(",".join([*body[: i + 1], *body[i:]]))

    def emit(t: float, channel: str, line: str) -> None:
        if rng.random() < 0.02:
            line = damage(line)
        out.append(format_log_line(round(t, 3), channel, line))  # type: ignore[arg-type]

    for s in range(seconds):
        t = t0 + s
        tod = (t % 86400.0) + 0.0
        lat += rng.uniform(-1e-6, 1e-6)
        lon += rng.uniform(-1e-6, 1e-6)
        fix = GGA("GP", tod, lat, lon, 1, rng.randrange(7, 13), 0.9, 31.2, 25.4)
        emit(t, "gps", gga(fix))
        emit(t + 0.01, "gps", rmc(RMC("GP", tod, True, lat, lon, 0.02, 12.3, (2026, 1, 1),
                                       -9.3, "A")))  # fmt: skip
        az = round(45.0 + rng.gauss(0, 0.05), 2) % 360
        emit(t + 0.02, "acu", psats(PSATS(tod, "T", True, "KS5", 113.0, az, None, None,
                                           44.1, round(rng.uniform(9, 12), 1))))  # fmt: skip
        for k in range(10):
            heading = (heading + rng.gauss(0, 0.1)) % 360
            var = -9.3 if (s // 30) % 2 else None  # the variation comes and goes
            emit(t + k / 10 + 0.05, "compass", hdg(heading, 0.0, var, "II"))
    return out


def sentences_of(log: list[str]) -> list[str]:
    return [r.sentence for r in iter_log(log) if isinstance(r, LogRecord)]


def _ours(lines: list[str]) -> int:
    n = 0
    for line in lines:
        if not isinstance(parse(line), Rejected):
            n += 1
    return n


def _pynmea2(lines: list[str]) -> int:
    n = 0
    for line in lines:
        try:
            pynmea2.parse(line, check=True)
            n += 1
        except (pynmea2.ParseError, pynmea2.ChecksumError, AttributeError, ValueError):
            pass
    return n


def _best(fns: dict[str, Callable[[], int]], repeat: int) -> dict[str, float]:
    """Best of ``repeat`` runs of each, interleaved."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def _best_batched(
    fns: dict[str, Callable[[Any], int]], batches: list[Any], repeat: int
) -> dict[str, float]:
    """Sum over batches of the best of ``repeat`` interleaved runs on that batch: a burst of
    load from elsewhere on the machine spoils one run of one batch, not a whole figure."""
    total = dict.fromkeys(fns, 0.0)
    for b in batches:
        for name, t in _best({n: (lambda f=f, b=b: f(b)) for n, f in fns.items()}, repeat).items():
            total[name] += t
    return total


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench.parse", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=int, default=600, help="seconds of traffic (13 lines/s)")
    ap.add_argument("--repeat", type=int, default=7, help="best of N")
    ap.add_argument("--write", type=Path, help="also write the generated log here")
    args = ap.parse_args(argv)

    log = generate_log(args.seconds)
    if args.write:
        args.write.write_text("\n".join(log) + "\n")
    lines = sentences_of(log)
    n = len(lines)
    kinds = Counter(type(parse(line)).__name__ for line in lines)
    accepted = {"ours": _ours(lines), "pynmea2": _pynmea2(lines)}

    batches = [lines[i : i + 250] for i in range(0, n, 250)]
    best = _best_batched({"ours": _ours, "pynmea2": _pynmea2}, batches, args.repeat)
    ours, theirs = n / best["ours"], n / best["pynmea2"]

    streams = [("".join(line + "\r\n" for line in b)) for b in batches]
    chunks = [(text.encode(), text) for text in streams]

    def framed_ours(chunk: tuple[bytes, str]) -> int:
        f = Framer()
        return sum(1 for line in f.feed(chunk[0]) if not isinstance(parse(line), Rejected))

    def framed_pynmea2(chunk: tuple[bytes, str]) -> int:
        return sum(1 for _ in pynmea2.NMEAStreamReader(errors="ignore").next(chunk[1]))

    sbest = _best_batched({"ours": framed_ours, "pynmea2": framed_pynmea2}, chunks, args.repeat)
    s_ours, s_theirs = n / sbest["ours"], n / sbest["pynmea2"]

    print(f"lines: {n} ({', '.join(f'{k} {v}' for k, v in kinds.most_common())})")
    print(f"accepted: ours {accepted['ours']}, pynmea2 {accepted['pynmea2']} "
          "(pynmea2 does not check fields: it takes the shifted-field lines)")  # fmt: skip
    print(f"parse  (best of {args.repeat}): ours {ours:,.0f}/s  pynmea2 {theirs:,.0f}/s  "
          f"ratio {ours / theirs:.2f}x")  # fmt: skip
    print(f"stream (best of {args.repeat}): ours {s_ours:,.0f}/s  pynmea2 {s_theirs:,.0f}/s  "
          f"ratio {s_ours / s_theirs:.2f}x")  # fmt: skip
    ok = ours / theirs >= TARGET
    print(f"target parse ratio >= {TARGET:.1f}x: {'met' if ok else 'NOT MET'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
