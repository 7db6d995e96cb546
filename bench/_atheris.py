"""Coverage-guided fuzzing of framing -> parse -> engine with atheris (libFuzzer), run by
``bench.fuzz`` in a subprocess (libFuzzer ends the process when it is done):

    python -m bench._atheris -runs=200000 -max_len=256 -seed=1 -artifact_prefix=DIR/

The first byte picks the role and the framer's limit; the rest is the byte stream, fed in
chunks whose sizes the input also chooses. Any exception is a crash (libFuzzer keeps the input
in ``artifact_prefix``). Seeded with the simulator's sentences.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import atheris

with atheris.instrument_imports(include=["app"]):
    from app.engine import Engine
    from app.nmea.framing import Framer
    from app.nmea.parse import parse

ROLES = ("compass", "gps", "acu")
_engine = Engine()
_t = [1767225600.0]
_n = [0]


def one_input(data: bytes) -> None:
    if not data:
        return
    head, body = data[0], data[1:]
    role = ROLES[head % 3]
    framer = Framer(82 if head & 0x10 else 200)
    global _engine
    _n[0] += 1
    if _n[0] % 5000 == 0:
        _engine = Engine()
    step = 1 + (head >> 5) * 9
    for i in range(0, len(body) + 1, step):
        for line in framer.feed(body[i : i + step]):
            _t[0] += 0.1
            _engine.feed(_t[0], role, parse(line, allow_no_checksum=bool(head & 0x08)))  # type: ignore[arg-type]
    for line in framer.flush():
        _engine.feed(_t[0], role, parse(line))  # type: ignore[arg-type]


def _seed_corpus() -> str:
    from app.sim.simulator import Simulator

    d = Path(tempfile.mkdtemp(prefix="satcompass-atheris-"))
    sim = Simulator("day", seed=0)
    for i, (_t0, channel, line) in enumerate(sim.iter_lines(60.0)):
        if i >= 400:
            break
        (d / f"seed{i:04d}").write_bytes(
            bytes([ROLES.index(channel) | 0x10]) + line.encode() + b"\r\n"
        )
    return str(d)


def main() -> None:
    argv = [*sys.argv, _seed_corpus()]
    atheris.Setup(argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
