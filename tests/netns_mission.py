"""The operator's side of a landing across the link, run in the ground namespace (`ip netns exec NS python ...`).

Takes off, waits for the hover point, sends land; if the landing ends without touchdown (the FSM back in HOVER or
IDLE without a land request: after a link loss, FAILSAFE and recovery), sends land again once the FSM says its data
is fresh. Prints one JSON line per FSM state change and per second of truth (height above the deck from the sim),
and a last line with the outcome.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
import uuid

from deckland.shared import keys
from deckland.shared.codec import decode, encode
from deckland.shared.messages import CommandResult, ContactEvent, FsmState, OperatorCommand, SimTruth
from deckland.shared.zenoh_config import ZenohSettings, open_session
from netns import emit


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", default="tcp/127.0.0.1:7447")
    p.add_argument("--vehicle", default="hexa1")
    p.add_argument("--hover-height", type=float, default=15.0)
    p.add_argument("--land-after", type=float, default=3.0)
    p.add_argument("--timeout", type=float, default=400.0)
    a = p.parse_args()
    v = a.vehicle
    lock = threading.Lock()
    st: dict = {"fsm": None, "contact": None, "results": {}, "truth_t": 0.0, "land_t": None}

    def on_fsm(sample) -> None:
        m = decode(sample.payload.to_bytes(), FsmState)
        with lock:
            prev = st["fsm"]
            st["fsm"] = m
        if prev is None or prev.state != m.state:
            emit(kind="state", state=m.state, reason=m.reason, data_ok=m.data_ok)

    def on_truth(sample) -> None:
        m = decode(sample.payload.to_bytes(), SimTruth)
        now = time.time()
        if now - st["truth_t"] >= 0.2:
            st["truth_t"] = now
            emit(kind="truth", height_m=round(m.deck_down_m - m.vehicle_down_m, 3), on_deck=m.on_deck)

    def on_contact(sample) -> None:
        m = decode(sample.payload.to_bytes(), ContactEvent)
        with lock:
            if st["land_t"] is not None and st["contact"] is None:
                st["contact"] = m
        emit(kind="contact", outcome=m.outcome, error_m=m.touchdown_error_m, rel_vz_mps=m.touchdown_rel_vz_mps)

    def on_result(sample) -> None:
        m = decode(sample.payload.to_bytes(), CommandResult)
        with lock:
            st["results"][m.id] = m

    session = open_session(ZenohSettings(connect=[a.connect]))
    subs = [session.declare_subscriber(keys.fsm_state(v), on_fsm),
            session.declare_subscriber(keys.sim_truth(), on_truth),
            session.declare_subscriber(keys.sim_contact(), on_contact),
            session.declare_subscriber(keys.fsm_command_result(v), on_result)]
    pub = session.declare_publisher(keys.fsm_command(v))
    deadline = time.monotonic() + a.timeout

    def wait(pred, limit_s: float) -> bool:
        end = min(deadline, time.monotonic() + limit_s)
        while time.monotonic() < end:
            with lock:
                if pred():
                    return True
            time.sleep(0.05)
        return False

    def command(name: str) -> bool:
        for _ in range(20):
            cid = f"mission-{name}-{uuid.uuid4().hex[:6]}"
            now = time.time()
            pub.put(encode(OperatorCommand(stamp_s=now, sample_time_s=now, id=cid, command=name, source="mission")))
            if wait(lambda cid=cid: cid in st["results"], 3.0):
                r = st["results"][cid]
                emit(kind="command", command=name, accepted=r.accepted, reason=r.reason)
                if r.accepted:
                    return True
            time.sleep(1.0)
        return False

    outcome = "timeout"
    try:
        if not wait(lambda: st["fsm"] is not None and st["fsm"].data_ok, 90):
            outcome = "no data"
        elif not command("takeoff"):
            outcome = "takeoff refused"
        elif not wait(lambda: st["fsm"].state == "HOVER" and abs(st["fsm"].height_above_deck_m - a.hover_height) < 1.0
                      and st["fsm"].horizontal_error_m < 1.5, 150):
            outcome = "no hover"
        else:
            time.sleep(a.land_after)
            st["land_t"] = time.time()
            lands = 0
            while time.monotonic() < deadline and st["contact"] is None:
                if not command("land"):
                    outcome = "land refused"
                    break
                lands += 1
                emit(kind="land", n=lands)
                # the landing goes on until touchdown, or ends without one (FAILSAFE, go-around limit, abort)
                wait(lambda: st["contact"] is not None or (st["fsm"].state in ("HOVER", "IDLE")
                                                            and not st["fsm"].land_requested), 300)
                if st["contact"] is None:
                    wait(lambda: st["fsm"].data_ok and st["fsm"].state == "HOVER", 60)  # fresh data again
            if st["contact"] is not None:
                outcome = st["contact"].outcome
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    emit(kind="end", outcome=outcome)
    return 0


if __name__ == "__main__":
    sys.exit(main())
