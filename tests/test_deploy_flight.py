"""A landing flown across the secured link, the two computers in two network namespaces (tests/netns.py).

ground: router (TLS on the link), the simulator standing in for the world, rtk-relay for the platform, recorder, and
the operator's mission script (takeoff, land) publishing from the ground namespace;
air: router (connects to the ground over TLS), rtk-relay for the vehicle, platform-estimator, fsm, controller,
mavlink-gateway. The simulator's MAVLink and vehicle GNSS reach the air side over a second veth pair that the faults
never touch (in the field they are wires on the airborne computer).

Fault: the radio link down for 10 s during DESCENT. Expected: the airborne side, cut off from the platform's RTK,
never descends on stale deck data; the landing resumes only on a fresh land command, and then lands.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import netns
import netns_system
import pytest
from test_deploy_link import _json_lines, _wait

pytestmark = [pytest.mark.process, pytest.mark.slow]

HERE = Path(__file__).resolve().parent
PY = sys.executable
V = "hexa1"
STOP_S = 3.0  # link loss -> stale deck (freshness limit) -> FAILSAFE -> braked

_reason = netns.available()
if _reason:
    pytestmark.append(pytest.mark.skip(reason=_reason))


@pytest.fixture
def flight(tmp_path: Path):
    with netns.Link(log_dir=tmp_path / "logs", world=True) as link:
        yield netns_system.start(link, tmp_path)


def test_link_down_during_descent(flight):
    link: netns.Link = flight["link"]
    mission = link.start("ground", [PY, str(HERE / "netns_mission.py"), "--land-after", "2", "--timeout", "420"],
                         "mission")
    procs = [*flight["procs"], mission]

    def events() -> list[dict]:
        return _json_lines(mission.output())

    _wait(lambda: any(e["kind"] == "state" and e["state"] == "DESCENT" for e in events()), 300,
          "DESCENT across the link", [p for p in procs if p is not mission])
    time.sleep(1.0)  # well into the descent
    t_down = time.time()
    link.down()
    time.sleep(10.0)
    link.up()
    t_up = time.time()
    _wait(lambda: any(e["kind"] == "end" for e in events()), 360, "the end of the mission",
          [p for p in procs if p is not mission])
    ev = events()
    report = {"link_down_s": [t_down, t_up], "events": [e for e in ev if e["kind"] != "truth"]}
    (flight["tmp"] / "report.json").write_text(json.dumps(report, indent=1))
    heights = [(e["t"], e["height_m"]) for e in ev if e["kind"] == "truth"]
    at_down = [h for t, h in heights if t <= t_down][-1]
    first = [h for t, h in heights if t_down <= t <= t_down + STOP_S]
    later = [h for t, h in heights if t_down + STOP_S < t <= t_up]
    # never descends on stale deck data: the platform RTK goes stale on the air side within its freshness limit,
    # the FSM goes to FAILSAFE (no more descent reference) and the vehicle brakes; from then on, while cut off,
    # it goes no lower. (Measured: stale after ~0.9 s, lowest point ~2.3 m under the height at link loss, 2.2 s
    # after it, at the DESCENT rate of 1 m/s.)
    netns_system.assert_held_then_landed_on_a_new_command(report, ev, first, later, at_down, t_down)
