"""The web ground station: watch the vehicle and the deck, tune the services in flight, give land / abort.

Serves a viser UI (default http://127.0.0.1:8080). ``deckland groundstation [--host H] [--port P]`` or
``deckland run groundstation ...``. If the port is taken it says so and exits with code 2.

Config file table ``[groundstation]``: any GroundstationParams field, plus ``host``, ``port``, ``log_dir`` and an optional
``[groundstation.ground_image]`` (see :class:`deckland.groundstation.scene.GroundImage`).
"""

from __future__ import annotations

import argparse
import errno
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


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default=None, help=f"address to serve the UI on (default {DEFAULT_HOST})")
    p.add_argument("--port", type=int, default=None, help=f"TCP port of the UI (default {DEFAULT_PORT})")
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="directory of the recorder's MCAP files for the Logs tab (default ./logs, "
                        "or [groundstation] log_dir)")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return keys.GROUND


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
    params = load(GroundstationParams, cfg)  # ParamError -> the CLI reports it and exits 2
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
