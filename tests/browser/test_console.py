"""The operator console in a real Chromium against a real server (see conftest.py).

The tests share one server and run in file order: sign-in, live heading, a manual-mode
proposal accepted (and audited), override validation and confirmation, a viewer's refusals,
the night palette, then screenshots of every page.
"""

from __future__ import annotations

import json
import os
import re

import pytest
from console_support import ARTIFACTS, ROOT, ServerProcess, Watch, csp_violations, login, shot
from playwright.sync_api import Browser, Page, expect

pytestmark = pytest.mark.browser

PAGES = ("/", "/history", "/devices", "/settings", "/users", "/tokens")

# Largest relative luminance (0 black .. 1 white) of any text or background in the night palette.
NIGHT_MAX_LUMINANCE = 0.3
LUMINANCE_JS = """
() => {
  function lin(c) { c /= 255; return c <= 0.03928 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4); }
  function lum(s) {
    const m = s.match(/rgba?\\((\\d+), (\\d+), (\\d+)(?:, ([\\d.]+))?\\)/);
    if (!m || (m[4] !== undefined && parseFloat(m[4]) === 0)) return 0;
    return 0.2126 * lin(+m[1]) + 0.7152 * lin(+m[2]) + 0.0722 * lin(+m[3]);
  }
  let worst = [0, ''];
  for (const el of document.querySelectorAll('body, body *')) {
    const cs = getComputedStyle(el);
    if (cs.display === 'none' || cs.visibility === 'hidden') continue;
    for (const prop of ['color', 'backgroundColor', 'borderTopColor', 'fill', 'stroke']) {
      const v = lum(cs[prop]);
      if (v > worst[0]) worst = [v, el.tagName + (el.id ? '#' + el.id : '') + '.' + el.className + ' ' + prop + ' ' + cs[prop]];
    }
  }
  return worst;
}
"""


def _csrf(page: Page) -> str:
    headers = page.locator("body").get_attribute("hx-headers")
    assert headers, "the signed-in page carries its CSRF token for htmx"
    return str(json.loads(headers)["X-CSRF-Token"])


def _actions_total(page: Page) -> int:
    got = page.request.get("/api/v1/actions?limit=1")
    assert got.ok, got.status
    return int(got.json()["total"])


def test_sign_in_and_live_heading_arrives(page: Page, watch: Watch) -> None:
    first = page.goto("/")
    assert first is not None
    assert "/login" in page.url  # signed out: the console sends you to sign in
    login(page)
    response = page.goto("/")
    assert response is not None
    csp = response.headers.get("content-security-policy", "")
    assert "script-src 'self'" in csp and "style-src 'self'" in csp and "default-src 'none'" in csp
    assert "unsafe-inline" not in csp and "unsafe-eval" not in csp

    expect(page.locator("#link-state")).to_have_text(re.compile("^live"), timeout=10_000)
    raw, rose = page.locator("#ro-raw"), page.locator("#rose-raw")
    readouts, angles = set(), set()
    for _ in range(30):
        readouts.add(raw.text_content())
        angles.add(rose.get_attribute("transform"))
        if len(readouts - {"—"}) >= 3 and len(angles) >= 3:
            break
        page.wait_for_timeout(100)
    assert len(readouts - {"—"}) >= 3, f"the raw heading readout did not move: {readouts}"
    assert len(angles) >= 3, f"the rose's compass needle did not turn: {angles}"
    assert re.fullmatch(r"\d{3}\.\d°", raw.text_content() or ""), raw.text_content()

    # one EventSource for the whole page, and it is the console's own stream
    assert page.evaluate("window.__eventSources") == ["/console/stream"]
    hz = float(page.locator("#rate").get_attribute("data-hz") or 0)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "sse_rate.json").write_text(json.dumps({"heading_updates_per_s": hz}))
    assert csp_violations(page) == []


def test_manual_mode_proposal_is_accepted_and_audited(page: Page, watch: Watch) -> None:
    login(page)
    card = page.locator("#proposal-panel [data-proposal-id]")
    expect(card).to_be_visible(timeout=30_000)
    pid = card.get_attribute("data-proposal-id")
    expect(page.locator("#proposal-panel")).to_contain_text(f"Correction #{pid}")

    page.get_by_role("button", name="Accept…").click()
    # the heading fire control receives changes only after a second, explicit step
    expect(page.locator("#confirm-title")).to_have_text(f"Apply correction #{pid}?")
    expect(page.locator("#ro-mode")).not_to_have_text("satellite-verified")
    page.locator("#confirm-yes").click()
    expect(page.locator("#flash")).to_contain_text(f"Correction #{pid} applied by admin")
    expect(page.locator("#ro-mode")).to_have_text("satellite-verified", timeout=10_000)
    expect(page.locator("#recent-panel")).to_contain_text("admin", timeout=10_000)

    page.goto("/history?kind=actions")
    row = page.locator("#history-table tbody tr").filter(has_text=re.compile(r"accept|approve"))
    expect(row.first).to_contain_text("admin")
    expect(row.first).to_contain_text(str(pid))
    page.goto("/history")
    applied = page.locator("#history-table tbody tr").filter(has_text="applied")
    expect(applied.first).to_contain_text("admin")
    assert csp_violations(page) == []


