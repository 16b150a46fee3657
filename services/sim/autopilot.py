"""Emulated ArduCopter on its GUIDED MAVLink interface, calibrated against a real ArduCopter SITL.

Reference: ``reference/ardupilot-sitl/README.md`` (ArduCopter V4.7.0-dev, hexa, default parameters). What is emulated
(structure follows ArduPilot's AC_PosControl / AC_AttitudeControl; numbers are the SITL's parameters or measurements):

- Modes by custom_mode: STABILIZE 0, GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17; every switch is accepted (SITL
  accepted all of them, armed or not).
- Arming: refused with FAILED (4) and a severity-2 STATUSTEXT while pre-arm checks fail ("Arm: Gyros inconsistent"
  before ``prearm_ok_after_s``), in GUIDED/LOITER/RTL/LAND/BRAKE before the EKF has a position ("Arm: Need Position
  Estimate"), and in modes that cannot be armed in ("Arm: Mode not armable" for RTL, LAND, BRAKE). "Arming motors" /
  "Disarming motors" (severity 6). Disarm in the air (not landed, non-manual-throttle mode) refused with 4 and no text
  unless forced (param2 21196). HEARTBEAT base_mode 89 disarmed / 217 armed (209/81 in STABILIZE, as measured).
- NAV_TAKEOFF: GUIDED only, armed, landed; refused with 4 otherwise (no text). Acknowledged at once; the motors spool
  for ``takeoff_spool_s`` (SITL: 3.3 s from the command to lift-off), then the vehicle climbs at ``takeoff_speed_mps``
  (WPNAV_SPEED_UP 2.5 m/s, accel 1 m/s^2) holding its horizontal position and heading.
- SET_POSITION_TARGET_LOCAL_NED: obeyed only in GUIDED, only MAV_FRAME_LOCAL_NED (1), only velocity setpoints
  with or without an acceleration (position ignored: type masks 3527 velocity, 2503 velocity + yaw, 1479 velocity +
  yaw rate, 2055 velocity + acceleration + yaw, or any mask with the same meaning). As ArduCopter's velaccel submode
  (``ModeGuided::set_velaccel``, ``AC_PosControl::input_vel_accel_xy/z``): the acceleration is added to the shaper's
  limited correction (``shape_vel_accel``, limit_output false) and moves the target velocity on between setpoints
  (``update_vel_accel``); GUID_TIMEOUT zeroes both. Everything else is ignored silently (counted in
  ``ignored_setpoints``; no ACK, no STATUSTEXT, as ArduCopter does for what it does not support). Note: real
  ArduCopter also flies position targets, acceleration-only targets and frames 7/8/9 (LOCAL_OFFSET_NED, BODY_NED,
  BODY_OFFSET_NED); deckland sends none of these, so the emulation ignores them rather than half-supporting them. Ignored while landed (a takeoff is needed to leave the ground); a velocity setpoint
  during the takeoff climb takes over (velocity submode). Velocities are clipped to the limits of Table 6.7
  (``wpnav_speed_*``).
- Yaw: ignored -> the nose turns toward the direction of travel when the ground speed exceeds 1 m/s (WP_YAW_BEHAVIOR 2,
  "look ahead"), slewed at 60 deg/s; given -> held; yaw rate -> integrated.
- GUID_TIMEOUT: ``guided_timeout_s`` (3 s) after the last velocity setpoint the target velocity is set to zero; the
  vehicle brakes along the shaper and hovers, staying in GUIDED, no STATUSTEXT.
- Position controller: velocity input -> jerk-limited kinematic shaper (sqrt controller, accel 2.5 m/s^2 / jerk
  5 m/s^3 horizontal, 1.0 / 5 vertical) -> integrated position target, position P 1 -> velocity PI (P 2, I 1
  horizontal; P 5 + hover-thrust integrator vertical) -> acceleration -> lean angles (limited to ANGLE_MAX) and thrust.
- Attitude: input shaping with ATC_INPUT_TC 0.15 s and the angular-acceleration limits (1100 deg/s^2 roll/pitch,
  270 deg/s^2 yaw), angle P 4.5, a first-order rate loop (``rate_bandwidth_radps``) -> torques, mixed by the vehicle.
- LAND: 1.5 m/s above LAND_ALT_LOW (10 m above home), 0.5 m/s below, position held; then the motors spool down and
  it disarms (SITL: 2.1 s after touchdown). In other modes a landed vehicle idles its motors and auto-disarms after
  DISARM_DELAY (10 s).
- Land detector (every mode; ``ArduCopter/land_detector.cpp``): landed once, for 1 s (LAND_DETECTOR_TRIGGER_SEC)
  without a break, the thrust is at its lower limit (motors.limit.throttle_lower), a descent is demanded (throttle mix
  at min), the earth-frame acceleration low-passed at 1 Hz is at most 1 m/s^2 and the vertical speed below 1 m/s.
  It is inferred from the controller's own outputs and the navigation state, as ArduCopter does, never from the
  world's contact flag: on a deck pushed on in GUIDED it fires 1-1.5 s after touchdown; a plain disarm is refused
  before it has (EXTENDED_SYS_STATE still in_air), accepted after.
- BRAKE: stops at 7.5 m/s^2 (BRAKE_MODE_DECEL_RATE) and holds; LOITER holds position; RTL climbs to RTL_ALT, flies home
  and lands (simplified). STABILIZE without RC: levels and cuts the throttle (stick low), like ArduCopter would.

Parameters: ``ap_params`` (``ardupilot_params.py``) holds ArduCopter's parameters with its names, types and units;
PARAM_SET of a modelled one (GUID_TIMEOUT, ANGLE_MAX, WPNAV_SPEED*, WPNAV_ACCEL*, PSC_JERK_*, LAND_SPEED*,
LAND_ALT_LOW, DISARM_DELAY, RTL_ALT) changes the behaviour; the others are stored and reported only.

Not emulated: EKF errors (the autopilot's local position is the truth about the EKF origin), RC, failsafes, geofence.
The model runs on the world's simulated clock; no clock reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from deckland.shared.angles import wrap_pi
from deckland.shared.params import update

from .ardupilot_params import ParamStore
from .params import SimParams

STABILIZE, GUIDED, LOITER, RTL, LAND, BRAKE = 0, 4, 5, 6, 9, 17
MODE_NAMES = {STABILIZE: "STABILIZE", GUIDED: "GUIDED", LOITER: "LOITER", RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE"}

MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 0, 2, 3, 4
MAV_LANDED_STATE_UNDEFINED, MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR = 0, 1, 2
MAV_LANDED_STATE_TAKEOFF, MAV_LANDED_STATE_LANDING = 3, 4
MAV_STATE_STANDBY, MAV_STATE_ACTIVE = 3, 4
MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO = 2, 6
MAV_FRAME_LOCAL_NED = 1
FORCE_DISARM_MAGIC = 21196

# type_mask bits
_POS = 1 | 2 | 4
_VEL = 8 | 16 | 32
_ACC = 64 | 128 | 256
_FORCE = 512
_YAW = 1024
_YAW_RATE = 2048
_ZERO3 = (0.0, 0.0, 0.0)

#: type_mask ArduCopter reports in POSITION_TARGET_LOCAL_NED (as measured)
REPORT_MASK_VELOCITY = 3079
REPORT_MASK_POSITION = 3576

G = 9.81
YAW_LOOK_AHEAD_MIN_SPEED_MPS = 1.0
YAW_SLEW_RADPS = math.radians(60.0)
LAND_DETECTOR_TRIGGER_S = 1.0
LAND_DETECTOR_ACCEL_MAX_MPS2 = 1.0
LAND_DETECTOR_VEL_Z_MAX_MPS = 1.0
LAND_DETECTOR_ACCEL_LPF_HZ = 1.0
LAND_SPOOL_DOWN_S = 1.05
BRAKE_DECEL_MPS2 = 7.5
_TWO_PI = 2.0 * math.pi
_INV_INPUT_TC = 1.0 / 0.15  # ATC_INPUT_TC
_ATT_ACCEL_MAX = (math.radians(1100.0), math.radians(1100.0), math.radians(270.0))  # ATC_ACCEL_R/P/Y_MAX
VELZ_FILT_HZ = 5.0  # PSC_VELZ_FLTE
ACCZ_KP = 1.8
ACCZ_KI = 3.6


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """ArduPilot's sqrt_controller (AP_Math/control.cpp)."""
    if second_ord_lim <= 0.0:
        out = error * p
    elif p == 0.0:
        out = math.sqrt(2.0 * second_ord_lim * abs(error))
        out = out if error >= 0.0 else -out
    else:
        linear = second_ord_lim / (p * p)
        if error > linear:
            out = math.sqrt(2.0 * second_ord_lim * (error - linear / 2.0))
        elif error < -linear:
            out = -math.sqrt(2.0 * second_ord_lim * (-error - linear / 2.0))
        else:
            out = error * p
    if dt > 0.0:
        lim = (error if error >= 0.0 else -error) / dt
        if out > lim:
            return lim
        if out < -lim:
            return -lim
    return out


