"""The ground station against the real SIL, in a real headless Chromium (Debian's chromium through Playwright).

One SIL for the whole module: the processes of ``deckland sil --free-ports --quiet --no-record --wind 6 --wind-dir 90``
(router, sim, RTK relays, platform estimator, controller, fsm, MAVLink gateway, ground station, each its own OS
process), started through ``deckland.sil.Launcher`` in this process. Not through ``deckland sil``'s own main loop:
that loop stops the whole SIL as soon as any service exits, and one test here kills a service on purpose.

The tests run in file order against that one SIL:
1. the page loads and shows every service alive;
2. a controller gain edited in the Tuning panel is applied by the real controller (its ParamState on zenoh carries
   it, the page shows what the controller reports); an out-of-range value is refused with the controller's message;
3. a killed service (the controller, SIGKILL) is shown DEAD within 2 s; a replacement process with the same command
   line is shown alive again;
4. Take off, Land leaves HOVER and descends, Abort returns to HOVER: asserted on the page and on zenoh (FsmState,
   SimTruth); a screenshot during the landing is saved as an artefact (pytest tmp dir or $DECKLAND_ARTEFACTS).
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("viser")
psutil = pytest.importorskip("psutil")
sync_api = pytest.importorskip("playwright.sync_api")

from conftest import Procs, wait_for  # noqa: E402
from deckland.shared import keys  # noqa: E402
from deckland.shared.codec import decode  # noqa: E402
from deckland.shared.messages import FsmState, ParamState, SimTruth  # noqa: E402
from deckland.shared.zenoh_config import ZenohSettings, open_session  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VEHICLE = "hexa1"
SIL_ARGS = ["--free-ports", "--quiet", "--no-record", "--seed", "1", "--wind", "6", "--wind-dir", "90"]

pytestmark = [
    pytest.mark.process, pytest.mark.slow,
    pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason=f"{CHROMIUM} not installed"),
    pytest.mark.skipif(importlib.util.find_spec("deckland.sil") is None, reason="deckland sil not available"),
]


@dataclass
class Zenoh:
    """What the test hears on zenoh, beside the page."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    fsm: list[FsmState] = field(default_factory=list)
    truth: SimTruth | None = None
    params: dict[str, ParamState] = field(default_factory=dict)

    def last_fsm(self) -> FsmState | None:
        with self.lock:
            return self.fsm[-1] if self.fsm else None


@dataclass
class Sil:
    launcher: Any
    log_dir: Path
    url: str
    router: str
    zenoh: Zenoh
    extra: Procs  # processes the tests start themselves (a replacement service)

    def child_pid(self, service: str) -> int:
        """The pid of the live process running ``deckland run <service>`` under the launcher (psutil)."""
        me = psutil.Process()
        for p in me.children(recursive=True):
            try:
                cmd = p.cmdline()
            except psutil.Error:
                continue
            if "run" in cmd and cmd[cmd.index("run") + 1:cmd.index("run") + 2] == [service] and p.is_running() \
                    and p.status() != psutil.STATUS_ZOMBIE:
                return p.pid
        raise LookupError(f"no process runs `deckland run {service}`")


@pytest.fixture(scope="module")
def sil(tmp_path_factory) -> Iterator[Sil]:
    from deckland.sil import Launcher, build_parser

    log_dir = tmp_path_factory.mktemp("sil_logs")  # each service's log lines: DIR/<service>.log
    launcher = Launcher(build_parser().parse_args([*SIL_ARGS, "--log-dir", str(log_dir)]))
    extra = Procs()
    session = None
    try:
        launcher.start()
        router = f"tcp/127.0.0.1:{launcher.ports.router}"
        z = Zenoh()
        session = open_session(ZenohSettings(mode="peer", connect=[router], multicast=False))

        def on_fsm(s: Any) -> None:
            m = decode(s.payload.to_bytes(), FsmState)
            with z.lock:
                z.fsm.append(m)

        def on_truth(s: Any) -> None:
            z.truth = decode(s.payload.to_bytes(), SimTruth)

        def on_params(s: Any) -> None:
            m = decode(s.payload.to_bytes(), ParamState)
            with z.lock:
                z.params[m.service] = m

        subs = [session.declare_subscriber(keys.fsm_state(VEHICLE), on_fsm),
                session.declare_subscriber(keys.sim_truth(), on_truth),
                session.declare_subscriber(keys.ALL_PARAMS, on_params)]
        yield Sil(launcher, log_dir, f"http://127.0.0.1:{launcher.ports.ui}", router, z, extra)
        for s in subs:
            s.undeclare()
    finally:
        if session is not None:
            session.close()
        extra.stop_all()
        launcher.stop()
        left = [c.name for c in launcher.children if c.proc is not None and c.proc.poll() is None]
        assert not left, f"SIL services still running after stop: {left}"


