"""The simulator's MAVLink server over a real TCP socket, spoken to with pymavlink like a GCS would.

Protocol tests run against a small kinematic fake of the World (so they test only the server); behaviour tests
(takeoff, GUIDED-only setpoints, GUID_TIMEOUT) run against the real World and its ArduCopter emulation.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import threading
import time

import pytest
from deckland.services.sim.params import SimParams
from deckland.services.sim.service import SimLoop
from deckland.services.sim.world import Snapshot
from deckland.shared.geodesy import NedFrame
from pymavlink import mavutil

GUIDED, STABILIZE, LOITER, LAND, BRAKE = 4, 0, 5, 9, 17


# ---------------------------------------------------------------------------------------------- fake world


class FakeAutopilot:
    """Just enough of ArduCopterModel for protocol tests: modes, arming, takeoff, velocity in GUIDED."""

    def __init__(self) -> None:
        self.custom_mode = STABILIZE
        self.armed = False
        self.time_boot_ms = 0
        self.vel_target = (0.0, 0.0, 0.0)
        self.last_sp_ms = -1e9
        self.texts: list[tuple[int, str]] = []
        self.setpoints = 0

    def arm(self, arm: bool, force: bool = False) -> tuple[int, str | None]:
        self.armed = arm
        self.texts.append((6, "Arming motors" if arm else "Disarming motors"))
        return 0, None

    def takeoff(self, altitude_m: float) -> tuple[int, str | None]:
        if not self.armed or self.custom_mode != GUIDED:
            return 4, None
        self.vel_target = (0.0, 0.0, -2.0)
        self.last_sp_ms = self.time_boot_ms
        return 0, None

    def set_mode(self, custom_mode: int) -> tuple[int, str | None]:
        if custom_mode not in (STABILIZE, GUIDED, LOITER, 6, LAND, BRAKE):
            return 4, None
        self.custom_mode = custom_mode
        return 0, None

    def set_position_target_local_ned(self, frame, type_mask, x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate):
        self.setpoints += 1
        if self.custom_mode == GUIDED:
            self.vel_target = (vx, vy, vz)
            self.last_sp_ms = self.time_boot_ms

    def landed_state(self) -> int:
        return 2 if self.armed else 1

    def base_mode(self) -> int:
        return 217 if self.armed else 89

    def system_status(self) -> int:
        return 4 if self.armed else 3

    def position_target(self) -> dict | None:
        vx, vy, vz = self.vel_target
        return {"coordinate_frame": 1, "type_mask": 3527, "vx": vx, "vy": vy, "vz": vz}

    def pop_statustexts(self) -> list[tuple[int, str]]:
        out, self.texts = self.texts, []
        return out


class FakeWorld:
    def __init__(self, params: SimParams | None = None, seed: int = 0) -> None:
        self.params = params or SimParams()
        self.frame = NedFrame(self.params.origin_lat_deg, self.params.origin_lon_deg, self.params.origin_height_m)
        self.autopilot = FakeAutopilot()
        self.t_s = 0.0
        self.pos = [0.0, 0.0, 0.0]
        self.contact = None

    def set_params(self, p: SimParams) -> None:
        self.params = p

    def step(self, dt: float) -> None:
        ap = self.autopilot
        self.t_s += dt
        ap.time_boot_ms = int(round(self.t_s * 1000))
        if ap.time_boot_ms - ap.last_sp_ms > 3000:
            ap.vel_target = (0.0, 0.0, 0.0)
        for i in range(3):
            self.pos[i] += ap.vel_target[i] * dt

    def antenna_truth(self, rover: str):
        return (*self.pos, *self.autopilot.vel_target)

    def snapshot(self) -> Snapshot:
        names = [f.name for f in dataclasses.fields(Snapshot)]
        vals: dict = dict.fromkeys(names, 0.0)
        ap = self.autopilot
        lat, lon, h = self.frame.ned_to_llh(*self.pos)
        vals.update(sim_time_s=self.t_s, sea_state=0, armed=ap.armed, mode="GUIDED", on_deck=False,
                    custom_mode=ap.custom_mode, time_boot_ms=ap.time_boot_ms, landed_state=ap.landed_state(),
                    base_mode=ap.base_mode(), system_status=ap.system_status(),
                    ap_north_m=self.pos[0], ap_east_m=self.pos[1], ap_down_m=self.pos[2],
                    ap_vn_mps=ap.vel_target[0], ap_ve_mps=ap.vel_target[1], ap_vd_mps=ap.vel_target[2],
                    vehicle_lat_deg=lat, vehicle_lon_deg=lon, vehicle_height_m=h, vehicle_alt_amsl_m=h - 41.0,
                    relative_alt_m=-self.pos[2], heading_deg=0.0, home_lat_deg=self.frame.lat_deg,
                    home_lon_deg=self.frame.lon_deg, home_height_m=self.frame.height_m, home_alt_amsl_m=4.0,
                    ekf_origin_lat_deg=self.frame.lat_deg, ekf_origin_lon_deg=self.frame.lon_deg,
                    ekf_origin_height_m=self.frame.height_m, battery_voltage_v=16.2, battery_current_a=0.5,
                    battery_remaining_pct=100.0, deck_radius_m=1.5)
        return Snapshot(**vals)


# ---------------------------------------------------------------------------------------------- harness


class Running:
    """A SimLoop on free ports in a thread; always stopped by the fixture."""

    def __init__(self, world, speed: float = 1.0) -> None:
        self.world = world
        self.loop = SimLoop(world, mavlink_port=0, gnss_ports={"vehicle": 0, "platform": 0}, rate_hz=200.0,
                            speed=speed)
        self.loop.open()
        self.thread = threading.Thread(target=self.loop.run, daemon=True)
        self.thread.start()
        self.conns: list = []

    @property
    def port(self) -> int:
        return self.loop.mavlink.port

    def connect(self, sysid: int = 255, compid: int = 190):
        m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.port}", source_system=sysid,
                                       source_component=compid, dialect="ardupilotmega")
        self.conns.append(m)
        return m

    def close(self) -> None:
        for m in self.conns:
            m.close()
        self.loop.stop()
        self.thread.join(5)
        assert not self.thread.is_alive()
        self.loop.close()
        assert self.loop.error is None, self.loop.error


@pytest.fixture
def fake_sim():
    r = Running(FakeWorld())
    try:
        yield r
    finally:
        r.close()


def real_world():
    from deckland.services.sim.world import World

    w = World(SimParams(), seed=1)
    try:
        w.step(0.005)
        w.snapshot()
    except NotImplementedError:
        pytest.skip("services/sim/world.py is still a stub")
    return w


@pytest.fixture
def real_sim():
    r = Running(real_world(), speed=3.0)  # simulated time runs 3x faster; checks use time_boot_ms
    try:
        yield r
    finally:
        r.close()


def recv(m, mtype: str, timeout_s: float = 3.0, cond=lambda msg: True):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = m.recv_match(type=mtype, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if msg is not None and cond(msg):
            return msg
    pytest.fail(f"no {mtype} within {timeout_s} s")


def command(m, cmd: int, *params: float, timeout_s: float = 2.0):
    """Send a COMMAND_LONG; return (ACK, seconds until it arrived)."""
    p = list(params) + [0.0] * (7 - len(params))
    t0 = time.monotonic()
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    ack = recv(m, "COMMAND_ACK", timeout_s, cond=lambda a: a.command == cmd)
    return ack, time.monotonic() - t0


def set_mode(m, mode: int):
    return command(m, 176, 1, mode)[0]


def velocity(m, vx: float, vy: float, vz: float, target_system: int = 1) -> None:
    m.mav.set_position_target_local_ned_send(0, target_system, 1, 1, 3527, 0, 0, 0, vx, vy, vz, 0, 0, 0, 0, 0)


def position(m, timeout_s: float = 2.0):
    """The newest LOCAL_POSITION_NED (pymavlink's socket buffer holds older ones)."""
    last = None
    while (msg := m.recv_match(type="LOCAL_POSITION_NED", blocking=False)) is not None:
        last = msg
    fresh = recv(m, "LOCAL_POSITION_NED", timeout_s)
    return fresh if fresh is not None else last


# ---------------------------------------------------------------------------------------------- protocol


def test_heartbeat_fields(fake_sim):
    m = fake_sim.connect()
    hb = recv(m, "HEARTBEAT")
    assert (hb.type, hb.autopilot) == (13, 3)
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.base_mode == 89 and hb.custom_mode == STABILIZE
    assert hb.get_header().mlen > 0 and m.WIRE_PROTOCOL_VERSION == "2.0"
    assert m.mavlink20()


def test_mode_change_and_arm_ack(fake_sim):
    m = fake_sim.connect()
    recv(m, "HEARTBEAT")
    m.mav.heartbeat_send(6, 8, 0, 0, 4)
    ack, latency = command(m, 176, 1, GUIDED)
    assert (ack.result, ack.progress, ack.result_param2) == (0, 0, 0)
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert latency < 0.1
    recv(m, "HEARTBEAT", cond=lambda h: h.custom_mode == GUIDED)
    ack, _ = command(m, 400, 1)
    assert ack.result == 0
    txt = recv(m, "STATUSTEXT", cond=lambda s: "Arming motors" in s.text)
    assert txt.severity == 6
    recv(m, "HEARTBEAT", cond=lambda h: h.base_mode == 217)
    # SET_MODE message: acknowledged with command 11, like ArduPilot
    m.mav.set_mode_send(1, 1, LOITER)
    ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == 11)
    assert ack.result == 0
    recv(m, "HEARTBEAT", cond=lambda h: h.custom_mode == LOITER)


