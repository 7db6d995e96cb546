"""Regression suite in the gpsd manner: tests/logs/*.log (the recorded-log format) with the
expected decoding beside each, *.chk: JSON lines, one per log line that is not blank or a
comment, in order.

A .chk line is ``{"line": n, "t": ..., "channel": ..., "parsed": {...}}`` for a record (``parsed``
holds ``"type"`` and the typed value's fields; for a Rejected, its ``reason`` — the human detail
is left out so rewording it does not churn the files), or ``{"line": n, "log_error": reason}``.

After a deliberate change to the codec, regenerate and review the diff before committing:

    .venv/bin/python tests/nmea/test_nmea_regression.py            # rewrites every tests/logs/*.chk
    .venv/bin/python tests/nmea/test_nmea_regression.py NAME.log   # just one
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import pytest

from app.nmea import Rejected, parse
from app.nmea.logfile import LogError, iter_log

LOGS = Path(__file__).resolve().parents[1] / "logs"


def decode(log_text: str) -> list[str]:
    """The .chk content for a log: one JSON text per record or error."""
    out = []
    for r in iter_log(log_text.splitlines()):
        obj: dict[str, Any]
        if isinstance(r, LogError):
            obj = {"line": r.lineno, "log_error": r.reason}
        else:
            p = parse(r.sentence)
            if isinstance(p, Rejected):
                parsed: dict[str, Any] = {"type": "Rejected", "reason": p.reason}
            else:
                parsed = {"type": type(p).__name__, **dataclasses.asdict(p)}
            obj = {"line": r.lineno, "t": r.t, "channel": r.channel, "parsed": parsed}
        out.append(json.dumps(obj))
    return out


def regenerate(names: list[str]) -> None:
    for log in sorted(LOGS.glob("*.log")):
        if names and log.name not in names:
            continue
        chk = log.with_suffix(".chk")
        chk.write_text("\n".join(decode(log.read_text())) + "\n")
        print(f"wrote {chk}")


@pytest.mark.parametrize("log", sorted(LOGS.glob("*.log")), ids=lambda p: p.name)
def test_log_decodes_to_its_chk(log: Path) -> None:
    chk = log.with_suffix(".chk")
    assert chk.exists(), f"{chk.name} missing: run .venv/bin/python {__file__}"
    assert decode(log.read_text()) == chk.read_text().splitlines()


def test_there_are_regression_logs() -> None:
    assert len(list(LOGS.glob("*.log"))) >= 4


if __name__ == "__main__":
    regenerate(sys.argv[1:])
