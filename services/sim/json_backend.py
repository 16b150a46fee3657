"""ArduPilot SITL's JSON physics backend: deckland's world (ship, waves, wind, deck, airframe) flown by a real
ArduCopter SITL (``arducopter --model JSON:127.0.0.1``), in lock-step with it.

Protocol (ArduPilot ``libraries/SITL/examples/JSON/readme.md``, ``libraries/SITL/SIM_JSON.cpp``):
- SITL sends binary servo packets to UDP 9002, little-endian ``uint16 magic, uint16 frame_rate, uint32 frame_count,
  uint16 pwm[16]`` (magic 18458, 40 bytes) or ``pwm[32]`` (magic 29569, 72 bytes, SERVO_32_ENABLE 1);
- the backend answers each frame, to the address it came from, with one JSON line (``"\\n"`` before and after):
  ``timestamp`` (s, physics time), ``imu.gyro`` (rad/s, body FRD; resting on the deck, the deck's rotation from the
  attitude change over the frame), ``imu.accel_body`` (m/s^2, body FRD, specific
  force: -9.81 on z at rest), ``position`` (m, NED about the home = where the vehicle started), ``velocity`` (m/s,
  NED) and ``quaternion`` (body -> NED, w x y z) (ArduPilot uses it in preference to ``attitude``, sent too).
- Lock-step: the physics steps once per new frame by 1/frame_rate s (SIM_RATE_HZ; SITL waits for the reply).
  ``frame_count`` repeated (SITL re-sends after 10 s without an answer): the last reply is sent again, no step.
  ``frame_count`` jumped (frames lost): one step, the gap counted. ``frame_count`` went backwards: SITL restarted,
  the world is rebuilt (vehicle back on the deck at the start) before the step.
- Bad packets (wrong size or magic, frame_rate 0 or above :data:`MAX_RATE_HZ`) are rejected, counted, logged
  (rate-limited) and get no answer.

Motors: ArduPilot's HEXA X layout (``AP_MotorsMatrix::setup_hexa_matrix``, MOTOR_FRAME_TYPE_X): servo outputs 1..6
are motors 1..6 at 90, -90, -30, 150, 30, -150 deg from the nose (clockwise from above), spinning CW, CCW, CW, CCW,
CCW, CW. Run SITL with FRAME_CLASS 2 (HEXA), FRAME_TYPE 1 (X). A motor's thrust from its PWM inverts ArduPilot's own
thrust linearisation (AP_MotorsMulticopter, MOT_PWM_MIN/MAX 1000/2000, MOT_SPIN_MIN/MAX 0.15/0.95,
MOT_THST_EXPO 0.65): actuator a = (pwm - 1000)/1000, x = (a - spin_min)/(spin_max - spin_min) clipped to 0..1,
thrust = ((1 - expo) x + expo x^2) * T_max (T_max per motor = m g / hover_thrust / 6), so ArduPilot's thrust demand is
the physical thrust fraction (hover at MOT_THST_HOVER = SimParams.hover_thrust). First-order lag
``motor_time_constant_s``. Reaction torque about body z (FRD, down): +yaw_torque_ratio_m * thrust for CCW rotors,
- for CW (ArduPilot's yaw factors +1/-1). Roll/pitch torques from the rotor positions on ``arm_length_m``.
"""

from __future__ import annotations

import collections
import json
import logging
import math
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .vehicle import G
from .world import World

MAGIC_16, MAGIC_32 = 18458, 29569
PACKET_16 = struct.Struct("<HHI16H")
PACKET_32 = struct.Struct("<HHI32H")
MAX_RATE_HZ = 20000
MIN_RATE_HZ = 20  # World.step takes dt <= 0.05 s
DEFAULT_PORT = 9002
#: a motor output this far above MOT_PWM_MIN means armed (MOT_SPIN_ARM 0.10 -> 1100 us)
ARMED_PWM_MARGIN = 25

#: ArduPilot HEXA X: (angle from the nose deg, clockwise from above; yaw factor: +1 CCW, -1 CW), motor 1..6
HEXA_X: tuple[tuple[float, int], ...] = ((90.0, -1), (-90.0, 1), (-30.0, -1), (150.0, 1), (30.0, 1), (-150.0, -1))


@dataclass(frozen=True)
class ServoPacket:
    frame_rate: int
    frame_count: int
    pwm: tuple[int, ...]


def parse_servo_packet(data: bytes) -> ServoPacket | str:
    """A SITL servo packet, or the reason it is rejected."""
    if len(data) < 2:
        return f"{len(data)} bytes, too short"
    (magic,) = struct.unpack_from("<H", data)
    if magic == MAGIC_16:
        st = PACKET_16
    elif magic == MAGIC_32:
        st = PACKET_32
    else:
        return f"bad magic {magic} (expected {MAGIC_16} or {MAGIC_32})"
    if len(data) != st.size:
        return f"{len(data)} bytes with magic {magic} (expected {st.size})"
    _, rate, count, *pwm = st.unpack(data)
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        return f"frame_rate {rate} outside {MIN_RATE_HZ}..{MAX_RATE_HZ} Hz"
    return ServoPacket(rate, count, tuple(pwm))


