"""The ground station in a real headless Chromium, over a real zenoh router, with small test publishers.

Each test starts ``deckland groundstation`` as a process on a free port and drives the page with Playwright."""

from __future__ import annotations

import shutil
import socket
import sys
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated

import pytest

pytest.importorskip("viser")
sync_api = pytest.importorskip("playwright.sync_api")

from conftest import free_port, wait_for  # noqa: E402
from deckland.shared import keys  # noqa: E402
from deckland.shared.codec import decode, encode  # noqa: E402
from deckland.shared.messages import CommandResult, FsmState, OperatorCommand  # noqa: E402
from deckland.shared.params import Float, Params  # noqa: E402
from deckland.shared.service import Service, ServiceContext  # noqa: E402
from deckland.shared.zenoh_config import ZenohSettings  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VEHICLE = "hexa1"

pytestmark = [pytest.mark.process,
              pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason=f"{CHROMIUM} not installed")]


@pytest.fixture(scope="module")
def browser() -> Iterator[sync_api.Browser]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(autouse=True)
def _close_pages(request) -> Iterator[None]:
    """Close each test's pages: an open page keeps rendering the 3D scene (software WebGL), and pages left open by
    earlier tests slowed the later ones past their timeouts on a 2-core machine."""
    yield
    if "browser" in request.fixturenames:
        for ctx in list(request.getfixturevalue("browser").contexts):
            ctx.close()


def start_groundstation(procs, router: str, port: int, *extra: str):
    proc = procs.deckland("groundstation", "--connect", router, "--port", str(port), "--vehicle", VEHICLE, *extra)

    def up() -> bool:
        if proc.poll() is not None:
            out = proc.stdout.read().decode(errors="replace") if proc.stdout else ""
            pytest.fail(f"groundstation exited with {proc.returncode}:\n{out}")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1) as r:
                return r.status == 200
        except OSError:
            return False

    wait_for(up, 20, 0.2, "the ground station to serve HTTP")
    return proc


@pytest.fixture
def gs(procs, zenoh_router):
    port = free_port()
    start_groundstation(procs, zenoh_router, port)
    return f"http://127.0.0.1:{port}"


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(url)
    page.get_by_role("button", name="Abort", exact=True).wait_for(timeout=30000)
    return page


class Repeater:
    """Call ``fn()`` at ``rate_hz`` in a thread until stopped (a small test publisher)."""

    def __init__(self, fn: Callable[[], None], rate_hz: float = 10.0) -> None:
        self.fn, self.period = fn, 1.0 / rate_hz
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.fn()
            self._stop.wait(self.period)

    def stop(self) -> None:
        self._stop.set()
        self._t.join(2)


def fsm_state(state: str, **kw) -> FsmState:
    now = time.time()
    base = dict(stamp_s=now, sample_time_s=now, state=state, time_in_state_s=2.0, land_requested=False,
                land_permission=False, permission_policy="thesis", retries=0, attempt=0, reason="test", data_ok=True,
                engaged=True, height_ref_m=15.0, descent_rate_mps=0.0, use_filtered_deck=True,
                horizontal_error_m=0.42, height_above_deck_m=14.9)
    base.update(kw)
    return FsmState(**base)


def collect(zsession, key: str, cls):
    got: list = []
    sub = zsession.declare_subscriber(key, lambda s: got.append(decode(s.payload.to_bytes(), cls)))
    return got, sub


# --------------------------------------------------------------------------------------------------- tests


def test_port_taken_exits_nonzero(procs, zenoh_router):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        proc = procs.deckland("groundstation", "--connect", zenoh_router, "--port", str(port))
        rc = proc.wait(30)
        out = proc.stdout.read().decode(errors="replace")
    assert rc != 0
    assert "already in use" in out and str(port) in out


