"""The gateway core without MAVLink bytes, for lockstep simulation (``deckland envelope``) and tests.

:class:`LockstepGateway` joins a :class:`~.core.GatewayCore` to an emulated autopilot object that has the interface
the sim's MAVLink server uses (``services/sim/mavlink_server.py: Autopilot``; ``services/sim/autopilot.py:
ArduCopterModel``): ``custom_mode``, ``armed``, ``arm(arm, force)``, ``takeoff(alt)``, ``set_mode(mode)``,
``set_position_target_local_ned(...)``, ``landed_state()``, ``base_mode()``, ``system_status()``,
``pop_statustexts()``, and ``ap_params`` for PARAM_REQUEST_READ. Commands become direct calls and ACK/STATUSTEXT events, setpoints become
``set_position_target_local_ned`` calls, exactly what the MAVLink path would deliver - so the forwarding rule, the
hold, the limits and the command bookkeeping are the same code in lockstep as in flight. Pure: no I/O, no clock.

Per simulation step::

    gw = LockstepGateway(GatewayParams(), model)
    out = gw.step(now, velocity=cmd, velocity_recv_s=t_cmd, velocity_count=n, commands=[...], yaw_rad=yaw)
    # out.results: CommandResults, out.status: AutopilotStatus when due
"""

from __future__ import annotations

import struct
from typing import Any

from deckland.shared.messages import AutopilotCommand, VelocityCommand

from . import ardupilot as ap
from .ap_params import ParamValueIn, SendParamRequestRead
from .core import (
    AutopilotEvent,
    CommandAckIn,
    ExtendedSysStateIn,
    GatewayCore,
    HeartbeatIn,
    Inputs,
    LinkEvent,
    Outputs,
    SendCommandLong,
    SendSetpoint,
    StatusTextIn,
)
from .params import GatewayParams

AP_SYSID, AP_COMPID = 1, 1
MAV_TYPE_HEXAROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA = 13, 3


class LockstepGateway:
    """GatewayCore + an in-process autopilot model. See the module docstring."""

    def __init__(self, params: GatewayParams, autopilot: Any, source_system: int = 1,
                 source_component: int = 191) -> None:
        self.core = GatewayCore(params, source_system, source_component)
        self.autopilot = autopilot
        self._pending: list[AutopilotEvent] = [LinkEvent(True, 1, "lockstep")]
        self.setpoints_applied = 0
        self._state_key: tuple[int, int, int, int] | None = None
        self._state_evs: tuple[HeartbeatIn, ExtendedSysStateIn] | None = None

    def _state_events(self) -> list[AutopilotEvent]:
        a = self.autopilot
        key = (int(a.base_mode()), int(a.custom_mode), int(a.system_status()), int(a.landed_state()))
        evs = self._state_evs
        if evs is None or key != self._state_key:  # the events are frozen: the same state gives the same two again
            self._state_key = key
            evs = self._state_evs = (HeartbeatIn(AP_SYSID, AP_COMPID, MAV_TYPE_HEXAROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                 key[0], key[1], key[2]),
                                     ExtendedSysStateIn(AP_SYSID, AP_COMPID, key[3]))
        return [evs[0], evs[1]]

    def _texts(self) -> list[AutopilotEvent]:
        return [StatusTextIn(AP_SYSID, AP_COMPID, int(sev), str(text)) for sev, text in self.autopilot.pop_statustexts()]

    def _execute(self, m: SendCommandLong) -> list[AutopilotEvent]:
        a, p = self.autopilot, m.params
        if m.command == ap.MAV_CMD_COMPONENT_ARM_DISARM:
            result, _ = a.arm(p[0] == 1.0, force=p[1] == ap.FORCE_DISARM_MAGIC)
        elif m.command == ap.MAV_CMD_NAV_TAKEOFF:
            result, _ = a.takeoff(p[6])
        elif m.command == ap.MAV_CMD_DO_SET_MODE:
            result, _ = a.set_mode(int(p[1]))
        elif m.command == ap.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = ap.MAV_RESULT_ACCEPTED  # every sample is visible in lockstep
        else:
            result = ap.MAV_RESULT_UNSUPPORTED
        # ArduPilot order: the ACK first, the reason (STATUSTEXT) right after
        return [CommandAckIn(AP_SYSID, AP_COMPID, m.command, int(result), self.core.source_system,
                             self.core.source_component), *self._texts()]

    def step(self, now: float, velocity: VelocityCommand | None = None, velocity_recv_s: float = 0.0,
             velocity_count: int = 0, commands: list[AutopilotCommand] | None = None,
             yaw_rad: float | None = None, down_m: float | None = None, controller_gone: bool = False) -> Outputs:
        """One gateway step at ``now``; applies its setpoints/commands to the autopilot model at once (their
        ACKs reach the core on the next step, as over a real link)."""
        events = self._pending + self._state_events() + self._texts()
        self._pending = []
        out = self.core.step(Inputs(events=events, commands=list(commands or []), velocity=velocity,
                                    velocity_recv_s=velocity_recv_s, velocity_count=velocity_count,
                                    yaw_rad=yaw_rad, down_m=down_m, controller_gone=controller_gone), now)
        for m in out.mavlink:
            if isinstance(m, SendCommandLong):
                self._pending.extend(self._execute(m))
            elif isinstance(m, SendSetpoint):
                self.autopilot.set_position_target_local_ned(ap.MAV_FRAME_LOCAL_NED, m.type_mask, 0.0, 0.0, 0.0,
                                                             m.vn_mps, m.ve_mps, m.vd_mps, 0.0, 0.0, m.ad_mps2,
                                                             m.yaw_rad, 0.0)
                self.setpoints_applied += 1
                if getattr(self.autopilot, "scripting", None) is not None:  # its Lua scripts see the message too
                    self.autopilot.received(ap.MSG_ID_SET_POSITION_TARGET_LOCAL_NED, self.core.source_system,
                                            self.core.source_component, self._setpoint_payload(m))
            elif isinstance(m, SendParamRequestRead):
                self._pending.extend(self._param(m.name))
        return out

    def _setpoint_payload(self, m: SendSetpoint) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED's MAVLink payload (wire order) as the gateway's adapter sends it."""
        return struct.pack("<I11fHBBB", int(getattr(self.autopilot, "time_boot_ms", 0)) & 0xFFFFFFFF, 0.0, 0.0, 0.0,
                           m.vn_mps, m.ve_mps, m.vd_mps, 0.0, 0.0, m.ad_mps2, m.yaw_rad, 0.0, m.type_mask, AP_SYSID,
                           AP_COMPID, ap.MAV_FRAME_LOCAL_NED)

    def _param(self, name: str) -> list[AutopilotEvent]:
        """PARAM_REQUEST_READ by name -> PARAM_VALUE from the model's ArduCopter parameters (``ap_params``, as the
        sim's MAVLink server answers it); nothing for a model without them or an unknown name, as ArduPilot."""
        store = getattr(self.autopilot, "ap_params", None)
        got = store.get(name) if store is not None else None
        if store is None or got is None:
            return []
        _, pname, value, mav_type = got
        return [ParamValueIn(AP_SYSID, AP_COMPID, pname, value, mav_type, len(store), 65535)]