@pytest.fixture(scope="module")
def page(sil: Sil) -> Iterator[Any]:
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            pg = browser.new_page(viewport={"width": 1440, "height": 900})
            deadline = time.monotonic() + 30
            while True:  # the UI process needs a moment to bind its port
                try:
                    pg.goto(sil.url)
                    break
                except sync_api.Error:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.5)
            pg.get_by_role("button", name="Abort", exact=True).wait_for(timeout=30000)
            yield pg
        finally:
            browser.close()


@pytest.fixture(scope="module")
def artefacts(tmp_path_factory) -> Path:
    out = Path(os.environ.get("DECKLAND_ARTEFACTS") or tmp_path_factory.mktemp("artefacts"))
    out.mkdir(parents=True, exist_ok=True)
    return out


def status_value(page, label: str) -> str:
    row = page.locator("tr", has_text=label).first
    return row.inner_text() if row.count() else ""


def service_row(page, service: str) -> Any:
    return page.locator("tr", has_text=f"{service} ({VEHICLE})").first


def plot_value_under_cursor(page, k: int, series: str, at: float = 0.8) -> float | None:
    """Hover chart ``k`` at ``at`` of its width; the value uPlot's legend shows for ``series`` (None for "--")."""
    from playwright.sync_api import Error as PlaywrightError

    chart = page.locator(".u-over").nth(k)
    try:
        chart.scroll_into_view_if_needed()
        box = chart.bounding_box()
        if box is None:
            return None
        page.mouse.move(box["x"] + box["width"] * at, box["y"] + box["height"] / 2)
        page.wait_for_timeout(150)
        legend = page.locator(".u-legend").nth(k)
        row = legend.locator("tr", has_text=series).first
        text = row.locator(".u-value").inner_text() if row.count() else "--"
    except PlaywrightError as e:
        # the ground station re-renders its charts: the element found may be gone by the time it is hovered
        if "not attached" not in str(e):
            raise
        return None
    try:
        return float(text)
    except ValueError:
        return None


SERVICES = ("controller", "fsm", "mavlink-gateway", "platform-estimator", "sim", "router", "rtk-relay")


# --------------------------------------------------------------------------------------------------- tests


def test_page_loads_with_every_service_alive(sil, page):
    for name in SERVICES:
        row = page.locator("tr", has_text=f"{name} (")
        wait_for(lambda row=row: row.count() and "alive" in row.first.inner_text(), 30, 0.2, f"{name} alive")
    wait_for(lambda: re.search(r"IDLE|LANDED|HOVER", status_value(page, "FSM state")), 60, 0.25,
             "the fsm's state on the page")


