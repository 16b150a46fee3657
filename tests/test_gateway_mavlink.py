"""The mavlink-gateway process against a scripted MAVLink peer over real TCP sockets, with real zenoh on loopback.

The peer (``FakeArduCopter``) is built from pymavlink: it accepts the gateway's TCP connection like ArduCopter SITL
on port 5760, sends HEARTBEATs as ArduCopter (sysid 1, compid 1, base_mode 89/217), LOCAL_POSITION_NED + ATTITUDE,
answers COMMAND_LONGs with COMMAND_ACKs the way SITL did (refusals: ACK result 4 first, the STATUSTEXT reason
right after), and records everything it receives. In GUIDED and armed it integrates the velocity setpoints it gets
(a velocity setpoint outside GUIDED is ignored, as measured on SITL).
"""

from __future__ import annotations

import select
import socket
import threading
import time
import uuid
from pathlib import Path

import pytest
from conftest import free_port, wait_for
from deckland.shared import keys
from deckland.shared.codec import decode, encode
from deckland.shared.messages import (
    AutopilotCommand,
    AutopilotOdometry,
    AutopilotStatus,
    CommandResult,
    Health,
    VelocityCommand,
)
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

VEHICLE = "gwtest"
GUIDED, STABILIZE, LOITER = 4, 0, 5


