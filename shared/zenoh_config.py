"""One place that builds every service's zenoh configuration (mode, connect, listen, multicast, TLS, access control).

SIL default: peer mode, loopback only, explicit endpoints, multicast scouting off (nothing leaves the machine). A peer
given no ``listen`` endpoint listens on loopback only (zenoh's own default is every interface, which would let anyone
on the radio link reach each service directly, around the router and its access control).

Field deployment (deploy/README.md): each computer runs a router; the routers talk to each other over ``tls/...`` with
mutual authentication (certificates from ``deckland deploy certs``), and each router loads the access-control table
from :func:`access_control`; the services on a computer connect to its router on loopback. One file per computer:

    [zenoh]                      # the services
    mode = "peer"
    connect = ["tcp/127.0.0.1:7447"]
    [zenoh.router]               # the router, over [zenoh]
    listen = ["tcp/127.0.0.1:7447", "tls/192.168.1.10:7447"]
    [zenoh.router.tls]
    root_ca_certificate = "/etc/deckland/tls/ca.pem"
    certificate = "/etc/deckland/tls/ground.pem"      # this computer's: used to listen and to connect
    private_key = "/etc/deckland/tls/ground.key"
    [zenoh.router.access_control]
    file = "/etc/deckland/tls/acl.json5"
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import graph, keys

if TYPE_CHECKING:
    import zenoh

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"

log = logging.getLogger("deckland.zenoh")


@dataclass
class TlsSettings:
    """zenoh ``transport/link/tls``: one certificate per computer, used to listen and to connect."""

    root_ca_certificate: str | None = None
    certificate: str | None = None
    private_key: str | None = None
    enable_mtls: bool = True
    verify_name_on_connect: bool = True
    close_link_on_expiration: bool = True

    @property
    def configured(self) -> bool:
        return bool(self.root_ca_certificate or self.certificate or self.private_key)

    def validate(self) -> None:
        missing = [n for n in ("root_ca_certificate", "certificate", "private_key") if not getattr(self, n)]
        if missing:
            raise ValueError(f"zenoh TLS needs {', '.join(missing)} ([zenoh.tls] in the config file, or "
                             "--tls-ca/--tls-cert/--tls-key); make them with `deckland deploy certs`")
        for n in ("root_ca_certificate", "certificate", "private_key"):
            p = Path(str(getattr(self, n)))
            if not p.is_file():
                raise ValueError(f"zenoh TLS {n} not found: {p}")
            if not os.access(p, os.R_OK):
                raise ValueError(f"zenoh TLS {n} not readable by this user: {p}")


@dataclass
class ZenohSettings:
    mode: str = "peer"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    multicast: bool = False
    config_file: str | None = None  # a zenoh JSON5 config, applied first
    tls: TlsSettings = field(default_factory=TlsSettings)
    acl_file: str | None = None  # a JSON file holding zenoh's `access_control` object (see access_control())
    #: zenoh's largest batch on a link (bytes; zenoh's default 65535). A batch once written is not preempted: on the
    #: 1 Mbit/s radio a 64 kB batch of background data holds a command back 0.5 s. The routers use 8192.
    tx_batch_size: int | None = None

    def validate(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"zenoh mode must be peer, client or router, got {self.mode!r}")
        for ep in [*self.connect, *self.listen]:
            proto, sep, rest = ep.partition("/")
            if not sep or proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws") or not rest:
                raise ValueError(f"invalid zenoh endpoint {ep!r}: expected e.g. tcp/127.0.0.1:7447")
        if self.config_file and not Path(self.config_file).is_file():
            raise ValueError(f"zenoh config file not found: {self.config_file}")
        uses_tls = any(ep.startswith(("tls/", "quic/")) for ep in [*self.connect, *self.listen])
        if uses_tls or self.tls.configured:
            self.tls.validate()
        if self.acl_file:
            load_acl(self.acl_file)
        if self.tx_batch_size is not None and not 1024 <= self.tx_batch_size <= 65535:
            raise ValueError(f"zenoh tx_batch_size must be 1024..65535 bytes, got {self.tx_batch_size}")


#: the keys of the config file's [zenoh] table ([zenoh.router] takes the same but ``router``)
FILE_KEYS: tuple[str, ...] = ("mode", "connect", "listen", "multicast", "config_file", "tls", "access_control",
                              "tx_batch_size", "router")


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"zenoh endpoint to connect to, repeatable (default {DEFAULT_ROUTER_ENDPOINT})")
    g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint to listen on, repeatable (default: loopback, any port)")
    g.add_argument("--mode", choices=["peer", "client", "router"], default=None, help="zenoh session mode")
    g.add_argument("--multicast", action=argparse.BooleanOptionalAction, default=None,
                   help="zenoh multicast scouting (default off)")
    g.add_argument("--zenoh-config", default=None, metavar="FILE", help="a zenoh JSON5 config file")
    g.add_argument("--tls-ca", default=None, metavar="FILE", help="zenoh TLS: the CA certificate (ca.pem)")
    g.add_argument("--tls-cert", default=None, metavar="FILE", help="zenoh TLS: this computer's certificate")
    g.add_argument("--tls-key", default=None, metavar="FILE", help="zenoh TLS: this computer's private key")
    g.add_argument("--zenoh-acl", default=None, metavar="FILE",
                   help="zenoh access control table (acl.json5 from `deckland deploy certs`)")


def _tls_from(sec: dict[str, Any]) -> TlsSettings:
    known = {"root_ca_certificate", "certificate", "private_key", "enable_mtls", "verify_name_on_connect",
             "close_link_on_expiration"}
    unknown = set(sec) - known
    if unknown:
        raise ValueError(f"[zenoh.tls]: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
    return TlsSettings(**sec)


def settings_from(args: argparse.Namespace, file_section: dict[str, Any] | None = None,
                  service: str | None = None) -> ZenohSettings:
    """Merge: defaults < the config file's [zenoh] section < its [zenoh.<service>] table (only ``router`` has one:
    one config file per computer serves the services and its router) < command-line flags."""
    sec = dict(file_section or {})
    overlay = sec.pop("router", None)
    if overlay is not None and not isinstance(overlay, dict):
        raise ValueError("[zenoh.router] must be a table (the router's own zenoh settings)")
    bad = sorted(set(overlay or {}) - set(FILE_KEYS) - {"router"})
    if bad:
        raise ValueError(f"[zenoh.router]: unknown key(s) {', '.join(bad)}; known: "
                         f"{', '.join(k for k in FILE_KEYS if k != 'router')}")
    if service == "router" and overlay:
        sec.update(overlay)
    acl_sec = sec.get("access_control") or {}
    if not isinstance(acl_sec, dict) or set(acl_sec) - {"file"}:
        raise ValueError("[zenoh.access_control] takes one key: file (acl.json5 from `deckland deploy certs`)")
    s = ZenohSettings(
        mode=sec.get("mode", "peer"),
        connect=list(sec.get("connect", [])),
        listen=list(sec.get("listen", [])),
        multicast=bool(sec.get("multicast", False)),
        config_file=sec.get("config_file"),
        tls=_tls_from(dict(sec.get("tls") or {})),
        acl_file=acl_sec.get("file") if isinstance(acl_sec, dict) else None,
        tx_batch_size=int(sec["tx_batch_size"]) if sec.get("tx_batch_size") is not None else None,
    )
    if getattr(args, "mode", None):
        s.mode = args.mode
    if getattr(args, "connect", None):
        s.connect = list(args.connect)
    if getattr(args, "listen", None):
        s.listen = list(args.listen)
    if getattr(args, "multicast", None) is not None:
        s.multicast = args.multicast
    if getattr(args, "zenoh_config", None):
        s.config_file = args.zenoh_config
    for flag, attr in (("tls_ca", "root_ca_certificate"), ("tls_cert", "certificate"), ("tls_key", "private_key")):
        if getattr(args, flag, None):
            setattr(s.tls, attr, getattr(args, flag))
    if getattr(args, "zenoh_acl", None):
        s.acl_file = args.zenoh_acl
    if not s.connect and not s.listen and s.mode != "router":
        s.connect = [DEFAULT_ROUTER_ENDPOINT]
    s.validate()
    return s


def build_config(s: ZenohSettings) -> zenoh.Config:
    import zenoh

    s.validate()
    conf = zenoh.Config.from_file(s.config_file) if s.config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(s.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(s.multicast))
    # zenoh's shared-memory transport maps a 16 MB segment (/dev/shm/*.zenoh) that some process of a computer ends
    # up paying for in resident memory (measured: 16 MB of the FSM's PSS in the SIL); deckland's payloads are small
    # JSON sent through the ordinary transport, never SHM buffers, so it gains nothing (the airborne board: 512 MB)
    conf.insert_json5("transport/shared_memory/enabled", "false")
    if s.connect:
        conf.insert_json5("connect/endpoints", json.dumps(s.connect))
    listen = s.listen or ([LOOPBACK_ANY_PORT] if s.mode == "peer" and not s.config_file else [])
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if s.tls.configured:
        t = s.tls
        tls = {"root_ca_certificate": t.root_ca_certificate,
               "listen_certificate": t.certificate, "listen_private_key": t.private_key,
               "connect_certificate": t.certificate, "connect_private_key": t.private_key,
               "enable_mtls": t.enable_mtls, "verify_name_on_connect": t.verify_name_on_connect,
               "close_link_on_expiration": t.close_link_on_expiration}
        for k, v in tls.items():
            conf.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
    if s.acl_file:
        conf.insert_json5("access_control", json.dumps(load_acl(s.acl_file)))
    if s.tx_batch_size is not None:
        conf.insert_json5("transport/link/tx/batch_size", json.dumps(s.tx_batch_size))
    if s.mode == "router":
        conf.insert_json5("downsampling", json.dumps(graph.link_downsampling()))
    return conf


def open_session(s: ZenohSettings) -> zenoh.Session:
    import zenoh

    return zenoh.open(build_config(s))


# ---------------------------------------------------------------------------------------------------- access control
#: what a put/delete may carry; declarations, queries and replies are governed by the catch-all rule
_WRITE = ["put", "delete"]
_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]


def default_command_keys(vehicle: str) -> list[str]:
    """Key expressions only a commanding identity (ground computer, operator) may publish into the vehicle: the
    service graph's command topics (:func:`deckland.shared.graph.command_keys`)."""
    from . import graph

    return graph.command_keys(keys.check_segment(vehicle))


