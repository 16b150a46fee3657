"""`deckland run sim` as a process: SimTruth on zenoh, MAVLink answers, GNSS lines arrive, live parameters,
SIGINT stops it with exit code 0; bad options exit 2 with a message."""

from __future__ import annotations

import os
import signal
import socket
import threading
import time
import uuid

import pytest
from conftest import free_port, wait_for
from deckland.services.sim.params import SimParams
from deckland.services.sim.service import SimLoop
from deckland.shared import keys
from deckland.shared.codec import decode, encode
from deckland.shared.messages import ContactEvent, ParamUpdate, ParamUpdateResult, SimTruth
from deckland.shared.params import update
from deckland.shared.timebase import gpst_to_unix
from pymavlink import mavutil
from test_sim_mavlink import FakeWorld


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


@pytest.mark.process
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
        assert abs(last.sample_time_s - time.time()) < 0.3, "simulated time on the wall clock (speed 1)"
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
            received = time.time()
            assert len(lines) == 5 and all(len(ln.split()) == 24 for ln in lines), lines
            week, tow = int(lines[-1].split()[0]), float(lines[-1].split()[1])
            assert abs(gpst_to_unix(week, tow) - received) < 0.3, "GNSS epochs on the wall clock (GPST - 18 s)"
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


@pytest.mark.process
def test_sim_bad_options_exit_2(procs):
    p = procs.deckland("run", "sim", "--connect", "tcp/127.0.0.1:1", "--sea-state", "12",
                       "--mavlink-port", str(free_port()))
    out, _ = p.communicate(timeout=30)
    assert p.returncode == 2 and b"sea_state" in out, out.decode()[-2000:]
    p = procs.deckland("run", "sim", "--connect", "tcp/127.0.0.1:1", "--rate-hz", "1")
    out, _ = p.communicate(timeout=30)
    assert p.returncode == 2 and b"rate-hz" in out, out.decode()[-2000:]


@pytest.mark.process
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


@pytest.mark.process
def test_contact_event_is_published_and_republished(procs, zenoh_router, zsession):
    _world_ready()
    mav = free_port()
    contacts: list[tuple[float, ContactEvent]] = []
    sub = zsession.declare_subscriber(keys.sim_contact(), lambda s: contacts.append(
        (time.monotonic(), decode(s.payload.to_bytes(), ContactEvent))))
    try:
        procs.deckland("run", "sim", "--connect", zenoh_router, "--mavlink-port", str(mav), "--speed", "4",
                       "--gnss-vehicle-port", str(free_port()), "--gnss-platform-port", str(free_port()))
        _connect_retry(mav)
        m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{mav}", source_system=255, source_component=190)
        try:
            def cmd(c: int, *p: float) -> int:
                m.mav.command_long_send(1, 1, c, 0, *(list(p) + [0.0] * (7 - len(p))))
                ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3,
                                   condition=f"COMMAND_ACK.command=={c}")
                assert ack is not None, f"no ACK for {c}"
                return ack.result

            assert cmd(176, 1, 4) == 0
            assert cmd(400, 1) == 0
            assert cmd(22, 0, 0, 0, 0, 0, 0, 3.0) == 0
            up = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=20,
                              condition="GLOBAL_POSITION_INT.relative_alt>2500")
            assert up is not None, "no climb"
            assert contacts == [], "no contact while flying"
            assert cmd(176, 1, 9) == 0  # LAND
        finally:
            m.close()
        wait_for(lambda: contacts, 30, what="ContactEvent after LAND")
        wait_for(lambda: len(contacts) >= 3, 5, what="ContactEvent republished")
        first = contacts[0][1]
        assert first.outcome == "landed", first
        assert all(c.sim_time_s == first.sim_time_s for _, c in contacts), "the same first contact"
        gaps = [b[0] - a[0] for a, b in zip(contacts, contacts[1:], strict=False)]
        assert all(0.7 < g < 1.3 for g in gaps), gaps
    finally:
        sub.undeclare()


# ---------------------------------------------------------------------------------------------- SimLoop pacing


def _loop(world, **kw) -> SimLoop:
    loop = SimLoop(world, mavlink_port=0, gnss_ports={"vehicle": 0, "platform": 0}, **kw)
    loop.open()
    return loop


def _run_for(loop: SimLoop, wall_s: float) -> None:
    th = threading.Thread(target=loop.run, daemon=True)
    th.start()
    time.sleep(wall_s)
    loop.stop()
    th.join(5)
    assert not th.is_alive()
    loop.close()
    assert loop.error is None, loop.error


