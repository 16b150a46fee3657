"""CPU share of the ground-station process while the SIL runs, with headless browsers connected.

    .venv/bin/python bench/bench_groundstation.py [--seconds 30] [--clients 1] [--synthetic] [--no-takeoff]

Starts ``deckland sil --free-ports`` (or, with --synthetic, a router + the synthetic publisher + the ground station),
connects ``--clients`` headless Chromium pages, presses Take off, then measures over ``--seconds``:
the UI process's CPU (percent of one core, user+system, children excluded), its RSS, the UI refresh rate
(from its Health counter ``ui_ticks``) and the websocket frames per second each browser receives.
Prints one line per figure. Needs /usr/bin/chromium and psutil.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import psutil

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Child:
    def __init__(self, args: list[str]) -> None:
        self.lines: list[str] = []
        self.p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.p.stdout is not None
        for raw in iter(self.p.stdout.readline, b""):
            self.lines.append(raw.decode(errors="replace"))

    def stop(self) -> None:
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGINT)
            try:
                self.p.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait(5)


def wait(pred, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.2)
    raise SystemExit(f"bench: timed out waiting for {what}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--clients", type=int, default=1)
    ap.add_argument("--synthetic", action="store_true", help="synthetic publisher instead of the SIL")
    ap.add_argument("--no-takeoff", action="store_true")
    a = ap.parse_args()
    py = sys.executable
    children: list[Child] = []
    try:
        if a.synthetic:
            router_ep = f"tcp/127.0.0.1:{free_port()}"
            ui_port = free_port()
            children.append(Child([py, "-m", "deckland", "run", "router", "--listen", router_ep]))
            time.sleep(1.0)
            children.append(Child([py, "-m", "deckland.groundstation.synthetic", "--connect", router_ep]))
            gs = Child([py, "-m", "deckland", "groundstation", "--connect", router_ep, "--port", str(ui_port)])
            children.append(gs)
            gs_pid = gs.p.pid
            url = f"http://127.0.0.1:{ui_port}"
        else:
            sil = Child([py, "-m", "deckland", "sil", "--free-ports", "--quiet", "--no-record"])
            children.append(sil)

            def found():
                text = "".join(sil.lines)
                m_url = re.search(r"ground station: (http://\S+)", text)
                m_pid = re.search(r"started groundstation \(pid (\d+)\)", text)
                return (m_url.group(1), int(m_pid.group(1))) if m_url and m_pid else None

            url, gs_pid = wait(found, 60, "the SIL to start the ground station")
            router_ep = wait(lambda: _router_endpoint(sil.p.pid), 10, "the SIL's router")
        proc = psutil.Process(gs_pid)
        health = HealthWatch(router_ep)
        from playwright.sync_api import sync_playwright

        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            frames = [0] * a.clients
            pages = []
            for i in range(a.clients):
                page = browser.new_page(viewport={"width": 1280, "height": 800})

                def on_ws(ws, i=i):
                    ws.on("framereceived", lambda _payload: frames.__setitem__(i, frames[i] + 1))

                page.on("websocket", on_ws)
                wait(lambda page=page: _try_goto(page, url), 30, "the UI to answer")
                page.get_by_role("button", name="Abort", exact=True).wait_for(timeout=20000)
                pages.append(page)
            if not a.no_takeoff:
                pages[0].get_by_role("button", name="Take off", exact=True).click()
                end = time.monotonic() + 60
                while time.monotonic() < end and "HOVER" not in _fsm_text(pages[0]):
                    pages[0].wait_for_timeout(500)
            ticks0 = health.ticks()
            f0 = list(frames)
            c0 = proc.cpu_times()
            t0 = time.monotonic()
            rss = []
            while time.monotonic() - t0 < a.seconds:
                pages[0].wait_for_timeout(1000)  # keeps Playwright's event loop (frame counting) running
                rss.append(proc.memory_info().rss)
            c1 = proc.cpu_times()
            dt = time.monotonic() - t0
            ticks1 = health.ticks()
            cpu = (c1.user + c1.system - c0.user - c0.system) / dt * 100.0
            state = _fsm_text(pages[0])
            browser.close()
        print(f"ground station pid {gs_pid}, source {'synthetic' if a.synthetic else 'deckland sil'}, "
              f"{a.clients} client(s), {dt:.1f} s, fsm at end: {state.strip()!r}")
        print(f"groundstation CPU: {cpu:.1f} % of one core ({psutil.cpu_count()} cores on this machine)")
        print(f"groundstation RSS: {max(rss) / 1e6:.0f} MB")
        if ticks0 is not None and ticks1 is not None and ticks1[0] > ticks0[0]:
            rate = (ticks1[1] - ticks0[1]) / (ticks1[0] - ticks0[0])
            print(f"UI refresh: {rate:.1f} Hz (ui_ticks in the ground station's Health)")
        for i, (x0, x1) in enumerate(zip(f0, frames, strict=True)):
            print(f"client {i}: {(x1 - x0) / dt:.1f} websocket frames/s received")
        health.close()
        return 0
    finally:
        for c in reversed(children):
            c.stop()


def _try_goto(page, url: str) -> bool:
    try:
        page.goto(url)
        return True
    except Exception:  # not serving yet
        return False


def _fsm_text(page) -> str:
    row = page.locator("tr", has_text="FSM state").first
    return row.inner_text() if row.count() else ""


def _router_endpoint(sil_pid: int) -> str | None:
    for child in psutil.Process(sil_pid).children(recursive=True):
        cmd = child.cmdline()
        if "router" in cmd and "--listen" in cmd:
            return cmd[cmd.index("--listen") + 1]
    return None


class HealthWatch:
    """The UI process counts its refreshes in Health.counters["ui_ticks"] (1 Hz heartbeat)."""

    def __init__(self, router_ep: str) -> None:
        from deckland.shared import keys
        from deckland.shared.codec import decode
        from deckland.shared.messages import Health
        from deckland.shared.zenoh_config import ZenohSettings, open_session

        self._last: tuple[float, int] | None = None
        self._session = open_session(ZenohSettings(mode="peer", connect=[router_ep]))

        def on(sample) -> None:
            h = decode(sample.payload.to_bytes(), Health)
            self._last = (h.stamp_s, int(h.counters.get("ui_ticks", 0)))

        self._sub = self._session.declare_subscriber(keys.health(keys.GROUND, "groundstation"), on)

    def ticks(self) -> tuple[float, int] | None:
        return self._last

    def close(self) -> None:
        self._session.close()


if __name__ == "__main__":
    sys.exit(main())
