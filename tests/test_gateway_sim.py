"""The mavlink-gateway against the deckland simulator's MAVLink server (`deckland run sim`), both as real processes,
over real TCP MAVLink and real zenoh on loopback: GUIDED, arm, takeoff, a velocity command over zenoh moves the
vehicle in the odometry, and the zero-velocity hold stops it well before ArduCopter's GUID_TIMEOUT would."""

from __future__ import annotations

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
    VelocityCommand,
)

VEHICLE = "simgw"

pytest.importorskip("deckland.services.sim.mavlink_server", reason="the simulator's MAVLink server is not there")


@pytest.fixture
def sim_and_gateway(procs, zenoh_router, zsession, tmp_path: Path):
    mav_port = free_port()
    sim_log = (tmp_path / "sim.log").open("w")
    gw_log = (tmp_path / "gateway.log").open("w")
    sim = procs.deckland("run", "sim", "--vehicle", VEHICLE, "--connect", zenoh_router, "--mavlink-port", str(mav_port),
                   "--gnss-vehicle-port", str(free_port()), "--gnss-platform-port", str(free_port()),
                   "--param", "guided_timeout_s=1.0", stdout=sim_log)  # GUID_TIMEOUT as deckland sets it
    procs.deckland("run", "mavlink-gateway", "--vehicle", VEHICLE, "--connect", zenoh_router,
                   "--autopilot", f"tcp:127.0.0.1:{mav_port}", "--param", "hold_duration_s=3.0", stdout=gw_log)
    got: dict[str, list] = {"status": [], "odom": [], "results": []}
    subs = [
        zsession.declare_subscriber(keys.autopilot_status(VEHICLE),
                                    lambda s: got["status"].append(decode(s.payload.to_bytes(), AutopilotStatus))),
        zsession.declare_subscriber(keys.autopilot_odometry(VEHICLE),
                                    lambda s: got["odom"].append(decode(s.payload.to_bytes(), AutopilotOdometry))),
        zsession.declare_subscriber(keys.autopilot_command_result(VEHICLE),
                                    lambda s: got["results"].append(decode(s.payload.to_bytes(), CommandResult))),
    ]
    try:
        wait_for(lambda: sim.poll() is not None or any(s.connected for s in got["status"]), 30,
                 what="the gateway connected to the sim")
        if sim.poll() is not None:
            sim_log.flush()
            tail = (tmp_path / "sim.log").read_text().strip().splitlines()[-1:] or ["(no output)"]
            pytest.fail(f"`deckland run sim` exited {sim.returncode}: {tail[0]}")
        yield got, zsession
    finally:
        for s in subs:
            s.undeclare()
        procs.stop_all()
        sim_log.close()
        gw_log.close()
        for name in ("sim.log", "gateway.log"):
            print(f"--- {name}\n" + (tmp_path / name).read_text()[-3000:])


def test_gateway_flies_the_sim(sim_and_gateway):
    got, zs = sim_and_gateway
    cmd_pub = zs.declare_publisher(keys.autopilot_command(VEHICLE))
    vel_pub = zs.declare_publisher(keys.controller_command(VEHICLE))

    def command(action: str, **kw) -> CommandResult:
        cid = uuid.uuid4().hex[:8]
        now = time.time()
        cmd_pub.put(encode(AutopilotCommand(stamp_s=now, sample_time_s=now, id=cid, action=action, **kw)))
        return wait_for(lambda: next((r for r in got["results"] if r.id == cid), None), 8,
                        what=f"CommandResult for {action}")

    wait_for(lambda: len(got["odom"]) > 10, 10, what="odometry from the sim")

    r = command("set_mode", mode="GUIDED")
    assert r.accepted, r
    wait_for(lambda: got["status"][-1].mode == "GUIDED", 5, what="GUIDED in the status")
    r = wait_for(lambda: (lambda x: x if x.accepted else None)(command("arm")), 30, period_s=1.0,
                 what="an accepted arm")
    wait_for(lambda: got["status"][-1].armed, 5, what="armed in the status")
    z0 = got["odom"][-1].down_m
    r = command("takeoff", altitude_m=6.0)
    assert r.accepted, r
    wait_for(lambda: got["odom"][-1].down_m < z0 - 5.0, 20, what="the vehicle climbing to about 6 m")

    # fly north at 2 m/s holding the current heading, commanded over zenoh like the controller does
    yaw = got["odom"][-1].yaw_rad
    n0 = got["odom"][-1].north_m
    stop = threading.Event()

    def publish() -> None:
        while not stop.wait(0.04):
            now = time.time()
            vel_pub.put(encode(VelocityCommand(stamp_s=now, sample_time_s=now, engaged=True, vn_mps=2.0,
                                               ve_mps=0.0, vd_mps=0.0, yaw_rad=yaw)))
    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        wait_for(lambda: got["status"][-1].forwarding, 5, what="forwarding in the status")
        wait_for(lambda: got["odom"][-1].vn_mps > 1.8, 8, what="the vehicle reaching 2 m/s north")
        time.sleep(1.0)
    finally:
        stop.set()
        th.join(2)
    t_stop = time.monotonic()
    od = got["odom"][-1]
    assert od.north_m - n0 > 2.0
    assert abs(od.east_m - got["odom"][0].east_m) < 1.0
    assert abs((od.yaw_rad - yaw + 3.14159) % 6.28318 - 3.14159) < 0.1  # heading held (type_mask 2503)

    # stale commands -> the gateway's zero-velocity hold brakes at once (GUID_TIMEOUT alone: 3 s at 2 m/s)
    wait_for(lambda: abs(got["odom"][-1].vn_mps) < 0.3, 3.0, what="the vehicle stopping after the commands stop")
    t_brake = time.monotonic() - t_stop
    st = got["status"][-1]
    assert not st.forwarding and "stale" in st.hold_reason
    print(f"stopped {t_brake:.2f} s after the last command (timeout 0.5 s + braking)")
    assert command("set_mode", mode="LAND").accepted