def test_state_shown_land_publishes_command_and_result_shown(browser, gs, zsession):
    pub = zsession.declare_publisher(keys.fsm_state(VEHICLE))
    rep = Repeater(lambda: pub.put(encode(fsm_state("HOVER"))), 10)
    cmds, sub = collect(zsession, keys.fsm_command(VEHICLE), OperatorCommand)
    try:
        page = open_page(browser, gs)
        page2 = open_page(browser, gs)  # a second browser sees the same state
        status = page.locator("td", has_text="HOVER")
        status.first.wait_for(timeout=10000)
        page2.locator("td", has_text="HOVER").first.wait_for(timeout=10000)
        assert page.get_by_text("0.42 m").count() >= 1
        page.get_by_role("button", name="Land", exact=True).click()
        wait_for(lambda: cmds, 5, what="an OperatorCommand on fsm/command")
        assert cmds[0].command == "land" and cmds[0].source == "groundstation"
        res_pub = zsession.declare_publisher(keys.fsm_command_result(VEHICLE))
        now = time.time()
        res_pub.put(encode(CommandResult(stamp_s=now, sample_time_s=now, id=cmds[0].id, command="land",
                                         accepted=False, service="fsm", result=4, reason="deck rising too fast")))
        result = page.locator("#command-result")
        wait_for(lambda: "REJECTED" in result.inner_text(), 5, what="the rejection on the page")
        assert "deck rising too fast" in result.inner_text()
        wait_for(lambda: "REJECTED" in page2.locator("#command-result").inner_text(), 5,
                 what="the rejection on the second page")
        # Abort is always available
        assert page.get_by_role("button", name="Abort", exact=True).is_enabled()
        page.get_by_role("button", name="Abort", exact=True).click()
        wait_for(lambda: len(cmds) >= 2, 5, what="the abort command")
        assert cmds[1].command == "abort" and cmds[1].id != cmds[0].id
        # stale: the publisher stops, the state is shown as stale, not as HOVER
        rep.stop()
        wait_for(lambda: "STALE" in page.locator("td", has_text="STALE").first.inner_text()
                 if page.locator("td", has_text="STALE").count() else False, 5, what="the FSM state shown as stale")
        assert page.locator("td", has_text="HOVER").count() == 0
    finally:
        rep.stop()
        sub.undeclare()


def test_disarm_needs_confirmation(browser, gs, zsession):
    cmds, sub = collect(zsession, keys.fsm_command(VEHICLE), OperatorCommand)
    try:
        page = open_page(browser, gs)
        page.get_by_role("button", name="Disarm", exact=True).click()
        confirm = page.get_by_role("button", name="Confirm disarm")
        confirm.wait_for(timeout=5000)
        time.sleep(0.5)
        assert cmds == []
        confirm.click()
        wait_for(lambda: cmds, 5, what="the disarm command after confirmation")
        assert [c.command for c in cmds] == ["disarm"]
        page.get_by_role("button", name="Confirm disarm").wait_for(state="detached", timeout=5000)
    finally:
        sub.undeclare()


class TunedParams(Params, kw_only=True):
    kp_z: Annotated[float, Float("1/s", 0.0, 10.0, "Altitude proportional gain")] = 0.4
    hover_height_m: Annotated[float, Float("m", 4.0, 50.0, "Hover height above the deck")] = 15.0


@pytest.fixture
def tuned_service(zenoh_router):
    """A real deckland Service (shared runtime) with parameters, in this process."""
    ctx = ServiceContext(name="controller", scope=VEHICLE, vehicle=VEHICLE,
                         zenoh=ZenohSettings(mode="peer", connect=[zenoh_router]))
    svc = Service(ctx, params=TunedParams())
    t = threading.Thread(target=svc.run, args=(None, 20.0), daemon=True)
    t.start()
    try:
        yield svc
    finally:
        svc.stop()
        t.join(5)


def test_param_inputs_edit_echo_and_refusal(browser, gs, tuned_service, zsession):
    page = open_page(browser, gs)
    kp = page.get_by_label("kp_z [1/s]")
    kp.wait_for(timeout=15000)
    assert float(kp.input_value()) == pytest.approx(0.4)
    updates, sub = collect(zsession, keys.params_set(VEHICLE, "controller"), __import__(
        "deckland.shared.messages", fromlist=["ParamUpdate"]).ParamUpdate)
    try:
        kp.fill("2.5")
        page.get_by_role("button", name="Apply controller").click()
        wait_for(lambda: updates, 5, what="a ParamUpdate")
        assert updates[0].values == {"kp_z": 2.5}
        status = page.locator('.param-status[data-service="controller"]')
        wait_for(lambda: "accepted" in status.inner_text(), 5, what="accepted shown")
        assert "kp_z = 2.5" in status.inner_text()
        wait_for(lambda: tuned_service.params.kp_z == 2.5, 5, what="the service to apply it")
        # a refused value shows the service's message and the input returns to the reported value
        kp.fill("99")
        page.get_by_role("button", name="Apply controller").click()
        wait_for(lambda: "refused" in status.inner_text(), 5, what="the refusal shown")
        assert "kp_z" in status.inner_text() and "10" in status.inner_text()
        wait_for(lambda: float(kp.input_value()) == pytest.approx(2.5), 5, what="the input back at 2.5")
        assert tuned_service.params.kp_z == 2.5
        # the input shows what the service reports, also when it changes for another reason
        tuned_service._param_updates._put(
            __import__("deckland.shared.messages", fromlist=["ParamUpdate"]).ParamUpdate(
                stamp_s=time.time(), sample_time_s=time.time(), id="other", values={"kp_z": 1.25}), time.time())
        wait_for(lambda: float(kp.input_value()) == pytest.approx(1.25), 8, what="the service's own change shown")
    finally:
        sub.undeclare()


