"""`deckland run sim` as a process: SimTruth on zenoh, MAVLink answers, GNSS lines arrive, live parameters,
SIGINT stops it with exit code 0; bad options exit 2 with a message."""

from __future__ import annotations

import os
import signal
import socket
import time
import uuid

import pytest
from conftest import free_port, wait_for
from deckland.shared import keys
from deckland.shared.codec import decode, encode
from deckland.shared.messages import ParamUpdate, ParamUpdateResult, SimTruth
from pymavlink import mavutil

pytestmark = pytest.mark.process


def _world_ready() -> None:
    from deckland.services.sim.params import SimParams
    from deckland.services.sim.world import World

    try:
        World(SimParams(), 0).step(0.005)
    except NotImplementedError:
        pytest.skip("services/sim/world.py is still a stub")


def _lines(port: int, n: int, timeout_s: float = 10.0) -> list[bytes]:
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as s:
        buf = b""
        deadline = time.monotonic() + timeout_s
        while buf.count(b"\r\n") < n and time.monotonic() < deadline:
            buf += s.recv(4096)
    return buf.split(b"\r\n")[:n]


def _connect_retry(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.2)
    pytest.fail(f"nothing listening on {port} after {timeout_s} s")


def test_sim_process_serves_truth_mavlink_gnss_and_stops_on_sigint(procs, zenoh_router, zsession):
    _world_ready()
    mav, gv, gp = free_port(), free_port(), free_port()
    truths: list[tuple[float, SimTruth]] = []
    results: list[ParamUpdateResult] = []
    subs = [
        zsession.declare_subscriber(keys.sim_truth(), lambda s: truths.append(
            (time.monotonic(), decode(s.payload.to_bytes(), SimTruth)))),
        zsession.declare_subscriber(keys.params_result("sim", "sim"), lambda s: results.append(
            decode(s.payload.to_bytes(), ParamUpdateResult))),
    ]
    try:
        p = procs.deckland("run", "sim", "--connect", zenoh_router, "--mavlink-port", str(mav),
                           "--gnss-vehicle-port", str(gv), "--gnss-platform-port", str(gp), "--seed", "3",
                           "--wind", "0", "--sea-state", "3")
        # SimTruth at 20 Hz
        wait_for(lambda: len(truths) >= 5, 30, what="SimTruth on zenoh")
        n0, t0 = len(truths), time.monotonic()
        time.sleep(2.0)
        rate = (len(truths) - n0) / (time.monotonic() - t0)
        assert 16.0 < rate < 24.0, rate
        last = truths[-1][1]
        assert last.sea_state == 3 and not last.armed and last.deck_radius_m > 0
        assert abs(last.sample_time_s - time.time()) < 2.0
        sim_dt = truths[-1][1].sim_time_s - truths[-21][1].sim_time_s
        assert sim_dt == pytest.approx(1.0, abs=0.06), "20 Hz of simulated time"
        # MAVLink
        _connect_retry(mav)
        m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{mav}", source_system=255, source_component=190)
        try:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
            assert hb is not None and (hb.type, hb.autopilot) == (13, 3)
            m.mav.command_long_send(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack is not None and (ack.command, ack.result) == (176, 0)
            wait_for(lambda: truths[-1][1].mode == "GUIDED", 3, what="GUIDED in SimTruth")
        finally:
            m.close()
        # GNSS, both rovers
        for port in (gv, gp):
            lines = _lines(port, 5)
            assert len(lines) == 5 and all(len(ln.split()) == 24 for ln in lines), lines
        # live parameters: the wind
        pub = zsession.declare_publisher(keys.params_set("sim", "sim"))
        now = time.time()
        pub.put(encode(ParamUpdate(stamp_s=now, sample_time_s=now, id=uuid.uuid4().hex, values={"wind_mps": 8.0,
                                                                                                 "wind_from_deg": 0.0})))
        wait_for(lambda: results, 5, what="ParamUpdateResult")
        assert results[-1].accepted, results[-1]
        wait_for(lambda: truths[-1][1].wind_n_mps < -6.0, 10, what="the wind (from north) in SimTruth")
        # SIGINT
        os.killpg(p.pid, signal.SIGINT)
        rc = p.wait(15)
        out = p.stdout.read().decode() if p.stdout else ""
        assert rc == 0, out[-3000:]
        assert "Traceback" not in out, out[-3000:]
    finally:
        for s in subs:
            s.undeclare()


def test_sim_bad_options_exit_2(procs):
    p = procs.deckland("run", "sim", "--connect", "tcp/127.0.0.1:1", "--sea-state", "12",
                       "--mavlink-port", str(free_port()))
    out, _ = p.communicate(timeout=30)
    assert p.returncode == 2 and b"sea_state" in out, out.decode()[-2000:]
    p = procs.deckland("run", "sim", "--connect", "tcp/127.0.0.1:1", "--rate-hz", "1")
    out, _ = p.communicate(timeout=30)
    assert p.returncode == 2 and b"rate-hz" in out, out.decode()[-2000:]


def test_sim_port_in_use_exits_2(procs):
    _world_ready()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        p = procs.deckland("run", "sim", "--connect", "tcp/127.0.0.1:1", "--mavlink-port", str(port),
                           "--gnss-vehicle-port", str(free_port()), "--gnss-platform-port", str(free_port()))
        out, _ = p.communicate(timeout=30)
    assert p.returncode == 2 and str(port).encode() in out, out.decode()[-2000:]