@dataclass
class Commands:
    """What the autopilot asks of the vehicle: collective thrust (N, along -z body) and body torques (N m, FRD)."""

    thrust_n: float = 0.0
    tau_x: float = 0.0
    tau_y: float = 0.0
    tau_z: float = 0.0


class _Shaper1D:
    """ArduPilot's shape_vel_accel + update_pos_vel_accel for one axis (vertical)."""

    __slots__ = ("pos", "vel", "acc")

    def __init__(self) -> None:
        self.pos = self.vel = self.acc = 0.0

    def reset(self, pos: float, vel: float) -> None:
        self.pos, self.vel, self.acc = pos, vel, 0.0

    def step(self, vel_input: float, accel_input: float, accel_max: float, jerk_max: float, dt: float) -> None:
        err = vel_input - self.vel
        kpa = jerk_max / accel_max
        a_t = sqrt_controller(err, kpa, jerk_max, dt)
        # the correction is limited, the input acceleration added after it (GUIDED: limit_output false)
        a_t = max(-accel_max, min(accel_max, a_t)) + accel_input
        da = a_t - self.acc
        lim = jerk_max * dt
        self.acc += max(-lim, min(lim, da))
        self.pos += self.vel * dt + 0.5 * self.acc * dt * dt
        self.vel += self.acc * dt


