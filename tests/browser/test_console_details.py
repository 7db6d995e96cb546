"""The console's smaller promises, in a real Chromium against the shared server (conftest.py):
settings in words with units, ranges and help; a confirmation that names the heading it will
send; toasts that cover nothing; the simulator's arrival time; angles in mils with the
uncertainty and the elevations left in degrees."""

from __future__ import annotations

import re

import pytest
from console_support import login
from playwright.sync_api import Page, expect

from app.config import SETTING_INFO, SETTING_RANGES, setting_range_text

pytestmark = pytest.mark.browser


def test_every_setting_shows_its_label_unit_range_and_help(page: Page) -> None:
    login(page)
    page.goto("/settings")
    rows = page.locator("form .thr[data-key]")
    expect(rows.first).to_be_visible()
    keys = rows.evaluate_all("rs => rs.map(r => r.getAttribute('data-key'))")
    assert set(keys) >= set(SETTING_RANGES), set(SETTING_RANGES) - set(keys)
    for key in keys:
        info = SETTING_INFO[key]
        row = page.locator(f'form .thr[data-key="{key}"]')
        label = row.locator("label, .thr-label").first
        # the label is words, the key only in its tooltip and behind "Key"
        expect(label).to_contain_text(info.label)
        assert key not in (label.text_content() or ""), key
        expect(label).to_have_attribute("title", f"Key: {key}")
        expect(row.locator("details code")).to_have_text(key)
        if info.unit:
            expect(label).to_contain_text(f"({info.unit})")
        help_ = row.locator(".thr-help")
        expect(help_).to_contain_text(info.help)
        if key in SETTING_RANGES:
            expect(help_).to_contain_text(f"Range {setting_range_text(key)}.")
    # the field is described by its help, and a refused value names the setting in words
    field = page.get_by_label(re.compile(r"^Samples per pointing window \(samples\)"))
    assert field.get_attribute("aria-describedby") == "thr-window_samples-help"
    field.fill("1")
    page.get_by_role("button", name="Save settings").click()
    error = page.locator("#thr-window_samples-error")
    expect(error).to_have_text(
        "Samples per pointing window must be between 2 and 1000 samples; 1 is outside."
    )
    expect(page.get_by_label(re.compile(r"^Samples per pointing window"))).to_have_attribute(
        "aria-invalid", "true"
    )


def test_the_override_confirmation_names_the_heading_it_will_send(page: Page) -> None:
    login(page)
    expect(page.locator("#link-state")).to_have_text(re.compile("^live"), timeout=15_000)
    expect(page.locator("#ro-raw")).to_have_text(re.compile(r"^\d{3}\.\d°$"), timeout=15_000)
    page.get_by_label("Correction, degrees").fill("2.5")
    page.get_by_label("Reason (required)").fill("confirmation check")
    page.get_by_role("button", name="Apply override…").click()
    result = page.locator("#confirm-result")
    expect(result).to_have_text(
        re.compile(r"^Heading after Confirm: \d{3}\.\d° \(compass \d{3}\.\d° \+2\.5°\)\.$")
    )
    text = result.text_content() or ""
    after, compass = (float(x) for x in re.findall(r"(\d{3}\.\d)°", text))
    assert abs(((after - compass - 2.5 + 180) % 360) - 180) <= 0.1, text
    expect(page.locator("#confirm-lines")).to_contain_text("Manual correction: +2.5°")
    page.locator("#confirm-cancel").click()  # nothing is set
    expect(page.locator("#confirm-result")).to_have_count(0)
    page.get_by_role("button", name="Clear correction…").click()
    expect(page.locator("#confirm-result")).to_have_text(
        re.compile(r"^Heading after Confirm: \d{3}\.\d° \(the compass, uncorrected\)\.$")
    )
    page.locator("#confirm-cancel").click()