def test_gain_edited_in_the_page_is_applied_by_the_controller(sil, page):
    z = sil.zenoh
    kp = page.get_by_label("kp_alt [1/s]")
    kp.wait_for(timeout=20000)
    before = float(kp.input_value())
    wait_for(lambda: "controller" in z.params, 10, 0.1, "the controller's ParamState on zenoh")
    assert z.params["controller"].values["kp_alt"] == pytest.approx(before)
    new = round(before + 0.35, 4)
    status = page.locator('.param-status[data-service="controller"]')
    try:
        kp.fill(str(new))
        kp.press("Tab")  # viser sends the number when the input changes
        page.get_by_role("button", name="Apply controller").click()
        # (a) the controller process reports the new value on zenoh
        wait_for(lambda: z.params["controller"].values.get("kp_alt") == pytest.approx(new), 10, 0.1,
                 "the controller's ParamState with the new kp_alt")
        # (b) the page shows what the controller reports
        wait_for(lambda: "accepted" in status.inner_text(), 10, 0.1, "accepted on the page")
        assert f"kp_alt = {new:g}" in status.inner_text()
        assert float(kp.input_value()) == pytest.approx(new)
        # an out-of-range value is refused with the controller's message; the input returns to the value in force
        kp.fill("99")
        kp.press("Tab")
        page.get_by_role("button", name="Apply controller").click()
        wait_for(lambda: "refused" in status.inner_text(), 10, 0.1, "the refusal on the page")
        text = status.inner_text()
        assert "kp_alt" in text and "99" in text and "[0.0, 10.0]" in text and "1/s" in text, text
        wait_for(lambda: float(kp.input_value()) == pytest.approx(new), 10, 0.1, "the input back at the value in force")
        time.sleep(0.5)
        assert z.params["controller"].values["kp_alt"] == pytest.approx(new)
    finally:  # the landing test flies with the default gain
        kp.fill(str(before))
        kp.press("Tab")
        page.get_by_role("button", name="Apply controller").click()
        wait_for(lambda: z.params["controller"].values.get("kp_alt") == pytest.approx(before), 10, 0.1,
                 "kp_alt restored")