def test_invalid_override_shows_its_error_and_changes_nothing(page: Page, watch: Watch) -> None:
    login(page)
    before = _actions_total(page)
    mode_before = page.locator("#ro-mode").text_content()

    page.locator("#override-value").fill("200")
    page.locator("#override-submit").click()
    expect(page.locator("#override-value-error")).to_contain_text("at most 180°")
    expect(page.locator("#override-reason-error")).to_contain_text("reason")
    expect(page.locator("#override-value")).to_have_attribute("aria-invalid", "true")
    expect(page.locator("#override-value")).to_have_value("200")  # kept for correcting

    page.locator("#override-value").fill("-180")
    page.locator("#override-reason").fill("swung the compass")
    page.locator("#override-submit").click()
    expect(page.locator("#override-value-error")).to_contain_text("greater than −180°")

    page.locator("#override-value").fill("two")
    page.locator("#override-submit").click()
    expect(page.locator("#override-value-error")).to_contain_text("not a number")
    expect(page.locator("#confirm-title")).to_have_count(0)

    # a rejection needs a reason: the server says so (the field is also `required` in the page)
    rejected = page.request.post(
        "/console/proposals/1/reject",
        form={"reason": "  ", "csrf_token": _csrf(page)},
        headers={"HX-Request": "true"},
    )
    assert rejected.status == 422
    assert "Give a reason" in rejected.text()

    assert _actions_total(page) == before
    expect(page.locator("#ro-mode")).to_have_text(mode_before or "")
    assert csp_violations(page) == []


def test_override_takes_a_confirmation_step(page: Page, watch: Watch) -> None:
    login(page)
    before = _actions_total(page)
    page.locator("#override-value").fill("1.5")
    page.locator("#override-reason").fill("checked against the lighthouse")
    page.locator("#override-submit").click()
    expect(page.locator("#confirm-title")).to_have_text("Set a manual correction?")
    expect(page.locator("#confirm-lines")).to_contain_text("+1.5°")
    expect(page.locator("#confirm-yes")).to_be_focused()  # Enter confirms, Tab reaches Cancel
    page.locator("#confirm-cancel").click()  # cancel: nothing happens
    expect(page.locator("#override-value")).to_be_visible()
    assert _actions_total(page) == before

    page.locator("#override-value").fill("1.5")
    page.locator("#override-reason").fill("checked against the lighthouse")
    page.locator("#override-submit").click()
    page.locator("#confirm-yes").click()
    expect(page.locator("#flash")).to_contain_text("Manual correction +1.5° set by admin")
    expect(page.locator("#ro-mode")).to_have_text("manual", timeout=10_000)
    expect(page.locator("#ro-correction")).to_have_text("+1.5°", timeout=10_000)
    assert _actions_total(page) == before + 1

    page.locator("#clear-submit").click()
    expect(page.locator("#confirm-title")).to_have_text("Clear the correction?")
    assert _actions_total(page) == before + 1
    page.locator("#confirm-yes").click()
    expect(page.locator("#flash")).to_contain_text("Correction cleared by admin")
    expect(page.locator("#ro-mode")).not_to_have_text("manual", timeout=10_000)
    assert _actions_total(page) == before + 2


