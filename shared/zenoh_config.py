"""One place that builds every service's zenoh configuration (mode, connect, listen, multicast, config file).

SIL default: peer mode, loopback only, explicit endpoints, multicast scouting off (nothing leaves the machine).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass
class ZenohSettings:
    mode: str = "peer"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    multicast: bool = False
    config_file: str | None = None  # a zenoh JSON5 config, applied first

    def validate(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"zenoh mode must be peer, client or router, got {self.mode!r}")
        for ep in [*self.connect, *self.listen]:
            proto, sep, rest = ep.partition("/")
            if not sep or proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws") or not rest:
                raise ValueError(f"invalid zenoh endpoint {ep!r}: expected e.g. tcp/127.0.0.1:7447")
        if self.config_file and not Path(self.config_file).is_file():
            raise ValueError(f"zenoh config file not found: {self.config_file}")


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"zenoh endpoint to connect to, repeatable (default {DEFAULT_ROUTER_ENDPOINT})")
    g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint to listen on, repeatable (default: none)")
    g.add_argument("--mode", choices=["peer", "client", "router"], default=None, help="zenoh session mode")
    g.add_argument("--multicast", action=argparse.BooleanOptionalAction, default=None,
                   help="zenoh multicast scouting (default off)")
    g.add_argument("--zenoh-config", default=None, metavar="FILE", help="a zenoh JSON5 config file")


def settings_from(args: argparse.Namespace, file_section: dict | None = None) -> ZenohSettings:
    """Merge: defaults < the config file's [zenoh] section < command-line flags."""
    sec = dict(file_section or {})
    s = ZenohSettings(
        mode=sec.get("mode", "peer"),
        connect=list(sec.get("connect", [])),
        listen=list(sec.get("listen", [])),
        multicast=bool(sec.get("multicast", False)),
        config_file=sec.get("config_file"),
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
    if not s.connect and not s.listen and s.mode != "router":
        s.connect = [DEFAULT_ROUTER_ENDPOINT]
    s.validate()
    return s


def build_config(s: ZenohSettings):  # -> zenoh.Config
    import zenoh

    s.validate()
    conf = zenoh.Config.from_file(s.config_file) if s.config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(s.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(s.multicast))
    if s.connect:
        conf.insert_json5("connect/endpoints", json.dumps(s.connect))
    if s.listen:
        conf.insert_json5("listen/endpoints", json.dumps(s.listen))
    return conf


def open_session(s: ZenohSettings):  # -> zenoh.Session
    import zenoh

    return zenoh.open(build_config(s))
