"""Faults in the real SIL (every service its own process, zenoh, MAVLink over TCP): the representative subset of
the lockstep campaign (tests/test_faults.py). The controller is killed (SIGKILL) in FINAL: the FSM sees its
liveliness token go and goes FAILSAFE, the gateway climbs the vehicle straight up (the controller's commands stopped
low over the deck), the launcher restarts the controller after its backoff (counted in report.json), and the landing
does not go on by itself: the scripted run ends `aborted` in HOVER, waiting for a new land command."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from conftest import free_port, wait_for
from deckland.shared import keys
from deckland.shared.codec import decode
from deckland.shared.messages import FsmState, Health, SimTruth
from deckland.shared.zenoh_config import ZenohSettings, open_session

pytestmark = [pytest.mark.process, pytest.mark.slow]
#: the gateway's reaction to the controller's token going (its 50 Hz loop) and the emulated ArduCopter's start of
#: braking (measured 0.2 s; waiting for the last command to go stale would add command_timeout_s, 0.5 s), then its
#: vertical acceleration limit (WPNAV_ACCEL_Z 1 m/s^2, services/sim/autopilot.py)
REACT_S = 0.3
VERTICAL_ACCEL_MPS2 = 1.0


def test_controller_killed_in_final_climbs_restarts_and_waits_for_a_new_land(tmp_path: Path):
    ports = {n: free_port() for n in ("router", "mavlink", "gnss-vehicle", "gnss-platform", "ui")}
    report = tmp_path / "report.json"
    cmd = [sys.executable, "-m", "deckland", "sil", "--headless", "--no-record", "--quiet", "--land-after", "5",
           "--until-landed", "--timeout", "240", "--seed", "3", "--wind", "4", "--sea-state", "3",
           "--report", str(report), "--log-dir", str(tmp_path / "logs"),
           *(x for n, p in ports.items() for x in (f"--{n}-port", str(p)))]
    sil = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    out: list[str] = []
    threading.Thread(target=lambda: out.extend(sil.stdout or []), daemon=True).start()
    session = open_session(ZenohSettings(connect=[f"tcp/127.0.0.1:{ports['router']}"]))
    seen: dict = {"fsm": None, "truth": None, "pid": None, "states": []}
    lock = threading.Lock()

    def on_fsm(s):
        m = decode(s.payload.to_bytes(), FsmState)
        with lock:
            seen["fsm"] = m
            if not seen["states"] or seen["states"][-1] != m.state:
                seen["states"].append(m.state)

    def on_truth(s):
        t = decode(s.payload.to_bytes(), SimTruth)
        with lock:
            seen["truth"] = t
            if seen.get("killed_at") is not None:
                h = t.deck_down_m - t.vehicle_down_m
                up = -t.vehicle_down_m  # the vehicle's own altitude: the heaving deck does not move it
                seen["min_up"] = min(seen.get("min_up", up), up)
                if h >= 4.0 and seen.get("back_s") is None:
                    seen["back_s"] = t.sim_time_s - seen["killed_at"]

    def on_health(s):
        h = decode(s.payload.to_bytes(), Health)
        with lock:
            seen["pid"] = h.pid

    subs = [session.declare_subscriber(keys.fsm_state("hexa1"), on_fsm),
            session.declare_subscriber(keys.sim_truth(), on_truth),
            session.declare_subscriber(keys.health("hexa1", "controller"), on_health)]
    try:
        wait_for(lambda: seen["fsm"] is not None and seen["fsm"].state == "FINAL", 200, what="FINAL")
        with lock:
            pid, t = seen["pid"], seen["truth"]
            seen["h0"] = t.deck_down_m - t.vehicle_down_m
            seen["up0"] = -t.vehicle_down_m
            seen["vd0"] = max(0.0, t.vehicle_vd_mps)
            seen["killed_at"] = t.sim_time_s
        os.kill(pid, signal.SIGKILL)
        sil.wait(240)
        rep = json.loads(report.read_text())
    finally:
        for s in subs:
            s.undeclare()
        session.close()
        if sil.poll() is None:
            os.killpg(sil.pid, signal.SIGINT)
            sil.wait(30)
    log = "".join(out)[-3000:]
    assert rep["outcome"] == "aborted", (rep["outcome"], rep["detail"], log)
    assert rep["restarts"].get("controller") == 1, rep["restarts"]
    assert "FAILSAFE" in seen["states"][seen["states"].index("FINAL"):], seen["states"]
    assert "TOUCHDOWN" not in seen["states"][seen["states"].index("FINAL"):]  # no landing without a new command
    # The vehicle itself (the heaving deck does not move it) sinks no more than it takes to stop its descent:
    # the gateway reacts when the controller's token goes and the autopilot answers within REACT_S, then brakes at
    # the vertical limit; 0.25 m for the real-time jitter of a loaded machine.
    vd0 = seen["vd0"]
    allowed = vd0 * REACT_S + vd0 * vd0 / (2.0 * VERTICAL_ACCEL_MPS2) + 0.25
    sink = seen["up0"] - seen["min_up"]
    print(f"controller killed in FINAL at {vd0:.2f} m/s down: sank {sink:.2f} m (allowed {allowed:.2f} m)")
    assert sink <= allowed, (seen["up0"], seen["min_up"], vd0, allowed)
    assert seen["back_s"] is not None and seen["back_s"] < 15.0, seen
