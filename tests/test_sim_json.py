"""ArduPilot SITL's JSON physics backend (services/sim/json_backend.py) with servo packets built to the documented
format (libraries/SITL/examples/JSON/readme.md): frame counting (repeat, loss, restart), bad packets rejected and
counted, ArduPilot's HEXA X motor layout (hover PWM, torque signs), and the UDP round trip."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import struct

import pytest
from deckland.services.sim.json_backend import (
    MAGIC_16,
    MAGIC_32,
    HexaXMotors,
    JsonPhysics,
    JsonServer,
    ServoPacket,
    parse_servo_packet,
)
from deckland.services.sim.params import SimParams
from deckland.services.sim.vehicle import G
from deckland.services.sim.world import World

RATE = 400


def pkt16(count: int, pwm=(1000,) * 6, rate: int = RATE, magic: int = MAGIC_16) -> bytes:
    ch = list(pwm) + [0] * (16 - len(pwm))
    return struct.pack("<HHI16H", magic, rate, count, *ch)


def pkt32(count: int, pwm=(1000,) * 6, rate: int = RATE) -> bytes:
    ch = list(pwm) + [0] * (32 - len(pwm))
    return struct.pack("<HHI32H", MAGIC_32, rate, count, *ch)


def reply(b: bytes) -> dict:
    assert b.startswith(b"\n") and b.endswith(b"\n")
    return json.loads(b.strip())


def motors(p: SimParams | None = None) -> HexaXMotors:
    p = p or SimParams()
    return HexaXMotors(p.mass_kg * G / p.hover_thrust, p.arm_length_m, p.yaw_torque_ratio_m)


# ---------------------------------------------------------------------------------------------- packets


def test_parse_documented_packets_and_reject_bad_ones():
    p = parse_servo_packet(pkt16(7, (1500, 1600)))
    assert p == ServoPacket(RATE, 7, (1500, 1600) + (0,) * 14)
    p = parse_servo_packet(pkt32(8))
    assert isinstance(p, ServoPacket) and len(p.pwm) == 32 and p.frame_count == 8
    assert "bad magic" in parse_servo_packet(pkt16(1, magic=1234))
    assert "expected 40" in parse_servo_packet(pkt16(1)[:-2])
    assert "expected 72" in parse_servo_packet(pkt16(1)[:4].replace(struct.pack("<H", MAGIC_16),
                                                                   struct.pack("<H", MAGIC_32)) + bytes(36))
    assert "frame_rate 0" in parse_servo_packet(pkt16(1, rate=0))
    assert "too short" in parse_servo_packet(b"\x01")


# ---------------------------------------------------------------------------------------------- motors


def test_hover_pwm_lifts_the_weight_with_no_torque():
    p = SimParams()
    m = motors(p)
    pwm = m.pwm_for_fraction(p.hover_thrust)
    assert 1550 < pwm < 1650  # MOT_THST_HOVER 0.39 through MOT_SPIN_MIN/MAX and MOT_THST_EXPO
    assert m.thrust_fraction(pwm) == pytest.approx(p.hover_thrust)
    t, tx, ty, tz = m.step((round(pwm),) * 6, 0.0025)
    assert t == pytest.approx(p.mass_kg * G, rel=2e-3)
    assert abs(tx) < 1e-9 and abs(ty) < 1e-9 and abs(tz) < 1e-9
    assert m.step((1000,) * 6, 0.0025)[0] == 0.0  # below MOT_SPIN_MIN: no thrust
    assert m.thrust_fraction(2000) == 1.0


def test_hexa_x_layout_and_torque_signs():
    m = motors()
    base = 1600

    def torques(up: set[int]) -> tuple[float, float, float]:
        m.reset()
        _, tx, ty, tz = m.step(tuple(base + (100 if i + 1 in up else 0) for i in range(6)), 0.0025)
        return tx, ty, tz

    # ArduPilot HEXA X: motor 1 right (90), 2 left (-90), 3 front-left (-30), 4 back-right (150),
    # 5 front-right (30), 6 back-left (-150); CW 1, 3, 6; CCW 2, 4, 5
    tx, _, _ = torques({1, 4, 5})  # right side up: rolls left (negative roll torque, FRD)
    assert tx < 0
    tx, _, _ = torques({2, 3, 6})
    assert tx > 0
    _, ty, _ = torques({3, 5})  # front up: pitches nose up (positive)
    assert ty > 0
    _, ty, _ = torques({4, 6})
    assert ty < 0
    tx, ty, tz = torques({2, 4, 5})  # CCW rotors up: reaction yaws right (positive about z down)
    assert tz > 0 and abs(tx) < 1e-9 and abs(ty) < 1e-9
    _, _, tz = torques({1, 3, 6})
    assert tz < 0


# ---------------------------------------------------------------------------------------------- lock-step


def physics() -> JsonPhysics:
    return JsonPhysics(lambda: World(SimParams(), seed=1))


def test_frame_counting_repeat_loss_and_restart():
    ph = physics()
    r1 = ph.on_packet(pkt16(0))
    assert reply(r1)["timestamp"] == pytest.approx(1 / RATE)
    r2 = ph.on_packet(pkt16(1))
    assert reply(r2)["timestamp"] == pytest.approx(2 / RATE)
    # repeated: the same reply, no step
    assert ph.on_packet(pkt16(1)) == r2
    assert ph.world.t_s == pytest.approx(2 / RATE)
    assert ph.counters["json_frames_repeated"] == 1
    # a jump: one step, the gap counted
    r = reply(ph.on_packet(pkt16(6)))
    assert r["timestamp"] == pytest.approx(3 / RATE)
    assert ph.counters["json_frames_lost"] == 4
    # backwards: SITL restarted, a new world
    old = ph.world
    r = reply(ph.on_packet(pkt16(0)))
    assert ph.world is not old and ph.counters["json_restarts"] == 1
    assert r["timestamp"] == pytest.approx(1 / RATE)
    # bad packets: no answer, counted, the stream goes on
    assert ph.on_packet(b"garbage") is None
    assert ph.on_packet(pkt16(1, magic=7)) is None
    assert ph.counters["json_bad_packets"] == 2
    assert reply(ph.on_packet(pkt16(1)))["timestamp"] == pytest.approx(2 / RATE)


def test_reply_at_rest_on_the_deck_then_lift_off():
    ph = physics()
    p = ph.world.params
    r = reply(ph.on_packet(pkt16(0)))
    assert set(r) >= {"timestamp", "imu", "position", "velocity", "quaternion", "attitude"}
    ax, ay, az = r["imu"]["accel_body"]
    assert az == pytest.approx(-G, abs=0.05) and abs(ax) < 0.05 and abs(ay) < 0.05
    assert all(abs(v) < 1e-6 for v in r["position"])
    q = r["quaternion"]
    assert math.fsum(x * x for x in q) == pytest.approx(1.0)
    # all motors a little above hover: the vehicle climbs off the deck
    pwm = round(ph.motors.pwm_for_fraction(p.hover_thrust * 1.15))
    for n in range(1, 2 * RATE):
        r = reply(ph.on_packet(pkt16(n, (pwm,) * 6)))
    assert r["position"][2] < -0.5, r["position"]
    assert not ph.world.on_deck
    assert r["imu"]["accel_body"][2] == pytest.approx(-G * 1.15, abs=0.3)  # thrust / mass, less drag


def test_udp_round_trip():
    ph = physics()
    srv = JsonServer(ph, port=0)
    cli = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cli.settimeout(2.0)
    try:
        cli.sendto(pkt16(0), ("127.0.0.1", srv.port))
        assert srv.poll(2.0) == 1
        r = reply(cli.recv(4096))
        assert r["timestamp"] == pytest.approx(1 / RATE)
        cli.sendto(b"\x00" * 40, ("127.0.0.1", srv.port))
        cli.sendto(pkt32(1), ("127.0.0.1", srv.port))
        assert srv.poll(2.0) >= 1
        srv.poll(0.2)
        r = reply(cli.recv(4096))
        assert r["timestamp"] == pytest.approx(2 / RATE)
        assert ph.counters["json_bad_packets"] == 1
    finally:
        cli.close()
        srv.close()


# ---------------------------------------------------------------------------------------------- the process


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeSitl:
    """Sends servo packets the way ArduPilot SITL's JSON backend does: one per frame at RATE Hz, waits for the
    reply (lock-step, 100 ms timeout then the same frame again)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(0.1)
        self.addr = ("127.0.0.1", port)
        self.count = 0
        self.replies: list[dict] = []

    def fly(self, seconds: float, pwm=(1000,) * 6) -> None:
        import time as _t

        t0 = _t.monotonic()
        n = int(seconds * RATE)
        for i in range(n):
            self.count += 1
            for _ in range(50):  # SITL re-sends the frame until answered
                self.sock.sendto(pkt16(self.count, pwm), self.addr)
                try:
                    data, _ = self.sock.recvfrom(4096)
                    break
                except TimeoutError:
                    continue
            else:
                raise AssertionError(f"no reply to frame {self.count}")
            self.replies.append(reply(data))
            ahead = t0 + (i + 1) / RATE - _t.monotonic()  # SITL at --speedup 1: frames on the wall clock
            if ahead > 0:
                _t.sleep(ahead)

    def restart(self) -> None:
        self.count = 0

    def close(self) -> None:
        self.sock.close()


