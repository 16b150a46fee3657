"""Pure core of the mavlink-gateway: setpoint forwarding decision, hold, limits, COMMAND_LONG/ACK bookkeeping,
companion heartbeat, stream-rate requests and the AutopilotStatus.

No I/O, no clock reads, no pymavlink: the adapter turns MAVLink messages into the event dataclasses below
(:mod:`.mavcodec`), calls :meth:`GatewayCore.step` with them and sends/publishes what it returns.

Forwarding rule (ArduCopter GUIDED interface): a VelocityCommand is forwarded as SET_POSITION_TARGET_LOCAL_NED
(MAV_FRAME_LOCAL_NED, type_mask 2503 = velocity + yaw) only while the autopilot link is up, its HEARTBEAT is fresh,
it reports GUIDED and armed, the command is ``engaged`` and it was received within ``command_timeout_s`` (local
receive time). When forwarding stops while the vehicle is still GUIDED and armed, the core sends a zero-velocity
setpoint with the vehicle's current yaw for ``hold_duration_s`` so that it stops at once instead of flying on at
the last velocity for GUID_TIMEOUT (3 s on ArduCopter, measured 7.4 m flown at 2 m/s).

Velocities are NED (north, east, down), m/s; the autopilot's local NED frame has the same axes.
"""

from __future__ import annotations

import collections
import math
from collections import deque
from dataclasses import dataclass, field

from deckland.shared.angles import wrap_pi
from deckland.shared.messages import (
    GROUNDSTATION_SOURCE,
    AutopilotCommand,
    AutopilotParams,
    AutopilotStatus,
    CommandResult,
    VelocityCommand,
    force_disarm_confirmation,
)

from . import ardupilot as ap
from .ap_params import Limits, ParamReader, ParamValueIn, SendParamRequestRead, check
from .params import GatewayParams

SERVICE_NAME = "mavlink-gateway"
#: the hold reason when the controller's process died (its liveliness token went): climb out at once
CONTROLLER_GONE = "controller gone (its liveliness token went)"

# ----------------------------------------------------------------------------------------------------------
# Inputs: events from the autopilot link (made by mavcodec from MAVLink messages, or by tests)


@dataclass(frozen=True)
class LinkEvent:
    """The transport came up (``up``) or went down. ``generation`` increments on every (re)connection."""

    up: bool
    generation: int
    detail: str = ""


@dataclass(frozen=True)
class HeartbeatIn:
    sysid: int
    compid: int
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int


@dataclass(frozen=True)
class CommandAckIn:
    sysid: int
    compid: int
    command: int
    result: int
    target_system: int = 0
    target_component: int = 0


@dataclass(frozen=True)
class StatusTextIn:
    sysid: int
    compid: int
    severity: int
    text: str


@dataclass(frozen=True)
class SysStatusIn:
    sysid: int
    compid: int
    voltage_v: float
    remaining_pct: float


@dataclass(frozen=True)
class ExtendedSysStateIn:
    sysid: int
    compid: int
    landed_state: int


@dataclass(frozen=True)
class GlobalPositionIn:
    sysid: int
    compid: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float


AutopilotEvent = (LinkEvent | HeartbeatIn | CommandAckIn | StatusTextIn | SysStatusIn | ExtendedSysStateIn
                  | GlobalPositionIn | ParamValueIn)


@dataclass
class Inputs:
    """Everything one step sees. Times are the caller's clock (UNIX seconds in the service)."""

    events: list[AutopilotEvent] = field(default_factory=list)  # in arrival order
    commands: list[AutopilotCommand] = field(default_factory=list)  # new AutopilotCommands
    velocity: VelocityCommand | None = None  # latest VelocityCommand (None: none received yet)
    velocity_recv_s: float = 0.0  # local receive time of ``velocity``
    velocity_count: int = 0  # how many VelocityCommands were received so far (detects a new one)
    yaw_rad: float | None = None  # latest ATTITUDE yaw of the vehicle, NED (None: unknown)
    down_m: float | None = None  # latest LOCAL_POSITION_NED z: down from the EKF origin, m (None: unknown)
    controller_gone: bool = False  # the controller's liveliness token went (its process died); back when restarted


# ----------------------------------------------------------------------------------------------------------
# Outputs: MAVLink messages to send (mavcodec packs them), results and status to publish


@dataclass(frozen=True)
class SendHeartbeat:
    """The gateway's HEARTBEAT as a companion computer (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID)."""