class FakeArduCopter:
    """A scripted ArduCopter MAVLink peer on a TCP server socket (one client at a time). See the module docstring."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", port))
        self.srv.listen(1)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser: mavlink2.MAVLink | None = None
        self.lock = threading.Lock()
        self.conn: socket.socket | None = None
        self.connections = 0
        self.received: list[tuple[float, int, object]] = []  # (time, connection number, message)
        self.custom_mode = STABILIZE
        self.armed = False
        self.refuse_arm: str | None = None  # STATUSTEXT reason to refuse arming with
        self.ignore_commands = 0  # drop this many COMMAND_LONGs without an ACK (lost ACK / lost command)
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.yaw = 0.2
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ test API
    def messages(self, mtype: str, connection: int | None = None) -> list:
        with self.lock:
            return [m for _, c, m in self.received
                    if m.get_type() == mtype and (connection is None or c == connection)]

    def inject(self, data: bytes) -> None:
        with self.lock:
            if self.conn is not None:
                self.conn.sendall(data)

    def drop_client(self) -> None:
        with self.lock:
            if self.conn is not None:
                self.conn.close()
                self.conn = None

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.drop_client()
        self.srv.close()

    # ------------------------------------------------------------------ peer
    def _send(self, msg) -> None:
        with self.lock:
            if self.conn is None:
                return
            try:
                self.conn.sendall(msg.pack(self.mav))
            except OSError:
                self.conn = None

    def _periodic(self, now: float, dt: float, tick: int) -> None:
        if self.custom_mode == GUIDED and self.armed:
            for i in range(3):
                self.pos[i] += self.vel[i] * dt
        boot_ms = int((now - self._t0) * 1000)
        if tick % 5 == 0:  # 10 Hz
            base = 217 if self.armed else 89
            self._send(mavlink2.MAVLink_heartbeat_message(13, 3, base, self.custom_mode, 4 if self.armed else 3, 3))
            self._send(mavlink2.MAVLink_extended_sys_state_message(0, 2 if self.armed else 1))
            self._send(mavlink2.MAVLink_sys_status_message(0, 0, 0, 500, 15800, -1, 87, 0, 0, 0, 0, 0, 0))
            self._send(mavlink2.MAVLink_global_position_int_message(
                boot_ms, -353632621, 1491652374, 584090, int(-self.pos[2] * 1000), 0, 0, 0, 35300))
        self._send(mavlink2.MAVLink_attitude_message(boot_ms, 0.01, -0.02, self.yaw, 0.0, 0.0, 0.0))
        self._send(mavlink2.MAVLink_local_position_ned_message(boot_ms, *self.pos, *self.vel))

    def _ack(self, msg, result: int) -> None:
        self._send(mavlink2.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                        msg.get_srcComponent()))

    def _on_command(self, m) -> None:
        if self.ignore_commands > 0:
            self.ignore_commands -= 1
            return
        if m.command == 511:
            self._ack(m, 0)
        elif m.command == 400:
            if m.param1 == 1.0:
                if self.refuse_arm:
                    self._ack(m, 4)
                    self._send(mavlink2.MAVLink_statustext_message(2, self.refuse_arm.encode()))
                else:
                    self.armed = True
                    self._ack(m, 0)
                    self._send(mavlink2.MAVLink_statustext_message(6, b"Arming motors"))
            else:
                self.armed = False
                self._ack(m, 0)
        elif m.command == 176:
            self.custom_mode = int(m.param2)
            self._ack(m, 0)
        elif m.command == 22:
            self._ack(m, 0 if self.armed and self.custom_mode == GUIDED else 4)
        else:
            self._ack(m, 3)

    def _on_message(self, m) -> None:
        t = m.get_type()
        if t == "COMMAND_LONG":
            self._on_command(m)
        elif t == "SET_POSITION_TARGET_LOCAL_NED" and self.custom_mode == GUIDED and self.armed:
            self.vel = [m.vx, m.vy, m.vz]

    def _run(self) -> None:
        self._t0 = time.monotonic()
        next_t = time.monotonic()
        tick = 0
        while not self._stop.is_set():
            with self.lock:
                conn = self.conn
            fds = [conn] if conn is not None else [self.srv]
            ready, _, _ = select.select(fds, [], [], max(0.0, next_t - time.monotonic()))
            if self.srv in ready:
                c, _ = self.srv.accept()
                c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                with self.lock:
                    self.conn = c
                    self.connections += 1
                    self.parser = mavlink2.MAVLink(None, 1, 1)
                    self.parser.robust_parsing = True
            elif conn is not None and conn in ready:
                try:
                    data = conn.recv(65536)
                except OSError:
                    data = b""
                if not data:
                    with self.lock:
                        if self.conn is conn:
                            self.conn = None
                    continue
                for m in self.parser.parse_buffer(data) or []:
                    if m.get_type() == "BAD_DATA":
                        continue
                    with self.lock:
                        self.received.append((time.monotonic(), self.connections, m))
                    self._on_message(m)
            now = time.monotonic()
            if now >= next_t:
                self._periodic(now, 0.02, tick)
                tick += 1
                next_t += 0.02


class Bus:
    """The test's zenoh side: publish commands/setpoints, collect what the gateway publishes."""

    def __init__(self, zs) -> None:
        self.zs = zs
        self.status: list[AutopilotStatus] = []
        self.odometry: list[AutopilotOdometry] = []
        self.results: list[CommandResult] = []
        self.health: list[Health] = []
        self._subs = [
            zs.declare_subscriber(keys.autopilot_status(VEHICLE), self._cb(self.status, AutopilotStatus)),
            zs.declare_subscriber(keys.autopilot_odometry(VEHICLE), self._cb(self.odometry, AutopilotOdometry)),
            zs.declare_subscriber(keys.autopilot_command_result(VEHICLE), self._cb(self.results, CommandResult)),
            zs.declare_subscriber(keys.health(VEHICLE, "mavlink-gateway"), self._cb(self.health, Health)),
        ]
        self.cmd_pub = zs.declare_publisher(keys.autopilot_command(VEHICLE))
        self.vel_pub = zs.declare_publisher(keys.controller_command(VEHICLE))
        self._vel_stop = threading.Event()
        self._vel_thread: threading.Thread | None = None

    @staticmethod
    def _cb(into: list, cls):
        return lambda sample: into.append(decode(sample.payload.to_bytes(), cls))

    def command(self, action: str, timeout_s: float = 6.0, **kw) -> CommandResult:
        cid = uuid.uuid4().hex[:8]
        now = time.time()
        self.cmd_pub.put(encode(AutopilotCommand(stamp_s=now, sample_time_s=now, id=cid, action=action, **kw)))
        return wait_for(lambda: next((r for r in self.results if r.id == cid), None), timeout_s,
                        what=f"CommandResult for {action}")

    def start_velocity(self, vn: float, ve: float, vd: float, yaw: float, engaged: bool = True) -> None:
        self.stop_velocity()
        self._vel_stop.clear()

        def loop() -> None:
            while not self._vel_stop.wait(0.04):  # 25 Hz, like the controller
                now = time.time()
                self.vel_pub.put(encode(VelocityCommand(stamp_s=now, sample_time_s=now, engaged=engaged,
                                                        vn_mps=vn, ve_mps=ve, vd_mps=vd, yaw_rad=yaw)))
        self._vel_thread = threading.Thread(target=loop, daemon=True)
        self._vel_thread.start()

    def stop_velocity(self) -> None:
        self._vel_stop.set()
        if self._vel_thread is not None:
            self._vel_thread.join(2)
            self._vel_thread = None

    def close(self) -> None:
        self.stop_velocity()
        for s in self._subs:
            s.undeclare()


