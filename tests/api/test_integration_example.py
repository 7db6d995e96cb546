"""examples/fire_control_client.py, the integration guide's client, run as a fire-control
integrator would run it, against a real server: it reads a satellite-verified heading, turns a
radar bearing true, follows the stream and sees an operator's action on it."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.serving import ROOT, serve

CLIENT = ROOT / "examples" / "fire_control_client.py"


def test_the_example_client_reads_a_verified_heading_a_bearing_and_the_stream(
    tmp_path: Path,
) -> None:
    with serve(tmp_path, env={"SATCOMPASS_APPROVAL": "auto"}) as s:
        read, operate = s.token("read", "fire-control"), s.token("operate")
        deadline = time.monotonic() + 180
        mode = None
        while time.monotonic() < deadline:
            h = httpx.get(
                s.base + "/api/v1/heading", headers={"Authorization": f"Bearer {read}"}
            ).json()
            mode = h["mode"]
            if mode == "A":
                break
            time.sleep(0.5)
        assert mode == "A", s.log_tail()
        proc = subprocess.Popen(
            [sys.executable, str(CLIENT), "--base", s.base, "--token", read,
             "--relative", "30", "--listen-s", "8"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        )  # fmt: skip
        assert proc.stdout is not None
        lines: list[dict[str, object]] = []
        for line in proc.stdout:
            lines.append(json.loads(line))
            if lines[-1]["kind"] == "connected":
                # an operator acts while the client listens: the client is told
                r = httpx.post(
                    s.base + "/api/v1/alarms/no_such_alarm/ack",
                    headers={"Authorization": f"Bearer {operate}"},
                )
                assert r.status_code in (404, 409, 422), r.text
                r = httpx.post(
                    s.base + "/api/v1/corrections/clear",
                    headers={"Authorization": f"Bearer {operate}"},
                    json={"reason": "integration test"},
                )
                assert r.status_code == 200, r.text
        assert proc.wait(timeout=60) == 0, proc.stderr.read() if proc.stderr else ""
    kinds = [line["kind"] for line in lines]
    assert kinds[:3] == ["heading", "bearing", "connected"] and kinds[-1] == "done", kinds
    heading, bearing = lines[0], lines[1]
    assert heading["mode"] == "A" and heading["meaning"] == "use" and heading["usable"] is True
    assert bearing["mode"] == "A" and bearing["relative_deg"] == 30.0
    assert isinstance(bearing["true_deg"], float)
    diff = (bearing["true_deg"] - heading["heading_deg"] - 30.0 + 180.0) % 360.0 - 180.0  # type: ignore[operator]
    assert abs(diff) < 5.0  # a moment apart, the same vehicle
    actions = [line for line in lines if line["kind"] == "event" and line["event"] == "action"]
    assert actions and actions[-1]["id"], lines
    assert lines[-1]["usable_seen"] is True and lines[-1]["last_event_id"]


pytestmark = pytest.mark.timeout(300)