def test_killed_service_shown_dead_within_2s_and_its_restart_alive(sil, page):
    pid = sil.child_pid("controller")
    cmdline = psutil.Process(pid).cmdline()
    assert "--connect" in cmdline and cmdline[cmdline.index("--connect") + 1] == sil.router
    row = service_row(page, "controller")
    wait_for(lambda: "alive" in row.inner_text(), 10, 0.1, "controller alive before the kill")
    os.kill(pid, signal.SIGKILL)
    t_kill = time.monotonic()
    wait_for(lambda: "DEAD" in row.inner_text(), 2.0, 0.05, "the controller shown DEAD within 2 s of the kill")
    dead_after_s = time.monotonic() - t_kill
    assert dead_after_s < 2.0
    # its tuning form is hidden while it is dead
    wait_for(lambda: not page.get_by_role("button", name="Apply controller").is_visible(), 5, 0.1,
             "the controller's form hidden")
    replacement = sil.extra.start(cmdline, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t_start = time.monotonic()
    wait_for(lambda: "alive" in row.inner_text() and "DEAD" not in row.inner_text(), 20, 0.1,
             "the replacement controller shown alive")
    assert replacement.poll() is None
    page.get_by_role("button", name="Apply controller").wait_for(timeout=10000)
    print(f"controller shown DEAD {dead_after_s:.2f} s after SIGKILL; replacement alive after "
          f"{time.monotonic() - t_start:.2f} s")


def test_takeoff_land_abort_from_the_browser(sil, page, artefacts):
    z = sil.zenoh
    wait_for(lambda: (f := z.last_fsm()) is not None and f.data_ok, 60, 0.25, "FSM data_ok on zenoh")
    if "HOVER" not in status_value(page, "FSM state"):
        page.get_by_role("button", name="Take off", exact=True).click()
        wait_for(lambda: "accepted" in page.locator("#command-result").inner_text(), 10, 0.1, "takeoff accepted")
    wait_for(lambda: "HOVER" in status_value(page, "FSM state"), 120, 0.25, "HOVER after Take off (page)")
    wait_for(lambda: (f := z.last_fsm()) and f.state == "HOVER" and abs(f.height_above_deck_m - 15.0) < 2.0, 60, 0.25,
             "HOVER near 15 m above the deck (zenoh)")
    h_hover = z.last_fsm().height_above_deck_m
    # On a loaded 2-core machine a data dropout can end a descent (DESCENT -> FAILSAFE "deck estimate not valid",
    # then HOVER): that attempt is recorded and Land pressed again, at most 3 times.
    interrupted: list[str] = []
    for _attempt in range(3):
        wait_for(lambda: "HOVER" in status_value(page, "FSM state"), 60, 0.25, "HOVER before Land (page)")
        page.get_by_role("button", name="Land", exact=True).click()
        wait_for(lambda: "land: accepted" in page.locator("#command-result").inner_text(), 10, 0.1,
                 "the land command accepted")
        wait_for(lambda: "HOVER" not in status_value(page, "FSM state"), 10, 0.1, "the page to leave HOVER after Land")
        assert re.search(r"DESCENT|FINAL|TOUCHDOWN", status_value(page, "FSM state")), status_value(page, "FSM state")
        f = z.last_fsm()
        assert f.state in ("DESCENT", "FINAL", "TOUCHDOWN") and f.land_requested, f
        # descending: the vehicle comes down 1.5 m (fsm on zenoh, sim truth), unless the fsm leaves the descent
        wait_for(lambda: (f := z.last_fsm()).height_above_deck_m < h_hover - 1.5
                 or f.state not in ("DESCENT", "FINAL", "TOUCHDOWN"), 30, 0.2, "the vehicle 1.5 m lower (zenoh)")
        f = z.last_fsm()
        if f.state in ("DESCENT", "FINAL", "TOUCHDOWN"):
            break
        interrupted.append(f"{f.state}: {f.reason}")
        print("landing attempt interrupted:", interrupted[-1])
    else:
        pytest.fail(f"no descent of 1.5 m in 3 attempts: {interrupted}")
    assert z.truth is not None and z.truth.vehicle_vd_mps > 0.1, z.truth
    page_h = float(re.search(r"([-\d.]+) m", status_value(page, "Height above deck")).group(1))
    assert page_h < h_hover - 1.0
    # the sim reports its wind (6 m/s from the east, with gusts), which the scene's wind label shows (the label is
    # drawn in WebGL, not in the DOM: look at the screenshot; tests/test_groundstation.py checks its text)
    truth = z.truth
    wind = (truth.wind_n_mps ** 2 + truth.wind_e_mps ** 2) ** 0.5
    assert 2.0 < wind < 12.0 and truth.wind_e_mps < 0, truth
    close = page.locator(".mantine-Notification-closeButton")  # the "software WebGL" notice hides the scene
    if close.count():
        close.first.click()
    shot = artefacts / "groundstation_sil_landing.png"
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 20000
    page.get_by_role("button", name="Abort", exact=True).click()
    wait_for(lambda: re.search(r"ABORT|HOVER", status_value(page, "FSM state")), 10, 0.1, "ABORT after Abort (page)")
    wait_for(lambda: (f := z.last_fsm()) and f.state in ("ABORT", "HOVER") and not f.land_requested, 10, 0.1,
             "ABORT or HOVER, land not requested (zenoh)")
    wait_for(lambda: "HOVER" in status_value(page, "FSM state"), 60, 0.25, "back in HOVER after Abort (page)")
    with z.lock:
        states = [m.state for m in z.fsm]
    assert z.last_fsm().state == "HOVER"
    seq = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    i = max(k for k, s in enumerate(seq) if s in ("DESCENT", "FINAL"))
    assert "HOVER" in seq[i:], seq
    page.get_by_role("tab", name="Plots").click()
    # each chart has data: hovering it makes uPlot's legend show the values under the cursor (not "--")
    charts = page.locator(".u-over")
    wait_for(lambda: charts.count() == 4, 10, 0.2, "the four charts")
    for k, series in enumerate(("horizontal error", "height above deck", "vn", "state")):
        wait_for(lambda k=k, series=series: plot_value_under_cursor(page, k, series) is not None, 15, 0.5,
                 f"data in chart {k} ({series})")
    states = wait_for(lambda: plot_value_under_cursor(page, 3, "state", at=0.95), 15, 0.5, "the state chart's value")
    assert states == pytest.approx(2.0), states  # HOVER is state 2, named on the axis
    page.screenshot(path=str(artefacts / "groundstation_sil_plots.png"))
    page.get_by_role("tab", name="Tuning").click()