def test_viewer_sees_no_action_and_is_refused(
    page: Page, watch: Watch, browser: Browser, server: str
) -> None:
    login(page)
    page.goto("/users")
    page.get_by_label("Name", exact=True).fill("watcher")
    page.get_by_label("Role", exact=True).select_option("viewer")
    page.get_by_label(re.compile("^Password")).fill("watcher-pw-1")
    page.get_by_role("button", name="Add user").click()
    expect(page.locator(".flash")).to_contain_text("User watcher (viewer) added")

    context = browser.new_context(base_url=server, viewport={"width": 1280, "height": 800})
    try:
        viewer = context.new_page()
        viewer_watch = Watch(server)
        viewer.on("request", lambda r: viewer_watch.requests.append(r.url))
        login(viewer, "watcher", "watcher-pw-1")
        expect(viewer.locator("#link-state")).to_have_text(re.compile("^live"), timeout=10_000)
        expect(viewer.locator("#proposal-panel")).to_be_visible()
        assert viewer.locator("main button").count() == 0, "a viewer gets no action buttons"
        assert viewer.locator("main form").count() == 0
        assert viewer.locator("#override-value").count() == 0
        expect(viewer.get_by_role("link", name="Users")).to_have_count(0)

        csrf = _csrf(viewer)
        forged = {
            "/console/override": {"value_deg": "5", "reason": "forged", "confirm": "yes"},
            "/console/clear": {"confirm": "yes"},
            "/console/proposals/1/accept": {"confirm": "yes"},
            "/console/proposals/1/reject": {"reason": "forged"},
            "/console/alarms/1/ack": {},
            "/console/sim/radar": {"on": "1"},
            "/settings": {"approval": "auto"},
            "/users": {"name": "mallory", "role": "admin", "password": "mallory-pw-1"},
            "/tokens": {"name": "mallory", "scope": "admin"},
        }
        before = _actions_total(viewer)
        for url, form in forged.items():
            got = viewer.request.post(
                url, form={**form, "csrf_token": csrf}, headers={"X-CSRF-Token": csrf}
            )
            assert got.status == 403, f"{url}: {got.status}"
        api = viewer.request.post(
            "/api/v1/corrections/override",
            data={"value_deg": 5.0, "reason": "forged"},
            headers={"X-CSRF-Token": csrf},
        )
        assert api.status == 403
        assert _actions_total(viewer) == before
        assert viewer_watch.outside() == []
        assert csp_violations(viewer) == []
    finally:
        context.close()

    # and an operator's form without the CSRF token is refused too
    no_csrf = page.request.post("/console/override", form={"value_deg": "1", "reason": "x"})
    assert no_csrf.status == 403


def test_keyboard_reaches_the_controls_with_a_visible_focus(page: Page, watch: Watch) -> None:
    login(page)
    page.keyboard.press("Tab")
    expect(page.locator("a.skip")).to_be_focused()  # first stop: skip to the content
    seen: list[str] = []
    for _ in range(60):
        page.keyboard.press("Tab")
        focused = page.evaluate(
            "(() => { const e = document.activeElement;"
            " const cs = getComputedStyle(e);"
            " return [e.id || e.textContent.trim(), cs.outlineStyle, cs.outlineWidth]; })()"
        )
        seen.append(focused[0])
        assert focused[1] != "none" and focused[2] != "0px", f"no focus ring on {focused[0]}"
        if focused[0] == "override-value":
            break
    assert "override-value" in seen, seen
    # the field has a label a screen reader announces, and typing + Enter submits in place
    expect(page.get_by_label("Correction, degrees (−180, 180]")).to_be_focused()
    page.keyboard.type("999")
    page.keyboard.press("Enter")
    expect(page.locator("#override-value-error")).to_be_visible()


def test_night_palette_applies_before_first_paint(page: Page, watch: Watch) -> None:
    login(page)
    page.get_by_role("link", name="Night").click()
    expect(page.locator("html")).to_have_class(re.compile(r"\bpalette-night\b"))
    assert page.evaluate("getComputedStyle(document.body).backgroundColor") == "rgb(0, 0, 0)"
    # the server renders the class into the HTML itself, so the next page never flashes white
    html = page.request.get("/history").text()
    assert '<html lang="en" class="palette-night"' in html
    assert '<meta name="color-scheme" content="dark">' in html
    for path in ("/", "/history", "/devices", "/settings"):
        page.goto(path)
        page.wait_for_timeout(300)
        worst, where = page.evaluate(LUMINANCE_JS)
        assert worst <= NIGHT_MAX_LUMINANCE, f"{path}: too bright for night: {where} ({worst:.2f})"
    page.get_by_role("link", name="Day").click()
    expect(page.locator("html")).to_have_class(re.compile(r"\bpalette-day\b"))
    assert csp_violations(page) == []


