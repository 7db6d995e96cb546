"""Fuzzing the pipeline: framing -> parsing -> engine, and the engine on its own.

Generated and mutated inputs, seeded (the same run every time), each fed through what a device
source does with bytes (``Framer.feed`` in random chunks, ``parse`` per line, ``Engine.feed``
with the line's role and a receive time) and every one must come back without an exception:
bad input is counted and dropped, never raised. Families:

``bytes``      random bytes (biased towards ``$ , * \\r \\n`` and hex digits)
``mutated``    valid sentences taken from the simulator's output (``day`` scenario) with one to
               three mutations: a bit flipped, a byte inserted, deleted or repeated, fields
               swapped, doubled, dropped or replaced by an odd value (huge, negative, NaN, inf,
               exponents, empty, non-ASCII), truncation; the checksum recomputed half the time
               so the field decoders see the damage
``fields``     sentences of every type the codec knows, each field drawn from numbers, letters
               and oddities, with a valid checksum
``engine``     ``Engine.feed`` with typed values the parser would never produce (NaN, inf,
               out-of-range angles, swapped roles, times that go backwards, jump or are NaN)
               and operator actions in between (whose refusals, ``ActionError``, are expected)

A failing input is kept (first few per distinct exception) under ``var/bench/fuzz/``. With
``atheris`` installed (``pip install atheris``), a coverage-guided pass of the same pipeline
runs as well, in a subprocess (``bench._atheris``).

Run: ``.venv/bin/python -m bench.fuzz [--inputs N] [--seed S] [--atheris-runs N]``.
Target: >= 1,000,000 inputs, zero unhandled exceptions. Writes ``var/bench/fuzz.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import math
import random
import subprocess
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from app.engine import (
    Accept,
    AckAlarm,
    ActionError,
    Clear,
    Engine,
    EngineConfig,
    Override,
    Reject,
)
from app.nmea import Framer, parse
from app.nmea.sentences import GGA, GLL, GNS, HDG, HDM, HDT, PSATS, RMC, THS, VTG
from bench._common import ROOT, VAR, write_result

ROLES = ("compass", "gps", "acu")
ODD_VALUES = [
    "", "0", "-0", "-1", "360", "360.0", "359.999999", "-360", "1e308", "-1e308", "1e-320",
    "nan", "NaN", "inf", "-inf", "Infinity", "0x1F", "1_0", " 1", "1 ", "+5", "--5", "5-",
    "99999999999999999999", "9" * 40, "0.", ".5", "..", "1.2.3", "A", "V", "T", "N", "S", "E",
    "W", "M", "Z", "é", "\x7f", "\x00", "ĀĀ", "*", ",", "$", "!", "\\", "9999.99999", "-0.0",
    "000000.00", "235960", "246060", "320199", "310299", "000000", "1" * 7,
]  # fmt: skip
ADDRESSES = ["IIHDG", "HCHDG", "HCHDT", "HEHDT", "INTHS", "HCHDM", "GPGGA", "GNGGA", "GPRMC",
             "GNRMC", "GNGNS", "GPGLL", "GPVTG", "PSATS", "IITXT", "IIXDR", "GPZDA", "XXXXX"]  # fmt: skip
BIASED = b"$$,,,**\r\n\r\n0123456789ABCDEFabcdef.-" + bytes(range(256))


def sample_sentences(n: int = 4000) -> list[tuple[str, str]]:
    """(channel, sentence) pairs from the simulator's recorded output: every kind it sends."""
    from app.sim.simulator import Simulator

    sim = Simulator("day", seed=0)
    out: list[tuple[str, str]] = []
    for _t, channel, line in sim.iter_lines(400.0):
        out.append((channel, line))
        if len(out) >= n:
            break
    return out


def _with_checksum(body: str) -> str:
    """``$body*hh`` with the XOR checksum over the body's bytes (any text, unlike the
    builders, which take ASCII only)."""
    x = 0
    for b in body.encode("utf-8", "surrogatepass"):
        x ^= b
    return f"${body}*{x:02X}"