def test_unknown_command_is_unsupported(fake_sim):
    m = fake_sim.connect()
    ack, _ = command(m, 31337)
    assert ack.result == 3
    ack, _ = command(m, 400, 5)  # arm param1 neither 0 nor 1
    assert ack.result == 3
    ack, _ = command(m, 176, 0, GUIDED)  # no custom-mode flag
    assert ack.result == 2
    nan = float("nan")
    ack, _ = command(m, 176, 1, nan)  # malformed values are refused, not fatal
    assert ack.result == 2
    ack, _ = command(m, 511, nan, nan)
    assert ack.result == 2
    ack, _ = command(m, 400, 1, nan)
    assert ack.result == 0


def test_set_message_interval_changes_rate(fake_sim):
    m = fake_sim.connect()

    def rate(mtype: str, window_s: float = 1.0) -> float:
        m.recv_match(type=mtype, blocking=True, timeout=1.0)
        t = []
        t_end = time.monotonic() + window_s
        while time.monotonic() < t_end:
            msg = m.recv_match(type=mtype, blocking=True, timeout=0.2)
            if msg is not None:
                t.append(msg.time_boot_ms)
        return (len(t) - 1) / ((t[-1] - t[0]) / 1000.0) if len(t) > 2 else 0.0

    assert rate("LOCAL_POSITION_NED") == pytest.approx(4.0, rel=0.2)
    ack, _ = command(m, 511, 32, 20000)  # 50 Hz
    assert ack.result == 0
    assert rate("LOCAL_POSITION_NED") == pytest.approx(50.0, rel=0.1)
    ack, _ = command(m, 511, 32, -1)  # disable
    assert ack.result == 0
    time.sleep(0.2)
    while m.recv_match(type="LOCAL_POSITION_NED", blocking=False) is not None:
        pass
    assert m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.6) is None
    ack, _ = command(m, 511, 32, 0)  # back to the default
    assert rate("LOCAL_POSITION_NED") == pytest.approx(4.0, rel=0.2)
    ack, _ = command(m, 511, 99999, 1000)  # not a message this vehicle sends
    assert ack.result == 4
    # REQUEST_MESSAGE: one HOME_POSITION
    ack, _ = command(m, 512, 242)
    assert ack.result == 0
    home = recv(m, "HOME_POSITION")
    assert home.latitude == round(SimParams().origin_lat_deg * 1e7)