def test_every_page_renders_day_and_night(page: Page, watch: Watch, server: str) -> None:
    login(page)
    csv = page.request.get("/history/corrections.csv")
    assert csv.ok and csv.headers["content-type"].startswith("text/csv")
    lines = csv.text().splitlines()
    assert lines[0].startswith("id,t,time_utc,value_deg,status")
    assert len(lines) >= 2, "the accepted correction is in the export"

    for palette in ("day", "night"):
        page.context.add_cookies([{"name": "palette", "value": palette, "url": server}])
        for path in PAGES:
            response = page.goto(path)
            assert response is not None and response.ok, path
            assert "content-security-policy" in response.headers
            if path == "/":
                expect(page.locator("#link-state")).to_have_text(re.compile("^live"))
                accept = page.get_by_role("button", name="Accept…")
                if accept.count():  # the picture for the README: a verified correction
                    accept.click()
                    page.locator("#confirm-yes").click()
                    expect(page.locator("#ro-mode")).to_have_text("satellite-verified")
                page.wait_for_timeout(600)
            elif path == "/devices":
                expect(page.locator(".sentences li").first).to_be_visible(timeout=10_000)
            elif path == "/history":
                expect(page.locator("svg.plot")).to_have_count(2)
            name = "live" if path == "/" else path.strip("/")
            shot(page, f"{name}-{palette}")
            if path == "/" and palette == "day" and os.environ.get("SATCOMPASS_DOCS_SCREENSHOT"):
                page.screenshot(path=str(ROOT / "docs" / "console.png"))  # the README's picture
            assert csp_violations(page) == [], path
    page.context.add_cookies([{"name": "palette", "value": "day", "url": server}])
    page.goto("/")
    page.get_by_role("button", name="Sign out").click()
    page.wait_for_url("**/login")
    shot(page, "login-day")


def test_wrong_satellite_holds_the_procedure_and_raises_an_alarm(page: Page, watch: Watch) -> None:
    login(page)
    page.goto("/settings")
    page.get_by_label("Satellite the ACU should track").select_option("custom")
    page.get_by_label(re.compile("^Custom longitude")).fill("116.0")
    page.get_by_role("button", name="Save settings").click()
    expect(page.locator(".flash")).to_have_text("Settings saved by admin.")

    page.goto("/")
    expect(page.locator("#status-panel .gate")).to_contain_text(
        "wrong satellite: ACU reports KS5, configured Custom 116°E", timeout=10_000
    )
    banner = page.locator("#alarms-panel .alarm-wrong_satellite")
    expect(banner).to_contain_text("Wrong satellite", timeout=10_000)
    shot(page, "live-alarm-day")
    banner.get_by_role("button", name="Acknowledge").click()
    expect(page.locator("#flash")).to_contain_text("acknowledged by admin")
    expect(banner).to_have_count(0)

    # angles in mils: the server renders them and the live readouts follow
    page.get_by_role("link", name="mil").click()
    expect(page.locator("#ro-raw")).to_have_text(re.compile(r"^\d{4} mil$"), timeout=10_000)
    page.get_by_role("link", name="°").click()
    expect(page.locator("#ro-raw")).to_have_text(re.compile(r"^\d{3}\.\d°$"), timeout=10_000)

    page.goto("/settings")
    page.get_by_label("Satellite the ACU should track").select_option("Koreasat 5")
    page.get_by_role("button", name="Save settings").click()
    expect(page.locator(".flash")).to_have_text("Settings saved by admin.")
    page.goto("/")
    expect(page.locator("#status-panel .gate")).not_to_contain_text(
        "wrong satellite", timeout=10_000
    )
    assert csp_violations(page) == []


def test_live_page_reconnects_by_itself(
    page: Page, watch: Watch, server_process: ServerProcess
) -> None:
    """Last: restarts the server. The page's one EventSource comes back without a reload."""
    login(page)
    link = page.locator("#link-state")
    expect(link).to_have_text(re.compile("^live"), timeout=10_000)
    buttons = page.locator("main form button")
    assert buttons.count() > 0 and buttons.first.is_enabled()
    age_live = page.locator("#ro-age").text_content()
    server_process.stop()
    # within 3 s the page says its data is stale: a banner, the link, no action possible
    banner = page.locator("#link-lost")
    expect(banner).to_be_visible(timeout=3_000)
    expect(banner).to_contain_text("Link to the server lost")
    expect(link).to_have_text("reconnecting…", timeout=3_000)
    expect(page.locator("body")).to_have_class(re.compile("link-lost"))
    for i in range(buttons.count()):
        expect(buttons.nth(i)).to_be_disabled()
    # ... and the heading's age counts up in the browser, not frozen at "0.0 s"
    first = page.locator("#ro-age").text_content()
    page.wait_for_timeout(1_500)
    later = page.locator("#ro-age").text_content()
    assert later != first and later != age_live, (age_live, first, later)
    server_process.start()
    expect(link).to_have_text(re.compile("^live"), timeout=20_000)
    expect(banner).to_be_hidden(timeout=5_000)
    expect(buttons.first).to_be_enabled()
    raw = page.locator("#ro-raw")
    seen = set()
    for _ in range(30):
        seen.add(raw.text_content())
        if len(seen) >= 3:
            break
        page.wait_for_timeout(100)
    assert len(seen) >= 3, f"no live heading after the reconnect: {seen}"
    watch.console_errors.clear()  # the browser logs the refused connections while down
