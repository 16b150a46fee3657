"""The gateway reads the autopilot parameters the landing depends on, publishes them and refuses a takeoff that they
would break: the rules (pure), the core's reading and gating, and the service against the built-in emulation over
real TCP MAVLink and zenoh (a GCS changes a parameter with PARAM_SET; the gateway sees ArduPilot's broadcast)."""

from __future__ import annotations

import time
import uuid
from pathlib import Path

import msgspec
import pytest
from conftest import wait_for
from deckland.services.gateway import ardupilot as ap
from deckland.services.gateway.ap_params import (
    OPTIONAL,
    REQUIRED,
    Limits,
    ParamValueIn,
    SendParamRequestRead,
    check,
)
from deckland.services.gateway.core import LinkEvent, SendCommandLong
from deckland.services.sim.ardupilot_params import REAL32, ParamStore
from deckland.services.sim.params import SimParams
from deckland.shared import keys
from deckland.shared.codec import decode, encode
from deckland.shared.messages import AutopilotCommand, AutopilotParams, AutopilotStatus, CommandResult
from test_gateway_core import DISARMED, Harness, cmd, hb
from test_sim_mavlink import Running, real_world, recv

SITL_DEFAULTS = {"GUID_TIMEOUT": 3.0, "ANGLE_MAX": 3000.0, "FS_GCS_ENABLE": 0.0, "FS_EKF_ACTION": 1.0,
                 "FS_EKF_THRESH": 0.8, "LAND_SPEED": 50.0, "WPNAV_SPEED_DN": 150.0, "FS_GCS_TIMEOUT": 5.0,
                 "SYSID_MYGCS": 255.0, "WPNAV_ACCEL_Z": 100.0}  # a real ArduCopter 4.7.0-dev SITL's values (tests/data)


# ---------------------------------------------------------------------------------------------- rules


def test_arducopter_defaults_are_landing_safe_with_deckland_guid_timeout():
    # ArduPilot's default GUID_TIMEOUT (3 s) flies a stale setpoint too long near a deck: deckland sets 1 s
    (problem,) = check(SITL_DEFAULTS, Limits())
    assert problem.startswith("GUID_TIMEOUT 3 s > 1 s")
    assert check({**SITL_DEFAULTS, "GUID_TIMEOUT": 1.0}, Limits()) == []
    store = ParamStore(SimParams(guided_timeout_s=1.0))  # the emulation as `deckland sil` configures it
    emulation = {n: store.get(n)[2] for n in REQUIRED + OPTIONAL if store.get(n) is not None}
    assert check(emulation, Limits()) == []


@pytest.mark.parametrize("change, words", [
    ({"GUID_TIMEOUT": 10.0}, "GUID_TIMEOUT 10 s > 1 s"),
    ({"GUID_TIMEOUT": 0.05}, "time out between setpoints"),
    ({"ANGLE_MAX": 1000.0}, "ANGLE_MAX 1000 cdeg = 10 deg"),
    ({"FS_GCS_ENABLE": 1.0}, "FS_GCS_ENABLE 1 (RTL): a GCS failsafe would fly to the fixed home"),
    ({"FS_GCS_ENABLE": 4.0}, "SmartRTL"),
    ({"FS_GCS_ENABLE": 9.0}, "unknown, ArduCopter does RTL"),
    ({"FS_GCS_ENABLE": 5.0}, "watches SYSID_MYGCS 255, not the gateway (sysid 1)"),
    ({"FS_GCS_ENABLE": 5.0, "SYSID_MYGCS": 1.0, "FS_GCS_TIMEOUT": 2.0}, "FS_GCS_TIMEOUT 2 s < 3 gateway heartbeat"),
    ({"FS_EKF_THRESH": 0.0}, "EKF failsafe is disabled"),
    ({"LAND_SPEED": 150.0}, "LAND_SPEED 150 cm/s > 70 cm/s"),
    ({"WPNAV_SPEED_DN": 50.0}, "WPNAV_SPEED_DN 50 cm/s < 100 cm/s"),
])
def test_each_rule(change, words):
    problems = check({**SITL_DEFAULTS, "GUID_TIMEOUT": 1.0, **change}, Limits())
    assert len(problems) == 1 and words in problems[0], problems


def test_fs_gcs_land_watching_the_gateway_is_fine():
    ok = {**SITL_DEFAULTS, "GUID_TIMEOUT": 1.0}
    assert check({**ok, "FS_GCS_ENABLE": 5.0, "SYSID_MYGCS": 1.0}, Limits(our_sysid=1)) == []
    assert check({**ok, "FS_GCS_ENABLE": 7.0, "SYSID_MYGCS": 1.0}, Limits(our_sysid=1)) == []


# ---------------------------------------------------------------------------------------------- core


def _answer(outs, values: dict[str, float]) -> list[ParamValueIn]:
    return [ParamValueIn(1, 1, m.name, values[m.name], REAL32, 80, 65535)
            for o in outs for m in o.mavlink if isinstance(m, SendParamRequestRead) and m.name in values]


