"""The web ground station: watch the vehicle and the deck, tune the services in flight, give land / abort.

Serves a viser UI (default http://127.0.0.1:8080). ``deckland groundstation [--host H] [--port P]`` or
``deckland run groundstation ...``. If the port is taken it says so and exits with code 2.

The UI has no login (viser has none): whoever reaches it can land, abort, retune and disarm. It binds loopback; another
address needs ``--allow-remote`` (``allow_remote = true``) and logs a warning. The supported remote way in is an SSH
tunnel to the ground computer: ``ssh -N -L 8080:127.0.0.1:8080 deckland@ground``, then http://127.0.0.1:8080.

Config file table ``[groundstation]``: any GroundstationParams field, plus ``host``, ``port``, ``log_dir``,
``allow_remote`` and an optional
``[groundstation.ground_image]`` (see :class:`deckland.groundstation.scene.GroundImage`).
"""

from __future__ import annotations

import argparse
import errno
import ipaddress
import logging
import socket
from pathlib import Path

from deckland.shared import keys
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .params import GroundstationParams

log = logging.getLogger("deckland.groundstation")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
EXIT_PORT_TAKEN = 2


#: its live parameters (the rest of its config table)
PARAMS = GroundstationParams
#: keys of this service's config table besides its parameters (deckland.cli checks config files with it)
CONFIG_OPTIONS = ("host", "port", "ground_image", "log_dir")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default=None, help=f"address to serve the UI on (default {DEFAULT_HOST})")
    p.add_argument("--allow-remote", action="store_true", default=None,
                   help="allow --host other than loopback; the UI has NO LOGIN: anyone who reaches it commands the "
                        "vehicle (prefer an SSH tunnel, see the README)")
    p.add_argument("--port", type=int, default=None, help=f"TCP port of the UI (default {DEFAULT_PORT})")
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="directory of the recorder's MCAP files for the Logs tab (default ./logs, "
                        "or [groundstation] log_dir)")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return keys.GROUND


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def check_bind(host: str, allow_remote: bool) -> str | None:
    """None if the UI may listen on ``host``, else why not (a non-loopback address without --allow-remote)."""
    if is_loopback(host) or allow_remote:
        return None
    return (f"refusing to serve the ground station on {host}: the UI has no login, so anyone who reaches it can "
            "land, abort, retune and disarm the vehicle; reach it through an SSH tunnel (ssh -N -L "
            f"{DEFAULT_PORT}:127.0.0.1:{DEFAULT_PORT} USER@GROUND) or pass --allow-remote if the network is yours")


def port_free(host: str, port: int) -> tuple[bool, str]:
    """Can we listen on host:port? (viser would silently move to another port, so we check first.)"""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return False, f"port {port} on {host} is already in use"
            return False, f"cannot listen on {host}:{port}: {exc.strerror}"
    return True, ""


def run(ctx: ServiceContext) -> int:
    cfg = dict(ctx.config)
    args = ctx.args
    host = getattr(args, "host", None) or str(cfg.pop("host", DEFAULT_HOST))
    cfg.pop("host", None)
    port_cfg = cfg.pop("port", DEFAULT_PORT)
    port = getattr(args, "port", None) or int(port_cfg)
    if not 0 < port < 65536:
        raise ValueError(f"--port must be 1..65535, got {port}")
    image_cfg = cfg.pop("ground_image", None)
    log_dir = Path(getattr(args, "log_dir", None) or str(cfg.pop("log_dir", "logs")))
    cfg.pop("log_dir", None)
    allow_remote = bool(getattr(args, "allow_remote", None) or cfg.pop("allow_remote", False))
    cfg.pop("allow_remote", None)
    params = load(GroundstationParams, cfg)  # ParamError -> the CLI reports it and exits 2
    refused = check_bind(host, allow_remote)
    if refused:
        raise ValueError(refused)  # the CLI logs it and exits 2 (also in a check run)
    ctx.validated()
    if not is_loopback(host):
        log.warning("serving the ground station on %s:%d WITHOUT A LOGIN (viser has none): anyone who can reach it "
                    "can command the vehicle; an SSH tunnel to 127.0.0.1 is the supported way in", host, port)
    ok, why = port_free(host, port)
    if not ok:
        log.error("cannot serve the ground station: %s (choose another with --port)", why)
        return EXIT_PORT_TAKEN

    import viser  # ground-only dependency

    from .app import LOOP_RATE_HZ, GroundStation
    from .scene import GroundImage

    ground_image = GroundImage.from_config(image_cfg) if image_cfg else None
    svc = Service(ctx, params=params)
    try:
        server = viser.ViserServer(host=host, port=port, label=f"deckland {ctx.vehicle}", verbose=False)
    except Exception:
        svc.close()
        raise
    if server.get_port() != port:  # lost a race for the port: viser moved elsewhere
        log.error("cannot serve the ground station: port %d on %s was taken while starting", port, host)
        server.stop()
        svc.close()
        return EXIT_PORT_TAKEN
    gs: GroundStation | None = None
    try:
        gs = GroundStation(svc, server, ctx.vehicle, params, ground_image, log_dir=log_dir)
        svc.on_params(gs.set_params)
        log.info("ground station for vehicle %s at http://%s:%d", ctx.vehicle, host, port)
        return svc.run(gs.tick, rate_hz=LOOP_RATE_HZ)
    finally:
        if gs is not None:
            gs.close()
        svc.close()
        server.stop()


def main(argv: list[str]) -> int:
    """``deckland groundstation [options]``: the same options as ``deckland run groundstation``."""
    from deckland.cli import cmd_run

    return cmd_run(["groundstation", *argv])