class Generators:
    def __init__(self, rng: random.Random, samples: list[tuple[str, str]]) -> None:
        self.rng = rng
        self.samples = samples

    def random_bytes(self) -> bytes:
        r = self.rng
        n = r.randrange(0, 160)
        if r.random() < 0.5:
            return bytes(r.randrange(256) for _ in range(n))
        return bytes(r.choice(BIASED) for _ in range(n))

    def mutate(self, line: str) -> str:
        r = self.rng
        s = line
        for _ in range(r.randint(1, 3)):
            k = r.randrange(9)
            if k == 0 and s:  # flip a bit
                i = r.randrange(len(s))
                s = s[:i] + chr(ord(s[i]) ^ (1 << r.randrange(7))) + s[i + 1 :]
            elif k == 1:  # insert a byte
                i = r.randrange(len(s) + 1)
                s = s[:i] + chr(r.randrange(256)) + s[i:]
            elif k == 2 and s:  # delete a run
                i = r.randrange(len(s))
                s = s[:i] + s[i + r.randint(1, 4) :]
            elif k == 3 and s:  # truncate
                s = s[: r.randrange(len(s))]
            else:  # field-level, checksum recomputed or not
                body = s[1:].split("*", 1)[0] if s.startswith(("$", "!")) else s
                f = body.split(",")
                if k == 4 and len(f) > 2:
                    i, j = r.randrange(1, len(f)), r.randrange(1, len(f))
                    f[i], f[j] = f[j], f[i]
                elif k == 5 and len(f) > 1:
                    i = r.randrange(1, len(f))
                    f.insert(i, f[i])
                elif k == 6 and len(f) > 1:
                    del f[r.randrange(1, len(f))]
                elif len(f) > 1:
                    f[r.randrange(1, len(f))] = r.choice(ODD_VALUES)
                body = ",".join(f)
                s = _with_checksum(body) if r.random() < 0.5 else f"${body}*{s[-2:]}"
        return s

    def fields(self) -> str:
        r = self.rng
        n = r.randrange(0, 16)
        values = []
        for _ in range(n):
            c = r.random()
            if c < 0.4:
                values.append(f"{r.uniform(-1000, 1000):.{r.randrange(0, 7)}f}")
            elif c < 0.6:
                values.append(r.choice("ANVTSEWMDIBRF"))
            elif c < 0.8:
                values.append("")
            else:
                values.append(r.choice(ODD_VALUES))
        body = ",".join([r.choice(ADDRESSES), *values])
        return _with_checksum(body) if r.random() < 0.9 else f"${body}"

    def odd_float(self) -> float:
        r = self.rng
        return r.choice([math.nan, math.inf, -math.inf, 1e308, -1e308, -0.0, 720.5, -720.5,
                         r.uniform(-1e6, 1e6), r.uniform(-400, 400), r.uniform(0, 360)])  # fmt: skip

    def maybe(self, v: Any) -> Any:
        return None if self.rng.random() < 0.2 else v

    def typed(self) -> tuple[str, Any]:
        r = self.rng
        f, m = self.odd_float, self.maybe
        k = r.randrange(10)
        value: Any
        if k == 0:
            value = HDG("II", f(), m(f()), m(f()))
        elif k == 1:
            value = HDT("HC", f())
        elif k == 2:
            value = THS("IN", m(f()), r.choice("AEMSV"))  # type: ignore[arg-type]
        elif k == 3:
            value = HDM("HC", f())
        elif k == 4:
            value = GGA("GP", m(f()), m(f()), m(f()), r.randrange(-1, 10), m(r.randrange(-5, 99)),
                        m(f()), m(f()), m(f()))  # fmt: skip
        elif k == 5:
            date = m((r.randrange(1900, 2200), r.randrange(0, 14), r.randrange(0, 33)))
            value = RMC("GP", m(f()), r.random() < 0.8, m(f()), m(f()), m(f()), m(f()), date,
                        m(f()), m(r.choice("ADENS")))  # fmt: skip
        elif k == 6:
            value = GNS("GN", m(f()), m(f()), m(f()), r.choice(["AA", "NN", "A", ""]),
                        m(r.randrange(0, 99)), m(f()), m(f()), m(f()))  # fmt: skip
        elif k == 7:
            value = GLL("GP", m(f()), m(f()), m(f()), r.random() < 0.8, m(r.choice("ADN")))
        elif k == 8:
            value = VTG("GP", m(f()), m(f()), m(f()), m(f()), m(r.choice("ADN")))
        else:
            value = PSATS(m(f()), r.choice("ISTBWX"), r.random() < 0.7,  # type: ignore[arg-type]
                          m(r.choice(["KS5", "KS6", "XX", ""])), m(f()), m(f()), m(f()), m(f()),
                          m(f()), m(f()))  # fmt: skip
        role = r.choice(ROLES) if r.random() < 0.2 else _role_of(value)
        return role, value

    def action(self) -> Any:
        r = self.rng
        k = r.randrange(5)
        who = r.choice(["op", "", " "])
        if k == 0:
            return Accept(r.randrange(-2, 50), who)
        if k == 1:
            return Reject(r.randrange(-2, 50), who, r.choice(["bad", "", " "]))
        if k == 2:
            return Override(self.odd_float(), who, r.choice(["x", ""]))
        if k == 3:
            return Clear(who, None)
        return AckAlarm(r.choice(["compass_lost", "correction_too_large", "x"]), who)