# every text node (and control) whose box meets the toast's
COVERED_JS = """
() => {
  const t = document.querySelector('#flash .flash');
  if (!t) return null;
  const f = t.getBoundingClientRect();
  const meets = b => b.width > 0 && b.height > 0 && b.left < f.right && b.right > f.left
    && b.top < f.bottom && b.bottom > f.top;
  const hits = [];
  const walk = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  while (walk.nextNode()) {
    const n = walk.currentNode;
    if (!n.textContent.trim() || n.parentElement.closest('#flash')) continue;
    const r = document.createRange();
    r.selectNodeContents(n);
    for (const b of r.getClientRects()) if (meets(b)) hits.push(n.textContent.trim().slice(0, 40));
  }
  for (const el of document.querySelectorAll('input, select, button, textarea')) {
    if (!el.closest('#flash') && meets(el.getBoundingClientRect())) hits.push(el.outerHTML.slice(0, 60));
  }
  return hits;
}
"""
PLACE_JS = "s => { const b = document.querySelector(s).getBoundingClientRect(); return [b.left, b.top + window.scrollY]; }"


@pytest.mark.parametrize("size", [(1280, 800), (1024, 600)])
def test_a_toast_covers_no_page_text_and_moves_nothing(page: Page, size: tuple[int, int]) -> None:
    page.set_viewport_size({"width": size[0], "height": size[1]})
    login(page)
    expect(page.locator("#link-state")).to_have_text(re.compile("^live"), timeout=15_000)
    before = [page.evaluate(PLACE_JS, s) for s in ("#ro-heading", "#proposal-panel h2")]
    page.get_by_role("button", name="Radar off").click()
    expect(page.locator("#flash .flash")).to_have_text("Radar off.")
    for scroll in ("0", "document.documentElement.scrollHeight"):  # the top, then the bottom
        page.evaluate(f"window.scrollTo(0, {scroll})")
        assert page.evaluate(COVERED_JS) == [], (size, scroll)
    after = [page.evaluate(PLACE_JS, s) for s in ("#ro-heading", "#proposal-panel h2")]
    assert after == before, (size, before, after)
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= size[0], width


def test_drive_to_a_new_site_says_when_the_vehicle_arrives(page: Page) -> None:
    login(page)
    page.get_by_label("New heading").fill("120")
    page.get_by_role("button", name="Drive to a new site").click()
    toast = page.locator("#flash .flash")
    expect(toast).to_have_text(
        re.compile(
            r"^Driving to a new site, heading 120\.0°\. "
            r"Arrives in about \d+ s \(\d\d:\d\d:\d\d UTC\)\.$"
        )
    )
    seconds = int(re.findall(r"about (\d+) s", toast.text_content() or "")[0])
    assert 5 <= seconds <= 600, seconds  # wall-clock seconds at the simulator's pace
    expect(page.locator("#sim-arrival")).to_have_text(
        re.compile(r"^driving, arrives about \d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC$"), timeout=10_000
    )


def test_in_mils_the_uncertainty_and_the_elevations_stay_in_degrees(page: Page) -> None:
    login(page)
    page.get_by_role("link", name="mil").click()
    try:
        expect(page.locator("#ro-raw")).to_have_text(re.compile(r"^\d{4} mil$"), timeout=15_000)
        expect(page.locator("#ro-unc")).to_have_text(re.compile(r"^±\d+\.\d\d°$"), timeout=15_000)
        facts = page.locator("#status-panel .facts")
        expect(facts).to_contain_text(re.compile(r"Reference azimuth\s*\d{4} mil"))
        expect(facts).to_contain_text(re.compile(r"Expected elevation\s*\d+\.\d°"))
        expect(facts).to_contain_text(re.compile(r"el \d+\.\d°"), timeout=15_000)
        # after live headings have repainted the readouts: still degrees
        expect(page.locator("#rate")).to_have_attribute("data-hz", re.compile(r"^[1-9]"))
        expect(page.locator("#ro-unc")).to_have_text(re.compile(r"^±\d+\.\d\d°$"))
    finally:
        page.get_by_role("link", name="°").click()
