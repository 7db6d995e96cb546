"""`satcompass azimuth`: the DESIGN.md contract, through the installed console script."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from app import geodesy
from app.cli import main

SCRIPT = Path(sys.executable).with_name("satcompass")


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=30)


def test_json_contract_from_the_console_script() -> None:
    r = run("azimuth", "--lat", "37-30-00N", "--lon", "129.1", "--sat-lon", "113", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert list(out) == ["azimuth_deg", "elevation_deg", "method"]
    assert out["method"] == "look"
    la = geodesy.look_angle(37.5, 129.1, 113.0)
    assert out["azimuth_deg"] == pytest.approx(la.azimuth_deg, abs=1e-9)
    assert out["elevation_deg"] == pytest.approx(la.elevation_deg, abs=1e-9)


@pytest.mark.parametrize("method", ["geodesic", "vincenty", "sphere"])
def test_other_methods_have_no_elevation(method: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["azimuth", "--lat", "35.1", "--lon", "129.04", "--sat-lon", "113",
                 "--method", method, "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == method and out["elevation_deg"] is None
    ref = geodesy.reference_azimuth(35.1, 129.04, 113.0, method=method)  # type: ignore[arg-type]
    assert out["azimuth_deg"] == pytest.approx(ref.azimuth_deg, abs=1e-9)


def test_negative_latitude_with_equals_and_altitude(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["azimuth", "--lat=-33.9", "--lon=18.4", "--sat-lon=0", "--alt-m", "500"]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("azimuth ") and "elevation" in line and line.endswith("(look)")
    expected = geodesy.look_angle(-33.9, 18.4, 0.0, 500.0)
    assert f"{expected.azimuth_deg:.4f}" in line


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--lat", "95", "--lon", "1", "--sat-lon", "1"], "latitude '95': out of range"),
        (["--lat", "37", "--lon", "1", "--sat-lon", "200"], "longitude '200': out of range"),
        (["--lat", "37-61-00", "--lon", "1", "--sat-lon", "1"], "minutes"),
        (["--lat", "37", "--lon", "1"], "required: --sat-lon"),
        (["--lat", "37", "--lon", "1", "--sat-lon", "1", "--method", "flat"], "invalid choice"),
        (["--lat", "37", "--lon", "1", "--sat-lon", "1", "--alt-m", "x"], "invalid float"),
        (["--lat", "37", "--lon", "1", "--sat-lon", "1", "--alt-m", "nan"], "--alt-m"),
    ],
)
def test_bad_input_exits_2_with_one_line(args: list[str], message: str) -> None:
    r = run("azimuth", *args)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]


def test_vincenty_failure_is_said_not_garbage() -> None:
    r = run("azimuth", "--lat", "0.5", "--lon", "-179.7", "--sat-lon", "0", "--method", "vincenty")
    assert r.returncode == 1
    assert "antipodal" in r.stderr and r.stdout == ""