class HexaXMotors:
    """PWM of ArduPilot's HEXA X motors -> rotor thrusts -> (thrust N, tau_x, tau_y, tau_z N m, body FRD)."""

    def __init__(self, thrust_max_total_n: float, arm_m: float, yaw_torque_ratio_m: float,
                 time_constant_s: float = 0.0, pwm_min: float = 1000.0, pwm_max: float = 2000.0,
                 spin_min: float = 0.15, spin_max: float = 0.95, expo: float = 0.65) -> None:
        self.t_max = thrust_max_total_n / 6.0
        self.tc = time_constant_s
        self.pwm_min, self.pwm_max = pwm_min, pwm_max
        self.spin_min, self.spin_max, self.expo = spin_min, spin_max, expo
        self.ratio = yaw_torque_ratio_m
        self.geometry = [(arm_m * math.cos(math.radians(a)), arm_m * math.sin(math.radians(a)), yf)
                         for a, yf in HEXA_X]
        self.thrusts = [0.0] * 6

    def reset(self) -> None:
        self.thrusts = [0.0] * 6

    def thrust_fraction(self, pwm: float) -> float:
        a = (pwm - self.pwm_min) / (self.pwm_max - self.pwm_min)
        x = (a - self.spin_min) / (self.spin_max - self.spin_min)
        x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
        return (1.0 - self.expo) * x + self.expo * x * x

    def pwm_for_fraction(self, frac: float) -> float:
        """Inverse of :meth:`thrust_fraction` (tests, hover PWM)."""
        e = self.expo
        x = frac if e == 0.0 else (-(1.0 - e) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * frac)) / (2.0 * e)
        a = self.spin_min + x * (self.spin_max - self.spin_min)
        return self.pwm_min + a * (self.pwm_max - self.pwm_min)

    def step(self, pwm: tuple[int, ...], dt: float) -> tuple[float, float, float, float]:
        k = 1.0 - math.exp(-dt / self.tc) if self.tc > 0.0 else 1.0
        thrust = tx = ty = tz = 0.0
        for i, (x, y, yf) in enumerate(self.geometry):
            want = self.thrust_fraction(pwm[i]) * self.t_max if pwm[i] > 0 else 0.0
            t = self.thrusts[i] + k * (want - self.thrusts[i])
            self.thrusts[i] = t
            thrust += t
            tx += -y * t  # force -t along body z at (x, y): tau = r x F
            ty += x * t
            tz += yf * self.ratio * t
        return thrust, tx, ty, tz


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


