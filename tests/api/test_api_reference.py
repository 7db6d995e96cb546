"""The API reference at /docs, fetched from a real server: every operation of /openapi.json is
on it, and nothing on it comes from outside (it must show on a vehicle with no network and under
the console's Content-Security-Policy)."""

from __future__ import annotations

import re
from pathlib import Path

import httpx
import pytest

from tests.serving import serve

METHODS = ("get", "post", "put", "patch", "delete")


def test_the_reference_lists_every_operation_and_loads_nothing_from_outside(
    tmp_path: Path,
) -> None:
    with serve(tmp_path) as s:
        spec = httpx.get(s.base + "/openapi.json", timeout=10).json()
        r = httpx.get(s.base + "/docs", timeout=10)
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/html")
        assert "script-src 'self'" in r.headers["content-security-policy"]
        html = r.text
        listed = set(re.findall(r'data-method="(\w+)" data-path="([^"]+)"', html))
        expected = {
            (method.upper(), path)
            for path, item in spec["paths"].items()
            for method in METHODS
            if method in item
        }
        assert len(expected) >= 20
        assert expected - listed == set()
        # no URL to another host: no CDN, no font service, nothing protocol-relative
        assert re.findall(r'(?:src|href)="(?:https?:)?//', html) == []
        assert "<script" not in html and "style=" not in html
        # the credentials and the error model are on the page
        assert "<code>bearer</code>" in html and "<code>session</code>" in html
        assert 'id="schema-Error"' in html and 'id="schema-Heading"' in html
        # FastAPI's CDN pages are gone
        assert httpx.get(s.base + "/redoc", timeout=10).status_code == 404


pytestmark = pytest.mark.timeout(120)