@pytest.mark.process
def test_sim_process_as_sitl_physics_backend(procs, zenoh_router, zsession):
    """`deckland run sim --physics json`: no MAVLink server, no stepping until SITL's frames come; then one physics
    step per frame (sim time = frames / rate), SimTruth on zenoh (mode SITL, armed from the motor outputs), GNSS
    lines for the relays on the wall clock; a SITL restart (frame_count back to 1) starts a new world at t = 0."""
    import threading
    import time

    from conftest import free_port, wait_for
    from deckland.shared import keys
    from deckland.shared.codec import decode
    from deckland.shared.messages import SimTruth
    from deckland.shared.timebase import gpst_to_unix

    jport, mav, gv, gp = _free_udp_port(), free_port(), free_port(), free_port()
    truths: list[SimTruth] = []
    sub = zsession.declare_subscriber(keys.sim_truth(), lambda s: truths.append(decode(s.payload.to_bytes(),
                                                                                       SimTruth)))
    sitl = FakeSitl(jport)
    try:
        p = procs.deckland("run", "sim", "--connect", zenoh_router, "--physics", "json", "--json-port", str(jport),
                           "--mavlink-port", str(mav), "--gnss-vehicle-port", str(gv), "--gnss-platform-port",
                           str(gp), "--seed", "2", "--sea-state", "3")
        # GNSS servers up (the service is running), but no world time passes before SITL's first frame
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", gv), timeout=1).close()
                break
            except OSError:
                time.sleep(0.2)
        time.sleep(1.0)
        assert not truths, "no SimTruth before SITL's first frame"
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", mav), timeout=1).close()  # SITL serves MAVLink, not the sim
        lines: list[bytes] = []
        received: list[float] = []

        def read_lines() -> None:
            with socket.create_connection(("127.0.0.1", gv), timeout=10) as s:
                buf = b""
                while buf.count(b"\r\n") < 8:
                    chunk = s.recv(4096)
                    if not chunk:
                        break
                    buf += chunk
            lines.extend(buf.split(b"\r\n")[:8])
            received.append(time.time())

        reader = threading.Thread(target=read_lines, daemon=True)
        reader.start()
        sitl.fly(2.0)  # disarmed: PWM 1000
        assert sitl.replies[-1]["timestamp"] == pytest.approx(2.0, abs=1e-6), "one 1/rate step per frame"
        wait_for(lambda: truths and truths[-1].sim_time_s > 1.8, 10, what="SimTruth following the frames")
        assert truths[-1].mode == "SITL" and not truths[-1].armed and truths[-1].on_deck
        sitl.fly(1.5, pwm=(1100,) * 6)  # armed, motors at MOT_SPIN_ARM: still on the deck
        wait_for(lambda: truths[-1].armed, 10, what="armed from the motor outputs")
        assert truths[-1].on_deck
        reader.join(10)
        assert len(lines) == 8 and all(len(ln.split()) == 24 for ln in lines), lines
        week, tow = int(lines[-1].split()[0]), float(lines[-1].split()[1])
        assert abs(gpst_to_unix(week, tow) - received[0]) < 0.5, "GNSS epochs on the wall clock"
        sitl.restart()
        sitl.fly(0.5)
        assert sitl.replies[-1]["timestamp"] == pytest.approx(0.5, abs=1e-6), "SITL restarted: a new world"
        wait_for(lambda: truths[-1].sim_time_s < 1.0 and not truths[-1].armed, 10, what="truth of the new world")
        os.killpg(p.pid, signal.SIGINT)
        rc = p.wait(15)
        out = p.stdout.read().decode() if p.stdout else ""
        assert rc == 0 and "Traceback" not in out, out[-3000:]
        assert "SITL restarted" in out
    finally:
        sitl.close()
        sub.undeclare()


def test_gyro_measures_the_deck_rotation_while_resting_on_it():
    """On a rolling deck the world sets the attitude, not rates: the reply's gyro must be the rotation between
    frames (Euler rates -> body rates), or ArduPilot's attitude drifts and its land detector never fires."""
    ph = JsonPhysics(lambda: World(SimParams(sea_state=5, ship_speed_mps=0.0), 3))
    r0 = reply(ph.on_packet(pkt16(1)))
    att = [r0["attitude"]]
    gyros = []
    for i in range(2, 2 * RATE):
        r = reply(ph.on_packet(pkt16(i)))
        att.append(r["attitude"])
        gyros.append(r["imu"]["gyro"])
    assert ph.world.on_deck
    # integrating the gyro reproduces the roll and pitch the deck went through (small angles)
    roll = att[0][0] + sum(g[0] for g in gyros) / RATE
    pitch = att[0][1] + sum(g[1] for g in gyros) / RATE
    assert max(abs(a[0] - att[0][0]) + abs(a[1] - att[0][1]) for a in att) > 0.005, "the deck rolled/pitched"
    assert roll == pytest.approx(att[-1][0], abs=0.003) and pitch == pytest.approx(att[-1][1], abs=0.003)