def test_core_reads_publishes_and_gates_takeoff():
    h = Harness()
    h.connect(mode=ap.GUIDED, base_mode=DISARMED)
    outs = h.run(1.2, heartbeat=hb(base_mode=DISARMED))
    asked = {m.name for o in outs for m in o.mavlink if isinstance(m, SendParamRequestRead)}
    assert set(REQUIRED) <= asked
    # before the answers: takeoff refused locally, nothing sent
    out = h.step(commands=[cmd("takeoff", "t0", altitude_m=10.0)])
    (r,) = out.results
    assert not r.accepted and "not read yet" in r.reason and "GUID_TIMEOUT" in r.reason
    assert not [m for m in out.mavlink if isinstance(m, SendCommandLong) and m.command == 22]
    # unanswered requests are asked again (after retry_s)
    outs = h.run(1.2, heartbeat=hb(base_mode=DISARMED))
    assert {m.name for o in outs for m in o.mavlink if isinstance(m, SendParamRequestRead)} >= set(REQUIRED)
    # answers, one of them breaking the landing
    bad = {**SITL_DEFAULTS, "GUID_TIMEOUT": 10.0}
    out = h.step(_answer(outs, bad))
    assert out.params is not None and out.params.complete and not out.params.takeoff_allowed
    assert out.params.guid_timeout_s == 10.0 and out.params.angle_max_deg == 30.0
    assert out.params.wpnav_speed_dn_mps == 1.5 and out.params.fs_gcs_enable == 0
    assert out.params.wpnav_accel_z_mps2 == 1.0  # ArduPilot's default: the FSM sizes its landing to it
    out = h.step(commands=[cmd("takeoff", "t1", altitude_m=10.0)])
    (r,) = out.results
    assert not r.accepted and r.result == ap.MAV_RESULT_DENIED and "GUID_TIMEOUT 10 s > 1 s" in r.reason
    # fixed by a GCS: ArduPilot's unsolicited PARAM_VALUE after its PARAM_SET
    out = h.step([ParamValueIn(1, 1, "GUID_TIMEOUT", 1.0, REAL32, 80, 65535)])
    assert out.params is not None and out.params.takeoff_allowed and out.params.problems == []
    out = h.step(commands=[cmd("takeoff", "t2", altitude_m=10.0)])
    assert [m for m in out.mavlink if isinstance(m, SendCommandLong) and m.command == 22]
    # a PARAM_VALUE from another system does not count
    h.step([ParamValueIn(2, 1, "GUID_TIMEOUT", 10.0, REAL32, 80, 65535)])
    assert h.core.param_problems() == []
    # a reconnection reads everything again
    h.step([LinkEvent(True, 2)])
    assert not h.core.ap_params.complete


# ---------------------------------------------------------------------------------------------- service


VEHICLE = "apparams"


@pytest.fixture
def sim_thread():
    w = real_world()
    w.set_params(msgspec.structs.replace(w.params, guided_timeout_s=1.0))  # as `deckland sil` configures it
    r = Running(w, speed=1.0)
    try:
        yield r
    finally:
        r.close()


def test_gateway_service_against_the_emulation(procs, zenoh_router, zsession, sim_thread, tmp_path: Path):
    got: dict[str, list] = {"params": [], "results": [], "status": []}
    subs = [
        zsession.declare_subscriber(keys.autopilot_params(VEHICLE),
                                    lambda s: got["params"].append(decode(s.payload.to_bytes(), AutopilotParams))),
        zsession.declare_subscriber(keys.autopilot_command_result(VEHICLE),
                                    lambda s: got["results"].append(decode(s.payload.to_bytes(), CommandResult))),
        zsession.declare_subscriber(keys.autopilot_status(VEHICLE),
                                    lambda s: got["status"].append(decode(s.payload.to_bytes(), AutopilotStatus))),
    ]
    log = (tmp_path / "gateway.log").open("w")
    try:
        procs.deckland("run", "mavlink-gateway", "--vehicle", VEHICLE, "--connect", zenoh_router,
                       "--autopilot", f"tcp:127.0.0.1:{sim_thread.port}", stdout=log)
        first = wait_for(lambda: next((p for p in got["params"] if p.complete), None), 30,
                         what="complete AutopilotParams from the gateway")
        assert first.takeoff_allowed, first
        assert first.values["GUID_TIMEOUT"] == 1.0 and first.values["ANGLE_MAX"] == 3000.0
        assert first.land_speed_mps == pytest.approx(0.5)
        # a GCS sets GUID_TIMEOUT to 10 s on the autopilot; the gateway hears ArduPilot's broadcast
        gcs = sim_thread.connect(sysid=255)
        recv(gcs, "HEARTBEAT")
        gcs.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 10.0, REAL32)
        wait_for(lambda: got["params"][-1].problems, 10, what="the gateway reporting the bad GUID_TIMEOUT")
        assert "GUID_TIMEOUT 10 s" in got["params"][-1].problems[0]

        pub = zsession.declare_publisher(keys.autopilot_command(VEHICLE))

        def command(action: str, **kw) -> CommandResult:
            cid = uuid.uuid4().hex[:8]
            now = time.time()
            pub.put(encode(AutopilotCommand(stamp_s=now, sample_time_s=now, id=cid, action=action, **kw)))
            return wait_for(lambda: next((r for r in got["results"] if r.id == cid), None), 8,
                            what=f"CommandResult for {action}")

        wait_for(lambda: got["status"] and got["status"][-1].connected, 10, what="connected status")
        r = command("takeoff", altitude_m=5.0)
        assert not r.accepted and "GUID_TIMEOUT 10 s > 1 s" in r.reason, r
        gcs.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 0.5, REAL32)
        wait_for(lambda: got["params"][-1].takeoff_allowed, 10, what="the parameters landing-safe again")
        r = command("takeoff", altitude_m=5.0)  # now it goes to the autopilot (which refuses: disarmed)
        assert not r.accepted and "gateway" not in r.reason, r
    finally:
        for s in subs:
            s.undeclare()
        procs.stop_all()
        log.close()
        print((tmp_path / "gateway.log").read_text()[-3000:])
