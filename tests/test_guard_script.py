"""deckland_guard.lua, the ArduPilot Lua script that climbs when the gateway's setpoints stop, run by the emulated
ArduCopter's scripting engine (services/sim/scripting.py, a real Lua 5.4 interpreter): in the pure model, under
Lua 5.3 and 5.4, over real MAVLink bytes from a TCP client, and in the lockstep fault that needed it (the gateway
killed during the touchdown push at sea state 5: without the script the vehicle holds over the sea and the ship's
deck edge meets it)."""

from __future__ import annotations

import copy
import struct
import time
from pathlib import Path

import pytest

pytest.importorskip("lupa")

from deckland.services.sim.autopilot import GUIDED, ArduCopterModel  # noqa: E402
from deckland.services.sim.params import SimParams  # noqa: E402
from deckland.services.sim.scripting import LuaScripting, mavlink_message_t, package_scripts  # noqa: E402
from deckland.shared.params import update  # noqa: E402

GATEWAY = 1
GUARD = [p for p in package_scripts() if p.name == "deckland_guard.lua"]
DT = 0.01


def flying_model(lua: str = "lua54", sysid_mygcs: int = GATEWAY) -> ArduCopterModel:
    """An emulated ArduCopter hovering 3 m up in GUIDED with the guard loaded (the model alone, no physics: the
    navigation state is fed back as commanded)."""
    m = ArduCopterModel(update(SimParams(), {"scr_enable": 1, "sysid_mygcs": sysid_mygcs, "guided_timeout_s": 1.0}))
    m.scripting = LuaScripting(m, GUARD, lua=lua)
    m.armed, m.land_complete, m.custom_mode = True, False, GUIDED
    m.n, m.e, m.d = 0.0, 0.0, -3.0
    return m


def setpoint(m: ArduCopterModel, vn: float, ve: float, vd: float, sysid: int = GATEWAY) -> None:
    m.set_position_target_local_ned(1, 2503, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0.0, 0)
    payload = struct.pack("<I11fHBBB", m.time_boot_ms, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0, 2503, 1, 1, 1)
    m.received(84, sysid, 191, payload)


def run(m: ArduCopterModel, seconds: float, vel=None, sysid: int = GATEWAY) -> None:
    """Step the model; ``vel``: the gateway's setpoint sent at 20 Hz meanwhile (None: silent)."""
    steps = int(round(seconds / DT))
    for i in range(steps):
        if vel is not None and i % 5 == 0:
            setpoint(m, *vel, sysid=sysid)
        target = m._sp_vel if not m._timed_out else (0.0, 0.0, 0.0)
        m.update(DT, m.n + target[0] * DT, m.e + target[1] * DT, m.d + target[2] * DT, *target,
                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)


def texts(m: ArduCopterModel) -> list[str]:
    return [t for _, t in m.pop_statustexts()]


@pytest.mark.parametrize("lua", ["lua53", "lua54"])
def test_the_guard_climbs_0_3_s_after_the_setpoints_stop_and_lets_go_when_they_return(lua):
    m = flying_model(lua)
    assert "deckland guard: watching the gateway's setpoints" in texts(m)
    run(m, 2.0, vel=(3.0, 0.0, 0.4))  # following the ship, descending
    assert not m.scripting.errors and texts(m) == []
    d0 = m.d
    run(m, 0.25)  # silent, within DKG_STALE_MS (0.3 s): nothing yet (ArduCopter flies the last setpoint)
    assert m._sp_vel == pytest.approx((3.0, 0.0, 0.4))
    run(m, 0.15)
    said = texts(m)
    assert any(t.startswith("deckland guard: no setpoints") for t in said), said
    assert m._sp_vel[2] == pytest.approx(-2.0) and m._sp_vel[0] == pytest.approx(3.0, abs=0.05)
    assert m._sp_yaw_mode == "fixed"
    run(m, 4.0)
    assert d0 - m.d == pytest.approx(5.0 - 0.4 * 0.3, abs=0.15)  # 5 m above where it engaged (0.12 m lower), held
    assert m._sp_vel[2] == 0.0
    run(m, 0.2, vel=(0.0, 0.0, 0.0))
    assert "deckland guard: setpoints back, released" in texts(m)
    run(m, 1.0, vel=(0.0, 0.0, 0.5))
    assert m._sp_vel == pytest.approx((0.0, 0.0, 0.5))  # the gateway flies it again
    assert not m.scripting.errors


