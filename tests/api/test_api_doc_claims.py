"""What docs/api.md says about errors and the demo controls, checked against a real server."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest

from tests.serving import serve


def test_the_documented_answers_are_the_servers(tmp_path: Path) -> None:
    with serve(tmp_path) as s:
        h = {"Authorization": f"Bearer {s.token('operate')}"}
        api = s.base + "/api/v1"
        # /sim/drive with distance_m 0 turns at the same site (simulator.md)
        r = httpx.post(api + "/sim/drive", headers=h, json={"distance_m": 0}, timeout=20)
        assert r.status_code == 200, r.text
        assert r.json()["result"]["deployment"] == 1
        r = httpx.post(api + "/sim/drive", headers=h, json={"distance_m": -1}, timeout=20)
        assert r.status_code == 422 and r.json()["field"] == "distance_m"
        # a body that is not JSON names the body, not a character offset
        r = httpx.post(
            api + "/corrections/override",
            headers={**h, "content-type": "application/json"},
            content=b'{"value_deg": 1,',
            timeout=20,
        )
        body = r.json()
        assert r.status_code == 422 and body["field"] == "body", body
        assert body["errors"] == [{"field": "body", "message": "not valid JSON at character 16"}]
        # 405 is in our error shape, with Allow
        r = httpx.delete(api + "/heading", headers=h, timeout=20)
        assert r.status_code == 405 and r.json()["error"] == "method_not_allowed"
        assert "GET" in r.headers["allow"]
        # a bearing time older than the history: 422 naming time, with its errors list
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            r = httpx.post(
                api + "/bearing",
                headers=h,
                json={"relative_deg": 10.0, "time": "2020-01-01T00:00:00Z"},
                timeout=20,
            )
            if r.status_code == 422:
                break
            time.sleep(0.5)  # until the first heading is in the history
        body = r.json()
        assert r.status_code == 422 and body["field"] == "time", body
        assert body["errors"] == [{"field": "time", "message": body["detail"]}]


pytestmark = pytest.mark.timeout(240)
