"""Pure-core tests of the mavlink-gateway: forwarding rule, hold, limits, command/ACK bookkeeping. No sockets."""

from __future__ import annotations

import math

import pytest
from deckland.services.gateway import ardupilot as ap
from deckland.services.gateway.core import (
    CommandAckIn,
    GatewayCore,
    HeartbeatIn,
    Inputs,
    LinkEvent,
    SendCommandLong,
    SendHeartbeat,
    SendSetpoint,
    StatusTextIn,
    clamp_velocity,
)
from deckland.services.gateway.params import GatewayParams
from deckland.shared.messages import AutopilotCommand, VelocityCommand
from deckland.shared.params import update

AP = (1, 1)  # autopilot sysid, compid
ARMED = 217  # ArduCopter base_mode armed (measured on SITL), 89 disarmed
DISARMED = 89


def hb(mode: int = ap.GUIDED, base_mode: int = ARMED, sysid: int = 1, compid: int = 1,
       mav_type: int = 13, autopilot: int = 3) -> HeartbeatIn:
    return HeartbeatIn(sysid, compid, mav_type, autopilot, base_mode, mode, 4)


def vel(vn=1.0, ve=0.0, vd=0.0, yaw=0.5, engaged=True, t=0.0) -> VelocityCommand:
    return VelocityCommand(stamp_s=t, sample_time_s=t, engaged=engaged, vn_mps=vn, ve_mps=ve, vd_mps=vd, yaw_rad=yaw)


def cmd(action: str, cid: str = "c1", **kw) -> AutopilotCommand:
    return AutopilotCommand(stamp_s=0.0, sample_time_s=0.0, id=cid, action=action, **kw)  # type: ignore[arg-type]


class Harness:
    """Drives a GatewayCore with a simulated clock and a latest-VelocityCommand slot, like the adapter."""

    def __init__(self, **params) -> None:
        self.core = GatewayCore(update(GatewayParams(), params), source_system=1, source_component=191)
        self.t = 1000.0
        self.v: VelocityCommand | None = None
        self.v_recv = 0.0
        self.v_count = 0
        self.yaw: float | None = 0.3
        self.down_m: float | None = -10.0  # 10 m above the EKF origin: above the climb-out height
        self.controller_gone = False

    def command_velocity(self, v: VelocityCommand) -> None:
        self.v, self.v_recv, self.v_count = v, self.t, self.v_count + 1

    def step(self, events=(), commands=(), dt: float = 0.02):
        self.t += dt
        return self.core.step(Inputs(events=list(events), commands=list(commands), velocity=self.v,
                                     velocity_recv_s=self.v_recv, velocity_count=self.v_count, yaw_rad=self.yaw,
                                     down_m=self.down_m, controller_gone=self.controller_gone),
                              self.t)

    def connect(self, mode: int = ap.GUIDED, base_mode: int = ARMED, ack_intervals: bool = True):
        out = self.step([LinkEvent(True, 1), hb(mode, base_mode)])
        if ack_intervals:
            for _ in range(10):  # ACK every SET_MESSAGE_INTERVAL (the next one goes out in the ACK's step)
                acks = [CommandAckIn(1, 1, m.command, 0, 1, 191) for m in out.mavlink
                        if isinstance(m, SendCommandLong) and m.command == ap.MAV_CMD_SET_MESSAGE_INTERVAL]
                out = self.step(acks)
            assert self.core.counters["intervals_ok"] == 6

    def run(self, seconds: float, dt: float = 0.02, heartbeat=None, refresh_velocity: bool = False):
        """Step for ``seconds``; returns every output. heartbeat: a HeartbeatIn re-sent each 0.2 s."""
        outs = []
        n = int(round(seconds / dt))
        for i in range(n):
            ev = [heartbeat] if heartbeat is not None and i % 10 == 0 else []
            if refresh_velocity and self.v is not None:
                self.command_velocity(self.v)
            outs.append(self.step(ev, dt=dt))
        return outs


def setpoints(outs) -> list[SendSetpoint]:
    return [m for o in outs for m in o.mavlink if isinstance(m, SendSetpoint)]


def commands_sent(outs, command: int | None = None) -> list[SendCommandLong]:
    return [m for o in outs for m in o.mavlink
            if isinstance(m, SendCommandLong) and (command is None or m.command == command)]


