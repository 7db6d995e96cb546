"""Field work in a real Chromium against a real server of its own (the simulator with the
compass mounted next to the radar units): a target verification entered by hand, then an
installation survey that sees the compass move when the demo control powers the radar up.

Own server, because the survey powers the radar up (it would disturb the shared server's
tests) and because its compass mount differs. The same watch as conftest.py: every request
stays on the test server, no Content-Security-Policy violation, no script error.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from typing import Any

import pytest
from console_support import Watch, csp_violations, login, shot
from playwright.sync_api import Page, expect

from tests.fieldwork_support import near_radar, serving_scenario

pytestmark = pytest.mark.browser

PASSWORD = "fieldwork-admin-pw-1"
KNOWN_AZ = 100.0
NIGHT_MAX_LUMINANCE = 0.3

SCENARIO = near_radar(
    "fieldwork-browser",
    "Browser tests of field work: parked, compass next to the radar units",
    radar=(600.0, 1200.0),
)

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


# The conftest's page watch (`watch`: every request on the test server, no CSP violation, no
# script error) against this module's own server: `server` and the context arguments are
# overridden here, for this module only.


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    env = {"SATCOMPASS_ADMIN_PASSWORD": PASSWORD}
    with serving_scenario(tmp_path_factory, "fieldwork-browser", SCENARIO, env) as s:
        yield s.base


@pytest.fixture(scope="module")
def browser_context_args(server: str) -> dict[str, Any]:
    return {
        "base_url": server, "viewport": {"width": 1280, "height": 800}, "locale": "en-GB",
        "timezone_id": "UTC", "accept_downloads": True,
    }  # fmt: skip


def _csrf(page: Page) -> str:
    headers = page.locator("body").get_attribute("hx-headers")
    assert headers
    return str(json.loads(headers)["X-CSRF-Token"])


def _number(text: str | None) -> float:
    m = re.search(r"[-+]?\d+(?:\.\d+)?", (text or "").replace("−", "-"))
    assert m, text
    return float(m.group(0))


def _night_is_dark(page: Page) -> None:
    page.locator("a.palette-choice[data-palette='night']").click()
    expect(page.locator("html")).to_have_class(re.compile("palette-night"))
    worst, where = page.evaluate(LUMINANCE_JS)
    assert worst <= NIGHT_MAX_LUMINANCE, f"too bright at night: {worst:.2f} {where}"


def _day(page: Page) -> None:
    page.locator("a.palette-choice[data-palette='day']").click()
    expect(page.locator("html")).to_have_class(re.compile("palette-day"))


def test_verification_entered_by_hand(page: Page, watch: Watch) -> None:
    login(page, "admin", PASSWORD)
    page.get_by_role("link", name="Fieldwork").click()
    page.get_by_role("link", name="Target verification").click()
    expect(page.get_by_role("heading", name="Target verification")).to_be_visible()
    page.get_by_label("Target", exact=True).fill("Jumunjin lighthouse")
    page.get_by_label("True azimuth, degrees [0, 360)").fill("100")
    page.get_by_role("button", name="Start verification").click()
    page.wait_for_url(re.compile(r"/verify/\d+$"))
    expect(page.get_by_role("heading", level=1)).to_contain_text("Jumunjin lighthouse")
    assert page.evaluate("window.__eventSources") == ["/console/stream"]
    # the live readouts come from the console's stream; wait for a verified heading
    expect(page.locator("#ro-mode")).to_have_text("satellite-verified", timeout=30_000)
    page.wait_for_timeout(1500)  # a second of headings with that correction to average

    # a bad bearing is explained next to the field and nothing is entered
    page.get_by_label(re.compile("Radar bearing to the target")).fill("north-ish")
    page.get_by_role("button", name="Enter", exact=True).click()
    expect(page.locator("#entry-relative-error")).to_contain_text("not a number")
    expect(page.locator("#verification-entries tbody tr[data-entry-id]")).to_have_count(0)

    truth: dict[str, Any] = page.request.get("/api/v1/sim").json()
    relative = (KNOWN_AZ - truth["heading_deg"]) % 360.0
    page.get_by_label(re.compile("Radar bearing to the target")).fill(f"{relative:.2f}")
    page.get_by_role("button", name="Enter", exact=True).click()
    rows = page.locator("#verification-entries tbody tr[data-entry-id]")
    expect(rows).to_have_count(1)
    expect(page.locator("#flash")).to_contain_text("true bearing")
    error = _number(rows.first.locator(".fw-err").text_content())
    assert abs(error) < 0.5, error
    assert _number(page.locator("#vs-max").text_content()) == pytest.approx(abs(error), abs=0.01)
    expect(rows.first).to_contain_text("100.00°")  # the known azimuth
    expect(rows.first.locator(".badge")).to_have_text("A")  # satellite-verified

    # a mistyped second entry (in mils), left out with a reason
    page.get_by_label(re.compile("Radar bearing to the target")).fill("1000 mil")
    page.get_by_role("button", name="Enter", exact=True).click()
    expect(rows).to_have_count(2)
    second = rows.nth(1)
    expect(second.locator("td").nth(4)).to_contain_text("056.25°")  # 1000 mil
    second.get_by_placeholder("reason").fill("mistyped")
    second.get_by_role("button", name="Leave out").click()
    expect(page.locator("#verification-entries tr.fw-excluded")).to_have_count(1)
    expect(page.locator("#verification-entries caption")).to_contain_text(
        "1 entry in use, 1 left out"
    )
    assert _number(page.locator("#vs-max").text_content()) == pytest.approx(abs(error), abs=0.01)
    shot(page, "fieldwork-verification")
    _night_is_dark(page)
    shot(page, "fieldwork-verification-night")
    _day(page)

    got = page.request.get(page.url + ".csv")
    assert got.ok and got.headers["content-type"].startswith("text/csv")
    assert got.text().count("\r\n") == 3 and "mistyped" in got.text()

    # finishing asks first; afterwards no more entries
    page.get_by_role("button", name="Finish verification…").click()
    expect(page.locator("#confirm-title")).to_contain_text("Finish verification")
    page.locator("#confirm-yes").click()
    expect(page.locator("#flash")).to_contain_text("finished by admin")
    expect(page.locator("#entry-form")).to_have_count(0)
    page.goto("/verify")
    expect(page.locator("#verification-table tbody tr").first).to_contain_text("lighthouse")
    assert csp_violations(page) == []


def test_survey_sees_the_radar_power_up(page: Page, watch: Watch) -> None:
    login(page, "admin", PASSWORD)
    page.get_by_role("link", name="Fieldwork").click()
    expect(page.get_by_role("heading", name="Installation survey")).to_be_visible()
    # the default states are offered; this survey uses two of its own, 2 s each
    states = page.get_by_label(re.compile("Equipment states"))
    expect(states).to_have_value(re.compile("^compass only\nradar power on"))
    page.get_by_label("Mounting position", exact=True).fill("next to the radar units")
    states.fill("compass only\nradar on")
    page.get_by_label("Recording time per state, s").fill("2")
    page.get_by_role("button", name="Start survey").click()
    page.wait_for_url(re.compile(r"/survey/\d+$"))
    survey_url = page.url
    expect(page.locator("#ro-raw")).to_have_text(re.compile(r"^\d{3}\.\d°$"), timeout=10_000)
    summary = page.locator("#survey-recommendation")
    expect(summary).to_contain_text("Record “compass only” first")

    page.get_by_role("button", name="Record: compass only").click()
    expect(page.locator("#survey-recording")).to_be_visible()
    expect(page.locator("#survey-recording")).to_contain_text("Recording “compass only”")
    # one recording at a time: no other Record button while it runs
    expect(page.get_by_role("button", name="Record: radar on")).to_have_count(0)
    expect(page.locator("#survey-recording")).to_have_count(0, timeout=10_000)
    base_row = page.locator("#survey-states tr[data-state='compass only']")
    assert 15 <= _number(base_row.locator("td").nth(0).text_content()) <= 25

    page.locator("#sim-radar-on").click()
    expect(page.locator("#flash")).to_contain_text("Radar on")
    page.wait_for_timeout(500)  # the compass moves at once; let its new samples arrive
    page.get_by_role("button", name="Record: radar on").click()
    expect(page.locator("#survey-recording")).to_be_visible()
    expect(page.locator("#survey-recording")).to_have_count(0, timeout=10_000)
    radar_row = page.locator("#survey-states tr[data-state='radar on']")
    shift = _number(radar_row.locator(".fw-shift").text_content())
    assert shift == pytest.approx(2.5, abs=0.5), shift  # near_radar: 2.5° at power
    expect(radar_row).to_have_class(re.compile("fw-exceeds"))
    expect(radar_row.locator(".fw-flag")).to_have_text("over 1°")
    expect(summary).to_contain_text("Relocate the compass")
    assert _number(page.locator("#survey-max-error").text_content()) == pytest.approx(
        abs(shift), abs=0.01
    )
    shot(page, "fieldwork-survey")
    _night_is_dark(page)
    shot(page, "fieldwork-survey-night")
    _day(page)
    page.request.post(
        "/api/v1/sim/radar", data={"on": False}, headers={"X-CSRF-Token": _csrf(page)}
    )

    got = page.request.get(survey_url + ".csv")
    assert got.ok and "radar on" in got.text() and "relocate" in got.text()

    page.get_by_role("button", name="Finish survey…").click()
    expect(page.locator("#confirm-title")).to_contain_text("Finish survey")
    expect(page.locator("#confirm-lines")).to_contain_text("2 of 2 states recorded")
    page.locator("#confirm-yes").click()
    expect(page.locator("#flash")).to_contain_text("finished by admin")
    expect(page.get_by_role("button", name=re.compile("^Record"))).to_have_count(0)

    page.goto("/survey")
    row = page.locator("#survey-table tbody tr").filter(has_text="next to the radar units")
    expect(row).to_contain_text("relocate")
    _night_is_dark(page)
    shot(page, "fieldwork-surveys-night")
    _day(page)
    assert csp_violations(page) == []