@pytest.fixture
def fake():
    f = FakeArduCopter(free_port())
    try:
        yield f
    finally:
        f.stop()


@pytest.fixture
def gateway(procs, zenoh_router, zsession, fake, tmp_path: Path):
    """The real gateway process connected to the fake autopilot; yields the test's Bus."""
    logf = (tmp_path / "gateway.log").open("w")
    procs.deckland("run", "mavlink-gateway", "--autopilot", f"tcp:127.0.0.1:{fake.port}", "--vehicle", VEHICLE,
                   "--connect", zenoh_router, "--param", "hold_duration_s=1.0", stdout=logf)
    bus = Bus(zsession)
    try:
        wait_for(lambda: any(s.connected for s in bus.status), 15, what="gateway connected to the fake autopilot")
        yield bus
    finally:
        bus.close()
        procs.stop_all()
        logf.close()
        print((tmp_path / "gateway.log").read_text()[-4000:])


def test_companion_heartbeat_intervals_odometry_status(gateway, fake):
    hbs = wait_for(lambda: fake.messages("HEARTBEAT"), 5, what="the gateway's HEARTBEAT")
    h = hbs[0]
    assert (h.get_srcSystem(), h.get_srcComponent()) == (1, 191)
    assert (h.type, h.autopilot) == (18, 8)  # MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID
    assert h.get_msgbuf()[0] == 0xFD  # MAVLink 2

    def intervals():
        return {int(m.param1): m.param2 for m in fake.messages("COMMAND_LONG") if m.command == 511}
    wait_for(lambda: len(intervals()) >= 6, 5, what="six SET_MESSAGE_INTERVAL requests")
    iv = intervals()
    assert iv[32] == pytest.approx(20000.0)  # LOCAL_POSITION_NED 50 Hz
    assert set(iv) >= {0, 1, 30, 32, 33, 245}
    assert all(m.target_system == 1 and m.target_component == 1 for m in fake.messages("COMMAND_LONG"))

    fake.pos = [3.0, -2.0, -1.5]
    od = wait_for(lambda: next((o for o in reversed(gateway.odometry) if o.north_m == 3.0), None), 3,
                  what="odometry with the fake's position")
    assert (od.east_m, od.down_m, od.yaw_rad) == pytest.approx((-2.0, -1.5, 0.2))
    assert abs(od.sample_time_s - time.time()) < 1.0
    st = wait_for(lambda: gateway.status and gateway.status[-1].relative_alt_m > 1.0 and gateway.status[-1], 3,
                  what="status with the altitude")
    assert st.mode == "STABILIZE" and not st.armed and st.landed_state == "on_ground"
    assert st.battery_voltage_v == pytest.approx(15.8) and st.battery_remaining_pct == 87
    assert st.lat_deg == pytest.approx(-35.3632621) and not st.forwarding