def default_vehicle_keys(vehicle: str) -> list[str]:
    """Key expressions only the airborne identity may publish: what the graph's airborne services publish
    (:func:`deckland.shared.graph.placement_keys`)."""
    from . import graph

    return graph.placement_keys("air", keys.check_segment(vehicle))


def default_vehicle_command_keys(vehicle: str) -> list[str]:
    """Command keys the airborne services publish themselves (:func:`deckland.shared.graph.placement_command_keys`):
    kept on the vehicle (see :func:`access_control`)."""
    from . import graph

    return graph.placement_command_keys("air", keys.check_segment(vehicle))


def access_control(command_keys: Iterable[str], vehicle_keys: Iterable[str], *, commanders: Iterable[str],
                   vehicles: Iterable[str], local_interfaces: Iterable[str] = ("lo",),
                   vehicle_commands: Iterable[str] = ()) -> dict[str, Any]:
    """zenoh 1.x ``access_control`` for a deckland router (the same table on the ground and the airborne one).

    - ``commanders`` (certificate common names: the ground computer, the operators) may publish everything except
      ``vehicle_keys``;
    - ``vehicles`` (the airborne computers) may publish everything except ``command_keys``;
    - ``vehicle_commands``: the command topics the vehicle's own services publish (the controller's setpoints, the
      FSM's autopilot commands) stay on the vehicle: a router never sends them to a commander (egress). Otherwise the
      airborne router forwards their copies to the ground for its recorder and ground station, the ground router
      refuses each as an order from the vehicle identity (counted: 25 a second, hiding a real refusal) and they load
      the radio link. Letting the vehicle identity publish them instead would let whoever holds its certificate
      order the vehicle through the ground router. The airborne recorder has them;
    - the services of this computer (transports on ``local_interfaces``: loopback) may do anything;
    - anyone else (a certificate from our CA with another name, or no match at all) gets nothing in or out
      (default deny).

    Deny wins over allow within a subject in zenoh, so the catch-all allow plus one deny rule per side is exact.
    """
    command_keys, vehicle_keys = list(command_keys), list(vehicle_keys)
    commanders, vehicles = sorted(set(commanders)), sorted(set(vehicles))
    if not command_keys or not vehicle_keys:
        raise ValueError("access_control needs command and vehicle key expressions")
    both = set(commanders) & set(vehicles)
    if both:
        raise ValueError(f"identities both commanding and vehicle: {', '.join(sorted(both))}")
    rules = [
        {"id": "everything", "permission": "allow", "flows": ["ingress", "egress"], "messages": _ALL_MESSAGES,
         "key_exprs": ["**"]},
        {"id": "no-commands", "permission": "deny", "flows": ["ingress"], "messages": _WRITE,
         "key_exprs": command_keys},
        {"id": "no-vehicle-topics", "permission": "deny", "flows": ["ingress"], "messages": _WRITE,
         "key_exprs": vehicle_keys},
    ]
    vehicle_commands = list(vehicle_commands)
    if vehicle_commands:
        rules.append({"id": "vehicle-commands-stay", "permission": "deny", "flows": ["egress"], "messages": _WRITE,
                      "key_exprs": vehicle_commands})
    # each transport matches exactly one subject: zenoh then logs one decision per message (counted by ZenohLog);
    # a transport that matches none (a certificate from our CA whose name is in no list) gets the default, deny,
    # for everything, and zenoh says so once when it connects
    subjects: list[dict[str, Any]] = [{"id": "local", "interfaces": list(local_interfaces)}]
    policies: list[dict[str, Any]] = [{"id": "local", "rules": ["everything"], "subjects": ["local"]}]
    if commanders:
        subjects.append({"id": "commanders", "cert_common_names": commanders})
        policies.append({"id": "commanders", "rules": ["everything", "no-vehicle-topics",
                                                        *(["vehicle-commands-stay"] if vehicle_commands else [])],
                         "subjects": ["commanders"]})
    if vehicles:
        subjects.append({"id": "vehicles", "cert_common_names": vehicles})
        policies.append({"id": "vehicles", "rules": ["everything", "no-commands"], "subjects": ["vehicles"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def load_acl(path: str) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"zenoh access control file not found: {path}")
    try:
        acl = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"zenoh access control file {path} is not JSON: {exc}") from exc
    if not isinstance(acl, dict) or "rules" not in acl:
        raise ValueError(f"zenoh access control file {path}: expected the `access_control` object (rules, ...)")
    return acl


# ---------------------------------------------------------------------------------------------------- zenoh's own log
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_LINE = re.compile(r"^(?P<ts>\S+)\s+(?P<level>TRACE|DEBUG|INFO|WARN|ERROR)\s+(?:[\w.-]+\s+)?"
                   r"(?:ThreadId\((?P<thread>\d+)\)\s+)?(?P<target>[\w:]+):\s(?P<msg>.*)$")
_DECISION = re.compile(r"^(?P<cached>Using cached result: )?(?P<zid>[0-9a-f]+)(?: on .+?)? is "
                       r"(?P<verdict>authorized|unauthorized) to (?P<action>.+?) on (?:Some\()?(?P<key>[^\s)]+)\)?$")
_UNKNOWN = re.compile(r"^(?P<zid>[0-9a-f]+) did not match any configured ACL subject")
_CACHING = re.compile(r"^ACL \((?:ingress|egress)\): caching permissions for `(?P<key>[^`]+)`")
_WRITES = ("Put (ingress)", "Delete (ingress)")
_LEVELS = {"TRACE": logging.DEBUG, "DEBUG": logging.DEBUG, "INFO": logging.INFO, "WARN": logging.WARNING,
           "ERROR": logging.ERROR}
ACL_TARGET = "zenoh::net::routing::interceptor::access_control"


class ZenohLog:
    """zenoh's own log (Rust ``tracing``, written to file descriptor 1) into Python logging, with a count of the
    writes (put/delete) that zenoh's access control refused and of the peers that matched no ACL subject.

    zenoh logs access-control decisions only at TRACE level and offers Python no counter, so the router turns that
    target's TRACE on, reads the lines here and counts. What zenoh logs, and how it is read (the table from
    :func:`access_control` gives each transport at most one subject, so each line is one final decision):
    - ``<zid> on <subject> is unauthorized to Put (ingress) on <key>``: a refused write;
    - ``Using cached result: <zid> is unauthorized to ...``: the same, once zenoh has cached the decision for a key;
    - ``ACL (ingress): caching permissions for `<key>```: zenoh then evaluates every message kind for that key
      without any such message having arrived; those lines are not counted;
    - ``<zid> did not match any configured ACL subject``: INFO, once per connection of an unknown identity;
      everything it sends is then dropped without further lines.
    ``on_denied(zid, action, key)`` and ``on_unknown(zid)`` are called from the reader thread.
    """

    _installed: ZenohLog | None = None

    def __init__(self, on_denied: Callable[[str, str, str], None] | None = None,
                 on_unknown: Callable[[str], None] | None = None, level: str = "warn", acl_audit: bool = True) -> None:
        self.on_denied = on_denied
        self.on_unknown = on_unknown
        self.denied = 0
        self.unknown = 0
        self.directives = level + (f",{ACL_TARGET}=trace" if acl_audit else "")
        self._log = logging.getLogger("zenoh")
        self._caching: dict[str, str] = {}  # thread -> key whose cache zenoh is computing
        self._thread: threading.Thread | None = None

    @classmethod
    def install(cls, on_denied: Callable[[str, str, str], None] | None = None,
                on_unknown: Callable[[str], None] | None = None, level: str = "warn",
                acl_audit: bool = True) -> ZenohLog:
        """Once per process, before the first session opens. Python's own ``sys.stdout`` keeps the real stdout."""
        import sys

        import zenoh

        if cls._installed is not None:
            cls._installed.on_denied, cls._installed.on_unknown = on_denied, on_unknown
            return cls._installed
        self = cls(on_denied, on_unknown, level, acl_audit)
        r, w = os.pipe()
        try:
            import fcntl

            fcntl.fcntl(w, 1031, 1 << 20)  # F_SETPIPE_SZ: 1 MiB, so a burst of log lines never stalls zenoh
        except (ImportError, OSError):
            pass
        real_stdout = os.dup(1)
        sys.stdout.flush()
        os.dup2(w, 1)
        os.close(w)
        sys.stdout = open(real_stdout, "w", buffering=1, closefd=True)  # noqa: SIM115 - lives as long as the process
        self._thread = threading.Thread(target=self._read, args=(r,), name="zenoh-log", daemon=True)
        self._thread.start()
        zenoh.init_log_from_env_or(self.directives)  # RUST_LOG, when set, wins (zenoh's rule)
        cls._installed = self
        return self

    def _read(self, fd: int) -> None:
        with open(fd, "rb", buffering=0) as fh:
            buf = b""
            while True:
                chunk = fh.read(65536)
                if not chunk:
                    return
                buf += chunk
                *lines, buf = buf.split(b"\n")
                for raw in lines:
                    self.feed(raw.decode("utf-8", "replace"))

    def feed(self, line: str) -> None:
        """One line of zenoh's log (public for tests)."""
        text = _ANSI.sub("", line).strip()
        m = _LINE.match(text)
        if m is None:
            if text:
                self._log.info("%s", text)
            return
        level, target, msg = m["level"], m["target"], m["msg"]
        if target == ACL_TARGET:
            if level == "TRACE":
                self._acl_line(m["thread"] or "", msg)
                return
            u = _UNKNOWN.match(msg)
            if u is not None:
                self.unknown += 1
                self._log.warning("access control: zenoh id %s has a certificate from our CA but matches no ACL "
                                  "subject: everything it sends is dropped", u["zid"])
                if self.on_unknown is not None:
                    self.on_unknown(u["zid"])
                return
        if level in ("TRACE", "DEBUG"):
            return
        self._log.log(_LEVELS[level], "%s: %s", target, msg)

    def _acl_line(self, thread: str, msg: str) -> None:
        c = _CACHING.match(msg)
        if c is not None:
            self._caching[thread] = c["key"]
            return
        d = _DECISION.match(msg)
        if d is None:
            return
        cached = bool(d["cached"])
        if not cached and self._caching.get(thread) == d["key"]:
            return  # the speculative evaluation while zenoh fills its cache for this key
        self._caching.pop(thread, None)
        if d["verdict"] == "unauthorized" and d["action"] in _WRITES:
            self.denied += 1
            if self.on_denied is not None:
                self.on_denied(d["zid"], d["action"].split()[0].lower(), d["key"])
