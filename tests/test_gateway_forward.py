"""`mavlink-gateway --forward udpout:HOST:PORT` (repeatable): two pymavlink UDP ground stations (listening, like
QGroundControl on 14550) see the autopilot's frames unchanged through the gateway and take over through it (mode
change, parameter read) while the gateway keeps working; garbage from a GCS is counted, never sent on."""

from __future__ import annotations

import time

import pytest
from conftest import free_port, wait_for
from deckland.services.gateway.forward import parse_forward
from deckland.shared import keys
from deckland.shared.codec import decode
from deckland.shared.messages import AutopilotStatus
from pymavlink import mavutil
from test_sim_mavlink import Running, real_world, recv

VEHICLE = "fwd"


def test_parse_forward():
    assert parse_forward("udpout:127.0.0.1:14550") == ("127.0.0.1", 14550)
    for bad in ("udp:127.0.0.1:14550", "udpout:127.0.0.1", "udpout::14550", "tcp:1.2.3.4:5760", "udpout:h:0"):
        with pytest.raises(ValueError):
            parse_forward(bad)


@pytest.fixture
def sim_thread():
    r = Running(real_world(), speed=1.0)
    try:
        yield r
    finally:
        r.close()


def _udp_gcs(port: int):
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                      dialect="ardupilotmega")


def test_forward_both_ways(procs, zenoh_router, zsession, sim_thread, tmp_path):
    p1, p2 = free_port(), free_port()
    gcs1, gcs2 = _udp_gcs(p1), _udp_gcs(p2)
    status: list[AutopilotStatus] = []
    sub = zsession.declare_subscriber(keys.autopilot_status(VEHICLE),
                                      lambda s: status.append(decode(s.payload.to_bytes(), AutopilotStatus)))
    log = (tmp_path / "gateway.log").open("w")
    try:
        procs.deckland("run", "mavlink-gateway", "--vehicle", VEHICLE, "--connect", zenoh_router,
                       "--autopilot", f"tcp:127.0.0.1:{sim_thread.port}",
                       "--forward", f"udpout:127.0.0.1:{p1}", "--forward", f"udpout:127.0.0.1:{p2}", stdout=log)
        # the autopilot's frames, unchanged (its ids), on both endpoints
        for g in (gcs1, gcs2):
            hb = recv(g, "HEARTBEAT", timeout_s=20, cond=lambda h: h.get_srcSystem() == 1)
            assert hb.get_srcComponent() == 1 and hb.type == 13 and hb.autopilot == 3
            recv(g, "LOCAL_POSITION_NED", timeout_s=5)
        wait_for(lambda: status and status[-1].connected, 10, what="the gateway connected")
        # gcs1 talks to the autopilot through the gateway: heartbeat, parameter read, take over (LOITER)
        gcs1.mav.heartbeat_send(6, 8, 0, 0, 0)
        gcs1.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
        pv = recv(gcs1, "PARAM_VALUE", timeout_s=5,
                  cond=lambda p: str(p.param_id).rstrip("\x00") == "GUID_TIMEOUT" and p.param_index == 65535)
        assert pv.param_value == 3.0
        gcs1.mav.command_long_send(1, 1, 176, 0, 1, 5, 0, 0, 0, 0, 0)
        ack = recv(gcs1, "COMMAND_ACK", timeout_s=5, cond=lambda a: a.command == 176 and a.target_system == 255)
        assert ack.result == 0
        wait_for(lambda: status[-1].mode == "LOITER", 10, what="the gateway seeing the GCS's LOITER")
        recv(gcs2, "HEARTBEAT", timeout_s=5, cond=lambda h: h.get_srcSystem() == 1 and h.custom_mode == 5)
        assert sim_thread.loop.mavlink.counters["mavlink_gcs_heartbeats"] >= 1
        # garbage from a GCS: dropped and counted; the forward keeps working
        for addr in list(gcs1.clients):  # the gateway's forward port (udpin learns its peers)
            gcs1.port.sendto(b"\xfd\x09garbage-not-mavlink" * 4, addr)
        gcs1.mav.command_long_send(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)
        recv(gcs1, "COMMAND_ACK", timeout_s=5, cond=lambda a: a.command == 176 and a.target_system == 255)
        wait_for(lambda: status[-1].mode == "GUIDED", 10, what="GUIDED again")
        assert sim_thread.loop.mavlink.counters["mavlink_bad_data"] == 0  # nothing malformed reached it
        time.sleep(0.2)
    finally:
        sub.undeclare()
        procs.stop_all()
        log.close()
        gcs1.close()
        gcs2.close()
        print((tmp_path / "gateway.log").read_text()[-3000:])


def test_bad_forward_exits_2(procs, zenoh_router):
    p = procs.deckland("run", "mavlink-gateway", "--vehicle", VEHICLE, "--connect", zenoh_router,
                       "--forward", "tcp:127.0.0.1:5760")
    assert p.wait(30) == 2
