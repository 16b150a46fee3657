"""MAVLink (pymavlink, MAVLink 2, ardupilotmega dialect) <-> deckland: decode autopilot messages into the core's
events and AutopilotOdometry, encode the core's outputs into MAVLink messages. Pure functions and small stateful
converters; no I/O.
"""

from __future__ import annotations

import math
from typing import Any

from deckland.shared.messages import AutopilotOdometry
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from . import ardupilot as ap
from .ap_params import ParamValueIn, SendParamRequestRead
from .core import (
    AutopilotEvent,
    CommandAckIn,
    ExtendedSysStateIn,
    GlobalPositionIn,
    HeartbeatIn,
    MavOut,
    SendCommandLong,
    SendHeartbeat,
    SendSetpoint,
    StatusTextIn,
    SysStatusIn,
)

MAVLink = mavlink2.MAVLink
MAVLinkMessage = mavlink2.MAVLink_message


def new_mavlink(source_system: int, source_component: int) -> Any:
    """A MAVLink 2 encoder/parser (robust parsing: bad bytes become BAD_DATA messages, never exceptions)."""
    mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    mav.robust_parsing = True
    return mav


def source(msg: Any) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def decode_event(msg: Any) -> AutopilotEvent | None:
    """A MAVLink message -> the core's event, or None for messages the core does not use."""
    t = msg.get_type()
    sysid, compid = source(msg)
    if t == "HEARTBEAT":
        return HeartbeatIn(sysid, compid, msg.type, msg.autopilot, msg.base_mode, msg.custom_mode, msg.system_status)
    if t == "COMMAND_ACK":
        return CommandAckIn(sysid, compid, msg.command, msg.result,
                            int(getattr(msg, "target_system", 0) or 0), int(getattr(msg, "target_component", 0) or 0))
    if t == "STATUSTEXT":
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        return StatusTextIn(sysid, compid, msg.severity, text.rstrip("\x00").strip())
    if t == "SYS_STATUS":
        mv = msg.voltage_battery
        volts = 0.0 if mv in (0, 0xFFFF) else mv / 1000.0
        return SysStatusIn(sysid, compid, volts, float(msg.battery_remaining))
    if t == "EXTENDED_SYS_STATE":
        return ExtendedSysStateIn(sysid, compid, msg.landed_state)
    if t == "PARAM_VALUE":
        pid = msg.param_id
        name = (pid.decode("ascii", "replace") if isinstance(pid, bytes | bytearray) else str(pid))
        return ParamValueIn(sysid, compid, name.split("\x00", 1)[0], float(msg.param_value), msg.param_type,
                            msg.param_count, msg.param_index)
    if t == "GLOBAL_POSITION_INT":
        return GlobalPositionIn(sysid, compid, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0, msg.relative_alt / 1000.0)
    return None


class BootClock:
    """Maps the autopilot's time_boot_ms to UNIX time: offset = the smallest (receive time - boot time) seen,
    which is the transport delay's lower envelope; it leaks slowly upward to follow clock drift and resets when
    the autopilot reboots (boot time goes backwards)."""

    LEAK_PER_SAMPLE_S = 1e-5

    def __init__(self) -> None:
        self.offset_s: float | None = None
        self._last_boot_s = -math.inf

    def to_unix(self, boot_s: float, recv_s: float) -> float:
        sample = recv_s - boot_s
        if self.offset_s is None or boot_s < self._last_boot_s - 1.0:
            self.offset_s = sample
        else:
            self.offset_s = min(self.offset_s + self.LEAK_PER_SAMPLE_S, sample)
        self._last_boot_s = boot_s
        return boot_s + self.offset_s


class OdometryBuilder:
    """LOCAL_POSITION_NED + the latest ATTITUDE -> AutopilotOdometry (autopilot local NED, EKF origin)."""

    def __init__(self) -> None:
        self.clock = BootClock()
        self.attitude: tuple[float, float, float] | None = None  # roll, pitch, yaw rad
        self.attitude_boot_s = 0.0

    @property
    def yaw_rad(self) -> float | None:
        return self.attitude[2] if self.attitude is not None else None

    def on_attitude(self, msg: Any) -> None:
        r, p, y = float(msg.roll), float(msg.pitch), float(msg.yaw)
        if all(math.isfinite(v) for v in (r, p, y)):
            self.attitude = (r, p, y)
            self.attitude_boot_s = msg.time_boot_ms / 1000.0

    def on_local_position(self, msg: Any, recv_s: float, now: float) -> AutopilotOdometry | None:
        """None until an ATTITUDE arrived, or when a value is not finite."""
        if self.attitude is None:
            return None
        vals = [float(msg.x), float(msg.y), float(msg.z), float(msg.vx), float(msg.vy), float(msg.vz)]
        if not all(math.isfinite(v) for v in vals):
            return None
        boot_s = msg.time_boot_ms / 1000.0
        roll, pitch, yaw = self.attitude
        return AutopilotOdometry(
            stamp_s=now, sample_time_s=self.clock.to_unix(boot_s, recv_s), time_boot_s=boot_s,
            north_m=vals[0], east_m=vals[1], down_m=vals[2], vn_mps=vals[3], ve_mps=vals[4], vd_mps=vals[5],
            roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw)


def encode(out: MavOut, time_boot_ms: int) -> Any:
    """The core's output -> a pymavlink message (packed later by the link with its own sequence numbers)."""
    if isinstance(out, SendHeartbeat):
        return mavlink2.MAVLink_heartbeat_message(ap.MAV_TYPE_ONBOARD_CONTROLLER, ap.MAV_AUTOPILOT_INVALID,
                                                  0, 0, ap.MAV_STATE_ACTIVE, 3)
    if isinstance(out, SendCommandLong):
        return mavlink2.MAVLink_command_long_message(out.target_system, out.target_component, out.command,
                                                     out.confirmation, *out.params)
    if isinstance(out, SendSetpoint):
        return mavlink2.MAVLink_set_position_target_local_ned_message(
            time_boot_ms & 0xFFFFFFFF, out.target_system, out.target_component, ap.MAV_FRAME_LOCAL_NED,
            out.type_mask, 0.0, 0.0, 0.0, out.vn_mps, out.ve_mps, out.vd_mps, 0.0, 0.0, out.ad_mps2, out.yaw_rad, 0.0)
    if isinstance(out, SendParamRequestRead):
        return mavlink2.MAVLink_param_request_read_message(out.target_system, out.target_component,
                                                           out.name.encode(), -1)
    raise TypeError(f"cannot encode {out!r}")