def test_streams_carry_the_state(fake_sim):
    m = fake_sim.connect()
    for t in ("ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS", "EXTENDED_SYS_STATE", "POSITION_TARGET_LOCAL_NED"):
        recv(m, t)
    g = recv(m, "GLOBAL_POSITION_INT")
    assert g.lat == pytest.approx(SimParams().origin_lat_deg * 1e7, abs=2)
    s = recv(m, "SYS_STATUS")
    assert s.voltage_battery == 16200 and s.battery_remaining == 100
    assert recv(m, "EXTENDED_SYS_STATE").landed_state == 1


def test_garbage_and_bad_crc_are_counted_and_server_still_answers(fake_sim):
    m = fake_sim.connect()
    recv(m, "HEARTBEAT")
    # raw bytes on the same TCP connection: garbage, then a COMMAND_LONG frame with a broken CRC
    good = m.mav.command_long_encode(1, 1, 176, 0, 1, GUIDED, 0, 0, 0, 0, 0).pack(m.mav)
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    garbage = bytes(b for b in range(256) if b not in (0xFD, 0xFE)) + b"hello garbage"  # no frame start
    m.write(garbage)
    m.write(bytes(bad))
    c = fake_sim.loop.counters
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline and c["mavlink_bad_crc"] < 1:
        time.sleep(0.02)
    assert c["mavlink_bad_data"] >= 2, dict(c)
    assert c["mavlink_bad_crc"] >= 1, dict(c)
    # the corrupted command was not executed
    assert fake_sim.world.autopilot.custom_mode == STABILIZE
    ack, _ = command(m, 176, 1, GUIDED)
    assert ack.result == 0
    assert fake_sim.world.autopilot.custom_mode == GUIDED


def test_several_clients_and_disconnect_does_not_stop_the_sim(fake_sim):
    a = fake_sim.connect(255, 190)
    b = fake_sim.connect(254, 191)
    recv(a, "HEARTBEAT")
    recv(b, "HEARTBEAT")
    # a raw client that vanishes abruptly
    s = socket.create_connection(("127.0.0.1", fake_sim.port))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
    s.close()  # RST
    a.close()
    fake_sim.conns.remove(a)
    ack, _ = command(b, 176, 1, GUIDED)
    assert (ack.result, ack.target_system, ack.target_component) == (0, 254, 191)
    t0 = fake_sim.loop.world.t_s
    time.sleep(0.3)
    assert fake_sim.loop.world.t_s > t0 + 0.2
    assert fake_sim.thread.is_alive()