# ---------------------------------------------------------------------------------------------- heartbeat, streams


def test_companion_heartbeat_only_while_link_up_at_1_hz():
    h = Harness()
    assert not any(isinstance(m, SendHeartbeat) for o in h.run(1.0) for m in o.mavlink)
    outs = [h.step([LinkEvent(True, 1)])] + h.run(2.9)
    n = sum(isinstance(m, SendHeartbeat) for o in outs for m in o.mavlink)
    assert n == 3


def test_message_intervals_requested_one_at_a_time_and_again_after_reconnect():
    h = Harness(local_position_rate_hz=40.0)
    out = h.step([LinkEvent(True, 1)])
    assert not commands_sent([out])  # no target yet
    out = h.step([hb()])
    first = commands_sent([out], ap.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert len(first) == 1  # serialised: one SET_MESSAGE_INTERVAL in flight
    assert first[0].params[0] == ap.MSG_LOCAL_POSITION_NED and first[0].params[1] == pytest.approx(25000.0)
    assert (first[0].target_system, first[0].target_component) == AP
    requested = {first[0].params[0]}
    for _ in range(10):
        out = h.step([CommandAckIn(1, 1, 511, 0, 1, 191)])  # the next request goes out with the ACK's step
        assert len(commands_sent([out], 511)) <= 1
        for m in commands_sent([out, h.step()], 511):
            requested.add(m.params[0])
    assert requested == {ap.MSG_LOCAL_POSITION_NED, ap.MSG_ATTITUDE, ap.MSG_HEARTBEAT, ap.MSG_EXTENDED_SYS_STATE,
                         ap.MSG_GLOBAL_POSITION_INT, ap.MSG_SYS_STATUS}
    assert not commands_sent(h.run(5.0, heartbeat=hb()), 511)  # all acknowledged: nothing more
    # reconnect -> requested again
    h.step([LinkEvent(False, 1), LinkEvent(True, 2), hb()])
    assert commands_sent(h.run(0.1), 511) or h.core.counters["interval_requests"] == 2
    assert h.core.counters["interval_requests"] == 2


def test_gcs_heartbeat_is_not_taken_for_the_autopilot():
    h = Harness()
    h.step([LinkEvent(True, 1), hb(sysid=255, compid=190, mav_type=ap.MAV_TYPE_GCS, autopilot=8)])
    assert h.core.target is None
    h.step([hb()])
    assert h.core.target == AP


# ---------------------------------------------------------------------------------------------- forwarding


def test_forwards_in_guided_armed_engaged_fresh_with_frame_mask_yaw():
    h = Harness()
    h.connect()
    h.command_velocity(vel(1.5, -0.5, 0.2, yaw=0.7))
    sps = setpoints([h.step()])
    assert len(sps) == 1
    sp = sps[0]
    assert (sp.vn_mps, sp.ve_mps, sp.vd_mps) == pytest.approx((1.5, -0.5, 0.2))
    assert sp.yaw_rad == pytest.approx(0.7) and sp.type_mask == 2503 and not sp.hold
    assert (sp.target_system, sp.target_component) == AP
    st = h.core.status(h.t)
    assert st.forwarding and st.hold_reason == "" and st.mode == "GUIDED" and st.armed


@pytest.mark.parametrize("mode,base_mode,engaged,age_s,reason", [
    (ap.COPTER_MODE_NUMBERS["LOITER"], ARMED, True, 0.0, "LOITER"),
    (ap.COPTER_MODE_NUMBERS["STABILIZE"], ARMED, True, 0.0, "STABILIZE"),
    (ap.GUIDED, DISARMED, True, 0.0, "disarmed"),
    (ap.GUIDED, ARMED, False, 0.0, "disengaged"),
    (ap.GUIDED, ARMED, True, 0.6, "stale"),
])
def test_no_forwarding_unless_every_condition_holds(mode, base_mode, engaged, age_s, reason):
    h = Harness(command_timeout_s=0.5)
    h.connect(mode=mode, base_mode=base_mode)
    h.command_velocity(vel(engaged=engaged))
    h.v_recv -= age_s
    outs = h.run(1.0, heartbeat=hb(mode, base_mode), refresh_velocity=age_s == 0.0)
    assert setpoints(outs) == []
    st = h.core.status(h.t)
    assert not st.forwarding and reason in st.hold_reason


def test_no_forwarding_without_heartbeat_or_link():
    h = Harness(link_timeout_s=1.0)
    h.connect()
    h.command_velocity(vel())
    assert setpoints(h.run(0.2, refresh_velocity=True))
    outs = h.run(2.0, refresh_velocity=True)  # no more HEARTBEATs
    late = setpoints(outs[60:])
    assert late and all(s.hold for s in late)  # HEARTBEAT lost while flying GUIDED: hold, never forward
    assert "HEARTBEAT" in h.core.hold_reason and not h.core.forwarding
    h.step([LinkEvent(False, 1)])
    assert "link" in h.core.hold_reason and not h.core.forwarding


def test_rate_at_least_setpoint_rate_and_every_new_command():
    h = Harness(setpoint_rate_hz=20.0, command_timeout_s=1.5)
    h.connect()
    h.command_velocity(vel())  # stays fresh for the whole second below without a new command
    outs = h.run(1.0, heartbeat=hb())
    assert 19 <= len(setpoints(outs)) <= 21
    outs = h.run(0.5, heartbeat=hb(), refresh_velocity=True)  # a new command every 20 ms -> every one sent
    assert len(setpoints(outs)) == 25


def test_stale_commands_stop_forwarding_and_hold_with_current_yaw():
    h = Harness(command_timeout_s=0.5, hold_duration_s=1.0, setpoint_rate_hz=20.0)
    h.connect()
    h.command_velocity(vel(2.0, 0.0, 0.0, yaw=1.0))
    assert setpoints(h.run(0.4, heartbeat=hb()))[-1].vn_mps == 2.0
    h.yaw = -0.25  # the vehicle's yaw from ATTITUDE when the hold starts
    outs = h.run(3.0, heartbeat=hb())
    sps = setpoints(outs)
    fwd = [s for s in sps if not s.hold]
    hold = [s for s in sps if s.hold]
    assert all(s.vn_mps == 2.0 for s in fwd)
    assert hold, "no hold setpoint after the commands went stale"
    assert all((s.vn_mps, s.ve_mps, s.vd_mps) == (0.0, 0.0, 0.0) for s in hold)
    assert all(s.yaw_rad == pytest.approx(-0.25) and s.type_mask == 2503 for s in hold)
    assert 18 <= len(hold) <= 22  # 1 s at 20 Hz, then silence
    assert setpoints(outs[-40:]) == []
    st = h.core.status(h.t)
    assert not st.forwarding and "stale" in st.hold_reason


def test_disengage_holds_mode_change_does_not():
    h = Harness(hold_duration_s=0.5)
    h.connect()
    h.command_velocity(vel())
    h.run(0.2, heartbeat=hb(), refresh_velocity=True)
    h.command_velocity(vel(engaged=False))
    sps = setpoints(h.run(0.2, heartbeat=hb(), refresh_velocity=True))
    assert sps and all(s.hold for s in sps) and "disengaged" in h.core.hold_reason
    # forwarding resumes at once on an engaged command
    h.command_velocity(vel(vn=0.5))
    sps = setpoints([h.step()])
    assert len(sps) == 1 and not sps[0].hold and sps[0].vn_mps == 0.5
    # leaving GUIDED: nothing sent (LOITER owns the vehicle)
    loiter = hb(mode=ap.COPTER_MODE_NUMBERS["LOITER"])
    h.step([loiter])
    assert setpoints(h.run(1.0, heartbeat=loiter, refresh_velocity=True)) == []
    assert h.core.counters["holds"] == 1


def test_forwarded_velocity_is_clamped():
    h = Harness()
    h.connect()
    h.command_velocity(vel(30.0, 40.0, -9.0))
    sp = setpoints([h.step()])[0]
    assert math.hypot(sp.vn_mps, sp.ve_mps) == pytest.approx(10.0)
    assert sp.vn_mps / sp.ve_mps == pytest.approx(0.75)  # direction kept
    assert sp.vd_mps == pytest.approx(-4.0)
    h.command_velocity(vel(0.0, 0.0, 7.0))
    assert setpoints([h.step()])[0].vd_mps == pytest.approx(2.5)
    assert h.core.counters["setpoints_clamped"] == 2


def test_acceleration_goes_with_the_velocity_in_the_velaccel_mask_limited():
    """A VelocityCommand with ad_mps2 is sent with the acceleration ignore bits cleared (2055 with the heading,
    3079 without: ArduCopter's velocity + acceleration target) and afz limited to max_accel_feedforward_mps2;
    without one, the velocity masks as before."""
    h = Harness()
    h.connect()
    h.command_velocity(VelocityCommand(stamp_s=0.0, sample_time_s=0.0, engaged=True, vn_mps=0.0, ve_mps=0.0,
                                       vd_mps=0.3, yaw_rad=0.1, ad_mps2=1.2))
    sp = setpoints([h.step()])[0]
    assert sp.type_mask == 2055 and sp.ad_mps2 == pytest.approx(1.2)
    h.command_velocity(VelocityCommand(stamp_s=h.t, sample_time_s=h.t, engaged=True, vn_mps=0.0, ve_mps=0.0,
                                       vd_mps=0.3, yaw_rad=0.1, ad_mps2=-7.0))
    sp = setpoints([h.step()])[0]
    assert sp.ad_mps2 == pytest.approx(-2.5) and h.core.counters["setpoints_clamped"] == 1
    h.command_velocity(vel(0.0, 0.0, 0.3, t=h.t))
    sp = setpoints([h.step()])[0]
    assert sp.type_mask == 2503 and sp.ad_mps2 == 0.0
    h2 = Harness(yaw_control="none")
    h2.connect()
    h2.command_velocity(VelocityCommand(stamp_s=0.0, sample_time_s=0.0, engaged=True, vn_mps=0.0, ve_mps=0.0,
                                        vd_mps=0.3, yaw_rad=0.1, ad_mps2=0.5))
    assert setpoints([h2.step()])[0].type_mask == 3079


def test_clamp_function_limits():
    p = GatewayParams()
    assert clamp_velocity(3.0, 4.0, 1.0, p) == (3.0, 4.0, 1.0, False)
    vn, ve, vd, c = clamp_velocity(-12.0, 16.0, -5.0, p)
    assert (vn, ve, vd, c) == (pytest.approx(-6.0), pytest.approx(8.0), -4.0, True)


def test_yaw_control_none_uses_velocity_only_mask():
    h = Harness(yaw_control="none")
    h.connect()
    h.command_velocity(vel())
    assert setpoints([h.step()])[0].type_mask == 3527


# ---------------------------------------------------------------------------------------------- commands


def _arm_connected(**params) -> Harness:
    h = Harness(**params)
    h.connect(mode=ap.GUIDED, base_mode=DISARMED)
    return h


def test_arm_retries_then_accepted():
    h = _arm_connected(ack_timeout_s=1.0, command_tries=3)
    out = h.step(commands=[cmd("arm", "a1")])
    (c,) = commands_sent([out], 400)
    assert c.params[0] == 1.0 and c.confirmation == 0 and (c.target_system, c.target_component) == AP
    outs = h.run(1.1, heartbeat=hb(base_mode=DISARMED))
    (c2,) = commands_sent(outs, 400)
    assert c2.confirmation == 1
    out = h.step([CommandAckIn(1, 1, 400, 0, 1, 191)])
    (r,) = out.results
    assert r.id == "a1" and r.accepted and r.result == 0 and r.command == "arm" and r.service == "mavlink-gateway"
    assert not commands_sent(h.run(3.0, heartbeat=hb(base_mode=DISARMED)), 400)


def test_no_ack_fails_after_three_tries():
    # (the autopilot-parameter gate on takeoff is tested in test_gateway_ap_params.py)
    h = _arm_connected(ack_timeout_s=1.0, command_tries=3, require_autopilot_params=False)
    outs = [h.step(commands=[cmd("takeoff", "t1", altitude_m=12.0)])]
    outs += h.run(3.5, heartbeat=hb(base_mode=DISARMED))
    sent = commands_sent(outs, 22)
    assert [c.confirmation for c in sent] == [0, 1, 2]
    assert sent[0].params[6] == 12.0
    results = [r for o in outs for r in o.results]
    assert len(results) == 1 and not results[0].accepted and results[0].result == 4
    assert "no COMMAND_ACK after 3 tries" in results[0].reason
    # the result comes after the third timeout, not before
    t_result = next(i for i, o in enumerate(outs) if o.results)
    assert t_result * 0.02 >= 2.9


def test_refused_arm_reason_from_statustext_after_the_ack():
    h = _arm_connected(statustext_wait_s=0.3)
    h.step(commands=[cmd("arm", "a2")])
    out = h.step([CommandAckIn(1, 1, 400, 4, 1, 191)])
    assert out.results == []  # waits for the STATUSTEXT
    out = h.step([StatusTextIn(1, 1, 2, "Arm: Need Position Estimate")])
    (r,) = out.results
    assert not r.accepted and r.result == 4 and r.reason == "Arm: Need Position Estimate"


def test_refused_arm_reason_from_statustext_before_the_ack_and_without_one():
    h = _arm_connected(statustext_wait_s=0.3)
    h.step(commands=[cmd("arm", "a3")])
    out = h.step([StatusTextIn(1, 1, 2, "PreArm: Gyros inconsistent"), CommandAckIn(1, 1, 400, 4, 1, 191)])
    assert out.results[0].reason == "PreArm: Gyros inconsistent"
    # an info text (severity 6) is no reason; without a reason the result comes after statustext_wait_s
    h.run(6.0, heartbeat=hb(base_mode=DISARMED))  # forget old texts
    h.step(commands=[cmd("arm", "a4")])
    h.step([StatusTextIn(1, 1, 6, "EKF3 IMU0 is using GPS"), CommandAckIn(1, 1, 400, 4, 1, 191)])
    outs = h.run(0.5)
    results = [r for o in outs for r in o.results]
    assert len(results) == 1 and results[0].reason == "FAILED (no STATUSTEXT)"
    assert next(i for i, o in enumerate(outs) if o.results) * 0.02 >= 0.26


def test_ack_for_another_gcs_is_ignored():
    h = _arm_connected(ack_timeout_s=1.0)
    h.step(commands=[cmd("arm", "a5")])
    out = h.step([CommandAckIn(1, 1, 400, 0, 255, 190)])
    assert out.results == [] and h.core.counters["acks_for_others"] == 1


def test_same_command_serialised_different_commands_in_parallel():
    h = _arm_connected()
    out = h.step(commands=[cmd("arm", "a"), cmd("disarm", "d"), cmd("set_mode", "m", mode="LAND")])
    sent = commands_sent([out])
    assert [c.command for c in sent if c.command != 511] == [176, 400]
    out = h.step([CommandAckIn(1, 1, 400, 0, 1, 191)])
    assert [r.id for r in out.results] == ["a"]
    (d,) = commands_sent([out], 400)
    assert d.params[0] == 0.0 and d.confirmation == 0  # the disarm goes out once the arm is answered


def test_command_parameters():
    h = _arm_connected()
    out = h.step(commands=[cmd("set_mode", "m", mode="guided"), cmd("force_disarm", "f")])
    sm = commands_sent([out], 176)[0]
    assert sm.params[:2] == (1.0, 4.0)
    fd = commands_sent([out], 400)[0]
    assert fd.params[:2] == (0.0, 21196.0)
    for name, num in (("BRAKE", 17), ("RTL", 6), ("LAND", 9), ("STABILIZE", 0), ("LOITER", 5)):
        h.step([CommandAckIn(1, 1, 176, 0, 1, 191)])
        out = h.step(commands=[cmd("set_mode", name, mode=name)])
        assert commands_sent([out], 176)[0].params[1] == float(num)


def test_invalid_requests_refused_locally():
    h = _arm_connected(max_takeoff_altitude_m=50.0)
    out = h.step(commands=[cmd("set_mode", "x", mode="FLY_AWAY"), cmd("takeoff", "y", altitude_m=0.0),
                           cmd("takeoff", "z", altitude_m=80.0)])
    assert [r.id for r in out.results] == ["x", "y", "z"]
    assert all(not r.accepted and r.result == 2 and r.reason.startswith("gateway:") for r in out.results)
    assert not [c for c in commands_sent([out]) if c.command != 511]


def test_command_without_autopilot_refused_at_once():
    h = Harness()
    h.step([LinkEvent(True, 1)])
    (r,) = h.step(commands=[cmd("arm", "n")]).results
    assert not r.accepted and "no autopilot" in r.reason


def test_status_rate_and_content():
    h = Harness(status_rate_hz=5.0)
    h.connect(mode=ap.COPTER_MODE_NUMBERS["LOITER"], base_mode=DISARMED)
    outs = h.run(2.0, heartbeat=hb(mode=5, base_mode=DISARMED))
    st = [o.status for o in outs if o.status is not None]
    assert 9 <= len(st) <= 11
    assert st[-1].connected and st[-1].mode == "LOITER" and not st[-1].armed and st[-1].heartbeat_age_s < 0.25


def test_live_stream_rate_change_requests_intervals_again():
    h = Harness()
    h.connect()
    assert not commands_sent(h.run(0.5, heartbeat=hb()), 511)
    h.core.set_params(update(h.core.p, {"local_position_rate_hz": 25.0}))
    sent = commands_sent(h.run(0.1, heartbeat=hb()), 511)
    assert sent and sent[0].params[:2] == (32.0, pytest.approx(40000.0))


def test_shutdown_sends_a_hold_only_when_forwarding():
    h = Harness()
    h.connect()
    assert h.core.shutdown_outputs() == []
    h.command_velocity(vel(3.0))
    h.step()
    (sp,) = h.core.shutdown_outputs()
    assert sp.hold and (sp.vn_mps, sp.ve_mps, sp.vd_mps) == (0.0, 0.0, 0.0) and sp.yaw_rad == pytest.approx(0.3)


def test_heartbeat_gap_requests_intervals_again():
    h = Harness(link_timeout_s=1.0)
    h.connect()
    h.run(2.0)  # autopilot reboots: no HEARTBEAT for 2 s, the link (serial/UDP) stays up
    assert not h.core.connected(h.t)
    sent = commands_sent([h.step([hb()])], 511)
    assert sent and h.core.counters["autopilot_heartbeat_resumed"] == 1


# ---------------------------------------------------------------------------------------------- lockstep bridge


class StubCopter:
    """The autopilot-model interface LockstepGateway drives (like services/sim/autopilot.py: ArduCopterModel)."""

    def __init__(self) -> None:
        self.custom_mode, self.armed, self.refuse = 0, False, ""
        self.texts: list[tuple[int, str]] = []
        self.setpoints: list[tuple] = []
        from deckland.services.sim.ardupilot_params import ParamStore
        from deckland.services.sim.params import SimParams

        self.ap_params = ParamStore(SimParams(guided_timeout_s=1.0))  # as deckland sets it; answers the gateway's PARAM_REQUEST_READs

    def arm(self, arm: bool, force: bool = False):
        if arm and self.refuse:
            self.texts.append((2, self.refuse))
            return 4, self.refuse
        self.armed = arm
        return 0, None

    def takeoff(self, altitude_m: float):
        return (0, None) if self.armed and self.custom_mode == 4 else (4, None)

    def set_mode(self, custom_mode: int):
        self.custom_mode = custom_mode
        return 0, None

    def set_position_target_local_ned(self, frame, type_mask, x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate):
        self.setpoints.append((frame, type_mask, vx, vy, vz, yaw))

    def landed_state(self) -> int:
        return 2 if self.armed else 1

    def base_mode(self) -> int:
        return 217 if self.armed else 89

    def system_status(self) -> int:
        return 4 if self.armed else 3

    def pop_statustexts(self):
        t, self.texts = self.texts, []
        return t


def test_lockstep_bridge_commands_and_forwarding():
    from deckland.services.gateway.lockstep import LockstepGateway

    model = StubCopter()
    gw = LockstepGateway(GatewayParams(), model)
    t = 0.0

    def run_until_result(c: AutopilotCommand):
        nonlocal t
        out = gw.step(t, commands=[c])
        for _ in range(100):
            if out.results:
                return out.results[0]
            t += 0.02
            out = gw.step(t)
        raise AssertionError("no result")

    gw.step(t)
    t += 0.02
    assert run_until_result(cmd("set_mode", "m", mode="GUIDED")).accepted and model.custom_mode == 4
    model.refuse = "Arm: Need Position Estimate"
    r = run_until_result(cmd("arm", "a"))
    assert not r.accepted and r.reason == "Arm: Need Position Estimate"
    model.refuse = ""
    assert run_until_result(cmd("arm", "b")).accepted and model.armed
    assert run_until_result(cmd("takeoff", "c", altitude_m=5.0)).accepted
    v = vel(1.0, 2.0, -0.5, yaw=0.4)
    for i in range(10):
        t += 0.04
        gw.step(t, velocity=v, velocity_recv_s=t, velocity_count=i + 1, yaw_rad=0.1)
    assert model.setpoints[-1] == (1, 2503, 1.0, 2.0, -0.5, pytest.approx(0.4))
    n = len(model.setpoints)
    for _ in range(50):  # commands stop: hold with the model's yaw
        t += 0.02
        gw.step(t, velocity=v, velocity_recv_s=t - 2.0, velocity_count=10, yaw_rad=0.1, down_m=-10.0)
    assert model.setpoints[n:] and model.setpoints[-1] == (1, 2503, 0.0, 0.0, 0.0, pytest.approx(0.1))


# ---------------------------------------------------------------------------------------------- climb-out
def test_controller_lost_low_climbs_to_the_safe_height_then_holds():
    """The controller's commands stop 1 m above the deck: climb straight up at 1.5 m/s to 6 m, then hold."""
    h = Harness(command_timeout_s=0.5, hold_duration_s=1.0, setpoint_rate_hz=20.0)
    h.connect()
    h.down_m = -1.0
    h.command_velocity(vel(0.5, 0.0, 0.3))
    h.run(0.4, heartbeat=hb())
    climbs = []
    for i in range(400):  # 8 s: the vehicle climbs as commanded
        sps = setpoints([h.step([hb()] if i % 10 == 0 else [])])
        for sp in sps:
            if sp.hold:
                climbs.append(sp)
                assert (sp.vn_mps, sp.ve_mps) == (0.0, 0.0)
        if h.core.climbing:
            h.down_m -= 1.5 * 0.02
    assert h.core.counters["failsafe_climbs"] == 1
    assert any(sp.vd_mps == -1.5 for sp in climbs) and climbs[-1].vd_mps == 0.0
    assert -h.down_m == pytest.approx(6.0, abs=0.1)
    assert not h.core.climbing and "stale" in h.core.hold_reason


def test_controller_gone_low_climbs_at_once_not_after_its_commands_go_stale():
    """The controller's process dies 1 m above the deck (its liveliness token goes): the very next step climbs,
    without flying the last descending command for command_timeout_s; a restarted controller takes over again."""
    h = Harness(command_timeout_s=0.5, hold_duration_s=0.2, setpoint_rate_hz=50.0)
    h.connect()
    h.down_m = -1.0
    h.command_velocity(vel(0.0, 0.0, 0.5))
    h.run(0.2, heartbeat=hb(), refresh_velocity=True)
    assert h.core.forwarding
    h.controller_gone = True  # its last command is 0.02 s old: not stale
    sps = setpoints([h.step([hb()])])
    assert h.core.climbing and h.core.counters["failsafe_climbs"] == 1
    assert sps and sps[-1].hold and sps[-1].vd_mps == -1.5 and "liveliness" in h.core.hold_reason
    h.controller_gone = False  # restarted: fresh engaged commands are forwarded again once up and held
    h.down_m = -7.0
    sps = setpoints(h.run(1.0, heartbeat=hb(), refresh_velocity=True))
    assert h.core.forwarding and not sps[-1].hold and sps[-1].vd_mps == 0.5


def test_controller_disengaged_low_does_not_climb():
    h = Harness(hold_duration_s=0.5)
    h.connect()
    h.down_m = -1.0
    h.command_velocity(vel())
    h.run(0.2, heartbeat=hb(), refresh_velocity=True)
    h.command_velocity(vel(engaged=False))  # the FSM/controller decided (e.g. LAND mode next): no climb
    sps = setpoints(h.run(0.2, heartbeat=hb(), refresh_velocity=True))
    assert sps and all(s.vd_mps == 0.0 for s in sps) and not h.core.climbing


def test_climb_out_unknown_height_climbs_and_zero_height_disables():
    h = Harness(command_timeout_s=0.5)
    h.down_m = None  # never a LOCAL_POSITION_NED
    h.connect()
    h.command_velocity(vel())
    h.run(0.2, heartbeat=hb())
    h.run(1.0, heartbeat=hb())
    assert h.core.climbing  # no height known: climbing is the safe side
    h2 = Harness(command_timeout_s=0.5, failsafe_safe_height_m=0.0)
    h2.connect()
    h2.down_m = -0.5
    h2.command_velocity(vel())
    h2.run(0.2, heartbeat=hb())
    sps = setpoints(h2.run(1.0, heartbeat=hb()))
    assert not h2.core.climbing and all(s.vd_mps == 0.0 for s in sps)


def test_climb_out_stops_when_the_mode_leaves_guided():
    h = Harness(command_timeout_s=0.5)
    h.connect()
    h.down_m = -1.0
    h.command_velocity(vel())
    h.run(0.2, heartbeat=hb())
    h.run(1.0, heartbeat=hb())
    assert h.core.climbing
    h.run(0.5, heartbeat=hb(mode=ap.COPTER_MODE_NUMBERS["LAND"]))
    assert not h.core.climbing and not h.core.holding


# ---- force_disarm in flight: the ground station with the operator's confirmation, or the FSM low over home
def _flying(alt_m: float, landed_state: int = 2) -> Harness:
    from deckland.services.gateway.core import ExtendedSysStateIn, GlobalPositionIn

    h = Harness()
    h.connect(mode=ap.GUIDED, base_mode=ARMED)
    h.step([ExtendedSysStateIn(1, 1, landed_state), GlobalPositionIn(1, 1, 50.0, 8.0, 100.0 + alt_m, alt_m)])
    return h


@pytest.mark.parametrize("source, confirmation", [("", ""), ("groundstation", ""), ("groundstation", "yes"),
                                                  ("groundstation", "operator confirmed force_disarm other-id"),
                                                  ("alice", "operator confirmed force_disarm kill"), ("fsm", "")])
def test_force_disarm_in_flight_refused_and_counted(source, confirmation):
    h = _flying(15.0)
    out = h.step(commands=[cmd("force_disarm", "kill", source=source, confirmation=confirmation)])
    assert not commands_sent([out], 400)
    (r,) = out.results
    assert not r.accepted and r.result == ap.MAV_RESULT_DENIED and "force_disarm" in r.reason
    assert h.core.counters["force_disarm_refused"] == 1


def test_force_disarm_in_flight_from_the_ground_station_with_confirmation():
    from deckland.shared.messages import force_disarm_confirmation

    h = _flying(15.0)
    out = h.step(commands=[cmd("force_disarm", "kill", source="groundstation",
                               confirmation=force_disarm_confirmation("kill"))])
    (fd,) = commands_sent([out], 400)
    assert fd.params[:2] == (0.0, 21196.0) and h.core.counters["force_disarm_refused"] == 0


def test_force_disarm_from_the_fsm_only_low_over_home():
    h = _flying(1.5, landed_state=4)  # at contact on a moving deck: the autopilot still says LANDING
    out = h.step(commands=[cmd("force_disarm", "c", source="fsm")])
    assert commands_sent([out], 400)
    h = _flying(3.5, landed_state=0)  # no EXTENDED_SYS_STATE: the height decides
    out = h.step(commands=[cmd("force_disarm", "c", source="fsm")])
    assert not commands_sent([out], 400) and h.core.counters["force_disarm_refused"] == 1


def test_force_disarm_on_the_ground_from_anyone():
    h = _flying(0.1, landed_state=1)
    out = h.step(commands=[cmd("force_disarm", "g")])
    assert commands_sent([out], 400)


def test_a_setpoint_with_acceleration_goes_out_as_mavlink_bytes_with_afz():
    """The wire form: SET_POSITION_TARGET_LOCAL_NED with type_mask 2055 and the acceleration in afz (afx, afy 0),
    packed and parsed back by pymavlink."""
    from deckland.services.gateway import mavcodec
    from deckland.services.gateway.core import SendSetpoint

    mav = mavcodec.new_mavlink(255, 190)
    msg = mavcodec.encode(SendSetpoint(1, 1, 0.5, -0.2, 0.3, 0.1, 2055, ad_mps2=0.8), 1234)
    back = mavcodec.new_mavlink(1, 1).parse_char(msg.pack(mav))
    assert back.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and back.type_mask == 2055
    assert (back.vx, back.vy, back.vz) == pytest.approx((0.5, -0.2, 0.3))
    assert (back.afx, back.afy, back.afz) == pytest.approx((0.0, 0.0, 0.8))
