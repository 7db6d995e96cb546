"""The bench's runner and input generator (the figures themselves are for `make bench`).

bench/ is not a package on the test path, so it is run as the Makefile runs it: a subprocess
with the repository root as working directory."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.conftest import ROOT


def run(*args: str) -> str:
    return subprocess.run(
        [sys.executable, *args], cwd=ROOT, capture_output=True, text=True, check=True, timeout=60
    ).stdout


def test_the_runner_lists_the_parse_bench() -> None:
    assert "parse" in run("-m", "bench", "--list").split()


def test_the_generated_log_is_deterministic_and_has_the_mix_it_claims() -> None:
    code = (
        "import json, collections\n"
        "from app.nmea import parse\n"
        "from bench.parse import generate_log, sentences_of\n"
        "log = generate_log(20)\n"
        "assert log == generate_log(20)\n"
        "print(json.dumps(collections.Counter(type(parse(s)).__name__ for s in sentences_of(log))))"
    )
    kinds = json.loads(run("-c", code))
    assert set(kinds) <= {"HDG", "GGA", "RMC", "PSATS", "Rejected"}
    assert sum(kinds.values()) == 20 * 13
    assert kinds["HDG"] >= 180 and kinds["GGA"] >= 15 and kinds["PSATS"] >= 15
