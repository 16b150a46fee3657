"""ArduCopter's PARAM protocol in the built-in emulation: the table (names, types, values against a real SITL), and the
protocol over a real TCP socket with pymavlink, driven the way MAVProxy does (``param fetch``: PARAM_REQUEST_LIST,
collect PARAM_VALUE by param_index, re-request the missing indices with PARAM_REQUEST_READ; ``param show NAME`` /
``param fetch NAME``: PARAM_REQUEST_READ by name; ``param set NAME VALUE`` then read back)."""

from __future__ import annotations

import csv
import math
import pathlib
import time

import pytest
from deckland.services.sim.ardupilot_params import INT8, INT16, REAL32, SPECS, ParamStore, cast
from deckland.services.sim.autopilot import ArduCopterModel
from deckland.services.sim.params import SimParams
from test_sim_mavlink import (
    GUIDED,
    Running,
    _arm_guided,
    _climb,
    command,
    position,
    real_world,
    recv,
    velocity,
)

DATA = pathlib.Path(__file__).parent / "data" / "ardupilot_sitl_hexa_params.csv"
#: emulation values that differ on purpose from the SITL's defaults (the thesis's Table 6.7 limits)
DIFFERENT_ON_PURPOSE = {"WPNAV_SPEED_UP": 400.0, "WPNAV_SPEED_DN": 250.0,
                        "LAND_SPEED_HIGH": 150.0}  # SITL 0 = use WPNAV_SPEED_DN (150): same 1.5 m/s


def _reference() -> dict[str, float]:
    with DATA.open() as f:
        rows = [r for r in f if not r.startswith("#")]
    return {r["name"]: float(r["value"]) for r in csv.DictReader(rows)}


# ---------------------------------------------------------------------------------------------- the table


def test_table_matches_the_real_sitl():
    store = ParamStore(SimParams())
    ref = _reference()
    assert len(ref) > 60
    for name, value in ref.items():
        got = store.get(name)
        assert got is not None, f"{name} not served"
        want = DIFFERENT_ON_PURPOSE.get(name, value)
        assert got[2] == pytest.approx(want, rel=1e-6), name
    # ArduPilot's types (AP_Param -> MAV_PARAM_TYPE) and units
    types = {s.name: s.mav_type for s in SPECS}
    assert types["GUID_TIMEOUT"] == REAL32 and types["WPNAV_SPEED"] == REAL32 and types["PSC_VELXY_P"] == REAL32
    assert types["ANGLE_MAX"] == INT16 and types["LAND_SPEED"] == INT16
    assert types["FS_GCS_ENABLE"] == INT8 and types["FRAME_CLASS"] == INT8 and types["FS_EKF_ACTION"] == INT8
    assert store.get("ANGLE_MAX")[2] == 3000.0  # centidegrees
    assert store.get("WPNAV_SPEED")[2] == 1000.0  # cm/s
    assert len({s.name for s in SPECS}) == len(SPECS)


def test_cast_like_ap_param_set_float():
    assert cast(1499.999, INT16) == 1500.0  # +0.01 before truncation
    assert cast(2500.4, INT16) == 2500.0
    assert cast(-3.2, INT8) == -3.0
    assert cast(1e9, INT16) == 32767.0
    assert cast(0.15, REAL32) == pytest.approx(0.15000000596046448, abs=0)


def test_param_set_changes_the_model_and_survives_world_param_changes():
    ap = ArduCopterModel(SimParams())
    assert ap.param_set("GUID_TIMEOUT", 1.0)[2] == 1.0
    assert ap.param_set("ANGLE_MAX", 1500)[2] == 1500.0
    assert ap.param_set("WPNAV_SPEED_DN", 80)[2] == 80.0
    assert ap.p.guided_timeout_s == 1.0 and ap.p.lean_angle_max_deg == 15.0 and ap.p.wpnav_speed_dn_mps == 0.8
    ap.set_params(SimParams(wind_mps=5.0))  # a live world change keeps what was set over MAVLink
    assert ap.p.guided_timeout_s == 1.0 and ap.p.wind_mps == 5.0
    # out of the emulation's range: stored as set (ArduPilot does not range-check), used clipped
    assert ap.param_set("GUID_TIMEOUT", 100.0)[2] == 100.0
    assert ap.p.guided_timeout_s == 30.0
    assert ap.param_set("LAND_SPEED_HIGH", 0)[2] == 0.0  # 0 = WPNAV_SPEED_DN
    assert ap.p.land_speed_high_mps == 0.8
    # reported only: stored, behaviour unchanged
    assert ap.param_set("FS_GCS_ENABLE", 1)[2] == 1.0
    assert ap.ap_params.get("FS_GCS_ENABLE")[2] == 1.0
    assert ap.param_set("NO_SUCH_PARAM", 1) is None
    assert ap.param_set("ANGLE_MAX", math.nan) is None
    assert ap.ap_params.get("ANGLE_MAX")[2] == 1500.0


