"""`satcompass serve` refuses a bad configuration or scenario up front: exit 2, one line naming
what is wrong, nothing started."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def serve(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", *args],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ("bogus = 1\n", "bogus: unknown key"),
        ('approval = "sometimes"\n', "approval"),
        ('[[sources]]\nname = "c"\nrole = "compass"\nkind = "serial"\ndevice = "/dev/x"\n'
         "baudrate = 4801\n", "sources[0].baudrate"),
    ],
)  # fmt: skip
def test_bad_config_names_the_key(tmp_path: Path, toml: str, message: str) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(toml)
    r = serve("--config", str(cfg), "--port", "1")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr


def test_unknown_scenario_and_bad_port() -> None:
    r = serve("--simulate=no-such-scenario")
    assert r.returncode == 2 and "no-such-scenario" in r.stderr and "field-check" in r.stderr
    r = serve("--port", "70000")
    assert r.returncode == 2 and "--port 70000" in r.stderr
