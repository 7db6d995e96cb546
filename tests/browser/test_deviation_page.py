"""The console's Deviation page in a real Chromium (shared server, see conftest.py): it renders
under the strict Content-Security-Policy, and an admin's reset goes through its confirmation
step and says how many samples it excluded (the shared server may have learned some from the
corrections earlier tests accepted)."""

from __future__ import annotations

import re

import pytest
from console_support import Watch, csp_violations, login
from playwright.sync_api import Page, expect

pytestmark = pytest.mark.browser


def test_deviation_page_and_reset_with_confirmation(page: Page, watch: Watch) -> None:
    login(page)
    page.get_by_role("link", name="Deviation").click()
    page.wait_for_url("**/deviation")
    # with at most a few deployments' samples the curve cannot be fitted yet
    expect(page.locator("#deviation-quality-word")).to_have_text("insufficient")
    expect(page.locator("svg.plot")).to_have_count(2)
    page.get_by_label("Reason").fill("compass replaced")
    page.locator("#deviation-reset-button").click()
    expect(page.locator("#confirm-title")).to_have_text("Reset the deviation curve?")
    page.locator("#confirm-yes").click()
    expect(page.locator("#deviation-message")).to_contain_text(
        re.compile(r"reset by admin: \d+ samples? excluded \(compass replaced\)")
    )
    assert csp_violations(page) == []
