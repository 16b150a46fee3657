"""A zenoh client for the two-namespace tests, run inside a namespace (`ip netns exec NS python netns_client.py`).

    send:    connect (optionally over TLS), then publish operator commands / parameter changes, print one JSON line
    observe: print one JSON line per command result, parameter result and parameter state seen (the trusted view,
             run on the airborne computer's loopback)
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
import uuid

import netns
from deckland.shared import keys
from deckland.shared.codec import decode, encode
from deckland.shared.messages import (
    CommandResult,
    Health,
    OperatorCommand,
    ParamState,
    ParamUpdate,
    ParamUpdateResult,
)
from deckland.shared.zenoh_config import TlsSettings, ZenohSettings, open_session

log = logging.getLogger("netns_client")


def _settings(a: argparse.Namespace) -> ZenohSettings:
    tls = TlsSettings(root_ca_certificate=a.tls_ca, certificate=a.tls_cert, private_key=a.tls_key) if a.tls_ca \
        else TlsSettings()
    return ZenohSettings(mode="client", connect=[a.connect], tls=tls)


def send(a: argparse.Namespace) -> int:
    out: dict = {"who": a.who, "connected": False, "sent": []}
    try:
        session = open_session(_settings(a))
    except Exception as exc:  # zenoh raises a plain ZError when no router could be reached
        out["error"] = str(exc)
        print(json.dumps(out), flush=True)
        return 0
    try:
        deadline = time.monotonic() + a.connect_timeout
        while time.monotonic() < deadline and not list(session.info.routers_zid()):
            time.sleep(0.1)
        out["connected"] = bool(list(session.info.routers_zid()))
        time.sleep(0.5)  # let the routers exchange the declarations
        v = a.vehicle
        for name in a.command or []:
            now = time.time()
            cid = f"{a.who}-{name}-{uuid.uuid4().hex[:6]}"
            session.put(keys.fsm_command(v), encode(OperatorCommand(stamp_s=now, sample_time_s=now, id=cid,
                                                                     command=name, source=a.who)))
            out["sent"].append(cid)
        for item in a.param or []:
            name, _, value = item.partition("=")
            now = time.time()
            pid = f"{a.who}-param-{uuid.uuid4().hex[:6]}"
            session.put(keys.params_set(v, "fsm"), encode(ParamUpdate(stamp_s=now, sample_time_s=now, id=pid,
                                                                       values={name: float(value)})))
            out["sent"].append(pid)
        time.sleep(0.5)
    finally:
        session.close()
    print(json.dumps(out), flush=True)
    return 0


def observe(a: argparse.Namespace) -> int:
    session = open_session(_settings(a))

    def emit(kind: str, body: dict) -> None:
        netns.emit(kind=kind, **body)

    def on_cmd(sample) -> None:
        m = decode(sample.payload.to_bytes(), CommandResult)
        emit("command_result", {"id": m.id, "accepted": m.accepted, "reason": m.reason})

    def on_param_result(sample) -> None:
        m = decode(sample.payload.to_bytes(), ParamUpdateResult)
        emit("param_result", {"id": m.id, "accepted": m.accepted})

    def on_params(sample) -> None:
        m = decode(sample.payload.to_bytes(), ParamState)
        emit("params", {"revision": m.revision, "values": {k: v for k, v in m.values.items()
                                                             if k in ("hover_height_m", "descent_rate_mps")}})

    def on_health(sample) -> None:
        m = decode(sample.payload.to_bytes(), Health)
        emit("health", {"key": str(sample.key_expr), "counters": dict(m.counters)})

    v = a.vehicle
    subs = [session.declare_subscriber(keys.fsm_command_result(v), on_cmd),
            session.declare_subscriber(keys.params_result(v, "fsm"), on_param_result),
            session.declare_subscriber(keys.params(v, "fsm"), on_params),
            session.declare_subscriber(keys.health(keys.GROUND, "router"), on_health)]
    stop = threading.Event()
    try:
        stop.wait(a.duration)
    except KeyboardInterrupt:
        pass
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    return 0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=["send", "observe"])
    p.add_argument("--who", default="client")
    p.add_argument("--connect", required=True)
    p.add_argument("--tls-ca")
    p.add_argument("--tls-cert")
    p.add_argument("--tls-key")
    p.add_argument("--vehicle", default="hexa1")
    p.add_argument("--command", action="append")
    p.add_argument("--param", action="append")
    p.add_argument("--connect-timeout", type=float, default=5.0)
    p.add_argument("--duration", type=float, default=600.0)
    a = p.parse_args()
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    return send(a) if a.what == "send" else observe(a)


if __name__ == "__main__":
    sys.exit(main())
