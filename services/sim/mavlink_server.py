"""MAVLink 2 over TCP, served like ArduPilot SITL (ArduCopter, HEXA) for the emulated autopilot.

Behaviour follows the measurements of a real ArduCopter 4.7 SITL (``shared/reference/ardupilot-sitl/README.md``):
- the vehicle is system 1, component 1; HEARTBEAT type MAV_TYPE_HEXAROTOR (13), autopilot ARDUPILOTMEGA (3),
  base_mode 89 disarmed / 217 armed (from the model), custom_mode = ArduCopter mode number;
- COMMAND_LONG (and COMMAND_INT for the same commands) are answered at once with COMMAND_ACK
  (result, progress 0, result_param2 0, target_system/component = the sender's): ARM_DISARM (400; forced with
  param2 2989 to arm, 21196 to disarm), NAV_TAKEOFF (22, param7 = altitude), DO_SET_MODE (176, param2 = custom
  mode, needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in param1), SET_MESSAGE_INTERVAL (511; -1 disables, 0 default),
  REQUEST_MESSAGE (512), GET_HOME_POSITION (410), REQUEST_AUTOPILOT_CAPABILITIES (520); any other command ->
  MAV_RESULT_UNSUPPORTED (3). The SET_MODE message is acknowledged with command = 11, as ArduPilot does.
- SET_POSITION_TARGET_LOCAL_NED for target_system 1 goes to the model (which ignores it outside GUIDED);
- STATUSTEXTs from the model ("Arming motors", refusals) go to every client;
- streams per client, scheduled on the vehicle's time_boot_ms: HEARTBEAT 1 Hz, ATTITUDE, LOCAL_POSITION_NED,
  GLOBAL_POSITION_INT 4 Hz, SYS_STATUS, EXTENDED_SYS_STATE, POSITION_TARGET_LOCAL_NED 2 Hz by default,
  each changeable with SET_MESSAGE_INTERVAL (per connection, like a link's rates in ArduPilot) or with the legacy
  REQUEST_DATA_STREAM (groups EXTENDED_STATUS, POSITION, EXTRA1, ALL; no ACK, like ArduPilot).
- PARAM protocol as ArduPilot's ``GCS_Param.cpp``: PARAM_REQUEST_LIST -> the banner STATUSTEXTs, then every
  parameter as PARAM_VALUE (param_count, param_index 0..count-1); PARAM_REQUEST_READ by index (param_index >= 0,
  answered with that index) or by name (param_index -1, answered with index 65535 = -1); PARAM_SET -> the value as
  stored (cast to the parameter's type) in a PARAM_VALUE with index 65535 to every client. Unknown names/indices and
  non-finite values get no answer, as on ArduPilot. Types and units: ``ardupilot_params.py``.
  Not served: missions, TIMESYNC, RC.

Optional MAVLink 2 signing, as ArduPilot with a key set (``signing_key``, 32 bytes, set before clients connect):
every frame sent is signed, unsigned and badly signed or replayed incoming frames are dropped and counted
(``mavlink_rejected_signature``).

Several clients may be connected; each has its own pymavlink ``MAVLink`` object (own sequence numbers, own parser
with ``robust_parsing``). Garbage bytes, bad CRCs and unknown messages are counted in ``counters``, never fatal.
A client disconnecting (or being too slow to read) only closes that client.

The server is driven by the caller's loop: it registers its sockets on a ``selectors`` selector whose ``data`` is
a callback ``(sock, mask) -> None``; the caller calls :meth:`MavlinkServer.update` after every physics step.
Not thread-safe: call everything from the loop thread.
"""

from __future__ import annotations

import collections
import logging
import math
import socket
import time
from collections.abc import Callable
from typing import Any, Protocol

from deckland.shared.angles import wrap_pi
from deckland.shared.geodesy import NedFrame
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .tcpserver import SelectorTcpServer, TcpClient