@dataclass(frozen=True)
class SendCommandLong:
    target_system: int
    target_component: int
    command: int
    params: tuple[float, float, float, float, float, float, float]
    confirmation: int  # 0 first transmission, +1 per retransmission (MAVLink spec)


@dataclass(frozen=True)
class SendSetpoint:
    """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED; velocities NED m/s, yaw rad (0 = north)."""

    target_system: int
    target_component: int
    vn_mps: float
    ve_mps: float
    vd_mps: float
    yaw_rad: float
    type_mask: int
    hold: bool = False  # a zero-velocity hold, not a forwarded controller command
    ad_mps2: float = 0.0  # acceleration down fed forward (type_mask without the acceleration ignore bits)


MavOut = SendHeartbeat | SendCommandLong | SendSetpoint | SendParamRequestRead


@dataclass
class Outputs:
    mavlink: list[MavOut] = field(default_factory=list)
    results: list[CommandResult] = field(default_factory=list)
    status: AutopilotStatus | None = None  # when a status publication is due
    params: AutopilotParams | None = None  # the autopilot's landing parameters, when a publication is due


# ----------------------------------------------------------------------------------------------------------
# Pure helpers


def clamp_velocity(vn: float, ve: float, vd: float, p: GatewayParams) -> tuple[float, float, float, bool]:
    """Limit a NED velocity: horizontal magnitude (direction kept), climb (-vd) and descent (vd) separately.
    Returns (vn, ve, vd, clamped)."""
    clamped = False
    h = math.hypot(vn, ve)
    if h > p.max_horizontal_speed_mps:
        s = p.max_horizontal_speed_mps / h
        vn, ve, clamped = vn * s, ve * s, True
    if vd > p.max_descent_speed_mps:
        vd, clamped = p.max_descent_speed_mps, True
    elif vd < -p.max_ascent_speed_mps:
        vd, clamped = -p.max_ascent_speed_mps, True
    return vn, ve, vd, clamped


def command_for(cmd: AutopilotCommand, p: GatewayParams) -> tuple[int, tuple[float, ...]] | str:
    """AutopilotCommand -> (MAV_CMD, 7 params), or a reason string when the request itself is invalid."""
    z = 0.0
    if cmd.action == "arm":
        return ap.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, z, z, z, z, z, z)
    if cmd.action == "disarm":
        return ap.MAV_CMD_COMPONENT_ARM_DISARM, (z, z, z, z, z, z, z)
    if cmd.action == "force_disarm":
        return ap.MAV_CMD_COMPONENT_ARM_DISARM, (z, ap.FORCE_DISARM_MAGIC, z, z, z, z, z)
    if cmd.action == "takeoff":
        alt = cmd.altitude_m
        if not (0.0 < alt <= p.max_takeoff_altitude_m):
            return f"takeoff altitude {alt:g} m outside (0, {p.max_takeoff_altitude_m:g}] m"
        return ap.MAV_CMD_NAV_TAKEOFF, (z, z, z, z, z, z, float(alt))
    if cmd.action == "set_mode":
        name = cmd.mode.strip().upper()
        if name not in ap.COPTER_MODE_NUMBERS:
            return f"unknown ArduCopter mode {cmd.mode!r} (known: {', '.join(sorted(ap.COPTER_MODE_NUMBERS))})"
        return ap.MAV_CMD_DO_SET_MODE, (float(ap.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                                        float(ap.COPTER_MODE_NUMBERS[name]), z, z, z, z, z)
    return f"unknown action {cmd.action!r}"


# ----------------------------------------------------------------------------------------------------------
# The core


@dataclass
class _Pending:
    command: int
    params: tuple[float, ...]
    action: str  # AutopilotCommand.action, or "interval" for internal requests
    request_id: str | None  # None: internal (no CommandResult)
    tries: int = 0
    next_send_s: float = 0.0
    first_sent_s: float | None = None
    in_progress: bool = False
    ack_result: int | None = None
    publish_after_s: float = 0.0
    deadline_s: float = 0.0


@dataclass
class _Autopilot:
    sysid: int
    compid: int
    last_heartbeat_s: float = -math.inf
    custom_mode: int = -1
    base_mode: int = 0
    system_status: int = 0
    landed_state: int = 0
    voltage_v: float = 0.0
    remaining_pct: float = -1.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_amsl_m: float = 0.0
    relative_alt_m: float = 0.0

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & ap.MAV_MODE_FLAG_SAFETY_ARMED)


