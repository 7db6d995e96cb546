"""SIGKILL a real server in the middle of a stream of operator actions: after a restart on the
same database every acknowledged action and correction is there, and the last applied
correction comes back as stale (mode E) until the satellite confirms it again."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import httpx
import pytest

from tests.serving import serve, wait_until


def test_nothing_acknowledged_is_lost_on_sigkill(tmp_path: Path) -> None:
    db = tmp_path / "durable.db"
    acked: list[tuple[int, float]] = []  # (action id, override value)
    stop = threading.Event()
    with serve(tmp_path, db=db, env={"SATCOMPASS_APPROVAL": "manual"}) as s:
        h = {"Authorization": f"Bearer {s.token('operate')}"}

        def hammer() -> None:
            with httpx.Client(base_url=s.base, headers=h, timeout=5.0) as c:
                i = 0
                while not stop.is_set():
                    i += 1
                    value = round((i % 1000) * 0.01 + 0.01, 2)
                    try:
                        r = c.post("/api/v1/corrections/override",
                                   json={"value_deg": value, "reason": f"k{i}"})  # fmt: skip
                    except httpx.HTTPError:
                        return  # the server died under us: that request was never acknowledged
                    if r.status_code == 200:
                        acked.append((r.json()["action"]["id"], value))

        worker = threading.Thread(target=hammer)
        worker.start()
        wait_until(lambda: len(acked) >= 40, 30.0, step_s=0.01)
        s.proc.kill()  # SIGKILL: no shutdown, no flush, mid-request
        s.proc.wait(timeout=5)
        stop.set()
        worker.join(timeout=10)
    assert len(acked) >= 40

    with serve(tmp_path, db=db, env={"SATCOMPASS_APPROVAL": "manual"}, scenario=None) as s2:
        read = {"Authorization": f"Bearer {s2.token('read')}"}
        actions = httpx.get(s2.base + "/api/v1/actions?limit=1000", headers=read).json()["items"]
        ids = {a["id"] for a in actions}
        missing = [a for a, _ in acked if a not in ids]
        assert missing == [], f"{len(missing)} acknowledged actions lost"
        corrections = httpx.get(s2.base + "/api/v1/corrections?limit=1000", headers=read).json()[
            "items"
        ]
        overrides = [c for c in corrections if (c["reason"] or "").startswith("k")]
        assert len(overrides) >= len(acked)
        # restored: the last applied correction is in use, stale until confirmed
        heading = httpx.get(s2.base + "/api/v1/heading", headers=read).json()
        status = httpx.get(s2.base + "/api/v1/status", headers=read).json()
        applied = status["applied"]
        assert applied is not None and applied["stale"] and applied["source"] == "restored"
        last_value = acked[-1][1]
        # the request in flight at the kill may have committed without its answer arriving
        assert applied["value_deg"] == pytest.approx(last_value) or applied["value_deg"] == (
            pytest.approx(round(last_value + 0.01, 2))
        )
        assert heading["mode"] in ("E", "V")  # no compass in this restart: V until one speaks
        time.sleep(0.1)