def _role_of(value: Any) -> str:
    if isinstance(value, HDG | HDT | THS | HDM):
        return "compass"
    if isinstance(value, PSATS):
        return "acu"
    return "gps"


class Harness:
    """Runs inputs, counts them, and keeps what raised."""

    def __init__(self, out_dir: Path) -> None:
        self.counts: Counter[str] = Counter()
        self.failures: dict[str, dict[str, Any]] = {}
        self.out_dir = out_dir
        self.engine = Engine()
        self.t = 1767225600.0
        self.engines_built = 1

    def fresh_engine(self, rng: random.Random) -> None:
        if rng.random() < 0.5:
            self.engine = Engine()
        else:  # small windows and short timeouts reach more of the procedure sooner
            self.engine = Engine(EngineConfig(window_samples=2, results_required=1, settle_s=0.0,
                                              compass_timeout_s=0.5, acu_gap_s=0.5))  # fmt: skip
        self.engines_built += 1

    def run(self, family: str, fn: Callable[[], None], sample: Any) -> None:
        self.counts[family] += 1
        try:
            fn()
        except Exception as e:
            tb = traceback.extract_tb(e.__traceback__)
            where = f"{tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else "?"
            key = f"{type(e).__name__} at {where}"
            f = self.failures.setdefault(key, {"count": 0, "family": family, "examples": []})
            f["count"] += 1
            if len(f["examples"]) < 3:
                f["examples"].append({"input": repr(sample)[:500], "error": str(e)[:300]})

    def pipeline(self, data: bytes, role: str, rng: random.Random) -> None:
        framer = Framer(rng.choice((82, 82, 200)))
        eng = self.engine
        pos = 0
        while pos <= len(data):
            step = rng.randint(1, 40)
            for line in framer.feed(data[pos : pos + step]):
                self.t += rng.choice((0.1, 0.1, 0.05, 1.0))
                eng.feed(self.t, role, parse(line, allow_no_checksum=rng.random() < 0.2))  # type: ignore[arg-type]
            pos += step
        for line in framer.flush() if hasattr(framer, "flush") else []:
            eng.feed(self.t, role, parse(line))  # type: ignore[arg-type]