class GatewayCore:
    """``step(inputs, now) -> Outputs``. See the module docstring.

    ``source_system``/``source_component`` are the gateway's own MAVLink ids (ACKs addressed to someone else are
    ignored). ``counters`` counts what happened (setpoints, holds, clamps, retries, ...)."""

    MAX_QUEUED_PER_COMMAND = 8
    TEXT_MEMORY_S = 5.0

    def __init__(self, params: GatewayParams, source_system: int = 1, source_component: int = 191) -> None:
        self.p = params
        self.source_system = source_system
        self.source_component = source_component
        self.counters: collections.Counter[str] = collections.Counter()
        self.link_up = False
        self.generation = 0
        self.ap: _Autopilot | None = None
        self._started_s: float | None = None
        self._inflight: dict[int, _Pending] = {}
        self._waiting: dict[int, deque[_Pending]] = collections.defaultdict(deque)
        self._texts: deque[tuple[float, int, str]] = deque(maxlen=64)
        self._intervals_for: tuple[int, int, int] | None = None  # (generation, sysid, compid) requested for
        self._intervals_dirty = False
        self._next_heartbeat_s = -math.inf
        self._next_status_s = -math.inf
        # forwarding state
        self.forwarding = False
        self.hold_reason = "no autopilot link"
        self._next_sp_s = -math.inf
        self._last_sp_count = -1
        self._last_yaw_rad = 0.0
        self._hold_until_s = -math.inf
        self._hold_yaw_rad = 0.0
        self._holding = False
        self._climbing = False  # the climb-out of a low hold (controller commands stopped)
        self._last_down_m: float | None = None
        # the autopilot parameters the landing depends on (ap_params.py)
        self.ap_params = ParamReader()
        self._params_for: tuple[int, int, int] | None = None  # (generation, sysid, compid) read from
        self._next_params_s = -math.inf

    # ------------------------------------------------------------------ public
    @property
    def target(self) -> tuple[int, int] | None:
        """(sysid, compid) of the autopilot learned from its HEARTBEAT, or None."""
        return (self.ap.sysid, self.ap.compid) if self.ap is not None else None

    @property
    def holding(self) -> bool:
        return self._holding

    @property
    def climbing(self) -> bool:
        return self._climbing

    def set_params(self, params: GatewayParams) -> None:
        old = self.p
        self.p = params
        rate_fields = ("local_position_rate_hz", "attitude_rate_hz", "global_position_rate_hz",
                       "sys_status_rate_hz", "extended_sys_state_rate_hz", "autopilot_heartbeat_rate_hz")
        if any(getattr(old, n) != getattr(params, n) for n in rate_fields):
            self._intervals_dirty = True

    def shutdown_outputs(self) -> list[MavOut]:
        """What to send when the gateway stops: a zero-velocity hold if it was forwarding or holding (so the
        vehicle does not fly on at the last velocity for GUID_TIMEOUT)."""
        if (self.forwarding or self._holding) and self.ap is not None and self.link_up:
            self.counters["holds"] += 1
            return [SendSetpoint(self.ap.sysid, self.ap.compid, 0.0, 0.0, 0.0, wrap_pi(self._last_yaw_rad),
                                 ap.TYPE_MASK_VELOCITY_YAW, hold=True)]
        return []

    def step(self, inp: Inputs, now: float) -> Outputs:
        out = Outputs()
        if self._started_s is None:
            self._started_s = now
        if inp.yaw_rad is not None and math.isfinite(inp.yaw_rad):
            self._last_yaw_rad = inp.yaw_rad
        if inp.down_m is not None and math.isfinite(inp.down_m):
            self._last_down_m = inp.down_m
        for ev in inp.events:
            self._on_event(ev, now)
        self._maybe_request_intervals(now)
        self._read_params(now, out)
        for cmd in inp.commands:
            self._on_command(cmd, now, out)
        self._service_commands(now, out)
        if self.link_up and now >= self._next_heartbeat_s:
            out.mavlink.append(SendHeartbeat())
            self._next_heartbeat_s = now + 1.0 / self.p.heartbeat_rate_hz
        self._forward(inp, now, out)
        if now >= self._next_status_s:
            out.status = self.status(now)
            period = 1.0 / self.p.status_rate_hz
            nxt = self._next_status_s + period
            self._next_status_s = nxt if now - period < nxt else now + period  # no burst after a stall
        return out

    def connected(self, now: float) -> bool:
        return (self.link_up and self.ap is not None
                and now - self.ap.last_heartbeat_s <= self.p.link_timeout_s)

    def status(self, now: float) -> AutopilotStatus:
        a = self.ap
        age = (now - a.last_heartbeat_s) if (a is not None and math.isfinite(a.last_heartbeat_s)) \
            else now - (self._started_s if self._started_s is not None else now)
        return AutopilotStatus(
            stamp_s=now, sample_time_s=now,
            connected=self.connected(now),
            mode=ap.mode_name(a.custom_mode) if a is not None and a.custom_mode >= 0 else "UNKNOWN",
            custom_mode=a.custom_mode if a is not None else -1,
            armed=a.armed if a is not None else False,
            system_status=a.system_status if a is not None else 0,
            landed_state=ap.LANDED_STATES.get(a.landed_state, "undefined") if a is not None else "undefined",  # type: ignore[arg-type]
            battery_voltage_v=a.voltage_v if a is not None else 0.0,
            battery_remaining_pct=a.remaining_pct if a is not None else -1.0,
            lat_deg=a.lat_deg if a is not None else 0.0,
            lon_deg=a.lon_deg if a is not None else 0.0,
            alt_amsl_m=a.alt_amsl_m if a is not None else 0.0,
            relative_alt_m=a.relative_alt_m if a is not None else 0.0,
            heartbeat_age_s=max(0.0, age),
            forwarding=self.forwarding,
            hold_reason=self.hold_reason,
            setpoints_sent=self.counters["setpoints_sent"],
        )

    # ------------------------------------------------------------------ events
    def _from_target(self, ev: HeartbeatIn | CommandAckIn | StatusTextIn | SysStatusIn | ExtendedSysStateIn
                     | GlobalPositionIn | ParamValueIn) -> bool:
        return self.ap is not None and ev.sysid == self.ap.sysid and ev.compid == self.ap.compid

    def _on_event(self, ev: AutopilotEvent, now: float) -> None:
        if isinstance(ev, LinkEvent):
            self.link_up = ev.up
            self.counters["link_up" if ev.up else "link_down"] += 1
            if ev.up:
                self.generation = ev.generation
                self._next_heartbeat_s = -math.inf
            else:
                self._intervals_for = None
            return
        if isinstance(ev, HeartbeatIn):
            if ev.autopilot == ap.MAV_AUTOPILOT_INVALID or ev.mav_type in (ap.MAV_TYPE_GCS,
                                                                           ap.MAV_TYPE_ONBOARD_CONTROLLER):
                self.counters["heartbeats_other"] += 1  # a GCS or companion on the same link
                return
            if self.ap is None or (not self._from_target(ev)
                                   and now - self.ap.last_heartbeat_s > self.p.link_timeout_s):
                self.ap = _Autopilot(sysid=ev.sysid, compid=ev.compid)
                self.counters["autopilot_learned"] += 1
            if not self._from_target(ev):
                self.counters["heartbeats_other"] += 1
                return
            if math.isfinite(self.ap.last_heartbeat_s) and now - self.ap.last_heartbeat_s > self.p.link_timeout_s:
                # HEARTBEATs are back after a gap (autopilot reboot on a serial/UDP link that stayed up):
                # its message intervals are back to the defaults, ask again (and read its parameters again)
                self._intervals_dirty = True
                self._params_for = None
                self.counters["autopilot_heartbeat_resumed"] += 1
            self.ap.last_heartbeat_s = now
            self.ap.custom_mode = ev.custom_mode
            self.ap.base_mode = ev.base_mode
            self.ap.system_status = ev.system_status
            self.counters["heartbeats"] += 1
            return
        if not self._from_target(ev):
            self.counters["messages_other_system"] += 1
            return
        assert self.ap is not None
        if isinstance(ev, CommandAckIn):
            self._on_ack(ev, now)
        elif isinstance(ev, StatusTextIn):
            self._texts.append((now, ev.severity, ev.text))
            self.counters["statustexts"] += 1
        elif isinstance(ev, SysStatusIn):
            self.ap.voltage_v, self.ap.remaining_pct = ev.voltage_v, ev.remaining_pct
        elif isinstance(ev, ExtendedSysStateIn):
            self.ap.landed_state = ev.landed_state
        elif isinstance(ev, ParamValueIn):
            if self.ap_params.on_value(ev):
                self.counters["param_values"] += 1
        elif isinstance(ev, GlobalPositionIn):
            self.ap.lat_deg, self.ap.lon_deg = ev.lat_deg, ev.lon_deg
            self.ap.alt_amsl_m, self.ap.relative_alt_m = ev.alt_amsl_m, ev.relative_alt_m

    def _on_ack(self, ack: CommandAckIn, now: float) -> None:
        if ack.target_system not in (0, self.source_system) or \
                ack.target_component not in (0, self.source_component):
            self.counters["acks_for_others"] += 1
            return
        pend = self._inflight.get(ack.command)
        if pend is None or pend.first_sent_s is None or pend.ack_result is not None:
            self.counters["acks_unexpected"] += 1
            return
        self.counters["acks"] += 1
        if ack.result == ap.MAV_RESULT_IN_PROGRESS:
            pend.in_progress = True
            return
        pend.ack_result = ack.result
        pend.publish_after_s = now if ack.result == ap.MAV_RESULT_ACCEPTED else now + self.p.statustext_wait_s

    # ------------------------------------------------------------------ commands
    def _result(self, pend: _Pending | AutopilotCommand, now: float, result: int, reason: str) -> CommandResult:
        rid = pend.request_id if isinstance(pend, _Pending) else pend.id
        return CommandResult(stamp_s=now, sample_time_s=now, id=rid or "", command=pend.action,
                             accepted=result == ap.MAV_RESULT_ACCEPTED, service=SERVICE_NAME, result=result,
                             reason=reason)

    def _on_command(self, cmd: AutopilotCommand, now: float, out: Outputs) -> None:
        self.counters["commands_received"] += 1
        spec = command_for(cmd, self.p)
        if isinstance(spec, str):
            self.counters["commands_refused_locally"] += 1
            out.results.append(self._result(cmd, now, ap.MAV_RESULT_DENIED, f"gateway: {spec}"))
            return
        if not self.connected(now):
            self.counters["commands_refused_locally"] += 1
            out.results.append(self._result(cmd, now, ap.MAV_RESULT_FAILED,
                                            "gateway: no autopilot connected (no HEARTBEAT)"))
            return
        if cmd.action == "force_disarm" and (why := self.force_disarm_refusal(cmd)):
            self.counters["force_disarm_refused"] += 1
            out.results.append(self._result(cmd, now, ap.MAV_RESULT_DENIED, f"gateway: {why}"))
            return
        if cmd.action == "takeoff" and (why := self.takeoff_refusal()):
            self.counters["takeoffs_refused_params"] += 1
            out.results.append(self._result(cmd, now, ap.MAV_RESULT_DENIED, f"gateway: {why}"))
            return
        command, params = spec
        pend = _Pending(command=command, params=params, action=cmd.action, request_id=cmd.id)
        self._enqueue(pend, out, now)

    def _enqueue(self, pend: _Pending, out: Outputs, now: float) -> None:
        q = self._waiting[pend.command]
        if len(q) >= self.MAX_QUEUED_PER_COMMAND:
            self.counters["commands_queue_full"] += 1
            if pend.request_id is not None:
                out.results.append(self._result(pend, now, ap.MAV_RESULT_TEMPORARILY_REJECTED,
                                                "gateway: too many queued commands of this kind"))
            return
        q.append(pend)

    def _relevant_text(self, since_s: float) -> str:
        for t, sev, text in self._texts:
            if t >= since_s and sev <= ap.MAV_SEVERITY_WARNING:
                return text
        return ""

    def _service_commands(self, now: float, out: Outputs) -> None:
        while self._texts and now - self._texts[0][0] > self.TEXT_MEMORY_S:
            self._texts.popleft()
        if not self._inflight and not self._waiting:  # the usual tick: nothing in flight
            return
        for command in sorted(set(self._inflight) | set(self._waiting)):
            while True:
                pend = self._inflight.get(command)
                if pend is None:
                    q = self._waiting.get(command)
                    if not q:
                        break
                    pend = self._inflight[command] = q.popleft()
                if not self._advance(pend, now, out):
                    break  # still in flight
                del self._inflight[command]
            if command in self._waiting and not self._waiting[command]:
                del self._waiting[command]

    def _advance(self, pend: _Pending, now: float, out: Outputs) -> bool:
        """Send/resend/finish one in-flight command. True when it is finished."""
        if pend.ack_result is not None:
            reason = self._relevant_text(pend.first_sent_s or now) if pend.ack_result != 0 else ""
            if pend.ack_result == 0 or reason or now >= pend.publish_after_s:
                self._finish(pend, now, out, pend.ack_result,
                             reason or ("" if pend.ack_result == 0 else
                                        f"{ap.MAV_RESULT_NAMES.get(pend.ack_result, pend.ack_result)} "
                                        "(no STATUSTEXT)"))
                return True
            return False
        if self.ap is None:
            self._finish(pend, now, out, ap.MAV_RESULT_FAILED, "gateway: autopilot lost")
            return True
        if pend.in_progress:
            if now >= pend.deadline_s:
                self._finish(pend, now, out, ap.MAV_RESULT_FAILED, "gateway: IN_PROGRESS, no final COMMAND_ACK")
                return True
            return False
        if now < pend.next_send_s:
            return False
        if pend.tries >= self.p.command_tries:
            self.counters["commands_timed_out"] += 1
            self._finish(pend, now, out, ap.MAV_RESULT_FAILED,
                         f"gateway: no COMMAND_ACK after {pend.tries} tries")
            return True
        out.mavlink.append(SendCommandLong(self.ap.sysid, self.ap.compid, pend.command,
                                           tuple(pend.params), pend.tries))  # type: ignore[arg-type]
        if pend.first_sent_s is None:
            pend.first_sent_s = now
            pend.deadline_s = now + self.p.ack_timeout_s * self.p.command_tries * 3.0
        else:
            self.counters["command_retries"] += 1
        self.counters["commands_sent"] += 1
        pend.tries += 1
        pend.next_send_s = now + self.p.ack_timeout_s
        return False

    def _finish(self, pend: _Pending, now: float, out: Outputs, result: int, reason: str) -> None:
        if pend.request_id is None:
            self.counters["intervals_ok" if result == 0 else "intervals_failed"] += 1
            return
        self.counters["commands_accepted" if result == 0 else "commands_failed"] += 1
        out.results.append(self._result(pend, now, result, reason))

    def _maybe_request_intervals(self, now: float) -> None:
        if not self.link_up or self.ap is None:
            return
        key = (self.generation, self.ap.sysid, self.ap.compid)
        if self._intervals_for == key and not self._intervals_dirty:
            return
        self._intervals_for = key
        self._intervals_dirty = False
        # drop stale interval requests of an older connection
        self._waiting.pop(ap.MAV_CMD_SET_MESSAGE_INTERVAL, None)
        p = self.p
        for msg_id, rate in ((ap.MSG_LOCAL_POSITION_NED, p.local_position_rate_hz),
                             (ap.MSG_ATTITUDE, p.attitude_rate_hz),
                             (ap.MSG_HEARTBEAT, p.autopilot_heartbeat_rate_hz),
                             (ap.MSG_EXTENDED_SYS_STATE, p.extended_sys_state_rate_hz),
                             (ap.MSG_GLOBAL_POSITION_INT, p.global_position_rate_hz),
                             (ap.MSG_SYS_STATUS, p.sys_status_rate_hz)):
            if rate <= 0.0:
                continue
            interval_us = 1e6 / rate
            self._waiting[ap.MAV_CMD_SET_MESSAGE_INTERVAL].append(
                _Pending(command=ap.MAV_CMD_SET_MESSAGE_INTERVAL,
                         params=(float(msg_id), interval_us, 0.0, 0.0, 0.0, 0.0, 0.0),
                         action="interval", request_id=None))
        self.counters["interval_requests"] += 1

    # ------------------------------------------------------------------ autopilot parameters
    def _limits(self) -> Limits:
        p = self.p
        return Limits(max_guid_timeout_s=p.max_guid_timeout_s, min_guid_timeout_s=3.0 / p.setpoint_rate_hz,
                      min_angle_max_deg=p.min_angle_max_deg, max_land_speed_mps=p.max_land_speed_mps,
                      min_wpnav_speed_dn_mps=p.min_wpnav_speed_dn_mps, our_sysid=self.source_system,
                      heartbeat_period_s=1.0 / p.heartbeat_rate_hz)

    def param_problems(self) -> list[str]:
        """What in the autopilot's parameters (as read so far) would break the landing."""
        return check(self.ap_params.values, self._limits())

    def in_flight(self) -> bool:
        """Armed and not reported on the ground (EXTENDED_SYS_STATE; without one: more than 1 m over home)."""
        a = self.ap
        if a is None or not a.armed:
            return False
        state = ap.LANDED_STATES.get(a.landed_state, "undefined")
        if state == "undefined":
            return a.relative_alt_m > 1.0
        return state != "on_ground"

    def force_disarm_refusal(self, cmd: AutopilotCommand) -> str:
        """Why a force_disarm must not go out now ("" = it may). In flight it stops the motors: the vehicle falls.
        Allowed there only from the ground station with the operator's confirmation of this command, or from the
        FSM (its last resort at contact, when a moving deck makes the autopilot refuse a normal disarm) low over
        home. Who may publish autopilot commands at all is the routers' access control (README, Field deployment)."""
        if not self.in_flight():
            return ""
        a = self.ap
        assert a is not None
        if cmd.source == GROUNDSTATION_SOURCE:
            if cmd.confirmation == force_disarm_confirmation(cmd.id):
                return ""
            return "force_disarm in flight needs the operator's confirmation (the ground station's dialog)"
        if cmd.source == "fsm":
            if a.relative_alt_m <= self.p.fsm_force_disarm_max_alt_m:
                return ""
            return (f"force_disarm from the fsm at {a.relative_alt_m:.1f} m over home (its contact last resort is "
                    f"allowed up to {self.p.fsm_force_disarm_max_alt_m:g} m)")
        return (f"force_disarm in flight ({a.relative_alt_m:.1f} m over home) only from the ground station with the "
                f"operator's confirmation (source {cmd.source!r})")

    def takeoff_refusal(self) -> str:
        """Why a takeoff must not go out now ("" = it may)."""
        if not self.p.require_autopilot_params:
            return ""
        r = self.ap_params
        if not r.complete:
            return f"autopilot parameters not read yet (missing {', '.join(r.missing)})"
        problems = self.param_problems()
        return "autopilot parameters would break the landing: " + "; ".join(problems) if problems else ""

    def _read_params(self, now: float, out: Outputs) -> None:
        if self.link_up and self.ap is not None:
            key = (self.generation, self.ap.sysid, self.ap.compid)
            if self._params_for != key:
                self._params_for = key
                self.ap_params.reset((self.ap.sysid, self.ap.compid))
                self.counters["param_reads_started"] += 1
            reqs = self.ap_params.step(now, self.connected(now))
            self.counters["param_requests_sent"] += len(reqs)
            out.mavlink.extend(reqs)
        if self.ap_params.changed or now >= self._next_params_s:
            self.ap_params.changed = False
            self._next_params_s = now + 1.0
            out.params = self.params_message(now)

    def params_message(self, now: float) -> AutopilotParams:
        v = self.ap_params.values
        problems = self.param_problems()

        def si(name: str, scale: float = 1.0) -> float | None:
            return v[name] * scale if name in v else None

        def integer(name: str) -> int | None:
            return int(round(v[name])) if name in v else None

        complete = self.ap_params.complete
        return AutopilotParams(
            stamp_s=now, sample_time_s=now, complete=complete, takeoff_allowed=complete and not problems,
            problems=problems, missing=self.ap_params.missing, values=dict(v),
            guid_timeout_s=si("GUID_TIMEOUT"), angle_max_deg=si("ANGLE_MAX", 0.01),
            land_speed_mps=si("LAND_SPEED", 0.01), wpnav_speed_dn_mps=si("WPNAV_SPEED_DN", 0.01),
            wpnav_accel_z_mps2=si("WPNAV_ACCEL_Z", 0.01),
            fs_gcs_enable=integer("FS_GCS_ENABLE"), fs_gcs_timeout_s=si("FS_GCS_TIMEOUT"),
            fs_ekf_action=integer("FS_EKF_ACTION"), fs_ekf_thresh=si("FS_EKF_THRESH"))

    # ------------------------------------------------------------------ forwarding
    def _decide(self, inp: Inputs, now: float) -> tuple[bool, str, bool]:
        """(forward, reason when not, vehicle is GUIDED + armed + reachable)."""
        if not self.link_up:
            return False, "no autopilot link", False
        if not self.connected(now):
            # the last known state decides whether a hold is sent: a setpoint outside GUIDED is ignored by
            # ArduCopter, so holding on a lost HEARTBEAT is harmless and stops a vehicle still in GUIDED
            last = self.ap is not None and self.ap.custom_mode == ap.GUIDED and self.ap.armed
            return False, "no autopilot HEARTBEAT", last
        assert self.ap is not None
        if self.ap.custom_mode != ap.GUIDED:
            return False, f"mode {ap.mode_name(self.ap.custom_mode)}, not GUIDED", False
        if not self.ap.armed:
            return False, "disarmed", False
        if inp.controller_gone:
            return False, CONTROLLER_GONE, True
        v = inp.velocity
        if v is None:
            return False, "no controller command", True
        age = now - inp.velocity_recv_s
        if age > self.p.command_timeout_s or age < -self.p.command_timeout_s:
            return False, f"controller command stale ({age:.2f} s old > {self.p.command_timeout_s:g} s)", True
        if not v.engaged:
            return False, "controller disengaged", True
        return True, "", True

    def _type_mask(self, with_accel: bool = False) -> int:
        mask = ap.TYPE_MASK_VELOCITY_YAW if self.p.yaw_control == "heading" else ap.TYPE_MASK_VELOCITY
        return mask & ~ap.TYPE_MASK_ACCEL_IGNORE if with_accel else mask

    def _forward(self, inp: Inputs, now: float, out: Outputs) -> None:
        ok, reason, guided_armed = self._decide(inp, now)
        was = self.forwarding
        self.forwarding = ok
        self.hold_reason = reason
        period = 1.0 / self.p.setpoint_rate_hz
        if ok:
            self._holding = False
            v = inp.velocity
            assert v is not None and self.ap is not None
            if inp.velocity_count != self._last_sp_count or now >= self._next_sp_s:
                vn, ve, vd, clamped = clamp_velocity(v.vn_mps, v.ve_mps, v.vd_mps, self.p)
                lim = self.p.max_accel_feedforward_mps2
                ad = min(max(v.ad_mps2, -lim), lim)
                if clamped or ad != v.ad_mps2:
                    self.counters["setpoints_clamped"] += 1
                out.mavlink.append(SendSetpoint(self.ap.sysid, self.ap.compid, vn, ve, vd, wrap_pi(v.yaw_rad),
                                                self._type_mask(ad != 0.0), ad_mps2=ad))
                self.counters["setpoints_sent"] += 1
                self._schedule_setpoint(now, period, inp.velocity_count != self._last_sp_count)
                self._last_sp_count = inp.velocity_count
            return
        if was and guided_armed:
            # forwarding just stopped while the vehicle flies GUIDED: stop it now; if the controller's commands
            # stopped (it may be dead) while the vehicle is low over the deck, climb straight up out of reach
            self._holding = True
            self._hold_until_s = now + self.p.hold_duration_s
            self._hold_yaw_rad = wrap_pi(self._last_yaw_rad)
            self._next_sp_s = -math.inf
            self.counters["holds"] += 1
            if self._controller_lost(reason) and self._below_safe_height():
                self._climbing = True
                self.counters["failsafe_climbs"] += 1
        if self._climbing and (not guided_armed or not self._below_safe_height()):
            self._climbing = False  # up (the hold goes on from here) or no longer flying GUIDED
            self._hold_until_s = now + self.p.hold_duration_s
        if self._holding and not self._climbing and (
                not guided_armed or now > self._hold_until_s and self._next_sp_s > -math.inf):
            self._holding = False
        if self._holding:
            vd = -self.p.failsafe_climb_speed_mps if self._climbing else 0.0
            self.hold_reason = f"{reason}; " + (f"climbing to {self.p.failsafe_safe_height_m:g} m" if self._climbing
                                                else "holding (zero velocity)")
            if now >= self._next_sp_s:
                assert self.ap is not None
                out.mavlink.append(SendSetpoint(self.ap.sysid, self.ap.compid, 0.0, 0.0, vd, self._hold_yaw_rad,
                                                ap.TYPE_MASK_VELOCITY_YAW, hold=True))
                self.counters["hold_setpoints_sent"] += 1
                self._schedule_setpoint(now, period, False)

    @staticmethod
    def _controller_lost(reason: str) -> bool:
        return reason.startswith(("no controller command", "controller command stale", CONTROLLER_GONE))

    def _below_safe_height(self) -> bool:
        """Below the climb-out height above the EKF origin (unknown height: assume low, climbing is safe)."""
        if self.p.failsafe_safe_height_m <= 0.0:
            return False
        return self._last_down_m is None or -self._last_down_m < self.p.failsafe_safe_height_m

    def _schedule_setpoint(self, now: float, period: float, restart: bool) -> None:
        """Next periodic send time: keeps the average rate exact on a coarser loop; restarts the phase after an
        event-driven send or a stall."""
        nxt = self._next_sp_s + period
        self._next_sp_s = now + period if restart or not now - period < nxt else nxt
