"""As a person uses the pages: Debian's Chromium (headless), driven by Playwright, against the served sim station.

An operator opens the machine page, then a result, the tool's history and the
printable report (downloaded); a service engineer is refused without a login,
logs in, validates and flashes a profile. Skips when Chromium is not installed
(CI=true: fails, .ci/run installs it). With SCANHEAD_SCREENSHOTS=DIR each page
is also shot at 1280x800 (the panel PC) and 1920x1080 (docs/hmi.md).
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from tests.web.conftest import PASSWORD, TOOL, USER

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
SHOTS = os.environ.get("SCANHEAD_SCREENSHOTS")


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI") == "true":
            pytest.fail("chromium missing: .ci/run installs Debian's chromium")
        pytest.skip("Debian's chromium is not installed")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        # the flags keep a headless Chromium off the network (this machine has none beyond loopback)
        b = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run", "--disable-quic"])
        yield b
        b.close()


def shoot(page, name: str) -> None:
    if not SHOTS:
        return
    Path(SHOTS).mkdir(parents=True, exist_ok=True)
    for w, h in ((1280, 800), (1920, 1080)):
        page.set_viewport_size({"width": w, "height": h})
        page.screenshot(path=str(Path(SHOTS) / f"{name}-{w}x{h}.png"))
    page.set_viewport_size({"width": 1280, "height": 800})


def test_an_operator_finds_a_result_its_tools_history_and_its_report(served, browser, tmp_path):
    ctx = browser.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True)
    page = ctx.new_page()
    page.goto(served.url + "/")
    page.wait_for_function("document.body.dataset.state !== undefined")  # the live stream's first state
    assert page.locator("#state").inner_text().lower() in ("idle", "fault", "done", "aborted")
    assert page.locator("#link").inner_text() == "live"
    shoot(page, "machine")

    page.click("text=History")
    page.fill("input[name=tool]", TOOL)
    page.click("button:has-text('Search')")
    assert "3 scan(s)" in page.inner_text("main")
    shoot(page, "history")
    page.locator("table.history a", has_text="2025-07-02").click()
    assert page.locator("h1").inner_text().startswith(TOOL)
    assert "11.960 mm" in page.inner_text(".cards")
    shoot(page, "result")

    page.click("text=This tool's history")
    assert "2 finished scan(s)" in page.inner_text("h1")
    page.wait_for_function("document.querySelector('figure.series img').naturalWidth > 0")  # the plot loaded
    shoot(page, "tool")

    page.go_back()
    with page.expect_download() as dl:
        page.click("text=Result JSON")
    assert dl.value.suggested_filename.endswith(".json")
    page.click("text=Printable report")
    assert "Tool measurement report" in page.inner_text("h1")
    pdf = tmp_path / "report.pdf"
    page.pdf(path=str(pdf), format="A4")  # what the operator's printer gets
    assert pdf.read_bytes().startswith(b"%PDF") and pdf.stat().st_size > 10_000
    ctx.close()


def test_a_service_engineer_is_refused_without_login_then_validates_and_flashes(served, browser):
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    page = ctx.new_page()
    page.goto(served.url + "/service/profiles")
    assert page.url.endswith("/login?next=/service/profiles")
    page.fill("input[name=user]", USER)
    page.fill("input[name=password]", "not the password")
    page.click("button:has-text('Log in')")
    assert "User or password wrong" in page.inner_text("main")
    shoot(page, "login")
    page.fill("input[name=user]", USER)
    page.fill("input[name=password]", PASSWORD)
    page.click("button:has-text('Log in')")
    assert page.url.endswith("/service/profiles")

    row = page.locator("tr", has_text="families/endmill-2f-d20.toml")
    row.locator("button:has-text('Validate')").click()
    assert "valid family profile" in page.inner_text("#outcome")
    row = page.locator("tr", has_text="families/endmill-2f-d20.toml")
    row.locator("button:has-text('Flash and activate')").click()
    assert "flashed into family slot" in page.inner_text("#outcome")
    shoot(page, "service-profiles")
    page.click("text=Devices")
    assert "EMU-0001" in page.inner_text("main")
    shoot(page, "service-devices")
    page.click("button:has-text('Log out')")
    page.goto(served.url + "/service")
    assert "/login" in page.url
    ctx.close()