def run_plain(n: int, seed: int, out_dir: Path) -> dict[str, Any]:
    rng = random.Random(seed)
    samples = sample_sentences()
    gen = Generators(rng, samples)
    h = Harness(out_dir)
    t0 = time.perf_counter()
    for i in range(n):
        if i % 20_000 == 0:
            h.fresh_engine(rng)
        k = i % 10
        if k < 2:
            data = gen.random_bytes()
            h.run("bytes", lambda d=data: h.pipeline(d, rng.choice(ROLES), rng), data)
        elif k < 6:
            channel, line = rng.choice(samples)
            mutated = gen.mutate(line)
            raw = (mutated + rng.choice(["\r\n", "\n", "\r", ""])).encode("utf-8", "surrogatepass")
            h.run("mutated", lambda d=raw, c=channel: h.pipeline(d, c, rng), mutated)
        elif k < 8:
            text = gen.fields()
            role = rng.choice(ROLES)
            h.run("fields", lambda s=text, r=role: h.pipeline((s + "\r\n").encode(), r, rng), text)
        else:
            if rng.random() < 0.1:
                action = gen.action()

                def act(a: Any = action) -> None:
                    with contextlib.suppress(ActionError):  # a refusal is the documented answer
                        h.engine.operator(h.t, a)

                h.run("engine", act, action)
                continue
            role, value = gen.typed()
            c = rng.random()
            if c < 0.05:
                h.t -= rng.uniform(0, 7200)  # the clock goes back
            elif c < 0.08:
                h.t += rng.uniform(0, 86400 * 30)  # or jumps ahead
            t = h.t if rng.random() > 0.01 else rng.choice([math.nan, math.inf, -1.0, 0.0])

            def feed(tt: float = t, r: str = role, v: Any = value) -> None:
                h.engine.feed(tt, r, v)  # type: ignore[arg-type]
                if rng.random() < 0.05:
                    h.engine.tick(tt)
                    h.engine.snapshot()

            h.run("engine", feed, (t, role, value))
    elapsed = time.perf_counter() - t0
    for key, f in h.failures.items():
        out_dir.mkdir(parents=True, exist_ok=True)
        name = key.replace(" ", "_").replace(":", "_").replace("/", "_")
        (out_dir / f"failure-{name}.txt").write_text(
            "\n".join(f"{e['input']}\n  -> {e['error']}" for e in f["examples"]) + "\n"
        )
    return {
        "inputs": sum(h.counts.values()),
        "by_family": dict(h.counts),
        "unhandled_exceptions": sum(f["count"] for f in h.failures.values()),
        "distinct_failures": h.failures,
        "elapsed_s": round(elapsed, 1),
        "inputs_per_s": round(sum(h.counts.values()) / elapsed),
        "seed": seed,
        "engines": h.engines_built,
    }


def run_atheris(runs: int, out_dir: Path) -> dict[str, Any]:
    if importlib.util.find_spec("atheris") is None:
        return {"skipped": "atheris is not installed (pip install atheris)"}
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-m", "bench._atheris", f"-runs={runs}", "-max_len=256", "-seed=1",
         f"-artifact_prefix={out_dir}/", "-print_final_stats=1"],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    tail = (p.stderr or "").strip().splitlines()[-12:]
    stats = {}
    for line in tail:
        if line.startswith("stat::"):
            k, _, v = line[6:].partition(":")
            stats[k.strip()] = v.strip()
    return {
        "runs": runs,
        "exit": p.returncode,
        "crashed": p.returncode != 0,
        "elapsed_s": round(time.perf_counter() - t0, 1),
        "stats": stats,
        "tail": tail if p.returncode != 0 else tail[-3:],
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fuzz", description=__doc__)
    ap.add_argument("--inputs", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--atheris-runs", type=int, default=200_000, help="0: no atheris pass")
    args = ap.parse_args(argv)
    out_dir = VAR / "fuzz"
    plain = run_plain(args.inputs, args.seed, out_dir)
    print(f"  plain: {plain['inputs']:,} inputs in {plain['elapsed_s']} s "
          f"({plain['inputs_per_s']:,}/s) {plain['by_family']}: "
          f"{plain['unhandled_exceptions']} unhandled exceptions", flush=True)  # fmt: skip
    for key, f in plain["distinct_failures"].items():
        print(f"    {f['count']} x {key} ({f['family']}): {f['examples'][0]['error']}")
        print(f"      e.g. {f['examples'][0]['input'][:200]}")
    ath = run_atheris(args.atheris_runs, out_dir) if args.atheris_runs else {"skipped": "--0"}
    if "skipped" in ath:
        print(f"  atheris: skipped ({ath['skipped']})")
    else:
        print(f"  atheris: {ath['runs']:,} runs in {ath['elapsed_s']} s, "
              f"{'CRASHED' if ath['crashed'] else 'no crash'} {ath['stats']}")  # fmt: skip
        if ath["crashed"]:
            print("    " + "\n    ".join(ath["tail"]))
    total = plain["inputs"] + (ath.get("runs", 0) if not ath.get("crashed") else 0)
    ok = plain["unhandled_exceptions"] == 0 and not ath.get("crashed", False)
    met = ok and plain["inputs"] >= 1_000_000
    write_result("fuzz", {"plain": plain, "atheris": ath, "total_inputs": total, "met": met},
                 "python -m bench.fuzz " + " ".join(argv or []))  # fmt: skip
    print(f"inputs {total:,}, unhandled exceptions "
          f"{plain['unhandled_exceptions'] + (1 if ath.get('crashed') else 0)}: "
          f"{'met' if met else 'MISSED'}")  # fmt: skip
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
