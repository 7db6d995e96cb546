"""The console as a shelter operator sees it: every text readable in every palette (contrast
from the browser's computed styles), the four modes told apart by more than colour, and the
live page whole on a 1024×600 panel PC. Uses the shared server (conftest.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from console_support import ARTIFACTS, login
from playwright.sync_api import Page, expect

pytestmark = pytest.mark.browser

CONTRAST_JS = Path(__file__).with_name("contrast.js").read_text(encoding="utf-8")
PALETTES = ("day", "dusk", "night")
PAGES = ("/", "/history", "/devices", "/settings", "/users", "/tokens", "/deviation")


def _palette(page: Page, server: str, palette: str) -> None:
    page.context.add_cookies([{"name": "palette", "value": palette, "url": server}])


def _low_contrast(page: Page) -> list[dict[str, object]]:
    """Texts under 4.5:1 (3:1 for large text) on this page; disabled controls are exempt, as
    WCAG exempts them."""
    found = page.evaluate(CONTRAST_JS)
    return [e for e in found if not e["disabled"] and e["ratio"] < (3.0 if e["large"] else 4.5)]


def test_every_text_meets_4_5_to_1_in_every_palette(page: Page, server: str) -> None:
    report: dict[str, float] = {}
    for palette in PALETTES:
        _palette(page, server, palette)
        page.goto("/login")
        bad = _low_contrast(page)
        login(page)
        expect(page.locator("#link-state")).to_have_text("live", timeout=15_000)
        lowest = 21.0
        for path in PAGES:
            page.goto(path)
            page.wait_for_load_state("networkidle") if path != "/" else page.wait_for_timeout(1500)
            found = page.evaluate(CONTRAST_JS)
            lowest = min([lowest, *(float(e["ratio"]) for e in found if not e["large"])])
            bad += [dict(e, page=path) for e in _low_contrast(page)]
        report[palette] = lowest
        assert bad == [], f"{palette}: texts below 4.5:1: {bad[:8]}"
        page.context.clear_cookies()
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "contrast.txt").write_text(
        "".join(f"{p}: lowest contrast of normal text {r:.2f}:1\n" for p, r in report.items())
    )


BADGES_JS = """
() => {
  const out = {};
  for (const m of ['A', 'E', 'M', 'V']) {
    const b = document.createElement('span');
    b.className = 'badge mode-' + m;
    b.textContent = m;
    document.querySelector('main').appendChild(b);
    const s = getComputedStyle(b), before = getComputedStyle(b, '::before');
    out[m] = { icon: before.content, border: s.borderTopStyle, bg: s.backgroundColor, fg: s.color };
    b.remove();
  }
  return out;
}
"""


def test_the_four_modes_differ_by_sign_and_border_in_every_palette(page: Page, server: str) -> None:
    for palette in PALETTES:
        _palette(page, server, palette)
        login(page)
        got = page.evaluate(BADGES_JS)
        icons = {m: v["icon"] for m, v in got.items()}
        assert len(set(icons.values())) == 4 and "none" not in icons.values(), (palette, icons)
        assert len({v["border"] for v in got.values()}) >= 3, (palette, got)
        if palette == "night":  # verified is the one filled badge at night
            assert got["A"]["bg"] not in {got[m]["bg"] for m in "EMV"}, got
        page.context.clear_cookies()


def _a_proposal_waiting(page: Page) -> None:
    """Manual approval: a new site gives a proposal that waits (drive there if none waits)."""
    form = page.locator("#proposal-panel form").first
    try:
        expect(form).to_be_visible(timeout=5_000)
        return
    except AssertionError:
        pass
    headers = json.loads(page.locator("body").get_attribute("hx-headers") or "{}")
    r = page.request.post("/api/v1/sim/drive", data={"distance_m": 500.0}, headers=headers)
    assert r.ok, r.text()
    expect(form).to_be_visible(timeout=120_000)


@pytest.mark.parametrize("palette", ["day", "night"])
def test_the_live_page_fits_a_1024x600_panel(page: Page, server: str, palette: str) -> None:
    page.set_viewport_size({"width": 1024, "height": 600})
    _palette(page, server, palette)
    login(page)
    expect(page.locator("#link-state")).to_have_text("live", timeout=15_000)
    _a_proposal_waiting(page)
    for path in PAGES:
        page.goto(path)
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= 1024, f"{path} is {width} px wide at 1024×600 ({palette})"
    page.goto("/")
    _a_proposal_waiting(page)
    for sel in ("#ro-heading", "#ro-mode", "#proposal-panel h2", "#proposal-panel form button",
                ".topbar form button"):  # fmt: skip
        box = page.locator(sel).first.bounding_box()
        assert box is not None, sel
        assert box["x"] >= 0 and box["x"] + box["width"] <= 1024, (sel, box)
        assert box["y"] >= 0 and box["y"] + box["height"] <= 600, (sel, box)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"console-1024x600-{palette}.png"))
