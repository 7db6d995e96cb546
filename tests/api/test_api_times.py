"""One rule for times and numbers in the API (docs/api.md, app/api/wire.py): every time is ISO
8601 UTC with milliseconds and Z (a UNIX twin only next to its documented `_iso`), and every
number is rounded to the precision it has."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.api.wire import wire
from tests.serving import serve

ISO_MS_Z = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z$")
TIME_KEY = re.compile(r"^(t|time|since|last_sent|t_.+|.+_t|.+_at)$")


def times_and_numbers(value: Any, path: str = "") -> tuple[list[tuple[str, Any]], list[str]]:
    """(every time-like field with its value, every float printed with more than 7 decimals)."""
    times: list[tuple[str, Any]] = []
    noisy: list[str] = []
    if isinstance(value, dict):
        for k, v in value.items():
            if TIME_KEY.match(k) and v is not None and f"{k}_iso" not in value:
                times.append((f"{path}.{k}", v))
            if k == "truth":
                continue  # the simulator counts simulated seconds
            t, n = times_and_numbers(v, f"{path}.{k}")
            times += t
            noisy += n
    elif isinstance(value, list):
        for i, v in enumerate(value):
            t, n = times_and_numbers(v, f"{path}.{i}")
            times += t
            noisy += n
    elif isinstance(value, float):
        text = json.dumps(value)
        if "." in text and len(text.split(".")[1]) > 7:
            noisy.append(f"{path}={text}")
    return times, noisy


def test_wire_writes_unix_times_as_iso_and_rounds_by_kind() -> None:
    got = wire(
        {
            "t": 1797445431.1803465,
            "heading_deg": 44.099999999999994,
            "lat": 37.77199016666667,
            "age_s": 0.0023212432861328125,
            "sources": {"gps": {"since": 1797445418.4308846, "last_error_t": None}},
            "items": [{"t": 1797445422.8414834, "t_iso": "2026-12-16T18:23:42.841Z"}],
            "truth": {"t": 12.751999999999953},
            "tiny_deg": -0.0001,
        }
    )
    assert got == {
        "t": "2026-12-16T18:23:51.180Z",
        "heading_deg": 44.1,
        "lat": 37.7719902,
        "age_s": 0.002,
        "sources": {"gps": {"since": "2026-12-16T18:23:38.430Z", "last_error_t": None}},
        "items": [{"t": 1797445422.841, "t_iso": "2026-12-16T18:23:42.841Z"}],
        "truth": {"t": 12.752},
        "tiny_deg": 0.0,
    }


def test_status_heading_and_lists_show_iso_times_and_rounded_numbers(tmp_path: Path) -> None:
    with serve(tmp_path, env={"SATCOMPASS_APPROVAL": "manual"}) as s:
        h = {"Authorization": f"Bearer {s.token('operate')}"}
        deadline = time.monotonic() + 120
        status: dict[str, Any] = {}
        while time.monotonic() < deadline:
            status = httpx.get(s.base + "/api/v1/status", headers=h, timeout=10).json()
            if status["compass"] and status["position"] and status["acu"]:
                break
            time.sleep(0.3)
        assert status["compass"] and status["position"] and status["acu"], status
        r = httpx.post(
            s.base + "/api/v1/corrections/override",
            headers=h,
            json={"value_deg": 1.25, "reason": "times test"},
            timeout=10,
        )
        assert r.status_code == 200, r.text
        answers = {
            name: httpx.get(s.base + f"/api/v1/{name}", headers=h, timeout=10).json()
            for name in ("status", "heading", "corrections", "actions")
        }
        for name, body in answers.items():
            times, noisy = times_and_numbers(body, name)
            assert times, name
            bad = [(p, v) for p, v in times if not (isinstance(v, str) and ISO_MS_Z.match(v))]
            assert bad == [], bad
            assert noisy == [], noisy
        st = answers["status"]
        for key in ("compass", "position", "acu"):
            assert ISO_MS_Z.match(st[key]["t"]), st[key]
        for src in st["sources"].values():
            assert ISO_MS_Z.match(src["since"]), src
        for out in st["outputs"].values():
            assert out["last_sent"] is None or ISO_MS_Z.match(out["last_sent"]), out
        # the audit lists keep UNIX `t` next to its ISO twin
        item = answers["actions"]["items"][0]
        assert isinstance(item["t"], float) and ISO_MS_Z.match(item["t_iso"])


pytestmark = pytest.mark.timeout(240)