def test_setpoints_for_another_system_are_ignored(fake_sim):
    m = fake_sim.connect()
    set_mode(m, GUIDED)
    velocity(m, 1, 0, 0, target_system=7)
    velocity(m, 1, 0, 0, target_system=1)
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline and fake_sim.world.autopilot.setpoints < 1:
        time.sleep(0.02)
    time.sleep(0.1)
    assert fake_sim.world.autopilot.setpoints == 1
    assert fake_sim.loop.counters["mavlink_other_target"] == 1


# ---------------------------------------------------------------------------------------------- behaviour (real World)


def _arm_guided(m) -> None:
    ack = set_mode(m, GUIDED)
    assert ack.result == 0
    deadline = time.monotonic() + 60
    while True:  # the emulated EKF may need time before arming in GUIDED
        ack, _ = command(m, 400, 1)
        if ack.result == 0:
            return
        assert time.monotonic() < deadline, "arming refused for 60 s"
        time.sleep(0.5)


def _climb(m, alt: float) -> None:
    ack, _ = command(m, 22, 0, 0, 0, 0, 0, 0, alt)
    assert ack.result == 0
    recv(m, "LOCAL_POSITION_NED", timeout_s=30, cond=lambda p: -p.z > alt - 0.5)


def test_arm_ack_and_takeoff_refused_while_disarmed(real_sim):
    m = real_sim.connect()
    recv(m, "HEARTBEAT")
    assert set_mode(m, GUIDED).result == 0
    ack, latency = command(m, 22, 0, 0, 0, 0, 0, 0, 10)
    assert ack.result == 4 and latency < 0.1
    _arm_guided(m)
    recv(m, "STATUSTEXT", cond=lambda s: "Arming motors" in s.text)
    recv(m, "HEARTBEAT", cond=lambda h: h.base_mode == 217)


def test_takeoff_climbs_and_velocity_moves_only_in_guided(real_sim):
    m = real_sim.connect()
    command(m, 511, 32, 20000)
    _arm_guided(m)
    _climb(m, 5.0)
    # BRAKE: setpoints ignored
    assert set_mode(m, BRAKE).result == 0
    recv(m, "HEARTBEAT", cond=lambda h: h.custom_mode == BRAKE)
    time.sleep(1.0)
    p0 = position(m)
    for _ in range(20):
        velocity(m, 2, 0, 0)
        time.sleep(0.1)
    p1 = position(m)
    assert math.hypot(p1.x - p0.x, p1.y - p0.y) < 0.3, (p0, p1)
    # GUIDED: they move it
    assert set_mode(m, GUIDED).result == 0
    p0 = position(m)
    for _ in range(30):
        velocity(m, 2, 0, 0)
        time.sleep(0.1)
    p1 = position(m)
    assert p1.x - p0.x > 2.5, (vars(p0), vars(p1))
    assert p1.vx > 1.5
    # GUID_TIMEOUT (3 s): without setpoints it keeps flying for 3 s, then stops (SITL: < 0.2 m/s 4.4 s after)
    t_sp = p1.time_boot_ms
    flying = recv(m, "LOCAL_POSITION_NED", timeout_s=5, cond=lambda p: p.time_boot_ms >= t_sp + 2500)
    assert flying.vx > 1.5, vars(flying)
    stopped = recv(m, "LOCAL_POSITION_NED", timeout_s=10, cond=lambda p: math.hypot(p.vx, p.vy) < 0.2)
    assert t_sp + 3000 < stopped.time_boot_ms < t_sp + 7000, (t_sp, vars(stopped))
    tgt = recv(m, "POSITION_TARGET_LOCAL_NED")
    assert abs(tgt.vx) < 0.05 and abs(tgt.vy) < 0.05


def test_request_data_stream_sets_a_group_rate(fake_sim):
    m = fake_sim.connect()
    recv(m, "HEARTBEAT")
    m.mav.request_data_stream_send(1, 1, 6, 20, 1)  # POSITION at 20 Hz
    time.sleep(0.3)
    while m.recv_match(type="GLOBAL_POSITION_INT", blocking=False) is not None:
        pass
    t = [recv(m, "GLOBAL_POSITION_INT").time_boot_ms for _ in range(11)]
    assert (t[-1] - t[0]) / 10 == pytest.approx(50.0, abs=3)
    m.mav.request_data_stream_send(1, 1, 6, 0, 0)  # stop
    time.sleep(0.3)
    while m.recv_match(type="LOCAL_POSITION_NED", blocking=False) is not None:
        pass
    assert m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.6) is None
    recv(m, "ATTITUDE")  # other groups untouched