def test_arm_accepted_refused_with_statustext_and_retried(gateway, fake):
    r = gateway.command("arm")
    assert r.accepted and r.result == 0 and fake.armed
    assert gateway.command("disarm").accepted and not fake.armed

    fake.refuse_arm = "Arm: Need Position Estimate"
    r = gateway.command("arm")
    assert not r.accepted and r.result == 4 and r.reason == "Arm: Need Position Estimate"
    assert not fake.armed

    fake.refuse_arm = None
    fake.ignore_commands = 1  # the first transmission gets no ACK: the gateway resends
    n0 = len([m for m in fake.messages("COMMAND_LONG") if m.command == 400])
    r = gateway.command("arm")
    assert r.accepted
    sent = [m for m in fake.messages("COMMAND_LONG") if m.command == 400][n0:]
    assert [m.confirmation for m in sent] == [0, 1]

    r = gateway.command("set_mode", mode="NOT_A_MODE")
    assert not r.accepted and "unknown ArduCopter mode" in r.reason


def test_setpoints_only_in_guided_and_hold_when_stale(gateway, fake):
    assert gateway.command("arm").accepted
    gateway.start_velocity(1.0, 0.5, 0.0, yaw=0.7)
    time.sleep(1.0)
    assert fake.messages("SET_POSITION_TARGET_LOCAL_NED") == []  # STABILIZE: nothing forwarded
    assert "STABILIZE" in gateway.status[-1].hold_reason

    assert gateway.command("set_mode", mode="GUIDED").accepted
    wait_for(lambda: len(fake.messages("SET_POSITION_TARGET_LOCAL_NED")) > 20, 5, what="setpoints in GUIDED")
    t0 = time.monotonic()
    time.sleep(1.0)
    sps = fake.messages("SET_POSITION_TARGET_LOCAL_NED")
    recent = [m for t, _, m in fake.received if t > t0 and m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(recent) >= 18  # >= 20 Hz minus jitter (25 Hz commands -> ~25 Hz setpoints)
    sp = sps[-1]
    assert (sp.coordinate_frame, sp.type_mask) == (1, 2503)
    assert (sp.vx, sp.vy, sp.vz, sp.yaw) == pytest.approx((1.0, 0.5, 0.0, 0.7))
    assert (sp.target_system, sp.target_component) == (1, 1)
    wait_for(lambda: gateway.odometry and gateway.odometry[-1].north_m > 0.5, 5, what="the vehicle moving north")
    assert gateway.status[-1].forwarding

    # the controller stops publishing -> stale; the vehicle is low (at the EKF origin's height): the gateway climbs
    # straight up at 1.5 m/s to 6 m, then holds zero velocity with the vehicle's yaw, then goes silent
    gateway.stop_velocity()
    t_stop = time.monotonic()
    wait_for(lambda: fake.vel == [0.0, 0.0, -1.5], 3, what="a climb-out setpoint")
    assert time.monotonic() - t_stop < 1.0  # command_timeout_s 0.5 + loop
    wait_for(lambda: fake.vel == [0.0, 0.0, 0.0], 8, what="the zero-velocity hold at the safe height")
    t_hold = time.monotonic()
    assert -fake.pos[2] == pytest.approx(6.0, abs=0.3)
    time.sleep(2.0)
    after = [m for t, _, m in fake.received if t > t_hold + 0.2 and m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert after and all((m.vx, m.vy, m.vz) == (0.0, 0.0, 0.0) and m.yaw == pytest.approx(0.2) for m in after)
    last_t = max(t for t, _, m in fake.received if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED")
    assert time.monotonic() - last_t > 0.5  # hold_duration_s = 1: the hold ends
    st = gateway.status[-1]
    assert not st.forwarding and "stale" in st.hold_reason
    assert any(h.counters.get("failsafe_climbs") == 1 for h in gateway.health)


def test_garbage_bytes_counted_and_gateway_keeps_working(gateway, fake):
    rng = bytes((i * 37 + 11) % 256 for i in range(3000))
    fake.inject(rng + b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00" + b"\xfe\x05junk" + rng)
    wait_for(lambda: any(h.counters.get("link_bad_data", 0) > 0 for h in gateway.health), 5,
             what="bad data counted in the gateway's health")
    r = gateway.command("arm")
    assert r.accepted and fake.armed
    assert any(h.status == "ok" for h in gateway.health[-2:])


def test_reconnects_when_the_peer_closes(gateway, fake):
    wait_for(lambda: len([m for m in fake.messages("COMMAND_LONG", 1) if m.command == 511]) >= 6, 5,
             what="intervals on the first connection")
    fake.drop_client()
    wait_for(lambda: fake.connections >= 2, 10, what="the gateway reconnecting")
    wait_for(lambda: len([m for m in fake.messages("COMMAND_LONG", 2) if m.command == 511]) >= 6, 5,
             what="intervals requested again after the reconnect")
    assert fake.messages("HEARTBEAT", 2)
    r = gateway.command("arm")
    assert r.accepted
    wait_for(lambda: any(h.counters.get("link_reconnects", 0) >= 1 for h in gateway.health), 3,
             what="the reconnect counted")


def test_bad_endpoint_exits_2(procs, zenoh_router):
    p = procs.deckland("run", "mavlink-gateway", "--autopilot", "tcp:nohost", "--connect", zenoh_router)
    out, _ = p.communicate(timeout=20)
    assert p.returncode == 2 and b"invalid autopilot endpoint" in out



# ---------------------------------------------------------------------------------------------- the link alone
# MavlinkLink in-process over UDP (in/out), a serial pty and TCP with a late peer: no zenoh needed.

from deckland.services.gateway.link import MavlinkLink, parse_endpoint  # noqa: E402


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _autopilot_heartbeat(mav) -> bytes:
    return mavlink2.MAVLink_heartbeat_message(13, 3, 89, 0, 3, 3).pack(mav)


def _companion_heartbeat():
    return mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)


class _Sink:
    def __init__(self) -> None:
        self.msgs: list = []
        self.links: list[tuple[bool, int]] = []

    def on_message(self, m, _t) -> None:
        self.msgs.append(m)

    def on_link(self, up: bool, gen: int, _d: str) -> None:
        self.links.append((up, gen))

    def link(self, url: str, **kw) -> MavlinkLink:
        return MavlinkLink(url, on_message=self.on_message, on_link=self.on_link, **kw)


def _parse(data: bytes) -> list:
    p = mavlink2.MAVLink(None, 2, 2)
    p.robust_parsing = True
    return [m for m in p.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]


def test_endpoint_validation():
    assert parse_endpoint("tcp:127.0.0.1:5760") == ("tcp", "tcp:127.0.0.1:5760")
    assert parse_endpoint("udpin:0.0.0.0:14550")[0] == "udp"
    assert parse_endpoint("/dev/ttyACM0") == ("serial", "/dev/ttyACM0")
    for bad in ("tcp:127.0.0.1", "tcp:host:99999", "udp:14550", "127.0.0.1:5760", ""):
        with pytest.raises(ValueError):
            parse_endpoint(bad)


def test_link_udpin_learns_the_peer_and_answers():
    port = _free_udp_port()
    sink = _Sink()
    link = sink.link(f"udpin:127.0.0.1:{port}")
    link.start()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.settimeout(3.0)
    try:
        wait_for(lambda: sink.links == [(True, 1)], 3, what="udp link up")
        mav = mavlink2.MAVLink(None, 1, 1)
        wait_for(lambda: peer.sendto(_autopilot_heartbeat(mav), ("127.0.0.1", port)) and
                 any(m.get_type() == "HEARTBEAT" for m in sink.msgs), 3, period_s=0.1,
                 what="the peer's HEARTBEAT through udpin")
        assert link.send(_companion_heartbeat())
        (m,) = _parse(peer.recv(1024))
        assert (m.get_type(), m.get_srcSystem(), m.get_srcComponent(), m.type) == ("HEARTBEAT", 1, 191, 18)
    finally:
        link.stop()
        peer.close()


def test_link_udpout_sends_and_receives_answers():
    port = _free_udp_port()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", port))
    peer.settimeout(3.0)
    sink = _Sink()
    link = sink.link(f"udpout:127.0.0.1:{port}")
    link.start()
    try:
        wait_for(lambda: link.connected, 3, what="udpout link up")
        assert link.send(_companion_heartbeat())
        data, addr = peer.recvfrom(1024)
        assert _parse(data)[0].type == 18
        peer.sendto(_autopilot_heartbeat(mavlink2.MAVLink(None, 1, 1)), addr)
        wait_for(lambda: any(m.get_type() == "HEARTBEAT" for m in sink.msgs), 3, what="the answer through udpout")
    finally:
        link.stop()
        peer.close()


def test_link_serial_pty_and_unplug():
    import os

    master, slave = os.openpty()
    path = os.ttyname(slave)
    sink = _Sink()
    link = sink.link(path, baud=57600, reconnect_max_s=0.5)
    link.start()
    try:
        wait_for(lambda: link.connected, 3, what="serial link up")
        mav = mavlink2.MAVLink(None, 1, 1)
        os.write(master, b"\x00garbage" + _autopilot_heartbeat(mav))
        wait_for(lambda: any(m.get_type() == "HEARTBEAT" for m in sink.msgs), 3, what="HEARTBEAT over the pty")
        assert link.counters["bad_data"] >= 1
        assert link.send(_companion_heartbeat())
        got = b""
        deadline = time.monotonic() + 3
        while not _parse(got) and time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.1)
            if ready:
                got += os.read(master, 1024)
        assert _parse(got)[0].get_srcComponent() == 191
        # unplug: the device goes away; the link notices, keeps retrying, never raises
        os.close(master)
        os.close(slave)
        master = slave = -1
        wait_for(lambda: (False, 1) in sink.links, 5, what="the link noticing the unplugged serial port")
        wait_for(lambda: link.counters["connect_failures"] >= 1, 5, what="reopen attempts")
        assert not link.send(_companion_heartbeat()) and link.counters["tx_dropped"] >= 1
    finally:
        link.stop()
        for fd in (master, slave):
            if fd >= 0:
                os.close(fd)


def test_link_tcp_waits_for_a_late_peer_with_backoff():
    port = free_port()
    sink = _Sink()
    link = sink.link(f"tcp:127.0.0.1:{port}", reconnect_min_s=0.1, reconnect_max_s=0.4)
    link.start()
    srv = None
    try:
        wait_for(lambda: link.counters["connect_failures"] >= 3, 5, what="refused connection attempts")
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", port))
        srv.listen(1)
        srv.settimeout(3.0)
        conn, _ = srv.accept()
        wait_for(lambda: sink.links == [(True, 1)], 3, what="tcp link up")
        conn.sendall(_autopilot_heartbeat(mavlink2.MAVLink(None, 1, 1)))
        wait_for(lambda: sink.msgs, 3, what="HEARTBEAT over tcp")
        conn.close()
        wait_for(lambda: (False, 1) in sink.links, 3, what="the link noticing the closed peer")
        conn2, _ = srv.accept()
        wait_for(lambda: (True, 2) in sink.links, 3, what="the reconnection")
        assert link.counters["reconnects"] == 1
        conn2.close()
    finally:
        t = time.monotonic()
        link.stop()
        assert time.monotonic() - t < 2.0
        if srv is not None:
            srv.close()