class _Shaper2D:
    """shape_vel_accel_xy + update_pos_vel_accel_xy (vector form, limits on the vector length)."""

    __slots__ = ("pn", "pe", "vn", "ve", "an", "ae")

    def __init__(self) -> None:
        self.pn = self.pe = self.vn = self.ve = self.an = self.ae = 0.0

    def reset(self, pn: float, pe: float, vn: float, ve: float) -> None:
        self.pn, self.pe, self.vn, self.ve, self.an, self.ae = pn, pe, vn, ve, 0.0, 0.0

    def step(self, vn_in: float, ve_in: float, an_in: float, ae_in: float, accel_max: float, jerk_max: float,
             dt: float) -> None:
        en, ee = vn_in - self.vn, ve_in - self.ve
        e = math.hypot(en, ee)
        if e > 0.0:
            a = sqrt_controller(e, jerk_max / accel_max, jerk_max, dt)
            a = min(a, accel_max)
            tn, te = en / e * a + an_in, ee / e * a + ae_in
        else:
            tn, te = an_in, ae_in
        dn, de = tn - self.an, te - self.ae
        d = math.hypot(dn, de)
        lim = jerk_max * dt
        if d > lim:
            dn, de = dn / d * lim, de / d * lim
        self.an += dn
        self.ae += de
        h = 0.5 * dt * dt
        self.pn += self.vn * dt + self.an * h
        self.pe += self.ve * dt + self.ae * h
        self.vn += self.an * dt
        self.ve += self.ae * dt


