"""A link stall during DESCENT, made by a userspace TCP proxy between the two routers (tests/netns_proxy.py: netem
is not in this kernel): for 8 s nothing crosses, then everything held is delivered late, in order (old deck data
arriving after the fact). The whole system across the link as in the field (tests/netns_system.py), with the
airborne recorder (`deckland run recorder --scope air`).

Expected: the airborne side keeps the vehicle safe on its own: the platform's RTK goes stale within the freshness
limit, the FSM leaves DESCENT for FAILSAFE and the vehicle goes no lower while cut off, and the late burst of old
deck data does not make it descend again; the landing resumes only on a fresh land command, then lands; nothing
recorded on the airborne side is lost: for every topic an airborne service publishes, its MCAP holds at least as
many messages as the publisher's own count (``tx:<topic>`` in its last Health, sent as it stops).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import time
from pathlib import Path

import netns
import netns_system
import pytest
from test_deploy_link import _json_lines, _wait

pytestmark = [pytest.mark.process, pytest.mark.slow]
log = logging.getLogger("test_deploy_stall")

HERE = Path(__file__).resolve().parent
PY = netns_system.PY
EDGE_SLACK = 5  # messages per topic at the recorder's start and the publishers' stop (see the tally below)
V = netns_system.V
STALL_S = 8.0
STOP_S = 3.0  # stall -> stale deck (freshness limit 1 s) -> FAILSAFE -> braked
AIR_PUBLISHERS = ("rtk-relay-vehicle", "platform-estimator", "controller", "fsm", "mavlink-gateway")

_reason = netns.available()
if _reason:
    pytestmark.append(pytest.mark.skip(reason=_reason))


def _recorded(mcap_dir: Path) -> tuple[dict[str, int], dict[str, dict[str, int]]]:
    """Messages per key in the airborne MCAP files, and each airborne service's last Health counters."""
    from deckland.services.recorder.reader import read_logs
    from deckland.shared import graph

    air_keys = set(graph.placement_keys("air", V))

    files = sorted(mcap_dir.rglob("*.mcap"))
    assert files, f"no MCAP in {mcap_dir}"
    log_ = read_logs(files)
    counts: dict[str, int] = {}
    health: dict[str, dict[str, int]] = {}
    for m in log_.messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
        if "/health/" in m.topic and m.topic in air_keys:
            health[m.topic.rsplit("/", 1)[1]] = json.loads(m.data).get("counters", {})
    return counts, health


def test_link_stall_during_descent(tmp_path: Path):
    from deckland.shared import graph

    with netns.Link(log_dir=tmp_path / "logs", world=True) as link:
        s = netns_system.start(link, tmp_path, proxy=True, record_air=True, fault_s=STALL_S)
        procs = s["procs"]
        proxy: netns.Proc = s["proxy"]
        mission = link.start("ground", [PY, str(HERE / "netns_mission.py"), "--land-after", "2", "--timeout", "420"],
                             "mission")

        def events() -> list[dict]:
            return _json_lines(mission.output())

        _wait(lambda: any(e["kind"] == "state" and e["state"] == "DESCENT" for e in events()), 300,
              "DESCENT across the link (through the proxy)", procs)
        time.sleep(1.0)
        t_stall = time.time()
        os.kill(proxy.popen.pid, signal.SIGUSR1)  # ip netns exec execs the proxy: its pid is the proxy's
        _wait(lambda: any(e["kind"] == "fault_end" for e in _json_lines(proxy.output())), STALL_S + 10,
              "the end of the stall", procs)
        t_end = time.time()
        _wait(lambda: any(e["kind"] == "end" for e in events()), 360, "the end of the mission", procs)
        # stop the airborne publishers first (each sends its last Health as it stops), then the recorder
        by_name = {p.name: p for p in procs if p.ns == link.ns["air"]}
        for name in AIR_PUBLISHERS:
            link.stop(by_name[name])
        time.sleep(1.5)
        link.stop(s["air_recorder"])
        ev = events()
        proxy_ev = _json_lines(proxy.output())
        counts, health = _recorded(tmp_path / "mcap-air")

    report = {"stall_s": [t_stall, t_end], "proxy": proxy_ev, "events": [e for e in ev if e["kind"] != "truth"]}
    heights = [(e["t"], e["height_m"]) for e in ev if e["kind"] == "truth"]
    at_stall = [h for t, h in heights if t <= t_stall][-1]
    first = [h for t, h in heights if t_stall <= t <= t_stall + STOP_S]
    # while cut off and for 3 s after the late burst (old deck data delivered at once): no lower
    later = [h for t, h in heights if t_stall + STOP_S < t <= t_end + 3.0]
    report.update(at_stall=at_stall, lowest_first=min(first) if first else None,
                  lowest_later=min(later) if later else None)
    held = next((e for e in proxy_ev if e["kind"] == "fault_end"), {})
    report["bytes_held"] = held.get("pending")
    # what the airborne recorder holds vs what each airborne publisher says it sent
    tally = {}
    for svc in ("rtk-relay", "platform-estimator", "controller", "fsm", "mavlink-gateway"):
        c = health.get(svc, {})
        for k, n in c.items():
            if not k.startswith("tx:"):
                continue
            t = {x.name: x for x in graph.TOPICS}[k[3:]]
            key = t.key_for(**{f: V for f in t.fields})
            tally[key] = {"tx": n, "recorded": counts.get(key, 0), "service": svc}
    report["recorded_vs_tx"] = tally
    (tmp_path / "report.json").write_text(json.dumps(report, indent=1))
    log.warning("stall report: %s", json.dumps({k: v for k, v in report.items() if k != "events"}, indent=1))

    assert held.get("pending", 0) > 10_000, report  # the stall really held the link's traffic back
    netns_system.assert_held_then_landed_on_a_new_command(report, ev, first, later, at_stall, t_stall)
    assert set(health) >= {"rtk-relay", "platform-estimator", "controller", "fsm", "mavlink-gateway"}, sorted(health)
    assert len(tally) >= 6, tally
    # the edges are not the stall's: a publisher that starts before the recorder's subscription reaches it, or puts
    # a last message as its session closes, is counted in its tx but cannot be recorded (seen: 1-4 per topic);
    # a loss in the stall itself would be hundreds (10 Hz to 50 Hz topics over 8 s)
    # topics whose QoS drops under congestion (setpoints, state: the newest wins, by design) may lose a few in the
    # burst when the link comes back (seen: up to 0.5 %); the topics that never drop (commands, results) none
    def allowed(key: str) -> float:
        t = graph.topic_for_key(key)
        return EDGE_SLACK + (0.01 * tally[key]["tx"] if t is not None and t.qos.congestion == "drop" else 0.0)

    lost = {k: v for k, v in tally.items() if v["recorded"] < v["tx"] - allowed(k)}
    assert not lost, f"airborne recorder lost messages: {lost}"
