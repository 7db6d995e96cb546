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
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from console_support import ServerProcess, Watch
from playwright.sync_api import ConsoleMessage, Page, Request

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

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


@pytest.fixture(scope="session")
def server_process(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A running `satcompass serve --simulate=fast.toml` (manual approval, fresh database)."""
    sp = ServerProcess(tmp_path_factory.mktemp("console"))
    sp.start()
    try:
        yield sp
    finally:
        sp.stop()


@pytest.fixture(scope="session")
def server(server_process: ServerProcess) -> str:
    """The test server's base URL."""
    return server_process.base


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
