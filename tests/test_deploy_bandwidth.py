"""The radio link limited to what a Rocket gives at range (tbf 1 Mbit/s each way, 32 kbit burst, 400 ms queue), with
the whole system running across it (tests/netns_system.py: full telemetry, the ground recorder pulling every topic
over the link) and the vehicle hovering: then a bulk flood at background priority in both directions, three times
what the link carries. Expected (zenoh priorities): operator commands and their results, the FSM state, the
odometry and the setpoints keep flowing; the flood takes what is left and is dropped, not queued ahead of them.

Prints and writes (report.json) per phase: the operator command round trip (ground -> airborne FSM -> ground) and,
per topic, the delivered rate and one-way latency (the namespaces share one clock).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import netns
import netns_system
import pytest
from deckland.services.recorder.reader import read_logs
from deckland.shared import graph
from test_deploy_link import _json_lines, _wait

pytestmark = [pytest.mark.process, pytest.mark.slow]
log = logging.getLogger("test_deploy_bandwidth")

HERE = Path(__file__).resolve().parent
PY = netns_system.PY
QUIET_S, FLOOD_S, AFTER_S, WINDOW_S = 15.0, 30.0, 10.0, 5.0

_reason = netns.available()
if _reason:
    pytestmark.append(pytest.mark.skip(reason=_reason))


def _phase(windows: list[dict], t0: float, t1: float) -> dict:
    """Merge the probe's windows that ended in (t0, t1]: rates averaged, latencies as the worst window's."""
    ws = [w for w in windows if t0 < w["t"] <= t1]
    out: dict = {"windows": len(ws), "cmd_unanswered_5s": sum(w["cmd_unanswered_5s"] for w in ws)}
    rtts = [w["rtt"] for w in ws if w["rtt"]["n"]]
    out["rtt"] = {"n": sum(r["n"] for r in rtts), "p50": max((r["p50"] for r in rtts), default=None),
                  "p95": max((r["p95"] for r in rtts), default=None), "max": max((r["max"] for r in rtts), default=None)}
    names = sorted({n for w in ws for n in w["topics"]})
    out["topics"] = {}
    for n in names:
        xs = [w["topics"][n] for w in ws if n in w["topics"]]
        out["topics"][n] = {"rate_hz": round(sum(x["rate_hz"] for x in xs) / max(1, len(ws)), 2),
                            "latency_p50_s": max((x.get("p50", 0) for x in xs), default=None),
                            "latency_p95_s": max((x.get("p95", 0) for x in xs), default=None)}
    return out


def _assert_link_rates(air_dir: Path, quiet: dict, t0: float, t1: float) -> None:
    """The telemetry with a ``link_hz`` crosses the link at most that often, while the airborne recorder (on the
    publishing computer) has every sample."""
    log_ = read_logs(sorted(air_dir.glob("*.mcap")))
    by_topic = log_.by_topic()
    for topic, probe_name in ((graph.DECK_STATE, "deck_state"), (graph.AUTOPILOT_ODOMETRY, "odometry"),
                              (graph.FSM_STATE, "fsm_state")):
        assert topic.link_hz is not None
        key = topic.key_for(**{f: netns_system.V for f in topic.fields})
        n_air = sum(1 for m in by_topic.get(key, []) if t0 < m.log_time_s <= t1)
        assert n_air / (t1 - t0) >= 1.8 * topic.link_hz, (key, n_air / (t1 - t0))
        assert quiet["topics"][probe_name]["rate_hz"] <= 1.1 * topic.link_hz, (key, quiet)


def test_control_before_telemetry_on_a_1mbit_link(tmp_path: Path):
    with netns.Link(log_dir=tmp_path / "logs", world=True) as link:
        s = netns_system.start(link, tmp_path, record_air=True)
        procs = s["procs"]
        link.limit_rate("1mbit", "32kbit", "400ms")
        probe = link.start("ground", [PY, str(HERE / "netns_load.py"), "probe", "--takeoff", "--duration",
                                      str(QUIET_S + FLOOD_S + AFTER_S), "--window", str(WINDOW_S)], "probe")
        _wait(lambda: any(e["kind"] in ("hover", "end") for e in _json_lines(probe.output())), 240,
              "the hover across the limited link", procs)
        assert any(e["kind"] == "hover" for e in _json_lines(probe.output())), probe.output()[-2000:]
        t_hover = time.time()
        time.sleep(QUIET_S)
        t_flood = time.time()
        floods = [link.start(side, [PY, str(HERE / "netns_load.py"), "flood", "--side", side, "--duration",
                                    str(FLOOD_S), "--size", "8192", "--rate", "40"], f"flood-{side}")
                  for side in ("air", "ground")]
        for f in floods:
            f.popen.wait(FLOOD_S + 30)
        t_end_flood = time.time()
        _wait(lambda: any(e["kind"] == "end" for e in _json_lines(probe.output())), AFTER_S + 60, "the probe's end",
              procs)
        ev = _json_lines(probe.output())
        windows = [e for e in ev if e["kind"] == "window"]
        flood = {e["side"]: e for f in floods for e in _json_lines(f.output()) if e["kind"] == "flood"}
        report = {"link": "tbf rate 1mbit burst 32kbit latency 400ms, both ends",
                  "quiet": _phase(windows, t_hover, t_flood),
                  "flood": _phase(windows, t_flood + WINDOW_S, t_end_flood),  # its first window half flooded
                  "after": _phase(windows, t_end_flood + WINDOW_S, time.time()),
                  "flood_sent": flood, "states": [e for e in ev if e["kind"] == "state"]}
        (tmp_path / "report.json").write_text(json.dumps(report, indent=1))
        log.warning("bandwidth report: %s", json.dumps(report, indent=1))
        q, f = report["quiet"], report["flood"]
        # the flood really saturates the link: 40 x 8 kB/s = 2.6 Mbit/s offered each way, at most 1 Mbit/s delivered
        air = flood["air"]
        delivered = f["topics"].get("flood_air", {}).get("rate_hz", 0.0)
        assert delivered < 0.6 * 40, report
        assert flood["ground"]["heard_other"] < 0.6 * air["tx"], report
        # control keeps flowing: every operator command answered, the control state at >= 80 % of its unloaded
        # rate and under 1 s old (p95); the vehicle hovers on
        assert f["cmd_unanswered_5s"] == 0 and f["rtt"]["n"] >= 0.8 * (FLOOD_S - WINDOW_S) / 0.5, report
        assert f["rtt"]["p95"] < 2.0, report
        # (the one-way bound: 0.73-0.93 s measured under the flood; about 0.3 s of it is in the kernel and the radio's
        # queue, the rest above the socket on the sending host: README, "The link at 1 Mbit/s")
        for name in ("fsm_state", "odometry", "deck_state", "rtk_vehicle", "autopilot_status"):
            assert f["topics"][name]["rate_hz"] >= 0.8 * q["topics"][name]["rate_hz"], (name, report)
            assert f["topics"][name]["latency_p95_s"] < 1.25, (name, report)
        _assert_link_rates(tmp_path / "mcap-air", q, t_hover, t_flood)
        # The radio's own 400 ms queue (no priority reorders it) brings the platform's fixes to the air side up to
        # ~0.8 s old against the estimator's 1 s limit: with the machine loaded as well, a fix can cross it. Then the
        # FSM holds (FAILSAFE, the designed reaction to a stale deck) and hovers again once fresh: allowed; anything
        # else (a descent, a landing, another reason) is not.
        assert [e["state"] for e in report["states"]][-1] == "HOVER", report
        after_hover = [e for e in report["states"] if e["t"] > t_hover and e["state"] != "HOVER"]
        assert all(e["state"] == "FAILSAFE" and "deck" in e["reason"] for e in after_hover), report
        if after_hover:
            log.warning("the deck went stale %d time(s) during the flood (held in FAILSAFE)", len(after_hover))
