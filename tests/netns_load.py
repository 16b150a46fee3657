"""Load and measurement clients for the bandwidth-limit test, run inside a namespace (`ip netns exec NS python ...`).

    probe: on the ground computer's loopback: optionally takes off and waits for the hover; then every ``--window``
           seconds prints one JSON line: per topic (FSM state, odometry, autopilot status, deck state, vehicle RTK,
           the airborne flood; the setpoints stay on the vehicle) the messages received and their one-way latency (receive time -
           ``stamp_s``: the namespaces share one clock), and the round trip of an operator command (``hold``,
           answered by the airborne FSM at once, harmless in HOVER) sent every ``--cmd-period`` seconds.
    flood: publishes ``--size``-byte payloads on ``deckland/bulk/<side>`` at ``--rate`` per second, background
           priority, congestion control drop (as a bulk telemetry or log stream would), and counts what it hears of
           the other side's flood. Prints one JSON line at the end.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import sys
import threading
import time
import uuid
from collections import defaultdict

import zenoh
from deckland.shared import graph, keys
from deckland.shared.codec import decode, encode
from deckland.shared.messages import CommandResult, FsmState, OperatorCommand
from deckland.shared.zenoh_config import ZenohSettings, open_session
from netns import emit

log = logging.getLogger("netns_load")



def _stats(xs: list[float]) -> dict[str, float]:
    if not xs:
        return {"n": 0}
    s = sorted(xs)
    return {"n": len(s), "p50": round(statistics.median(s), 4), "p95": round(s[int(0.95 * (len(s) - 1))], 4),
            "max": round(s[-1], 4)}


def probe(a: argparse.Namespace) -> int:
    v = a.vehicle
    session = open_session(ZenohSettings(connect=[a.connect]))
    lock = threading.Lock()
    lat: dict[str, list[float]] = defaultdict(list)
    rtt: list[float] = []
    sent: dict[str, float] = {}
    st: dict = {"fsm": None, "results": {}}
    topics = {"fsm_state": keys.fsm_state(v), "odometry": graph.AUTOPILOT_ODOMETRY.key_for(vehicle=v),
              "autopilot_status": graph.AUTOPILOT_STATUS.key_for(vehicle=v), "deck_state": graph.DECK_STATE.key_for(),
              "rtk_vehicle": graph.RTK_SOLUTION.key_for(rover=v)}

    def on_any(name: str):
        def cb(sample: zenoh.Sample) -> None:
            now = time.time()
            try:
                stamp = json.loads(sample.payload.to_bytes())["stamp_s"]
            except (ValueError, KeyError):
                return
            with lock:
                lat[name].append(now - stamp)
        return cb

    def on_fsm(sample: zenoh.Sample) -> None:
        m = decode(sample.payload.to_bytes(), FsmState)
        now = time.time()
        with lock:
            lat["fsm_state"].append(now - m.stamp_s)
            prev, st["fsm"] = st["fsm"], m
        if prev is None or prev.state != m.state:
            emit(kind="state", state=m.state, reason=m.reason)

    def on_flood(sample: zenoh.Sample) -> None:
        now = time.time()
        b = sample.payload.to_bytes()
        with lock:
            lat["flood_air"].append(now - float(b[:20].decode().strip()))

    def on_result(sample: zenoh.Sample) -> None:
        m = decode(sample.payload.to_bytes(), CommandResult)
        now = time.time()
        with lock:
            st["results"][m.id] = m
            if m.id in sent:
                rtt.append(now - sent.pop(m.id))

    subs = [session.declare_subscriber(k, on_any(n)) for n, k in topics.items() if n != "fsm_state"]
    subs += [session.declare_subscriber(keys.fsm_state(v), on_fsm),
             session.declare_subscriber("deckland/bulk/air", on_flood),
             session.declare_subscriber(keys.fsm_command_result(v), on_result)]
    pub = session.declare_publisher(keys.fsm_command(v), **graph.FSM_COMMAND.qos.publisher_options())

    def command(name: str) -> str:
        cid = f"probe-{name}-{uuid.uuid4().hex[:6]}"
        now = time.time()
        with lock:
            sent[cid] = now
        pub.put(encode(OperatorCommand(stamp_s=now, sample_time_s=now, id=cid, command=name, source="probe")))
        return cid

    def wait(pred, limit_s: float) -> bool:
        end = time.monotonic() + limit_s
        while time.monotonic() < end:
            with lock:
                if pred():
                    return True
            time.sleep(0.05)
        return False

    try:
        if a.takeoff:
            if not wait(lambda: st["fsm"] is not None and st["fsm"].data_ok, 120):
                emit(kind="end", outcome="no data")
                return 0
            for _ in range(10):
                cid = command("takeoff")
                if wait(lambda cid=cid: cid in st["results"], 5) and st["results"][cid].accepted:
                    break
                time.sleep(1)
            if not wait(lambda: st["fsm"].state == "HOVER" and abs(st["fsm"].height_above_deck_m - 15.0) < 1.5, 150):
                emit(kind="end", outcome="no hover")
                return 0
            emit(kind="hover")
        with lock:
            lat.clear()
            rtt.clear()
            sent.clear()
        end = time.monotonic() + a.duration
        next_cmd = next_win = time.monotonic()
        next_win += a.window
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= next_cmd:
                command("hold")
                next_cmd += a.cmd_period
            if now >= next_win:
                with lock:
                    lost = [cid for cid, t0 in sent.items() if time.time() - t0 > 5.0]
                    win = {"topics": {n: {**_stats(x), "rate_hz": round(len(x) / a.window, 2)} for n, x in lat.items()},
                           "rtt": _stats(rtt), "cmd_unanswered_5s": len(lost),
                           "fsm": st["fsm"].state if st["fsm"] else None}
                    lat.clear()
                    rtt.clear()
                emit(kind="window", **win)
                next_win += a.window
            time.sleep(0.01)
        emit(kind="end", outcome="done")
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    return 0


def flood(a: argparse.Namespace) -> int:
    session = open_session(ZenohSettings(connect=[a.connect]))
    other = "ground" if a.side == "air" else "air"
    heard = [0]

    def on_other(_sample: zenoh.Sample) -> None:
        heard[0] += 1

    sub = session.declare_subscriber(f"deckland/bulk/{other}", on_other)
    pub = session.declare_publisher(f"deckland/bulk/{a.side}", priority=zenoh.Priority.BACKGROUND,
                                    congestion_control=zenoh.CongestionControl.DROP)
    pad = b"x" * max(0, a.size - 20)
    tx = 0
    stop = threading.Event()
    try:
        period = 1.0 / a.rate
        nxt = time.monotonic()
        end = nxt + a.duration
        while time.monotonic() < end and not stop.is_set():
            pub.put(f"{time.time():<20.6f}".encode() + pad)
            tx += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
    except KeyboardInterrupt:
        pass
    finally:
        emit(kind="flood", side=a.side, tx=tx, bytes=tx * a.size, heard_other=heard[0])
        sub.undeclare()
        session.close()
    return 0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=["probe", "flood"])
    p.add_argument("--connect", default="tcp/127.0.0.1:7447")
    p.add_argument("--vehicle", default="hexa1")
    p.add_argument("--takeoff", action="store_true")
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--window", type=float, default=5.0)
    p.add_argument("--cmd-period", type=float, default=0.5)
    p.add_argument("--side", default="air")
    p.add_argument("--size", type=int, default=8192)
    p.add_argument("--rate", type=float, default=40.0)
    a = p.parse_args()
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    return probe(a) if a.what == "probe" else flood(a)


if __name__ == "__main__":
    sys.exit(main())
