"""A zenoh router: the meeting point of the services (SIL on a laptop, or each computer in the field).

With an access-control table (``[zenoh.access_control] file`` or ``--zenoh-acl``), the router counts the writes zenoh
refused (health counter ``acl_denied``; logged at most once per key and 5 s) and the connections of identities that
match no ACL subject (``acl_unknown_peer``; each logged).
"""

from __future__ import annotations

import argparse
import re
import threading

from deckland.shared import keys
from deckland.shared.service import Service, ServiceContext
from deckland.shared.zenoh_config import ZenohLog

PARAMS = None  # no live parameters
#: keys of this service's config table besides its parameters (deckland.cli checks config files with it)
CONFIG_OPTIONS: tuple[str, ...] = ()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scope", default=keys.GROUND,
                   help="key scope of this router's health and liveliness (default ground; the airborne one: air)")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return keys.check_segment(getattr(args, "scope", None) or keys.GROUND)


def run(ctx: ServiceContext) -> int:
    ctx.zenoh.mode = "router"
    if not ctx.zenoh.listen:
        ctx.zenoh.listen = ["tcp/127.0.0.1:7447"]
    if ctx.zenoh.connect == ["tcp/127.0.0.1:7447"]:
        ctx.zenoh.connect = []
    denied: list[tuple[str, str, str]] = []
    lock = threading.Lock()
    if ctx.zenoh.acl_file:
        ZenohLog.install(on_denied=lambda zid, action, key: _append(lock, denied, (zid, action, key)),
                         on_unknown=lambda zid: _append(lock, denied, (zid, "", "")))
    import zenoh

    try:
        svc = Service(ctx)
    except zenoh.ZError as exc:  # the session could not open: a listen endpoint is taken or not local
        raise ValueError(_open_error(str(exc), ctx.zenoh.listen)) from exc
    svc.log.info("zenoh router listening on %s%s", ", ".join(ctx.zenoh.listen),
                 f" (access control from {ctx.zenoh.acl_file})" if ctx.zenoh.acl_file else "")
    last_log: dict[str, float] = {}

    def tick(now: float) -> None:
        with lock:
            batch = list(denied)
            denied.clear()
        for zid, action, key in batch:
            if not action:
                svc.counters["acl_unknown_peer"] += 1
                continue
            svc.counters["acl_denied"] += 1
            if now - last_log.get(key, 0.0) > 5.0:
                last_log[key] = now
                svc.log.warning("access control refused a %s on %s from zenoh id %s (%d refused so far)",
                                action, key, zid, svc.counters["acl_denied"])

    return svc.run(tick, rate_hz=2.0)


def _append(lock: threading.Lock, out: list, item: tuple[str, str, str]) -> None:
    with lock:
        if len(out) < 10000:
            out.append(item)


def _open_error(text: str, listen: list[str]) -> str:
    """A one-line reason from zenoh's error text (which carries Rust source paths)."""
    busy = re.search(r"bound to (\S+?):? \[.*?Address already in use", text)
    if busy:
        return (f"cannot listen on {busy.group(1)}: the address is already in use (another router running?); "
                "stop it or choose a free port with --listen tcp/HOST:PORT")
    reason = re.sub(r"\s+at /[^\]\s]+\]?", "", text).replace("[", "").strip()
    return f"the zenoh router cannot open (listen {', '.join(listen)}): {reason}"