def test_setpoints_from_another_system_do_not_keep_the_guard_quiet():
    m = flying_model()
    run(m, 1.0, vel=(0.0, 0.0, 0.0))
    texts(m)
    run(m, 1.0, vel=(0.0, 0.0, 0.3), sysid=42)  # a GCS on the forward: obeyed by ArduCopter, not the gateway
    assert any(t.startswith("deckland guard: no setpoints") for t in texts(m))


def test_the_guard_stays_out_of_the_way_on_the_ground_outside_guided_and_before_the_first_setpoint():
    m = flying_model()
    run(m, 2.0)  # flying GUIDED but no setpoint since arming (e.g. the NAV_TAKEOFF climb): nothing
    assert texts(m) == ["deckland guard: watching the gateway's setpoints"]
    run(m, 1.0, vel=(0.0, 0.0, 0.0))
    m.custom_mode = 9  # LAND (the GCS failsafe, or the pilot)
    run(m, 2.0)
    assert texts(m) == []
    m.custom_mode, m.land_complete = GUIDED, True  # landed on the deck, armed until the disarm
    run(m, 2.0)
    assert texts(m) == []


def test_a_broken_script_stops_with_a_statustext_and_the_vehicle_flies_on(tmp_path: Path):
    bad = tmp_path / "bad.lua"
    bad.write_text("local function update() return nil + 1 end\nreturn update, 10\n")
    m = ArduCopterModel(SimParams())
    m.scripting = LuaScripting(m, [bad, *GUARD])
    m.armed, m.land_complete, m.custom_mode = True, False, GUIDED
    run(m, 0.1)
    said = texts(m)
    assert any(t.startswith("Lua: bad.lua:1:") for t in said), said
    assert m.scripting.scripts[0].fn is None and m.scripting.scripts[1].fn is not None
    assert len(m.scripting.errors) == 1


def test_the_message_structure_is_ardupilots():
    """What receive_chan() returns: mavlink_message_t (291 bytes, one-byte sysid), CRC as on the wire."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    link = mav.MAVLink(None, srcSystem=7, srcComponent=191)
    msg = link.set_position_target_local_ned_encode(1234, 1, 1, 1, 2503, 0, 0, 0, 1.5, -0.5, 0.25, 0, 0, 0, 0.3, 0)
    wire = msg.pack(link)
    s = mavlink_message_t(84, 7, 191, msg.get_payload())
    assert len(s) == 291
    crc, magic, length, _inc, _comp, _seq, sysid, compid = struct.unpack_from("<HBBBBBBB", s)
    assert (magic, sysid, compid, int.from_bytes(s[9:12], "little")) == (0xFD, 7, 191, 84)
    assert length == wire[1] and s[12:12 + length] == wire[10:10 + length]
    assert crc == int.from_bytes(wire[-2:], "little")


def test_the_checksum_is_mavlinks_x25_for_any_bytes():
    """The table-driven checksum against pymavlink's own X.25 (byte by byte), over random messages and seeds."""
    import random

    from deckland.services.sim.scripting import _x25
    from pymavlink.generator.mavcrc import x25crc

    rng = random.Random(7)
    for n in range(300):
        data = bytes(rng.randrange(256) for _ in range(n % 70))
        assert _x25(data) == x25crc(data).crc, data.hex()


def test_the_sil_emulation_runs_the_guard_over_real_mavlink(tmp_path):
    """A GCS over TCP (pymavlink, sysid 255 = SYSID_MYGCS here): its setpoints keep the guard quiet; when they stop,
    the vehicle climbs on its own and says why."""
    from deckland.services.sim.world import World
    from test_sim_mavlink import GUIDED as G
    from test_sim_mavlink import Running, _arm_guided, _climb, recv, velocity

    w = World(update(SimParams(), {"scr_enable": 1, "sysid_mygcs": 255, "guided_timeout_s": 1.0}), seed=1)
    r = Running(w, speed=3.0)
    try:
        m = r.connect()
        recv(m, "HEARTBEAT")
        assert G == GUIDED
        _arm_guided(m)
        _climb(m, 4.0)
        for _ in range(10):
            velocity(m, 0.0, 0.0, 0.0)
            time.sleep(0.05)
        recv(m, "STATUSTEXT", timeout_s=5, cond=lambda s: "deckland guard: no setpoints" in s.text)
        up = recv(m, "LOCAL_POSITION_NED", timeout_s=5, cond=lambda p: p.vz < -1.5)
        assert up.vz < -1.5
        for _ in range(5):
            velocity(m, 0.0, 0.0, 0.0)
            time.sleep(0.05)
        recv(m, "STATUSTEXT", timeout_s=5, cond=lambda s: "released" in s.text)
        assert not w.autopilot.scripting.errors
    finally:
        r.close()