def test_service_liveliness_dead_and_back(browser, gs, zsession):
    page = open_page(browser, gs)
    token = zsession.liveliness().declare_token(keys.alive(VEHICLE, "platform-estimator"))
    row = page.locator("tr", has_text="platform-estimator (hexa1)")
    row.first.wait_for(timeout=10000)
    wait_for(lambda: "alive" in row.first.inner_text(), 5, what="alive shown")
    token.undeclare()
    t0 = time.monotonic()
    wait_for(lambda: "DEAD" in row.first.inner_text(), 2.5, 0.05, what="dead shown")
    assert time.monotonic() - t0 < 2.0
    token = zsession.liveliness().declare_token(keys.alive(VEHICLE, "platform-estimator"))
    wait_for(lambda: "alive" in row.first.inner_text(), 2.5, 0.05, what="alive again")
    token.undeclare()


def test_synthetic_scene_screenshot(browser, procs, zenoh_router, tmp_path_factory):
    """The synthetic stand-in publishes everything the SIL would; the page shows it (artefact: a screenshot)."""
    port = free_port()
    start_groundstation(procs, zenoh_router, port)
    procs.start([sys.executable, "-m", "deckland.groundstation.synthetic", "--connect", zenoh_router])
    page = open_page(browser, f"http://127.0.0.1:{port}")
    page.locator("td", has_text="GUIDED").first.wait_for(timeout=15000)
    page.locator("td", has_text="HOVER").first.wait_for(timeout=5000)
    page.get_by_text("fsm (hexa1)", exact=True).and_(page.locator(":not(td)")).click()  # forms other than the controller's start collapsed
    page.get_by_label("hover_height_m [m]").wait_for(timeout=10000)
    page.get_by_role("button", name="Land", exact=True).click()
    page.locator("td", has_text="DESCENT").first.wait_for(timeout=5000)
    assert "accepted" in page.locator("#command-result").inner_text()
    time.sleep(2)
    out = Path(tmp_path_factory.mktemp("artefacts")) / "groundstation_synthetic.png"
    page.screenshot(path=str(out))
    assert out.stat().st_size > 10000


def test_params_found_by_query_alone(browser, procs, zenoh_router, zsession):
    """A service that only answers the query (never publishes ParamState) still gets its form."""
    from deckland.shared.messages import ParamState
    from deckland.shared.params import definitions

    def answer(query) -> None:
        now = time.time()
        query.reply(keys.params(VEHICLE, "queried"), encode(ParamState(
            stamp_s=now, sample_time_s=now, service="queried", scope=VEHICLE, revision=7,
            values={"kp_z": 3.5, "hover_height_m": 15.0}, definitions=definitions(TunedParams))))

    qbl = zsession.declare_queryable(keys.params(VEHICLE, "queried"), answer)
    try:
        port = free_port()
        start_groundstation(procs, zenoh_router, port)
        page = open_page(browser, f"http://127.0.0.1:{port}")
        page.get_by_text("queried (hexa1)", exact=True).and_(page.locator(":not(td)")).click()
        kp = page.get_by_label("kp_z [1/s]")
        kp.wait_for(timeout=10000)
        assert float(kp.input_value()) == pytest.approx(3.5)
    finally:
        qbl.undeclare()


def test_logs_tab_lists_the_log_directory(browser, procs, zenoh_router, tmp_path):
    (tmp_path / "flight_0001.mcap").write_bytes(b"\x89MCAP0\r\n")
    port = free_port()
    start_groundstation(procs, zenoh_router, port, "--log-dir", str(tmp_path))
    page = open_page(browser, f"http://127.0.0.1:{port}")
    page.get_by_role("tab", name="Logs").click()
    page.get_by_role("button", name="Landing report").wait_for(timeout=10000)
    files = page.get_by_label("Log file")
    wait_for(lambda: "flight_0001.mcap" in files.input_value(), 10, 0.2, "the log file in the Logs tab")
