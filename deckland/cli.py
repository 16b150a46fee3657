"""The `deckland` command: `deckland run <service>`, `deckland sil`, and tools (`deckland --help`)."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import logging
import re
import sys
from typing import Any

from deckland.shared.config import (
    DEFAULT_VEHICLE,
    ConfigError,
    check_config,
    load_config,
    parse_param_overrides,
)
from deckland.shared.graph import NODES
from deckland.shared.params import ParamError
from deckland.shared.service import CheckOnly, ServiceContext
from deckland.shared.zenoh_config import add_zenoh_arguments, settings_from

#: service name -> module providing add_arguments(parser), scope(args, vehicle) -> str, run(ctx) -> int
SERVICES: dict[str, str] = {n.name: n.module for n in NODES}

#: other commands -> "module:function" taking argv and returning an exit code
COMMANDS: dict[str, tuple[str, str]] = {
    "sil": ("deckland.sil:main", "start the whole software-in-the-loop system"),
    "groundstation": ("deckland.groundstation.service:main", "serve the web ground station"),
    "log": ("deckland.services.recorder.logcli:main_log", "log info FILE | log recover FILE"),
    "report": ("deckland.services.recorder.report:main", "landing report and figures from an MCAP log"),
    "export": ("deckland.services.recorder.export:main", "export an MCAP log to .mat or CSV"),
    "replay": ("deckland.services.recorder.replay:main", "republish an MCAP log on zenoh"),
    "envelope": ("deckland.envelope:main", "weather envelope sweep in lockstep simulation"),
    "graph": ("deckland.deploy_gen:main", "the service graph: docker-compose.yml, systemd units, topic table"),
    "params": ("deckland.paramscli:main", "list, get or set the services' live parameters over zenoh"),
    "completion": ("deckland.cli:cmd_completion", "print a shell completion script: completion bash|zsh"),
    "deploy": ("deckland.deploy:main", "field deployment: deploy certs (TLS CA and certificates), deploy acl"),
}

#: what each service's table of the config file takes: (its Params class "module:Class" or None, the
#: non-parameter options its adapter reads from the table). Checked against the adapters in tests/test_cli.py.

#: options that take a position (LAT,LON,HEIGHT): their value may start with '-' (south, west)
POSITION_OPTIONS: tuple[str, ...] = ("--origin",)
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_NEGATIVE_NUMBER_LIST = re.compile(rf"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?:\s*,\s*{_NUM})*$")

LOG_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)-7s %(name)s: %(message)s"


def config_keys() -> dict[str, frozenset[str]]:
    """Service name -> every key its config table takes: its parameters (the adapter's ``PARAMS``) and the other
    options its adapter reads (``CONFIG_OPTIONS``); one place for each, the adapter."""
    out: dict[str, frozenset[str]] = {}
    for name in SERVICES:
        mod = _load_service(name)
        params = getattr(mod, "PARAMS", None)
        fields = params.__struct_fields__ if params is not None else ()
        out[name] = frozenset((*fields, *getattr(mod, "CONFIG_OPTIONS", ())))
    return out


def check_config_file(cfg: dict[str, Any], path: str | None) -> None:
    """Refuse unknown sections and keys of a loaded config file (ConfigError naming the closest valid one)."""
    if cfg:
        check_config(cfg, config_keys(), source=f"config file {path}")
        # what one service assumes of another (the services' params: imported only when there is a file)
        from deckland.crosschecks import config_cross_checks

        problems = config_cross_checks(cfg)
        if problems:
            raise ConfigError(f"config file {path}: " + "; ".join(problems))


def join_negative_values(argv: list[str], options: tuple[str, ...] = POSITION_OPTIONS) -> list[str]:
    """``--origin -35.36,149.16,584`` -> ``--origin=-35.36,149.16,584``: argparse takes a value starting with
    '-' for an option, so positions south of the equator or west of Greenwich need the joined form."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--":
            out += argv[i:]
            break
        if a in options and i + 1 < len(argv) and _NEGATIVE_NUMBER_LIST.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def deckland_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("deckland")
    except PackageNotFoundError:
        return "unknown (not installed)"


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


def service_parser(name: str, mod: Any = None) -> argparse.ArgumentParser:
    """The command line of ``deckland run NAME`` (parse it after ``join_negative_values``)."""
    mod = mod or _load_service(name)
    p = argparse.ArgumentParser(prog=f"deckland run {name}", description=(mod.__doc__ or "").strip())
    add_common_arguments(p)
    p.add_argument("--check", action="store_true",
                   help="validate the options, config file and parameters, then exit (0: it would start)")
    mod.add_arguments(p)
    return p


class StartError(Exception):
    """A service cannot start: bad option, config or parameter (exit 2)."""


def _prepare(name: str, argv: list[str], check_only: bool = False) -> tuple[Any, ServiceContext]:
    """Parse ``deckland run NAME argv`` and load its config: (module, context). Raises :class:`StartError`;
    argparse's own errors exit 2 with its usage message."""
    mod = _load_service(name)
    args = service_parser(name, mod).parse_args(join_negative_values(argv))
    try:
        cfg = load_config(args.config)
        check_config_file(cfg, args.config)
        vehicle = args.vehicle or cfg.get("vehicle", DEFAULT_VEHICLE)
        zs = settings_from(args, cfg.get("zenoh"), service=name)
        scope = mod.scope(args, vehicle)
        section = cfg.get(name, {})
        if isinstance(section, dict) and scope in section and isinstance(section[scope], dict):
            section = section[scope]  # per-instance table, e.g. [rtk-relay.platform]
        overrides = parse_param_overrides(args.param)
    except (ConfigError, ParamError, ValueError, FileNotFoundError) as exc:
        raise StartError(str(exc)) from exc
    ctx = ServiceContext(name=name, scope=scope, vehicle=vehicle, zenoh=zs, args=args,
                         config={**section, **overrides}, check_only=check_only or args.check)
    return mod, ctx


def _start(mod: Any, ctx: ServiceContext) -> int:
    try:
        return int(mod.run(ctx) or 0)
    except CheckOnly:
        return 0
    except (ConfigError, ParamError, ValueError, FileNotFoundError) as exc:
        raise StartError(str(exc)) from exc


def check_service(name: str, argv: list[str]) -> str | None:
    """Validate ``deckland run NAME argv`` in this process without starting anything: None when it would start,
    else the message the service would print (the SIL launcher checks every process before starting one)."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            mod, ctx = _prepare(name, argv, check_only=True)
            _start(mod, ctx)
    except StartError as exc:
        return str(exc)
    except SystemExit as exc:  # argparse: usage and message on stderr
        if exc.code not in (0, None):
            return err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else f"exit {exc.code}"
    return None


def cmd_run(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: deckland run SERVICE [options]\n\nservices: " + ", ".join(SERVICES))
        return 0 if argv else 2
    name = argv[0]
    if name not in SERVICES:
        print(f"deckland: unknown service {name!r}; known: {', '.join(SERVICES)}", file=sys.stderr)
        return 2
    log = logging.getLogger(f"deckland.{name}")
    try:
        mod, ctx = _prepare(name, argv[1:])
        setup_logging(ctx.args.log_level)
        rc = _start(mod, ctx)
        if ctx.check_only:
            log.info("check passed: %s would start", name)
        return rc
    except StartError as exc:
        setup_logging("info")
        log.error("cannot start: %s", exc)
        return 2
    except KeyboardInterrupt:
        return 0


def build_parser() -> argparse.ArgumentParser:
    """The whole command line as one argparse tree, for shell completion: every service's options under
    ``run SERVICE``; the other commands by name (and params' subcommands)."""
    p = argparse.ArgumentParser(prog="deckland", description="deckland: landing a multirotor on a moving deck")
    p.add_argument("--version", action="version", version=f"deckland {deckland_version()}")
    sub = p.add_subparsers(dest="command")
    run = sub.add_parser("run", help="run one service").add_subparsers(dest="service")
    for name in SERVICES:
        sp = run.add_parser(name, help=f"run {name}")
        add_common_arguments(sp)
        try:
            _load_service(name).add_arguments(sp)
        except SystemExit:  # a ground-only dependency is missing: complete the common options only
            pass
    for name, (_, help_) in COMMANDS.items():
        cp = sub.add_parser(name, help=help_)
        if name == "completion":
            cp.add_argument("shell", choices=["bash", "zsh"])
        elif name == "params":
            from deckland.paramscli import add_subcommands

            add_subcommands(cp)
    return p


def cmd_completion(argv: list[str]) -> int:
    """``deckland completion bash|zsh``: print the completion script (e.g. ``source <(deckland completion bash)``)."""
    if len(argv) != 1 or argv[0] not in ("bash", "zsh"):
        print("usage: deckland completion bash|zsh\n\n  bash: source <(deckland completion bash)\n"
              "  zsh:  deckland completion zsh > ~/.zfunc/_deckland  (with fpath+=~/.zfunc; compinit)",
              file=sys.stderr if argv[:1] not in (["-h"], ["--help"]) else sys.stdout)
        return 0 if argv[:1] in (["-h"], ["--help"]) else 2
    try:
        import shtab
    except ModuleNotFoundError:
        print("deckland: completion needs shtab: pip install shtab", file=sys.stderr)
        return 2
    print(shtab.complete(build_parser(), shell=argv[0]))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["-V"], ["--version"]):
        print(f"deckland {deckland_version()}")
        return 0
    if not argv or argv[0] in ("-h", "--help"):
        lines = ["usage: deckland [--version] COMMAND ...", "", "commands:",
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