# ---------------------------------------------------------------------------------------------- over MAVLink


@pytest.fixture
def sim():
    r = Running(real_world(), speed=3.0)
    try:
        yield r
    finally:
        r.close()


def _name(msg) -> str:
    pid = msg.param_id
    return (pid.decode() if isinstance(pid, bytes) else pid).rstrip("\x00")


def _param_value(m, cond, timeout_s: float = 2.0):
    return recv(m, "PARAM_VALUE", timeout_s, cond=cond)


def test_param_fetch_like_mavproxy(sim):
    m = sim.connect()
    recv(m, "HEARTBEAT")
    m.mav.param_request_list_send(1, 1)
    banner = recv(m, "STATUSTEXT")
    assert "ArduCopter" in banner.text
    seen: dict[int, tuple[str, float, int]] = {}
    count = None
    dropped = {3, 17, 40}  # as if lost on a radio link: MAVProxy re-requests them by index
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and (count is None or len(seen) + len(dropped) < count):
        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if msg is None:
            continue
        count = msg.param_count
        if msg.param_index in dropped:
            continue
        seen[msg.param_index] = (_name(msg), msg.param_value, msg.param_type)
    assert count == len(SPECS)
    missing = sorted(set(range(count)) - set(seen))
    assert missing == sorted(dropped)
    for i in missing:
        m.mav.param_request_read_send(1, 1, b"", i)
        msg = _param_value(m, lambda p, i=i: p.param_index == i)
        assert msg.param_count == count
        seen[i] = (_name(msg), msg.param_value, msg.param_type)
    assert sorted(seen) == list(range(count))
    by_name = {n: (v, t) for n, v, t in seen.values()}
    assert by_name["GUID_TIMEOUT"] == (3.0, REAL32)
    assert by_name["ANGLE_MAX"] == (3000.0, INT16)
    assert by_name["FRAME_CLASS"] == (2.0, INT8)
    assert by_name["LAND_SPEED"] == (50.0, INT16)


def test_param_show_set_and_read_back(sim):
    m = sim.connect()
    other = sim.connect(sysid=254)
    recv(m, "HEARTBEAT")
    recv(other, "HEARTBEAT")
    # param show / param fetch GUID_TIMEOUT: by name, answered with index -1 (65535)
    m.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
    msg = _param_value(m, lambda p: _name(p) == "GUID_TIMEOUT")
    assert msg.param_value == 3.0 and msg.param_type == REAL32 and msg.param_index == 65535
    # param set: the stored value comes back to every client (ArduPilot notifies all channels)
    m.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 1.5, REAL32)
    msg = _param_value(m, lambda p: _name(p) == "GUID_TIMEOUT")
    assert msg.param_value == 1.5 and msg.param_index == 65535
    assert _param_value(other, lambda p: _name(p) == "GUID_TIMEOUT").param_value == 1.5
    m.mav.param_set_send(1, 1, b"ANGLE_MAX", 2500.4, INT16)
    assert _param_value(m, lambda p: _name(p) == "ANGLE_MAX").param_value == 2500.0
    m.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
    assert _param_value(m, lambda p: _name(p) == "GUID_TIMEOUT").param_value == 1.5
    # unknown names / NaN: no answer (as ArduPilot), counted; the server keeps answering
    m.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    m.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, REAL32)
    m.mav.param_set_send(1, 1, b"LAND_SPEED", math.nan, INT16)
    m.mav.param_request_read_send(1, 1, b"LAND_SPEED", -1)
    msg = _param_value(m, lambda p: _name(p) in ("LAND_SPEED", "NO_SUCH_PARAM"))
    assert _name(msg) == "LAND_SPEED" and msg.param_value == 50.0
    assert sim.loop.mavlink.counters["mavlink_param_unknown"] == 3
    # for another system: ignored
    m.mav.param_set_send(7, 1, b"LAND_SPEED", 30.0, INT16)
    m.mav.param_request_read_send(1, 1, b"LAND_SPEED", -1)
    assert _param_value(m, lambda p: _name(p) == "LAND_SPEED").param_value == 50.0


def test_param_set_changes_the_flight(sim):
    """WPNAV_SPEED set over MAVLink limits the horizontal speed the emulation flies a velocity setpoint at."""
    m = sim.connect()
    command(m, 511, 32, 20000)
    m.mav.param_set_send(1, 1, b"WPNAV_SPEED", 150.0, REAL32)
    assert _param_value(m, lambda p: _name(p) == "WPNAV_SPEED").param_value == 150.0
    _arm_guided(m)
    _climb(m, 5.0)
    assert command(m, 176, 1, GUIDED)[0].result == 0
    top = 0.0
    for _ in range(40):
        velocity(m, 4, 0, 0)
        time.sleep(0.1)
        top = max(top, position(m).vx)
    assert 1.2 < top < 1.7, top
