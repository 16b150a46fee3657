"""The `deckland` command: `deckland run <service>`, `deckland sil`, and tools."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from typing import Any

from deckland.shared.config import DEFAULT_VEHICLE, ConfigError, load_config, parse_param_overrides
from deckland.shared.params import ParamError
from deckland.shared.service import ServiceContext
from deckland.shared.zenoh_config import add_zenoh_arguments, settings_from

#: service name -> module providing add_arguments(parser), scope(args, vehicle) -> str, run(ctx) -> int
SERVICES: dict[str, str] = {
    "router": "deckland.services.router.service",
    "sim": "deckland.services.sim.service",
    "rtk-relay": "deckland.services.rtk_relay.service",
    "platform-estimator": "deckland.services.estimator.service",
    "controller": "deckland.services.controller.service",
    "fsm": "deckland.services.fsm.service",
    "mavlink-gateway": "deckland.services.gateway.service",
    "groundstation": "deckland.groundstation.service",
    "recorder": "deckland.services.recorder.service",
}

#: other commands -> "module:function" taking argv and returning an exit code
COMMANDS: dict[str, tuple[str, str]] = {
    "sil": ("deckland.sil:main", "start the whole software-in-the-loop system"),
    "groundstation": ("deckland.groundstation.service:main", "serve the web ground station"),
    "log": ("deckland.services.recorder.logcli:main_log", "log info FILE | log recover FILE"),
    "report": ("deckland.services.recorder.report:main", "landing report and figures from an MCAP log"),
    "export": ("deckland.services.recorder.export:main", "export an MCAP log to .mat or CSV"),
    "replay": ("deckland.services.recorder.replay:main", "republish an MCAP log on zenoh"),
    "envelope": ("deckland.envelope:main", "weather envelope sweep in lockstep simulation"),
}

LOG_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)-7s %(name)s: %(message)s"


def setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO), format=LOG_FORMAT,
                        datefmt="%H:%M:%S", stream=sys.stderr)


def add_common_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, metavar="FILE", help="deckland TOML config file")
    p.add_argument("--vehicle", default=None, help=f"vehicle id (default {DEFAULT_VEHICLE})")
    p.add_argument("--param", action="append", default=None, metavar="NAME=VALUE",
                   help="set a service parameter at start, repeatable")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    add_zenoh_arguments(p)


def _load_service(name: str) -> Any:
    try:
        return importlib.import_module(SERVICES[name])
    except ModuleNotFoundError as exc:
        raise SystemExit(f"deckland: service {name!r} cannot start: missing module {exc.name!r} "
                         f"(install it: pip install -e '.[ground]' or see README)") from exc


def cmd_run(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: deckland run SERVICE [options]\n\nservices: " + ", ".join(SERVICES))
        return 0 if argv else 2
    name = argv[0]
    if name not in SERVICES:
        print(f"deckland: unknown service {name!r}; known: {', '.join(SERVICES)}", file=sys.stderr)
        return 2
    mod = _load_service(name)
    p = argparse.ArgumentParser(prog=f"deckland run {name}", description=(mod.__doc__ or "").strip())
    add_common_arguments(p)
    mod.add_arguments(p)
    args = p.parse_args(argv[1:])
    setup_logging(args.log_level)
    log = logging.getLogger(f"deckland.{name}")
    try:
        cfg = load_config(args.config)
        vehicle = args.vehicle or cfg.get("vehicle", DEFAULT_VEHICLE)
        zs = settings_from(args, cfg.get("zenoh"))
        scope = mod.scope(args, vehicle)
        section = cfg.get(name, {})
        if isinstance(section, dict) and scope in section and isinstance(section[scope], dict):
            section = section[scope]  # per-instance table, e.g. [rtk-relay.platform]
        overrides = parse_param_overrides(args.param)
        ctx = ServiceContext(name=name, scope=scope, vehicle=vehicle, zenoh=zs, args=args,
                             config={**section, **overrides})
        return int(mod.run(ctx) or 0)
    except (ConfigError, ParamError, ValueError, FileNotFoundError) as exc:
        log.error("cannot start: %s", exc)
        return 2
    except KeyboardInterrupt:
        return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        lines = ["usage: deckland COMMAND ...", "", "commands:",
                 f"  {'run SERVICE':14s}run one service (" + ", ".join(SERVICES) + ")"]
        lines += [f"  {name:14s}{help_}" for name, (_, help_) in COMMANDS.items()]
        print("\n".join(lines))
        return 0 if argv else 2
    if argv[0] == "run":
        return cmd_run(argv[1:])
    if argv[0] not in COMMANDS:
        print(f"deckland: unknown command {argv[0]!r} (deckland --help lists them)", file=sys.stderr)
        return 2
    modname, func = COMMANDS[argv[0]][0].split(":")
    try:
        mod = importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        print(f"deckland: {argv[0]} needs module {exc.name!r}: pip install -e '.[ground]'", file=sys.stderr)
        return 2
    return int(getattr(mod, func)(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