MAV = mavlink2
SYSID, COMPID = 1, 1
FORCE_ARM_MAGIC = 2989
FORCE_DISARM_MAGIC = 21196
MAX_OUT_BUFFER = 1 << 20  # a client that lets this much pile up is dropped
#: STATUSTEXTs ArduPilot sends on PARAM_REQUEST_LIST (send_banner); MAVProxy/QGC show them
BANNER = ("ArduCopter V4.7.0-dev (deckland emulation)", "Frame: HEXA/PLUS")

MSG_HEARTBEAT = MAV.MAVLINK_MSG_ID_HEARTBEAT
MSG_SYS_STATUS = MAV.MAVLINK_MSG_ID_SYS_STATUS
MSG_ATTITUDE = MAV.MAVLINK_MSG_ID_ATTITUDE
MSG_LOCAL_POSITION_NED = MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_GLOBAL_POSITION_INT = MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MSG_POSITION_TARGET_LOCAL_NED = MAV.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
MSG_EXTENDED_SYS_STATE = MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
MSG_HOME_POSITION = MAV.MAVLINK_MSG_ID_HOME_POSITION
MSG_AUTOPILOT_VERSION = MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION

#: streamed messages and their default rate (Hz)
DEFAULT_RATES_HZ: dict[int, float] = {
    MSG_HEARTBEAT: 1.0,
    MSG_ATTITUDE: 4.0,
    MSG_LOCAL_POSITION_NED: 4.0,
    MSG_GLOBAL_POSITION_INT: 4.0,
    MSG_SYS_STATUS: 2.0,
    MSG_EXTENDED_SYS_STATE: 2.0,
    MSG_POSITION_TARGET_LOCAL_NED: 2.0,
}
#: messages that SET_MESSAGE_INTERVAL / REQUEST_MESSAGE accept
STREAMABLE = set(DEFAULT_RATES_HZ) | {MSG_HOME_POSITION}
#: legacy REQUEST_DATA_STREAM groups (ArduCopter's SRx_ groups) -> our messages in them
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    MAV.MAV_DATA_STREAM_EXTENDED_STATUS: (MSG_SYS_STATUS, MSG_EXTENDED_SYS_STATE, MSG_POSITION_TARGET_LOCAL_NED),
    MAV.MAV_DATA_STREAM_POSITION: (MSG_LOCAL_POSITION_NED, MSG_GLOBAL_POSITION_INT),
    MAV.MAV_DATA_STREAM_EXTRA1: (MSG_ATTITUDE,),
}
REQUESTABLE = set(DEFAULT_RATES_HZ) | {MSG_HOME_POSITION, MSG_AUTOPILOT_VERSION}

_SENSORS = (MAV.MAV_SYS_STATUS_SENSOR_3D_GYRO | MAV.MAV_SYS_STATUS_SENSOR_3D_ACCEL | MAV.MAV_SYS_STATUS_SENSOR_3D_MAG
            | MAV.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | MAV.MAV_SYS_STATUS_SENSOR_GPS
            | MAV.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | MAV.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | MAV.MAV_SYS_STATUS_SENSOR_YAW_POSITION | MAV.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | MAV.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | MAV.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | MAV.MAV_SYS_STATUS_AHRS | MAV.MAV_SYS_STATUS_SENSOR_BATTERY | MAV.MAV_SYS_STATUS_PREARM_CHECK)


class Autopilot(Protocol):
    """What the server needs of the emulated ArduCopter (``services/sim/autopilot.py: ArduCopterModel``)."""

    custom_mode: int
    armed: bool
    time_boot_ms: int

    def arm(self, arm: bool, force: bool = False) -> tuple[int, str | None]: ...
    def takeoff(self, altitude_m: float) -> tuple[int, str | None]: ...
    def set_mode(self, custom_mode: int) -> tuple[int, str | None]: ...
    def set_position_target_local_ned(self, frame: int, type_mask: int, x: float, y: float, z: float,
                                      vx: float, vy: float, vz: float, afx: float, afy: float, afz: float,
                                      yaw: float, yaw_rate: float) -> None: ...
    def landed_state(self) -> int: ...
    def base_mode(self) -> int: ...
    def system_status(self) -> int: ...
    def position_target(self) -> dict | None: ...
    def pop_statustexts(self) -> list[tuple[int, str]]: ...
    def param_set(self, name: str, value: float) -> tuple[int, str, float, int] | None: ...
    def received(self, msgid: int, sysid: int, compid: int, payload: bytes) -> None: ...


