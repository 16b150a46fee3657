"""Autopilot commands straight to the airborne gateway, for the force_disarm test (run in a namespace).

    fly:     as the ground station (ground loopback): GUIDED, arm, takeoff to --altitude; waits until the gateway's
             AutopilotStatus says that high, prints {"kind": "flying", ...}
    send:    one AutopilotCommand (--action, --source, --confirm: the operator's confirmation), optionally over TLS
             with a certificate; prints the gateway's CommandResult, if any came back within --wait seconds
    watch:   prints the gateway's AutopilotStatus (armed, height) and its force_disarm_refused counter every 0.5 s
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
import uuid

from deckland.shared import graph
from deckland.shared.codec import decode, encode
from deckland.shared.messages import (
    AutopilotCommand,
    AutopilotStatus,
    CommandResult,
    Health,
    force_disarm_confirmation,
)
from deckland.shared.zenoh_config import TlsSettings, ZenohSettings, open_session
from netns import emit


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=["fly", "send", "watch"])
    p.add_argument("--connect", default="tcp/127.0.0.1:7447")
    p.add_argument("--tls-ca")
    p.add_argument("--tls-cert")
    p.add_argument("--tls-key")
    p.add_argument("--vehicle", default="hexa1")
    p.add_argument("--altitude", type=float, default=12.0)
    p.add_argument("--action", default="force_disarm")
    p.add_argument("--source", default="")
    p.add_argument("--confirm", action="store_true")
    p.add_argument("--wait", type=float, default=4.0)
    p.add_argument("--duration", type=float, default=300.0)
    a = p.parse_args()
    v = a.vehicle
    tls = TlsSettings(root_ca_certificate=a.tls_ca, certificate=a.tls_cert, private_key=a.tls_key) if a.tls_ca \
        else TlsSettings()
    session = open_session(ZenohSettings(mode="client" if a.tls_ca else "peer", connect=[a.connect], tls=tls))
    lock = threading.Lock()
    st: dict = {"status": None, "results": {}, "refused": None}

    def on_status(sample) -> None:
        m = decode(sample.payload.to_bytes(), AutopilotStatus)
        with lock:
            st["status"] = m

    def on_result(sample) -> None:
        m = decode(sample.payload.to_bytes(), CommandResult)
        with lock:
            st["results"][m.id] = m

    def on_health(sample) -> None:
        m = decode(sample.payload.to_bytes(), Health)
        with lock:
            st["refused"] = m.counters.get("force_disarm_refused", 0)

    subs = [session.declare_subscriber(graph.AUTOPILOT_STATUS.key_for(vehicle=v), on_status),
            session.declare_subscriber(graph.AUTOPILOT_COMMAND_RESULT.key_for(vehicle=v), on_result),
            session.declare_subscriber(f"deckland/{v}/health/mavlink-gateway", on_health)]
    pub = session.declare_publisher(graph.AUTOPILOT_COMMAND.key_for(vehicle=v),
                                    **graph.AUTOPILOT_COMMAND.qos.publisher_options())

    def send(action: str, **kw: object) -> CommandResult | None:
        cid = f"{action}-{uuid.uuid4().hex[:6]}"
        if kw.pop("confirm", False):
            kw["confirmation"] = force_disarm_confirmation(cid)
        now = time.time()
        pub.put(encode(AutopilotCommand(stamp_s=now, sample_time_s=now, id=cid, action=action, **kw)))  # type: ignore[arg-type]
        end = time.monotonic() + a.wait
        while time.monotonic() < end:
            with lock:
                if cid in st["results"]:
                    return st["results"][cid]
            time.sleep(0.05)
        return None

    try:
        time.sleep(1.0)
        if a.what == "fly":
            end = time.monotonic() + 90
            while time.monotonic() < end and not (st["status"] and st["status"].connected):
                time.sleep(0.2)
            for action, kw in (("set_mode", {"mode": "GUIDED"}), ("arm", {}), ("takeoff", {"altitude_m": a.altitude})):
                for _ in range(20):
                    r = send(action, source="groundstation", **kw)
                    if r is not None and r.accepted:
                        break
                    time.sleep(1.0)
                emit(kind="command", action=action, accepted=bool(r and r.accepted), reason=r.reason if r else "")
            end = time.monotonic() + 90
            while time.monotonic() < end:
                s = st["status"]
                if s is not None and s.relative_alt_m >= a.altitude - 1.5:
                    emit(kind="flying", alt_m=s.relative_alt_m, armed=s.armed)
                    break
                time.sleep(0.2)
        elif a.what == "send":
            r = send(a.action, source=a.source, confirm=a.confirm)
            emit(kind="result", answered=r is not None, accepted=bool(r and r.accepted),
                 reason=r.reason if r else "", connected=bool(list(session.info.routers_zid())))
        else:
            end = time.monotonic() + a.duration
            while time.monotonic() < end:
                with lock:
                    s = st["status"]
                    if s is not None:
                        emit(kind="status", armed=s.armed, alt_m=round(s.relative_alt_m, 2), refused=st["refused"])
                time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        for s_ in subs:
            s_.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
