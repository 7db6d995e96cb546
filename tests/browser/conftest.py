"""Browser tests: a real `satcompass serve` in a subprocess, driven by Debian's Chromium.

- The server runs the simulator on tests/browser/fast.toml (an ACU at 10 Hz that locks in about
  two seconds) with manual approval, on 127.0.0.1 and a free port, with a fresh database.
- Chromium is /usr/bin/chromium. When it is missing the tests are skipped, or fail when the
  environment variable CI is set (a CI machine must have it).
- Every page is watched: each request must go to the test server, and a Content-Security-Policy
  violation (reported by the page or on the console) fails the test.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from console_support import ADMIN_PASSWORD, ROOT, Watch
from playwright.sync_api import ConsoleMessage, Page, Request

CHROMIUM = "/usr/bin/chromium"
SCENARIO = Path(__file__).with_name("fast.toml")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
SERVER_START_S = 30.0

# Reported to the page by the browser itself; collected before any page script runs.
CSP_LISTENER = """
window.__cspViolations = [];
document.addEventListener('securitypolicyviolation', function (e) {
  window.__cspViolations.push(e.violatedDirective + ' ' + e.blockedURI);
});
window.__eventSources = [];
(function () {
  const Native = window.EventSource;
  function Counted(url, options) {
    window.__eventSources.push(String(url));
    return new Native(url, options);
  }
  Counted.prototype = Native.prototype;
  Counted.CONNECTING = 0; Counted.OPEN = 1; Counted.CLOSED = 2;
  window.EventSource = Counted;
})();
"""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.is_relative_to(Path(__file__).parent):
            # one worker runs them all: they share one server and one browser
            item.add_marker(pytest.mark.xdist_group("browser"))


@pytest.fixture(scope="session", autouse=True)
def _chromium_present() -> None:
    if not os.path.exists(CHROMIUM):
        message = f"{CHROMIUM} is missing (apt-get install chromium)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)


@pytest.fixture(scope="session")
def browser_type_launch_args(browser_type_launch_args: dict[str, Any]) -> dict[str, Any]:
    return {**browser_type_launch_args, "executable_path": CHROMIUM, "args": CHROMIUM_ARGS}


@pytest.fixture(scope="session")
def browser_context_args(browser_context_args: dict[str, Any], server: str) -> dict[str, Any]:
    return {
        **browser_context_args,
        "viewport": {"width": 1280, "height": 800},
        "base_url": server,
        "locale": "en-GB",
        "timezone_id": "UTC",
    }


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """Base URL of a running `satcompass serve --simulate=fast.toml` (manual approval)."""
    tmp = tmp_path_factory.mktemp("console")
    port = _free_port()
    log = (tmp / "server.log").open("wb")
    env = {
        **os.environ,
        "SATCOMPASS_ADMIN_PASSWORD": ADMIN_PASSWORD,
        "SATCOMPASS_APPROVAL": "manual",
        "PYTHONUNBUFFERED": "1",
    }
    cmd = [
        sys.executable, "-m", "app.cli", "serve", f"--simulate={SCENARIO}",
        "--host", "127.0.0.1", "--port", str(port), "--db", str(tmp / "console.db"),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + SERVER_START_S
    try:
        while True:
            if proc.poll() is not None:
                raise RuntimeError(
                    f"server exited ({proc.returncode}):\n{(tmp / 'server.log').read_text()[-3000:]}"
                )
            try:
                if httpx.get(base + "/login", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"server not up in {SERVER_START_S} s:\n"
                    f"{(tmp / 'server.log').read_text()[-3000:]}"
                )
            time.sleep(0.2)
        yield base
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        log.close()


@pytest.fixture
def watch(page: Page, server: str) -> Iterator[Watch]:
    w = Watch(server)

    def on_request(r: Request) -> None:
        if not r.url.startswith(("data:", "about:", "blob:")):
            w.requests.append(r.url)

    def on_console(m: ConsoleMessage) -> None:
        if m.type == "error":
            w.console_errors.append(m.text)

    page.on("request", on_request)
    page.on("console", on_console)
    page.on("pageerror", lambda e: w.page_errors.append(str(e)))
    page.add_init_script(CSP_LISTENER)
    yield w
    assert w.outside() == [], f"requests left 127.0.0.1: {w.outside()}"
    assert w.csp_console() == [], f"CSP violations on the console: {w.csp_console()}"
    assert w.page_errors == [], f"script errors: {w.page_errors}"