class JsonPhysics:
    """The lock-step protocol logic on a World (no sockets): ``on_packet(bytes) -> reply bytes | None``."""

    def __init__(self, make_world: Callable[[], World], log: logging.Logger | None = None,
                 counters: collections.Counter[str] | None = None) -> None:
        self.make_world = make_world
        self.log = log or logging.getLogger("deckland.sim.json")
        self.counters: collections.Counter[str] = counters if counters is not None else collections.Counter()
        self.world: World = make_world()
        self._new_world_state()
        self.last_count: int | None = None
        self.last_reply: bytes | None = None
        self._bad_log_s = 0.0
        #: called after every physics step (the service publishes truth, serves GNSS from here)
        self.on_step: Callable[[World], None] | None = None

    def _new_world_state(self) -> None:
        w = self.world
        p = w.params
        self.motors = HexaXMotors(w.body.thrust_max_n, p.arm_length_m, p.yaw_torque_ratio_m, p.motor_time_constant_s)
        b = w.body
        self.home_ned = (b.n, b.e, b.d_)
        self._v_prev = (b.vn, b.ve, b.vd)

    def reset(self) -> None:
        self.world = self.make_world()
        self._new_world_state()
        self.last_count = None
        self.last_reply = None

    def _bad(self, reason: str) -> None:
        self.counters["json_bad_packets"] += 1
        now = time.monotonic()
        if now - self._bad_log_s > 5.0:
            self._bad_log_s = now
            self.log.warning("JSON backend: servo packet rejected: %s (%d so far)", reason,
                             self.counters["json_bad_packets"])

    def on_packet(self, data: bytes) -> bytes | None:
        pkt = parse_servo_packet(data)
        if isinstance(pkt, str):
            self._bad(pkt)
            return None
        self.counters["json_frames_in"] += 1
        last = self.last_count
        if last is not None and pkt.frame_count == last:
            self.counters["json_frames_repeated"] += 1
            return self.last_reply
        if last is not None and pkt.frame_count < last:
            self.counters["json_restarts"] += 1
            self.log.info("JSON backend: frame_count %d after %d: SITL restarted, vehicle reset on the deck",
                          pkt.frame_count, last)
            self.reset()
        elif last is not None and pkt.frame_count > last + 1:
            self.counters["json_frames_lost"] += pkt.frame_count - last - 1
        self.last_count = pkt.frame_count
        self._step(pkt)
        self.last_reply = self._reply()
        self.counters["json_frames_out"] += 1
        return self.last_reply

    def _step(self, pkt: ServoPacket) -> None:
        dt = 1.0 / pkt.frame_rate
        w = self.world
        b = w.body
        self._v_prev = (b.vn, b.ve, b.vd)
        self._att_prev = (b.roll, b.pitch, b.yaw)
        # ArduPilot outputs MOT_PWM_MIN (1000) to every motor while disarmed, at least MOT_SPIN_ARM (1100) armed
        w.external_armed = max(pkt.pwm[:6]) > self.motors.pwm_min + ARMED_PWM_MARGIN
        w.step(dt, self.motors.step(pkt.pwm, dt))
        self._dt = dt
        if self.on_step is not None:
            self.on_step(w)

    def _reply(self) -> bytes:
        w = self.world
        b = w.body
        dt = getattr(self, "_dt", 0.0)
        if dt > 0.0:
            an, ae, ad = ((b.vn - self._v_prev[0]) / dt, (b.ve - self._v_prev[1]) / dt,
                          (b.vd - self._v_prev[2]) / dt)
        else:
            an = ae = ad = 0.0
        # specific force (what an accelerometer measures) in body FRD: R^T (a - g)
        fn, fe, fd = an, ae, ad - G
        cf, sf = math.cos(b.roll), math.sin(b.roll)
        ct, st = math.cos(b.pitch), math.sin(b.pitch)
        cp, sp = math.cos(b.yaw), math.sin(b.yaw)
        ax = ct * cp * fn + ct * sp * fe - st * fd
        ay = (sf * st * cp - cf * sp) * fn + (sf * st * sp + cf * cp) * fe + sf * ct * fd
        az = (cf * st * cp + sf * sp) * fn + (cf * st * sp - sf * cp) * fe + cf * ct * fd
        gyro = [b.p, b.q, b.r]
        prev = getattr(self, "_att_prev", None)
        if w.on_deck and prev is not None and dt > 0.0:
            # resting on the deck, the world places the body on the moving deck (attitude from the deck's roll,
            # pitch and the ship's heading) without integrating rates: the gyro must still measure that rotation,
            # or ArduPilot's attitude drifts from the accelerometers' (gravity leaks into its earth-frame
            # acceleration and its land detector never sees the vehicle stationary). Euler rates -> body rates.
            dr = (b.roll - prev[0]) / dt
            dp = (b.pitch - prev[1]) / dt
            dy = math.remainder(b.yaw - prev[2], 2.0 * math.pi) / dt
            gyro = [dr - dy * st, dp * cf + dy * sf * ct, -dp * sf + dy * cf * ct]
        h = self.home_ned
        msg: dict[str, Any] = {
            "timestamp": round(w.t_s, 6),
            "imu": {"gyro": gyro, "accel_body": [ax, ay, az]},
            "position": [b.n - h[0], b.e - h[1], b.d_ - h[2]],
            "velocity": [b.vn, b.ve, b.vd],
            "attitude": [b.roll, b.pitch, b.yaw],
            "quaternion": list(_quaternion(b.roll, b.pitch, b.yaw)),
        }
        return ("\n" + json.dumps(msg, separators=(",", ":")) + "\n").encode()


class JsonServer:
    """UDP socket for :class:`JsonPhysics`: answers each servo packet to the address it came from."""

    def __init__(self, physics: JsonPhysics, host: str = "127.0.0.1", port: int = DEFAULT_PORT) -> None:
        self.physics = physics
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.port = self.sock.getsockname()[1]
        self.peer: tuple[str, int] | None = None

    def fileno(self) -> int:
        return self.sock.fileno()

    def poll(self, timeout_s: float) -> int:
        """Handle every packet waiting (waits up to timeout_s for the first). Returns how many were handled."""
        self.sock.settimeout(timeout_s)
        n = 0
        while True:
            try:
                data, addr = self.sock.recvfrom(2048)
            except (TimeoutError, BlockingIOError):
                return n
            self.sock.settimeout(0.0)
            n += 1
            if addr != self.peer:
                self.physics.log.info("JSON backend: SITL at %s:%d", *addr)
                self.peer = addr
            reply = self.physics.on_packet(data)
            if reply is not None:
                try:
                    self.sock.sendto(reply, addr)
                except OSError as exc:
                    self.physics.counters["json_send_errors"] += 1
                    self.physics.log.warning("JSON backend: reply to %s:%d failed: %s", addr[0], addr[1], exc)

    def close(self) -> None:
        self.sock.close()
