"""End-to-end latency: an RTK solution line entering the relay -> the MAVLink setpoint leaving the gateway.

    .venv/bin/python bench/bench_latency.py [--seconds 30] [--rate-hz 10]

Starts real processes: a zenoh router, `rtk-relay` (reading this script's TCP server like rtkrcv's tcpsvr output),
`controller` and `mavlink-gateway` (connected to this script's MAVLink server, which plays an ArduCopter in GUIDED,
armed). The script publishes a steady deck state and an engaged hover FSM state, and serves RTK lines whose north
position alternates between two values every line, so every line flips the sign of the controller's north velocity
command. The latency of a line is the time from writing it to the socket until the first SET_POSITION_TARGET_LOCAL_NED
whose vx has the new sign arrives. Prints p50, p90, p99 and max.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
from deckland.services.sim.rtklib_format import LlhSolution, format_llh
from deckland.shared import keys
from deckland.shared.codec import encode
from deckland.shared.geodesy import NedFrame
from deckland.shared.messages import DeckState, FsmState
from deckland.shared.timebase import unix_to_gpst
from deckland.shared.zenoh_config import ZenohSettings, open_session
from pymavlink.dialects.v20 import ardupilotmega as mav2

ORIGIN = NedFrame(63.45, 10.35, 45.0)
VEHICLE = "bench1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeArduCopter(threading.Thread):
    """A MAVLink 2 TCP server that says it is an armed ArduCopter in GUIDED and records setpoints."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.srv = socket.create_server(("127.0.0.1", port))
        self.stop = threading.Event()
        self.setpoints: list[tuple[float, float]] = []  # (receive time, vx)
        self.lock = threading.Lock()

    def run(self) -> None:
        self.srv.settimeout(0.5)
        while not self.stop.is_set():
            try:
                conn, _ = self.srv.accept()
            except TimeoutError:
                continue
            self._serve(conn)

    def _serve(self, conn: socket.socket) -> None:
        m = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
        m.robust_parsing = True
        conn.settimeout(0.05)
        next_hb = 0.0
        boot = time.monotonic()
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.5
                try:
                    conn.sendall(m.heartbeat_encode(mav2.MAV_TYPE_HEXAROTOR, mav2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                    217, 4, mav2.MAV_STATE_ACTIVE).pack(m))
                    conn.sendall(m.local_position_ned_encode(int((now - boot) * 1000), 0, 0, -15.0, 0, 0, 0).pack(m))
                except OSError:
                    return
            try:
                data = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            t = time.time()
            for msg in m.parse_buffer(data) or []:
                if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    with self.lock:
                        self.setpoints.append((t, msg.vx))
                elif msg.get_type() == "COMMAND_LONG":
                    conn.sendall(m.command_ack_encode(msg.command, 0, 0, 0, msg.get_srcSystem(),
                                                      msg.get_srcComponent()).pack(m))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate-hz", type=float, default=10.0, help="RTK line rate")
    args = ap.parse_args()
    zport, mport, rport = free_port(), free_port(), free_port()
    ep = f"tcp/127.0.0.1:{zport}"
    fake = FakeArduCopter(mport)
    fake.start()
    rtk_srv = socket.create_server(("127.0.0.1", rport))
    common = ["--connect", ep, "--vehicle", VEHICLE, "--log-level", "warning"]
    run = [sys.executable, "-m", "deckland", "run"]
    origin = f"{ORIGIN.lat_deg},{ORIGIN.lon_deg},{ORIGIN.height_m}"
    procs = [subprocess.Popen([*run, "router", "--listen", ep, "--log-level", "warning"], start_new_session=True)]
    time.sleep(0.5)
    procs += [subprocess.Popen(c, start_new_session=True) for c in (
        [*run, "rtk-relay", *common, "--rover", VEHICLE, "--source", f"tcpcli://127.0.0.1:{rport}", "--format", "llh",
         "--origin", origin],
        [*run, "controller", *common],
        [*run, "mavlink-gateway", *common, "--autopilot", f"tcp:127.0.0.1:{mport}"],
    )]
    sess = open_session(ZenohSettings(connect=[ep]))
    deck_pub = sess.declare_publisher(keys.platform_state())
    fsm_pub = sess.declare_publisher(keys.fsm_state(VEHICLE))
    stop = threading.Event()

    def context_publisher() -> None:
        while not stop.wait(0.04):
            now = time.time()
            deck_pub.put(encode(DeckState(
                stamp_s=now, sample_time_s=now, valid=True, north_m=1.0, east_m=0.0, down_m=0.0, vn_mps=0.0,
                ve_mps=0.0, vd_mps=0.0, down_filtered_m=0.0, mean_down_m=0.0, heave_up_m=0.0, heave_sigma_m=0.0,
                heading_rad=0.0, speed_mps=0.0, forecast_down_m=[0.0] * 25, rtk_fix="fix")))
            fsm_pub.put(encode(FsmState(
                stamp_s=now, sample_time_s=now, state="HOVER", time_in_state_s=1.0, land_requested=False,
                land_permission=False, permission_policy="predictive", retries=0, attempt=0, reason="bench",
                data_ok=True, engaged=True, height_ref_m=15.0, descent_rate_mps=0.0, use_filtered_deck=True)))

    threading.Thread(target=context_publisher, daemon=True).start()
    rtk_srv.settimeout(20)
    try:
        conn, _ = rtk_srv.accept()
    except TimeoutError:
        print("the relay never connected", file=sys.stderr)
        return 1
    sent: list[tuple[float, int]] = []  # (send time, sign of expected vx)
    period = 1.0 / args.rate_hz
    t_end = time.monotonic() + args.seconds
    k = 0
    while time.monotonic() < t_end:
        now = time.time()
        north = 0.0 if k % 2 == 0 else 2.0  # deck at 1.0 m north: expected vx sign +1 / -1
        lat, lon, h = ORIGIN.ned_to_llh(north, 0.0, -15.0)
        week, tow = unix_to_gpst(now)
        line = format_llh(LlhSolution(week=week, tow_s=tow, lat_deg=lat, lon_deg=lon, height_m=h, quality=1,
                                      num_sats=17, sdn_m=0.01, sde_m=0.01, sdu_m=0.02, sdne_m=0.0, sdeu_m=0.0,
                                      sdun_m=0.0, age_s=1.0, ratio=50.0, vn_mps=0.0))
        conn.sendall(line.encode())
        sent.append((time.time(), 1 if north < 1.0 else -1))
        k += 1
        time.sleep(period)
    stop.set()
    time.sleep(0.5)
    with fake.lock:
        sps = list(fake.setpoints)
    lat_ms = []
    j = 0
    for i, (t_sent, sign) in enumerate(sent[5:], start=5):  # skip the warm-up lines
        t_next = sent[i + 1][0] if i + 1 < len(sent) else float("inf")
        while j < len(sps) and sps[j][0] < t_sent:
            j += 1
        for t_sp, vx in sps[j:]:
            if t_sp >= t_next:
                break
            if vx * sign > 0.05:
                lat_ms.append(1000 * (t_sp - t_sent))
                break
    for p in procs:
        try:
            os.killpg(p.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
    fake.stop.set()
    sess.close()
    if not lat_ms:
        print(f"no matched setpoints ({len(sps)} setpoints received, {len(sent)} lines sent)", file=sys.stderr)
        return 1
    a = np.array(lat_ms)
    print(f"RTK line -> MAVLink setpoint latency over {len(a)} lines ({len(sent)} sent, {len(sps)} setpoints): "
          f"p50 {np.percentile(a, 50):.1f} ms, p90 {np.percentile(a, 90):.1f} ms, p99 {np.percentile(a, 99):.1f} ms, "
          f"max {a.max():.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