def test_the_gateway_killed_during_the_touchdown_push_no_longer_lands_off_the_deck():
    """Sea state 5, wind 8 m/s, heave phase 14: the fault campaign's case that touched down off the deck."""
    from deckland.envelope import load_profile
    from deckland.lockstep_faults import Fault, fly_fault, violations

    prof = load_profile("default")
    assert prof["sim"]["scr_enable"] == 1
    fault = Fault("kill", "mavlink-gateway", "TOUCHDOWN")
    # the default: its deck-rise limits (the tenth round) start this push at another moment of the heave; safe too
    r, _ = fly_fault(prof, fault, wind_mps=8, sea_state=5, seed=14)
    assert r.fired and violations(r) == [] and r.contact_outcome is None
    # the push as the campaign found it (the ninth round's 0.3 m/s rise limit): clear of the deck with the script,
    # off the deck without it
    ninth = copy.deepcopy(prof)
    ninth.setdefault("fsm", {})["max_deck_rise_mps"] = 0.3
    r, _ = fly_fault(ninth, fault, wind_mps=8, sea_state=5, seed=14)
    assert r.fired and violations(r) == [] and r.contact_outcome is None
    assert r.min_height_unhealthy_m is not None and r.min_height_unhealthy_m > 1.0
    off = copy.deepcopy(ninth)
    off["sim"]["scr_enable"] = 0
    r_off, _ = fly_fault(off, fault, wind_mps=8, sea_state=5, seed=14)
    assert r_off.contact_outcome == "missed_deck"  # what the script prevents


def test_deploy_ardupilot_writes_the_sd_card_the_emulation_flies(tmp_path):
    """`deckland deploy ardupilot --out DIR`: the very scripts the emulation runs and the vehicle's parameter file."""
    import subprocess
    import sys

    out = tmp_path / "card"
    r = subprocess.run([sys.executable, "-m", "deckland", "deploy", "ardupilot", "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert (out / "scripts" / "deckland_guard.lua").read_bytes() == GUARD[0].read_bytes()
    repo = Path(__file__).resolve().parents[1]

    def parm(p: Path) -> dict[str, float]:
        rows = (ln.split() for ln in p.read_text().splitlines() if ln.strip() and not ln.startswith("#"))
        return {k: float(v) for k, v in rows}

    assert parm(out / "deckland-vehicle.parm") == parm(repo / "deploy" / "ardupilot" / "deckland-vehicle.parm")
    assert parm(out / "deckland-vehicle.parm")["SCR_ENABLE"] == 1


def test_the_guards_tunables_are_autopilot_parameters_a_gcs_can_set():
    """DKG_STALE_MS, DKG_CLIMB_MPS, DKG_CLIMB_M, DKG_FOLLOW_S join the parameter table (PARAM_REQUEST_READ and
    PARAM_SET reach them, as on ArduPilot); the script reads them every tick."""
    m = flying_model()
    got = {n: m.ap_params.get(n) for n in ("DKG_STALE_MS", "DKG_CLIMB_MPS", "DKG_CLIMB_M", "DKG_FOLLOW_S")}
    assert {n: g[2] for n, g in got.items()} == {"DKG_STALE_MS": 300.0, "DKG_CLIMB_MPS": 2.0, "DKG_CLIMB_M": 5.0,
                                                 "DKG_FOLLOW_S": 10.0}
    assert m.param_set("DKG_CLIMB_M", 2.0) is not None and m.param_set("DKG_CLIMB_MPS", 1.0) is not None
    run(m, 1.0, vel=(0.0, 0.0, 0.0))
    d0 = m.d
    run(m, 0.6)
    assert m._sp_vel[2] == pytest.approx(-1.0)  # DKG_CLIMB_MPS
    run(m, 6.0)
    assert m._sp_vel[2] == 0.0 and d0 - m.d == pytest.approx(2.0, abs=0.1)  # DKG_CLIMB_M
    assert not m.scripting.errors