def test_loop_follows_the_wall_clock_times_speed():
    for speed in (1.0, 3.0):
        w = FakeWorld()
        loop = _loop(w, rate_hz=100.0, speed=speed)
        t0 = time.monotonic()
        _run_for(loop, 1.5)
        assert w.t_s == pytest.approx(speed * (time.monotonic() - t0), rel=0.1), speed
        assert loop.counters["resyncs"] == 0


class SlowWorld(FakeWorld):
    def step(self, dt: float) -> None:
        super().step(dt)
        time.sleep(0.012)  # slower than the 5 ms step


def test_loop_counts_overruns_and_resyncs():
    w = SlowWorld()
    loop = _loop(w, rate_hz=200.0)
    _run_for(loop, 1.5)
    assert loop.counters["overruns"] > 50
    assert loop.counters["resyncs"] >= 1
    assert w.t_s < 1.0  # it could not keep up
    # ... but its UNIX mapping stayed on the wall clock (speed 1): time was lost, not delayed
    assert loop.unix0 + w.t_s == pytest.approx(time.time(), abs=0.3)


def test_sim_clock_starts_when_the_loop_starts():
    w = FakeWorld()
    loop = _loop(w, rate_hz=100.0)
    time.sleep(0.6)  # opening zenoh etc. between construction and run
    th = threading.Thread(target=loop.run, daemon=True)
    th.start()
    try:
        time.sleep(0.5)
        snap, unix0 = loop.drain_truth()[-1]
        assert unix0 + snap.sim_time_s == pytest.approx(time.time(), abs=0.1)
    finally:
        loop.stop()
        th.join(5)
        loop.close()


def test_loop_applies_params_between_steps():
    w = FakeWorld()
    loop = _loop(w, rate_hz=100.0)
    th = threading.Thread(target=loop.run, daemon=True)
    th.start()
    try:
        p = update(SimParams(), {"wind_mps": 7.0, "gnss_rate_hz": 2.0, "vehicle_fix": "float"})
        loop.set_params(p)
        wait_for(lambda: w.params.wind_mps == 7.0, 2, what="params applied")
        assert loop.receivers["vehicle"].config.rate_hz == 2.0
        assert loop.receivers["vehicle"].config.fix_mode == "float"
        assert loop.receivers["platform"].config.fix_mode == "fix"
    finally:
        loop.stop()
        th.join(5)
        loop.close()


class ScriptedContactWorld(FakeWorld):
    """Heights and contacts set by the test."""

    def __init__(self) -> None:
        super().__init__()
        self.contacts: list = []
        self.on_deck = True
        self.height_m = 0.0  # feet above the deck

    def snapshot(self):
        s = super().snapshot()
        s.on_deck = self.on_deck
        s.deck_down_m = -3.0
        s.vehicle_down_m = -3.0 - self.height_m - self.params.gear_height_m
        return s


def test_contact_at_lift_off_is_not_the_landing():
    from deckland.services.sim.contact import ContactEvent as WorldContact

    w = ScriptedContactWorld()
    loop = SimLoop(w, rate_hz=100.0)

    def steps(n: int) -> None:
        for _ in range(n):
            loop.step_once()

    def touch(t: float) -> WorldContact:
        ev = WorldContact(sim_time_s=t, outcome="landed", touchdown_error_m=0.1, touchdown_rel_vz_mps=0.0,
                          deck_tilt_rad=0.0, vehicle_tilt_rad=0.0)
        w.contacts.append(ev)
        w.on_deck = True
        w.height_m = 0.0
        return ev

    steps(10)
    w.on_deck, w.height_m = False, 0.2  # lifts off, the deck rises under it
    steps(5)
    touch(1.0)
    steps(5)
    assert loop.contact is None and loop.counters["contacts_at_liftoff"] == 1
    w.on_deck, w.height_m = False, 0.3
    steps(3)
    w.height_m = 5.0  # a real flight
    steps(3)
    w.height_m = 0.01
    steps(2)
    landing = touch(2.0)
    steps(2)
    assert loop.contact is landing
    assert [c for c, _ in loop.drain_contacts()] == [landing]
    touch(3.0)  # resting on the deck: no flight ended
    steps(2)
    w.on_deck, w.height_m = False, 2.0  # a second flight
    steps(3)
    second = touch(4.0)
    steps(2)
    assert loop.contact is landing, "the first flight-ending contact stays the contact"
    assert [c for c, _ in loop.drain_contacts()] == [second], "every flight-ending contact is published once"
    assert loop.counters["contacts_at_liftoff"] == 2 and loop.counters["contacts"] == 2
