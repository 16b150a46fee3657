"""The ground station driving the full SIL (``deckland sil``) in headless Chromium: Take off, Land makes the FSM
leave HOVER, Abort brings it back to HOVER. Saves screenshots during the landing as test artefacts."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("viser")
sync_api = pytest.importorskip("playwright.sync_api")

from conftest import wait_for  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]

pytestmark = [
    pytest.mark.process, pytest.mark.slow,
    pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason=f"{CHROMIUM} not installed"),
    pytest.mark.skipif(importlib.util.find_spec("deckland.sil") is None, reason="deckland sil not available"),
]


def fsm_state_text(page) -> str:
    row = page.locator("tr", has_text="FSM state").first
    return row.inner_text() if row.count() else ""


def test_sil_takeoff_land_abort_from_the_browser(procs, tmp_path_factory):
    sil = procs.deckland("sil", "--free-ports", "--quiet", "--seed", "1")
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(raw.decode(errors="replace")) for raw in iter(
        sil.stdout.readline, b"")], daemon=True).start()

    def url() -> str | None:
        if sil.poll() is not None:
            pytest.fail("deckland sil exited early:\n" + "".join(lines[-40:]))
        m = next((re.search(r"ground station: (http://\S+)", ln) for ln in lines if "ground station:" in ln), None)
        return m.group(1) if m else None

    address = wait_for(url, 60, 0.2, "the SIL to print the ground station URL")
    artefacts = Path(os.environ.get("DECKLAND_ARTEFACTS", tmp_path_factory.mktemp("artefacts")))
    artefacts.mkdir(parents=True, exist_ok=True)
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1440, "height": 900})
            deadline = time.monotonic() + 30
            while True:  # the UI process may need a moment after the URL is printed
                try:
                    page.goto(address)
                    break
                except sync_api.Error:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.5)
            page.get_by_role("button", name="Abort", exact=True).wait_for(timeout=20000)
            wait_for(lambda: re.search(r"IDLE|LANDED|HOVER", fsm_state_text(page)), 60, 0.25,
                     "the fsm's state on the page")
            if "HOVER" not in fsm_state_text(page):
                page.get_by_role("button", name="Take off", exact=True).click()
                wait_for(lambda: "HOVER" in fsm_state_text(page), 90, 0.25, "HOVER after Take off")
            time.sleep(2.0)
            page.get_by_role("button", name="Land", exact=True).click()
            wait_for(lambda: "accepted" in page.locator("#command-result").inner_text(), 10, 0.1,
                     "the land command accepted")
            wait_for(lambda: "HOVER" not in fsm_state_text(page), 10, 0.1, "the FSM to leave HOVER after Land")
            left = fsm_state_text(page)
            assert re.search(r"DESCENT|FINAL|TOUCHDOWN", left), left
            time.sleep(4.0)  # let it descend a little, then look at it
            page.screenshot(path=str(artefacts / "groundstation_sil_landing.png"))
            page.get_by_role("button", name="Abort", exact=True).click()
            wait_for(lambda: re.search(r"ABORT|HOVER", fsm_state_text(page)), 10, 0.1, "ABORT after Abort")
            wait_for(lambda: "HOVER" in fsm_state_text(page), 60, 0.25, "back in HOVER after Abort")
            page.get_by_role("tab", name="Plots").click()
            time.sleep(1.0)
            page.screenshot(path=str(artefacts / "groundstation_sil_plots.png"))
        finally:
            browser.close()