class _Client(TcpClient):
    def __init__(self, sock: socket.socket, addr: Any, rates_hz: dict[int, float]) -> None:
        super().__init__(sock, addr)
        self.mav = MAV.MAVLink(self, srcSystem=SYSID, srcComponent=COMPID)
        self.mav.robust_parsing = True
        self.period_ms: dict[int, float | None] = {m: 1000.0 / r for m, r in rates_hz.items()}
        self.next_ms: dict[int, float] = {}
        self.gcs: tuple[int, int] | None = None  # (sysid, compid) of the last HEARTBEAT seen
        self.last_gcs_heartbeat_s = 0.0
        self.rx_errors_seen = 0

    # pymavlink calls file.write(buf) from MAVLink.send()
    def write(self, data: bytes) -> None:
        self.out += data


class MavlinkServer(SelectorTcpServer):
    """See the module docstring. ``snapshot`` is the latest World snapshot (set by :meth:`update`)."""

    name = "MAVLink"
    recv_size = 65536
    max_out_buffer = MAX_OUT_BUFFER
    accepted_counter = "mavlink_clients_accepted"
    closed_counter = "mavlink_clients_closed"
    slow_counter = "mavlink_slow_client_dropped"

    def __init__(self, autopilot: Autopilot, host: str = "127.0.0.1", port: int = 5760,
                 counters: collections.Counter[str] | None = None, log: logging.Logger | None = None,
                 rates_hz: dict[int, float] | None = None) -> None:
        super().__init__(host, port, counters if counters is not None else collections.Counter(),
                         log or logging.getLogger("deckland.sim.mavlink"))
        self.autopilot = autopilot
        self.default_rates_hz = dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz)
        self.clients: list[_Client] = []
        #: MAVLink 2 signing secret (32 bytes) or None: applies to clients accepted after it is set
        self.signing_key: bytes | None = None
        self._snap: Any = None
        self._bad_log_s = 0.0

    # ------------------------------------------------------------------ sockets (see tcpserver.SelectorTcpServer)
    def _make_client(self, conn: socket.socket, addr: Any) -> _Client:
        c = _Client(conn, addr, self.default_rates_hz)
        if self.signing_key is not None:
            # the gateway's signing setup: both ends of the SIL alike
            from deckland.services.gateway.link import attach_signing, new_signing

            attach_signing(c.mav, new_signing(self.signing_key))
        return c

    def _on_listening(self) -> None:
        self.log.info("MAVLink 2 (like ArduPilot SITL) on tcp:%s:%d", self.host, self.port)

    def _on_accepted(self, c: _Client) -> None:
        self.log.info("MAVLink client %s:%d connected (%d connected)", c.addr[0], c.addr[1], len(self.clients))
        # first messages at once, then on schedule
        if self._snap is not None:
            self._send_streams(c, self._snap.time_boot_ms, force=True)
        self._flush(c)

    def _on_closed(self, c: _Client, why: str) -> None:
        self.log.info("MAVLink client %s:%d closed: %s (%d connected)", c.addr[0], c.addr[1], why, len(self.clients))

    def _on_data(self, c: _Client, data: bytes) -> None:
        self._receive(c, data)

    def _send(self, c: _Client, msg: Any) -> None:
        c.mav.send(msg)
        self.counters["mavlink_tx"] += 1

    # ------------------------------------------------------------------ input
    def _receive(self, c: _Client, data: bytes) -> None:
        self.counters["mavlink_rx_bytes"] += len(data)
        try:
            msgs = c.mav.parse_buffer(data) or []
        except MAV.MAVError as exc:  # robust_parsing turns most errors into BAD_DATA; count the rest
            self.counters["mavlink_rx_errors"] += 1
            self._log_bad(f"parse error: {exc}")
            msgs = []
        for msg in msgs:
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                self.counters["mavlink_bad_data"] += 1
                reason = getattr(msg, "reason", "")
                if reason == "Invalid signature":
                    self.counters["mavlink_rejected_signature"] += 1
                if "CRC" in reason:
                    self.counters["mavlink_bad_crc"] += 1
                self._log_bad(f"bad data from {c.addr[0]}:{c.addr[1]}: {reason}")
                continue
            self.counters["mavlink_rx"] += 1
            try:
                self._to_scripts(msg)
                self._handle(c, msg)
            except (ValueError, TypeError, OverflowError) as exc:  # a malformed field; never fatal
                self.counters["mavlink_rejected"] += 1
                self._log_bad(f"{mtype} rejected: {exc}")
        self.counters["mavlink_rx_errors"] += c.mav.total_receive_errors - c.rx_errors_seen
        c.rx_errors_seen = c.mav.total_receive_errors
        self._send_statustexts()
        self._flush_all()

    def _to_scripts(self, msg: Any) -> None:
        """Every message received goes to the Lua scripts first (GCS_MAVLINK::packetReceived -> AP_Scripting)."""
        if getattr(self.autopilot, "scripting", None) is not None:  # skip the packing when no script runs
            self.autopilot.received(msg.get_msgId(), msg.get_srcSystem(), msg.get_srcComponent(), msg.get_payload())

    def _log_bad(self, text: str) -> None:
        now = time.monotonic()
        if now - self._bad_log_s > 5.0:
            self._bad_log_s = now
            self.log.warning("%s (%d bad so far)", text, self.counters["mavlink_bad_data"] + self.counters["mavlink_rejected"])

    @staticmethod
    def _for_us(target_system: int, target_component: int) -> bool:
        return target_system in (0, SYSID) and target_component in (0, COMPID)

    def _handle(self, c: _Client, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "HEARTBEAT":
            c.gcs = (msg.get_srcSystem(), msg.get_srcComponent())
            c.last_gcs_heartbeat_s = time.monotonic()
            self.counters["mavlink_gcs_heartbeats"] += 1
        elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_us(msg.target_system, msg.target_component):
                self.counters["mavlink_other_target"] += 1
                return
            if mtype == "COMMAND_LONG":
                params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            else:
                params = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
            self._command(c, msg, msg.command, params)
        elif mtype == "SET_MODE":
            if msg.target_system != SYSID:
                self.counters["mavlink_other_target"] += 1
                return
            result, text = self._set_mode(msg.base_mode, msg.custom_mode)
            self._ack(c, msg, MAV.MAVLINK_MSG_ID_SET_MODE, result)
            self._queue_text(result, text)
        elif mtype == "REQUEST_DATA_STREAM":
            if not self._for_us(msg.target_system, msg.target_component):
                self.counters["mavlink_other_target"] += 1
                return
            self._data_stream(c, msg.req_stream_id, msg.req_message_rate, msg.start_stop)
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system != SYSID:
                self.counters["mavlink_other_target"] += 1
                return
            vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz, msg.yaw, msg.yaw_rate)
            if not all(math.isfinite(v) for v in vals):
                self.counters["mavlink_rejected"] += 1
                self._log_bad("SET_POSITION_TARGET_LOCAL_NED with non-finite values ignored")
                return
            self.autopilot.set_position_target_local_ned(msg.coordinate_frame, msg.type_mask, *vals)
            self.counters["mavlink_setpoints"] += 1
        elif mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if not self._for_us(msg.target_system, msg.target_component):
                self.counters["mavlink_other_target"] += 1
                return
            self._param(c, msg)
        else:
            self.counters[f"mavlink_ignored:{mtype}"] += 1

    # ------------------------------------------------------------------ PARAM protocol
    def _param_id(self, raw: Any) -> str:
        name = raw.decode("ascii", "replace") if isinstance(raw, bytes | bytearray) else str(raw)
        return name.split("\x00", 1)[0]

    def _param_value(self, c: _Client, got: tuple[int, str, float, int], index: int) -> None:
        _, name, value, mav_type = got
        store = getattr(self.autopilot, "ap_params", None)
        count = len(store) if store is not None else 0
        self._send(c, c.mav.param_value_encode(name.encode(), value, mav_type, count, index & 0xFFFF))
        self.counters["mavlink_param_values"] += 1

    def _param(self, c: _Client, msg: Any) -> None:
        store = getattr(self.autopilot, "ap_params", None)
        if store is None:
            self.counters["mavlink_param_unsupported"] += 1
            return
        mtype = msg.get_type()
        if mtype == "PARAM_REQUEST_LIST":
            self.counters["mavlink_param_lists"] += 1
            for text in BANNER:
                self._send(c, c.mav.statustext_encode(MAV.MAV_SEVERITY_INFO, text.encode()[:50]))
            for i in range(len(store)):
                got = store.get(i)
                if got is not None:
                    self._param_value(c, got, i)
        elif mtype == "PARAM_REQUEST_READ":
            by_index = msg.param_index >= 0
            got = store.get(int(msg.param_index) if by_index else self._param_id(msg.param_id))
            if got is None:
                self.counters["mavlink_param_unknown"] += 1
                return
            self._param_value(c, got, int(msg.param_index) if by_index else -1)
        else:  # PARAM_SET
            name = self._param_id(msg.param_id)
            got = self.autopilot.param_set(name, float(msg.param_value))
            if got is None:
                self.counters["mavlink_param_unknown"] += 1
                self._log_bad(f"PARAM_SET {name!r} = {msg.param_value!r} ignored (unknown or not finite)")
                return
            self.counters["mavlink_param_sets"] += 1
            self.log.info("PARAM_SET %s = %g", got[1], got[2])
            for other in self.clients:  # ArduPilot notifies every active channel
                self._param_value(other, got, -1)

    def _set_mode(self, base_mode: float, custom_mode: float) -> tuple[int, str | None]:
        if _int(base_mode, 0) & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and _int(custom_mode) >= 0:
            return self.autopilot.set_mode(_int(custom_mode))
        return MAV.MAV_RESULT_DENIED, None

    def _ack(self, c: _Client, msg: Any, command: int, result: int) -> None:
        self._send(c, c.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _queue_text(self, result: int, text: str | None) -> None:
        """Send the model's queued STATUSTEXTs; the text a command returned too unless it was among them
        (ArduCopterModel queues what it returns; a model that only returns its text is served as well)."""
        queued = self.autopilot.pop_statustexts()
        for sev, t in queued:
            self._broadcast_text(sev, t)
        if text and all(t != text for _, t in queued):
            sev = MAV.MAV_SEVERITY_INFO if result == MAV.MAV_RESULT_ACCEPTED else MAV.MAV_SEVERITY_CRITICAL
            self._broadcast_text(sev, text)

    def _command(self, c: _Client, msg: Any, cmd: int, p: list[float]) -> None:
        self.counters[f"mavlink_cmd:{cmd}"] += 1
        text: str | None = None
        after: Callable[[], None] | None = None
        if cmd == MAV.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                result, text = self.autopilot.arm(True, force=_int(p[1]) == FORCE_ARM_MAGIC)
            elif p[0] == 0.0:
                result, text = self.autopilot.arm(False, force=_int(p[1]) == FORCE_DISARM_MAGIC)
            else:
                result = MAV.MAV_RESULT_UNSUPPORTED
        elif cmd == MAV.MAV_CMD_NAV_TAKEOFF:
            result, text = self.autopilot.takeoff(float(p[6])) if math.isfinite(p[6]) else (MAV.MAV_RESULT_DENIED, None)
        elif cmd == MAV.MAV_CMD_DO_SET_MODE:
            result, text = self._set_mode(p[0], p[1])
        elif cmd == MAV.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(c, _int(p[0]), p[1]) if math.isfinite(p[1]) else MAV.MAV_RESULT_DENIED
        elif cmd == MAV.MAV_CMD_REQUEST_MESSAGE:
            mid = _int(p[0])
            if mid in REQUESTABLE and self._snap is not None:
                result = MAV.MAV_RESULT_ACCEPTED
                after = lambda: self._send_one(c, mid, self._snap)  # noqa: E731
            else:
                result = MAV.MAV_RESULT_FAILED
        elif cmd == MAV.MAV_CMD_GET_HOME_POSITION and self._snap is not None:
            result = MAV.MAV_RESULT_ACCEPTED
            after = lambda: self._send_one(c, MSG_HOME_POSITION, self._snap)  # noqa: E731
        elif cmd == MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = MAV.MAV_RESULT_ACCEPTED
            after = lambda: self._send_one(c, MSG_AUTOPILOT_VERSION, self._snap)  # noqa: E731
        else:
            result = MAV.MAV_RESULT_UNSUPPORTED
            self.counters["mavlink_unsupported_cmd"] += 1
        self._ack(c, msg, cmd, result)
        if after is not None:
            after()
        self._queue_text(result, text)

    def _set_interval(self, c: _Client, mid: int, interval_us: float) -> int:
        if mid not in STREAMABLE:
            return MAV.MAV_RESULT_FAILED
        if interval_us < 0:
            c.period_ms[mid] = None  # disabled
        elif interval_us == 0:
            r = self.default_rates_hz.get(mid)
            c.period_ms[mid] = 1000.0 / r if r else None
        else:
            c.period_ms[mid] = max(interval_us / 1000.0, 1.0)
        c.next_ms.pop(mid, None)  # restart the schedule now
        return MAV.MAV_RESULT_ACCEPTED

    def _data_stream(self, c: _Client, stream_id: int, rate_hz: int, start: int) -> None:
        """Legacy REQUEST_DATA_STREAM (no ACK, as ArduPilot): a group's rate; 0 Hz or stop disables it."""
        if stream_id == MAV.MAV_DATA_STREAM_ALL:
            groups = list(DATA_STREAMS.values())
        elif stream_id in DATA_STREAMS:
            groups = [DATA_STREAMS[stream_id]]
        else:
            self.counters["mavlink_unsupported_stream"] += 1
            return
        for group in groups:
            for mid in group:
                c.period_ms[mid] = 1000.0 / rate_hz if start and rate_hz > 0 else None
                c.next_ms.pop(mid, None)

    # ------------------------------------------------------------------ output
    def _broadcast_text(self, severity: int, text: str) -> None:
        for c in self.clients:
            self._send(c, c.mav.statustext_encode(severity, text.encode()[:50]))
        self.counters["mavlink_statustexts"] += 1

    def _send_statustexts(self) -> None:
        for sev, text in self.autopilot.pop_statustexts():
            self._broadcast_text(sev, text)

    def _flush_all(self) -> None:
        for c in list(self.clients):
            self._flush(c)

    def update(self, snap: Any) -> None:
        """After a physics step: remember the snapshot, send due stream messages and pending STATUSTEXTs."""
        self._snap = snap
        self._send_statustexts()
        now_ms = snap.time_boot_ms
        for c in list(self.clients):
            self._send_streams(c, now_ms)
            self._flush(c)

    def _send_streams(self, c: _Client, now_ms: int, force: bool = False) -> None:
        for mid, period in c.period_ms.items():
            if period is None:
                continue
            due = c.next_ms.get(mid)
            if due is None or force or now_ms >= due:
                self._send_one(c, mid, self._snap)
                # keep the phase (exact rates); resynchronise after a pause
                nxt = now_ms + period if due is None or now_ms - due > period else due + period
                c.next_ms[mid] = nxt

    def _send_one(self, c: _Client, mid: int, s: Any) -> None:
        msg = self._encode(c, mid, s)
        if msg is not None:
            self._send(c, msg)

    def _encode(self, c: _Client, mid: int, s: Any) -> Any:
        ap = self.autopilot
        mav = c.mav
        if mid == MSG_HEARTBEAT:
            return mav.heartbeat_encode(MAV.MAV_TYPE_HEXAROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, ap.base_mode(),
                                        ap.custom_mode, ap.system_status(), 3)
        if s is None:
            return None
        t = int(s.time_boot_ms) & 0xFFFFFFFF
        if mid == MSG_ATTITUDE:
            return mav.attitude_encode(t, s.vehicle_roll_rad, s.vehicle_pitch_rad, wrap_pi(s.vehicle_yaw_rad),
                                       s.rollspeed_radps, s.pitchspeed_radps, s.yawspeed_radps)
        if mid == MSG_LOCAL_POSITION_NED:
            return mav.local_position_ned_encode(t, s.ap_north_m, s.ap_east_m, s.ap_down_m,
                                                 s.ap_vn_mps, s.ap_ve_mps, s.ap_vd_mps)
        if mid == MSG_GLOBAL_POSITION_INT:
            return mav.global_position_int_encode(
                t, _i32(s.vehicle_lat_deg * 1e7), _i32(s.vehicle_lon_deg * 1e7), _i32(s.vehicle_alt_amsl_m * 1000.0),
                _i32(s.relative_alt_m * 1000.0), _i16(s.ap_vn_mps * 100.0), _i16(s.ap_ve_mps * 100.0),
                _i16(s.ap_vd_mps * 100.0), int(round(s.heading_deg * 100.0)) % 36000)
        if mid == MSG_SYS_STATUS:
            remaining = int(max(-1, min(100, round(s.battery_remaining_pct))))
            return mav.sys_status_encode(_SENSORS, _SENSORS, _SENSORS, 200,
                                         int(max(0, min(65535, round(s.battery_voltage_v * 1000.0)))),
                                         _i16(s.battery_current_a * 100.0), remaining, 0, 0, 0, 0, 0, 0)
        if mid == MSG_EXTENDED_SYS_STATE:
            return mav.extended_sys_state_encode(MAV.MAV_VTOL_STATE_UNDEFINED, ap.landed_state())
        if mid == MSG_POSITION_TARGET_LOCAL_NED:
            pt = ap.position_target()
            if not pt:
                return None
            g = pt.get
            return mav.position_target_local_ned_encode(
                t, int(g("coordinate_frame", MAV.MAV_FRAME_LOCAL_NED)), int(g("type_mask", 0)),
                g("x", 0.0), g("y", 0.0), g("z", 0.0), g("vx", 0.0), g("vy", 0.0), g("vz", 0.0),
                g("afx", 0.0), g("afy", 0.0), g("afz", 0.0), g("yaw", 0.0), g("yaw_rate", 0.0))
        if mid == MSG_HOME_POSITION:
            origin = NedFrame(s.ekf_origin_lat_deg, s.ekf_origin_lon_deg, s.ekf_origin_height_m)
            hx, hy, hz = origin.llh_to_ned(s.home_lat_deg, s.home_lon_deg, s.home_height_m)
            return mav.home_position_encode(_i32(s.home_lat_deg * 1e7), _i32(s.home_lon_deg * 1e7),
                                            _i32(s.home_alt_amsl_m * 1000.0), hx, hy, hz, [1.0, 0.0, 0.0, 0.0],
                                            0.0, 0.0, 0.0, int(t) * 1000)
        if mid == MSG_AUTOPILOT_VERSION:
            caps = (MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
            version = (4 << 24) | (7 << 16) | (0 << 8) | 0  # 4.7.0 dev
            return mav.autopilot_version_encode(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
        return None


def _int(v: float, default: int = -1) -> int:
    """A MAVLink float parameter as an integer; ``default`` for NaN/inf (never raises)."""
    return int(v) if math.isfinite(v) else default


def _i32(v: float) -> int:
    return int(max(-(2**31), min(2**31 - 1, round(v))))


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))
