"""The API reference page at /docs in Debian's Chromium: it renders its operations and schemas
under the strict Content-Security-Policy, without one violation and without leaving 127.0.0.1
(the `watch` fixture fails the test on either)."""

from __future__ import annotations

from console_support import Watch, csp_violations
from playwright.sync_api import Page, expect


def test_api_reference_renders_offline_with_no_csp_violation(page: Page, watch: Watch) -> None:
    page.goto("/docs")
    expect(page.get_by_role("heading", name="satcompass API", exact=False)).to_be_visible()
    heading_op = page.locator('article.operation[data-path="/api/v1/heading"]')
    expect(heading_op).to_be_visible()
    expect(heading_op).to_contain_text("The corrected heading now")
    expect(heading_op).to_contain_text("Heading")
    expect(page.locator("#schema-Error")).to_be_visible()
    assert page.locator("article.operation").count() >= 20
    # the console's stylesheet applied (not a bare unstyled page)
    bg = page.evaluate("getComputedStyle(document.body).backgroundColor")
    assert bg not in ("rgba(0, 0, 0, 0)", "transparent"), bg
    assert csp_violations(page) == []