class ArduCopterModel:
    """ArduCopter GUIDED-interface emulation. Driven by :meth:`update` from the World every step; commanded by the
    MAVLink server (or tests) through the methods below. Units SI; positions in the autopilot local NED frame."""

    def __init__(self, params: SimParams | None = None, mass_kg: float | None = None,
                 thrust_max_n: float | None = None, inertia: tuple[float, float, float] | None = None,
                 rate_bandwidth_radps: float = 25.0, takeoff_spool_s: float = 3.3, prearm_ok_after_s: float = 0.0):
        p = params or SimParams()
        self.p = p
        #: ArduCopter's parameters (PARAM protocol); modelled ones set over MAVLink override ``p``
        self.ap_params = ParamStore(p)
        self.mass = mass_kg if mass_kg is not None else p.mass_kg
        self.thrust_max_n = thrust_max_n if thrust_max_n is not None else self.mass * G / p.hover_thrust
        self.inertia = inertia or (p.inertia_xx_kgm2, p.inertia_yy_kgm2, p.inertia_zz_kgm2)
        self.rate_bw = rate_bandwidth_radps
        self.takeoff_spool_s = takeoff_spool_s
        self.prearm_ok_after_s = prearm_ok_after_s
        # public state
        self.custom_mode: int = STABILIZE
        self.armed: bool = False
        self.time_boot_ms: int = 0
        self.land_complete = True
        self.ignored_setpoints = 0
        self.accepted_setpoints = 0
        self.commands = Commands()
        #: the Lua scripts (SCR_ENABLE 1; services/sim/scripting.py), run every step before the flight mode
        self.scripting: Any = None
        # clock
        self._t = 0.0
        # navigation state (autopilot local NED), set by update()
        self.n = self.e = self.d = 0.0
        self.vn = self.ve = self.vd = 0.0
        self.roll = self.pitch = self.yaw = 0.0
        self.pr = self.qr = self.rr = 0.0
        self.home_ned = (0.0, 0.0, 0.0)
        # guided
        self._submode = "velocity"  # velocity | takeoff | position
        self._sp_vel = (0.0, 0.0, 0.0)
        self._sp_acc = _ZERO3  # acceleration target (type masks with acceleration), m/s^2 NED
        self._sp_time = -1e9
        self._sp_yaw_mode = "look_ahead"  # look_ahead | fixed | rate
        self._sp_yaw = 0.0
        self._sp_yaw_rate = 0.0
        self._timed_out = True
        self._takeoff_alt_m = 0.0
        self._takeoff_t0 = 0.0
        self._takeoff_climbing = False
        # controllers
        self._xy = _Shaper2D()
        self._z = _Shaper1D()
        self._ivn = self._ive = 0.0
        self._iz = 0.0
        self._yaw_cmd = 0.0  # heading the yaw controller is asked to reach (slewed)
        self._att = [0.0, 0.0, 0.0]  # attitude target (roll, pitch, yaw)
        self._att_rate = [0.0, 0.0, 0.0]
        self._brake_accel = p.accel_xy_mps2
        self._rtl_stage = ""
        # land detector / spool
        self._on_surface_s = 0.0  # how long the land detector's conditions have held
        self._acc_f = [0.0, 0.0, 0.0]  # earth-frame acceleration, 1 Hz low-pass (land_accel_ef_filter)
        self._v_prev: tuple[float, float, float] | None = None
        self._landed_since = None  # type: float | None
        self._spool = 0.0  # 0..1 fraction of hover thrust allowed while spooling
        self._statustexts: list[tuple[int, str]] = []
        self._thrust_cmd = 0.0
        self._ia = 0.0
        self._ad_meas: float | None = None
        self._rate_k_dt = -1.0
        self._rate_k = 0.0
        self._fz_dt = -1.0
        self._fz_a = 1.0
        self._evd_f = 0.0

    # ======================================================================================== MAVLink-facing API
    def set_params(self, params: SimParams) -> None:
        """New world parameters; the ArduCopter parameters set over MAVLink (PARAM_SET) stay in force."""
        self.ap_params.refresh(params)
        self.p = update(params, self.ap_params.overrides) if self.ap_params.overrides else params

    def param_set(self, name: str, value: float) -> tuple[int, str, float, int] | None:
        """PARAM_SET: (index, name, stored value, MAV_PARAM_TYPE), or None (unknown name, non-finite value).
        A modelled parameter changes the emulation's behaviour from the next step."""
        got = self.ap_params.set(name, value, self.p)
        if got is not None and self.ap_params.overrides:
            self.p = update(self.p, self.ap_params.overrides)
        return got

    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get(self.custom_mode, f"UNKNOWN({self.custom_mode})")

    def _text(self, severity: int, text: str) -> None:
        self._statustexts.append((severity, text))

    def pop_statustexts(self) -> list[tuple[int, str]]:
        out, self._statustexts = self._statustexts, []
        return out

    def ekf_position_ok(self) -> bool:
        return self._t >= self.p.ekf_position_ok_after_s

    def arm(self, arm: bool, force: bool = False) -> tuple[int, str | None]:
        """MAV_CMD_COMPONENT_ARM_DISARM. Returns (MAV_RESULT, STATUSTEXT sent with it or None)."""
        if arm:
            if self.armed:
                return MAV_RESULT_ACCEPTED, None
            if not force:
                reason = None
                if self._t < self.prearm_ok_after_s:
                    reason = "Arm: Gyros inconsistent"
                elif self.custom_mode in (RTL, LAND, BRAKE):
                    reason = "Arm: Mode not armable"
                elif (self.p.arming_check_position and self.custom_mode != STABILIZE
                      and not self.ekf_position_ok()):
                    reason = "Arm: Need Position Estimate"
                if reason:
                    self._text(MAV_SEVERITY_CRITICAL, reason)
                    return MAV_RESULT_FAILED, reason
            self.armed = True
            self.land_complete = True
            self._landed_since = self._t
            self.home_ned = (self.n, self.e, self.d)
            self._reset_controllers()
            self._text(MAV_SEVERITY_INFO, "Arming motors")
            return MAV_RESULT_ACCEPTED, "Arming motors"
        if not self.armed:
            return MAV_RESULT_ACCEPTED, None
        if not force and not self.land_complete and self.custom_mode != STABILIZE:
            return MAV_RESULT_FAILED, None
        self._disarm()
        return MAV_RESULT_ACCEPTED, "Disarming motors"

    def _disarm(self) -> None:
        self.armed = False
        self.land_complete = True
        self._takeoff_climbing = False
        self._text(MAV_SEVERITY_INFO, "Disarming motors")

    def takeoff(self, altitude_m: float) -> tuple[int, str | None]:
        """MAV_CMD_NAV_TAKEOFF (param7 = altitude above home, m)."""
        if not self.armed or self.custom_mode != GUIDED or not self.land_complete:
            return MAV_RESULT_FAILED, None
        if not math.isfinite(altitude_m) or altitude_m <= 0.0:
            return MAV_RESULT_FAILED, None
        self._submode = "takeoff"
        self._takeoff_alt_m = altitude_m
        self._takeoff_t0 = self._t
        self._takeoff_climbing = False
        self._yaw_cmd = self.yaw
        return MAV_RESULT_ACCEPTED, None

    def set_mode(self, custom_mode: int) -> tuple[int, str | None]:
        """MAV_CMD_DO_SET_MODE / SET_MODE with a custom mode."""
        if custom_mode not in MODE_NAMES:
            return MAV_RESULT_FAILED, None
        if custom_mode == self.custom_mode:
            return MAV_RESULT_ACCEPTED, None
        self.custom_mode = custom_mode
        self._enter_mode()
        return MAV_RESULT_ACCEPTED, None

    def set_position_target_local_ned(self, frame: int, type_mask: int, x: float, y: float, z: float, vx: float,
                                      vy: float, vz: float, afx: float, afy: float, afz: float, yaw: float,
                                      yaw_rate: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED. Silently ignored unless GUIDED, frame 1 and a velocity mask (position
        ignored), with or without acceleration (ArduCopter's set_velaccel: acceleration used unless all three of
        its ignore bits are set)."""
        use_acc = (type_mask & _ACC) != _ACC
        ok = (self.custom_mode == GUIDED and frame == MAV_FRAME_LOCAL_NED
              and (type_mask & _POS) == _POS and (type_mask & _VEL) == 0
              and not (type_mask & _FORCE) and (type_mask & (_YAW | _YAW_RATE)) != 0
              and all(math.isfinite(v) for v in (vx, vy, vz))
              and (not use_acc or all(math.isfinite(v) for v in (afx, afy, afz))))
        if ok and not (type_mask & _YAW) and not math.isfinite(yaw):
            ok = False
        if ok and not (type_mask & _YAW_RATE) and not math.isfinite(yaw_rate):
            ok = False
        if not ok or self.land_complete:  # on the ground (also spooling for a takeoff): ignored
            self.ignored_setpoints += 1
            return
        if not (type_mask & _YAW):
            yaw_mode = "fixed"
        elif not (type_mask & _YAW_RATE):
            yaw_mode = "rate"
        else:
            yaw_mode = "look_ahead"
        self._set_velaccel(vx, vy, vz, (afx, afy, afz) if use_acc else _ZERO3, yaw_mode, yaw, yaw_rate)
        self.accepted_setpoints += 1

    def _set_velaccel(self, vx: float, vy: float, vz: float, acc: tuple[float, float, float], yaw_mode: str,
                      yaw: float, yaw_rate: float) -> None:
        """ModeGuided::set_velaccel: the velocity (limited to WPNAV_SPEED / _UP / _DN) and acceleration target."""
        p = self.p
        vh = math.hypot(vx, vy)
        if vh > p.wpnav_speed_mps:
            vx, vy = vx / vh * p.wpnav_speed_mps, vy / vh * p.wpnav_speed_mps
        vz = max(-p.wpnav_speed_up_mps, min(p.wpnav_speed_dn_mps, vz))
        if self._submode != "velocity":
            self._submode = "velocity"
            self._takeoff_climbing = False
        self._sp_vel = (vx, vy, vz)
        self._sp_acc = acc
        self._sp_time = self._t
        self._timed_out = False
        self._sp_yaw_mode = yaw_mode
        if yaw_mode == "fixed":
            self._sp_yaw = yaw
        elif yaw_mode == "rate":
            self._sp_yaw_rate = yaw_rate

    def script_set_velaccel(self, vn: float, ve: float, vd: float, an: float, ae: float, ad: float,
                            yaw_rad: float | None) -> bool:
        """A Lua script's ``vehicle:set_target_velaccel_NED`` (Copter::set_target_velaccel_NED): refused outside
        GUIDED, on the ground and for non-finite values; ``yaw_rad`` None keeps the mask's default (look ahead)."""
        vals = (vn, ve, vd, an, ae, ad, 0.0 if yaw_rad is None else yaw_rad)
        if self.custom_mode != GUIDED or self.land_complete or not all(math.isfinite(v) for v in vals):
            return False
        self._set_velaccel(vn, ve, vd, (an, ae, ad), "look_ahead" if yaw_rad is None else "fixed",
                           0.0 if yaw_rad is None else yaw_rad, 0.0)
        return True

    def received(self, msgid: int, sysid: int, compid: int, payload: bytes) -> None:
        """A MAVLink message as received (after ArduPilot handled it): to the Lua scripts that registered it."""
        if self.scripting is not None:
            self.scripting.received(msgid, sysid, compid, payload, self.time_boot_ms)

    def _takeoff_pending(self) -> bool:
        return self.custom_mode == GUIDED and self._submode == "takeoff"

    def landed_state(self) -> int:
        if not self.armed or self.land_complete:
            if self.armed and self._takeoff_pending():
                return MAV_LANDED_STATE_TAKEOFF
            return MAV_LANDED_STATE_ON_GROUND
        if self._takeoff_pending():
            return MAV_LANDED_STATE_TAKEOFF
        if self.custom_mode == LAND or (self.custom_mode == RTL and self._rtl_stage == "land"):
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    def base_mode(self) -> int:
        # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED 1 | STABILIZE_ENABLED 16 | MANUAL_INPUT 64 (| GUIDED 8) (| SAFETY_ARMED 128)
        base = 1 | 16 | 64
        if self.custom_mode != STABILIZE:
            base |= 8
        if self.armed:
            base |= 128
        return base

    def system_status(self) -> int:
        return MAV_STATE_ACTIVE if self.armed and not self.land_complete else MAV_STATE_STANDBY

    def position_target(self) -> dict[str, Any] | None:
        """POSITION_TARGET_LOCAL_NED as ArduCopter reports it (GUIDED only; None when it would not be sent)."""
        if self.custom_mode != GUIDED:
            return None
        if self._submode in ("takeoff", "position"):
            mask = REPORT_MASK_POSITION
            vel = (0.0, 0.0, 0.0)
        else:
            mask = REPORT_MASK_VELOCITY
            vel = (0.0, 0.0, 0.0) if self._timed_out else self._sp_vel
        return {"time_boot_ms": self.time_boot_ms, "coordinate_frame": MAV_FRAME_LOCAL_NED, "type_mask": mask,
                "x": 0.0, "y": 0.0, "z": 0.0, "vx": vel[0], "vy": vel[1], "vz": vel[2],
                "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0, "yaw_rate": 0.0}

    # ======================================================================================== modes
    def _reset_controllers(self) -> None:
        self._xy.reset(self.n, self.e, self.vn, self.ve)
        self._z.reset(self.d, self.vd)
        self._ivn = self._ive = 0.0
        self._iz = 0.0
        self._ia = 0.0
        self._evd_f = 0.0
        self._att = [self.roll, self.pitch, self.yaw]
        self._att_rate = [0.0, 0.0, 0.0]
        self._yaw_cmd = self.yaw

    def _enter_mode(self) -> None:
        m = self.custom_mode
        # every mode starts its position controller from the current position and velocity (stopping point)
        self._xy.reset(self.n, self.e, self.vn, self.ve)
        self._z.reset(self.d, self.vd)
        self._brake_accel = self.p.accel_xy_mps2
        if m == GUIDED:
            # ArduCopter (4.5+) starts GUIDED in the velocity submode with a zero target
            self._submode = "velocity"
            self._sp_vel, self._sp_acc = (0.0, 0.0, 0.0), _ZERO3
            self._timed_out = True
            self._sp_yaw_mode = "look_ahead"
        elif m == BRAKE:
            self._brake_accel = BRAKE_DECEL_MPS2
        elif m == RTL:
            self._rtl_stage = "climb"
        self._takeoff_climbing = False
        self._yaw_cmd = self.yaw

    # ======================================================================================== the loop
    def update(self, dt: float, n: float, e: float, d: float, vn: float, ve: float, vd: float, roll: float,
               pitch: float, yaw: float, p_radps: float, q_radps: float, r_radps: float, on_surface: bool,
               ad_meas: float | None = None) -> Commands:
        """Advance the autopilot by dt with the navigation state (autopilot local NED; body rates FRD) and whether the
        vehicle rests on a surface (kept for callers; the land detector infers landing from throttle and motion,
        as ArduCopter does)."""
        self._t += dt
        self.time_boot_ms = int(round(self._t * 1000.0))
        if self._v_prev is not None and dt > 0.0:
            k = 1.0 - math.exp(-_TWO_PI * LAND_DETECTOR_ACCEL_LPF_HZ * dt)
            for i, (v, v0) in enumerate(zip((vn, ve, vd), self._v_prev, strict=True)):
                self._acc_f[i] += k * ((v - v0) / dt - self._acc_f[i])
        self._v_prev = (vn, ve, vd)
        self.n, self.e, self.d, self.vn, self.ve, self.vd = n, e, d, vn, ve, vd
        self.roll, self.pitch, self.yaw = roll, pitch, yaw
        self.pr, self.qr, self.rr = p_radps, q_radps, r_radps
        self._ad_meas = ad_meas
        if self.scripting is not None:
            self.scripting.tick(self.time_boot_ms)
        c = self.commands
        if not self.armed:
            c.thrust_n = c.tau_x = c.tau_y = c.tau_z = 0.0
            self._reset_controllers()
            return c
        p = self.p
        mode = self.custom_mode
        # ------------------------------------------------------------ land detector
        if self.land_complete:
            self._on_surface_s = 0.0
            if self._landed_since is not None and p.disarm_delay_s > 0 and mode != LAND and not self._takeoff_pending():
                if self._t - self._landed_since >= p.disarm_delay_s:
                    self._disarm()
                    c.thrust_n = c.tau_x = c.tau_y = c.tau_z = 0.0
                    return c
            if mode == LAND or (mode == RTL and self._rtl_stage == "land"):
                if self._landed_since is not None and self._t - self._landed_since >= LAND_SPOOL_DOWN_S:
                    self._disarm()
                    c.thrust_n = c.tau_x = c.tau_y = c.tau_z = 0.0
                    return c
        else:
            if self._landed_conditions():
                self._on_surface_s += dt
                if self._on_surface_s >= LAND_DETECTOR_TRIGGER_S:
                    self.land_complete = True
                    self._landed_since = self._t
                    self._submode = "velocity" if mode == GUIDED else self._submode
                    self._sp_vel, self._sp_acc = (0.0, 0.0, 0.0), _ZERO3
                    self._timed_out = True
            else:
                self._on_surface_s = 0.0
        # ------------------------------------------------------------ on the ground
        if self.land_complete:
            if mode == GUIDED and self._submode == "takeoff":
                return self._takeoff_spool(dt)
            return self._ground_idle()
        # ------------------------------------------------------------ mode logic -> velocity inputs
        vin_n = vin_e = 0.0
        vin_d = 0.0
        ain = _ZERO3
        accel_xy = p.accel_xy_mps2
        yaw_mode = "hold"
        thrust_override = None
        if mode == GUIDED:
            if self._submode == "takeoff":
                vin_d = self._takeoff_climb_velocity(dt)
            elif self._submode == "velocity":
                if not self._timed_out and self._t - self._sp_time >= p.guided_timeout_s - 1e-9:
                    self._timed_out = True
                if not self._timed_out:
                    vin_n, vin_e, vin_d = self._sp_vel
                    ain = self._sp_acc
                yaw_mode = self._sp_yaw_mode
            else:  # position hold
                pass
        elif mode == LAND:
            vin_d = self._land_speed()
        elif mode == BRAKE:
            accel_xy = self._brake_accel
        elif mode == LOITER:
            pass
        elif mode == RTL:
            vin_n, vin_e, vin_d = self._rtl_velocity(dt)
        elif mode == STABILIZE:
            thrust_override = 0.0  # no RC: throttle stick low
        # ------------------------------------------------------------ position controller
        if thrust_override is None:
            an, ae, ad = self._pos_control(dt, vin_n, vin_e, vin_d, accel_xy, ain)
            if ain != _ZERO3:  # update_vel_accel: the target velocity moves on with its acceleration
                self._sp_vel = (vin_n + ain[0] * dt, vin_e + ain[1] * dt, vin_d + ain[2] * dt)
        else:
            an = ae = 0.0
            ad = 0.0
            self._xy.reset(self.n, self.e, self.vn, self.ve)
            self._z.reset(self.d, self.vd)
        # ------------------------------------------------------------ yaw target
        self._update_yaw(dt, yaw_mode)
        # ------------------------------------------------------------ accel -> lean angles, thrust
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        a_fwd = an * cy + ae * sy
        a_right = -an * sy + ae * cy
        pitch_t = math.atan2(-a_fwd, G)
        roll_t = math.atan2(a_right * math.cos(pitch_t), G)
        lim = math.radians(p.lean_angle_max_deg)
        roll_t = max(-lim, min(lim, roll_t))
        pitch_t = max(-lim, min(lim, pitch_t))
        cosf = max(0.5, math.cos(self.roll) * math.cos(self.pitch))
        if thrust_override is None:
            thrust = self.mass * self._accel_z_loop(dt, ad) / cosf
        else:
            thrust = thrust_override
        thrust = max(0.0, min(self.thrust_max_n, thrust))
        self._thrust_cmd = thrust
        self._attitude(dt, roll_t, pitch_t, self._yaw_cmd, thrust)
        return c

    # ------------------------------------------------------------------------------------------ helpers
    def _landed_conditions(self) -> bool:
        """ArduCopter's land detector conditions this tick (see the module docstring)."""
        a = self._acc_f
        return (self._thrust_cmd <= 1e-6 and self._descend_intent()
                and math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) <= LAND_DETECTOR_ACCEL_MAX_MPS2
                and abs(self.vd) < LAND_DETECTOR_VEL_Z_MAX_MPS)

    def _descend_intent(self) -> bool:
        m = self.custom_mode
        if m == LAND or (m == RTL and self._rtl_stage == "land"):
            return True
        if m == STABILIZE:
            return True
        if m == GUIDED and self._submode == "velocity" and not self._timed_out:
            return self._sp_vel[2] > 0.05
        return False

    def _ground_idle(self) -> Commands:
        c = self.commands
        c.thrust_n = c.tau_x = c.tau_y = c.tau_z = 0.0
        self._thrust_cmd = 0.0
        self._reset_controllers()
        return c

    def _takeoff_spool(self, dt: float) -> Commands:
        """Motors spooling up for takeoff; the vehicle stays on the ground until the climb starts."""
        c = self.commands
        frac = (self._t - self._takeoff_t0) / self.takeoff_spool_s
        self._reset_controllers()
        if frac < 1.0:
            c.thrust_n = 0.9 * self.mass * G * max(0.0, frac)
            c.tau_x = c.tau_y = c.tau_z = 0.0
            self._thrust_cmd = c.thrust_n
            return c
        # throttle above the non-takeoff level: ArduCopter clears land_complete and climbs
        self.land_complete = False
        self._landed_since = None
        self._takeoff_climbing = True
        self._xy.reset(self.n, self.e, 0.0, 0.0)
        self._z.reset(self.d, 0.0)
        self._yaw_cmd = self.yaw
        c.thrust_n = 0.9 * self.mass * G
        return c

    def _takeoff_climb_velocity(self, dt: float) -> float:
        p = self.p
        target_d = self.home_ned[2] - self._takeoff_alt_m
        err_up = self._z.pos - target_d  # positive: target above
        if err_up <= 0.02 and abs(self._z.vel) < 0.05:
            self._submode = "position"
            self._takeoff_climbing = False
            return 0.0
        v_up = sqrt_controller(err_up, 1.0, 0.7 * p.accel_z_mps2, dt)
        v_up = min(v_up, p.takeoff_speed_mps)
        return -v_up

    def _land_speed(self) -> float:
        p = self.p
        height = self.home_ned[2] - self.d
        return p.land_speed_high_mps if height > p.land_alt_low_m else p.land_speed_mps

    def _rtl_velocity(self, dt: float) -> tuple[float, float, float]:
        p = self.p
        hn, he, hd = self.home_ned
        height = hd - self.d
        if self._rtl_stage == "climb":
            if height < p.rtl_alt_m - 0.2:
                return 0.0, 0.0, -min(p.wpnav_speed_up_mps, sqrt_controller(p.rtl_alt_m - height, 1.0, 0.5, dt))
            self._rtl_stage = "return"
        if self._rtl_stage == "return":
            dn, de = hn - self._xy.pn, he - self._xy.pe
            dist = math.hypot(dn, de)
            if dist < 0.5 and math.hypot(self.vn, self.ve) < 0.3:
                self._rtl_stage = "land"
            else:
                v = min(p.wpnav_speed_mps, sqrt_controller(dist, 1.0, p.accel_xy_mps2, dt))
                return (dn / dist * v, de / dist * v, 0.0) if dist > 0 else (0.0, 0.0, 0.0)
        return 0.0, 0.0, self._land_speed()

    def _pos_control(self, dt: float, vin_n: float, vin_e: float, vin_d: float, accel_xy: float,
                     ain: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
        p = self.p
        xy, z = self._xy, self._z
        ain_n, ain_e, ain_d = ain
        xy.step(vin_n, vin_e, ain_n, ain_e, accel_xy,
                p.jerk_xy_mps3 if accel_xy <= p.accel_xy_mps2 else 3.0 * accel_xy, dt)
        z.step(vin_d, ain_d, p.accel_z_mps2, p.jerk_z_mps3, dt)
        # horizontal: position P (sqrt controller) + velocity PI + acceleration feedforward
        en, ee = xy.pn - self.n, xy.pe - self.e
        e = math.hypot(en, ee)
        if e > 0.0:
            k = sqrt_controller(e, 1.0, p.accel_xy_mps2, dt) / e
            cn, ce = en * k, ee * k
        else:
            cn = ce = 0.0
        vtn, vte = xy.vn + cn, xy.ve + ce
        evn, eve = vtn - self.vn, vte - self.ve
        an = xy.an + 2.0 * evn + self._ivn
        ae = xy.ae + 2.0 * eve + self._ive
        amax = G * math.tan(math.radians(p.lean_angle_max_deg))
        ah = math.hypot(an, ae)
        if ah > amax:
            an, ae = an / ah * amax, ae / ah * amax
        else:  # integrate only when not saturated (ArduPilot's limit vector)
            self._ivn += 1.0 * evn * dt
            self._ive += 1.0 * eve * dt
            ih = math.hypot(self._ivn, self._ive)
            if ih > 10.0:
                self._ivn, self._ive = self._ivn / ih * 10.0, self._ive / ih * 10.0
        # vertical: position P + velocity P 5 + integrator (ArduPilot's accel-loop I: hover throttle learning)
        ez = z.pos - self.d
        vtd = z.vel + sqrt_controller(ez, 1.0, p.accel_z_mps2 * 2.5, dt)
        # PSC_VELZ error filter (5 Hz), exact first order
        if dt != self._fz_dt:
            self._fz_dt = dt
            self._fz_a = 1.0 - math.exp(-dt * 2.0 * math.pi * VELZ_FILT_HZ)
        self._evd_f += self._fz_a * (vtd - self.vd - self._evd_f)
        evd = self._evd_f
        ad = z.acc + 5.0 * evd + self._iz
        ad = max(-G * 2.0, min(G * 0.95, ad))
        self._iz += 1.0 * evd * dt
        self._iz = max(-3.0, min(3.0, self._iz))
        return an, ae, ad

    def _accel_z_loop(self, dt: float, ad_target: float) -> float:
        """ArduPilot's vertical acceleration PID (PSC_ACCZ_P 0.5, I 1.0 on the measured acceleration, in throttle
        units; at MOT_THST_HOVER 0.39 / MOT_THST_EXPO 0.65 that is ~1.8 and ~3.6 (m/s^2) per (m/s^2)). Returns the
        upward specific thrust wanted (m/s^2)."""
        if self._ad_meas is None:
            return G - ad_target
        err = self._ad_meas - ad_target  # positive: accelerating down more than wanted -> more thrust
        self._ia = max(-5.0, min(5.0, self._ia + ACCZ_KI * err * dt))
        return G + ACCZ_KP * err + self._ia

    def _update_yaw(self, dt: float, yaw_mode: str) -> None:
        if yaw_mode == "look_ahead":
            if math.hypot(self.vn, self.ve) > YAW_LOOK_AHEAD_MIN_SPEED_MPS:
                want = math.atan2(self.ve, self.vn)
            else:
                want = self._yaw_cmd
        elif yaw_mode == "fixed":
            want = self._sp_yaw
        elif yaw_mode == "rate":
            want = self._yaw_cmd + max(-YAW_SLEW_RADPS, min(YAW_SLEW_RADPS, self._sp_yaw_rate)) * dt
        else:
            want = self._yaw_cmd
        err = wrap_pi(want - self._yaw_cmd)
        step = YAW_SLEW_RADPS * dt
        self._yaw_cmd = wrap_pi(self._yaw_cmd + max(-step, min(step, err)))

    def _attitude(self, dt: float, roll_c: float, pitch_c: float, yaw_c: float, thrust: float) -> None:
        """Input shaping (ATC_INPUT_TC, accel limits) -> angle P 4.5 -> first-order rate loop -> torques."""
        att, rate = self._att, self._att_rate
        for i, cmd in ((0, roll_c), (1, pitch_c), (2, yaw_c)):
            err = cmd - att[i]
            if i == 2:
                err = (err + math.pi) % _TWO_PI - math.pi
            amax = _ATT_ACCEL_MAX[i]
            desired = sqrt_controller(err, _INV_INPUT_TC, amax, dt)
            lim = amax * dt
            d = desired - rate[i]
            rate[i] += lim if d > lim else (-lim if d < -lim else d)
            att[i] += rate[i] * dt
        att[2] = (att[2] + math.pi) % _TWO_PI - math.pi
        # Euler-rate targets with the angle P correction, converted to body rates (eq 3.8)
        kp = 4.5
        fd = rate[0] + kp * (att[0] - self.roll)
        td = rate[1] + kp * (att[1] - self.pitch)
        yd = rate[2] + kp * wrap_pi(att[2] - self.yaw)
        cf, sf = math.cos(self.roll), math.sin(self.roll)
        ct, st = math.cos(self.pitch), math.sin(self.pitch)
        p_c = fd - st * yd
        q_c = cf * td + sf * ct * yd
        r_c = -sf * td + cf * ct * yd
        jx, jy, jz = self.inertia
        if dt != self._rate_k_dt:
            self._rate_k_dt = dt
            self._rate_k = (1.0 - math.exp(-self.rate_bw * dt)) / dt
        k = self._rate_k
        pr, qr, rr = self.pr, self.qr, self.rr
        c = self.commands
        c.thrust_n = thrust
        c.tau_x = jx * k * (p_c - pr) + (jz - jy) * qr * rr
        c.tau_y = jy * k * (q_c - qr) + (jx - jz) * rr * pr
        c.tau_z = jz * k * (r_c - rr) + (jy - jx) * pr * qr
