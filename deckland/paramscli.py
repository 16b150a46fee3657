"""`deckland params`: the services' live parameters over zenoh.

    deckland params [list]                       every live service: scope/service, revision, parameter count
    deckland params get SERVICE                  its parameters: value, unit, range, description
    deckland params set SERVICE NAME=VALUE ...   change some (all-or-nothing); prints the service's answer

SERVICE is a service name (``controller``) or ``SCOPE/SERVICE`` (``platform/rtk-relay``) when several instances run.
It uses the same zenoh flags as the services (``--connect``, ``--mode``, ...) and the [zenoh] table of ``--config``.
Exit codes: 0 done, 1 no such live service / no answer / change refused, 2 bad command line or config.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
import uuid
from typing import Any

from deckland.shared import keys
from deckland.shared.codec import DecodeError, decode, encode
from deckland.shared.config import ConfigError, load_config, parse_param_overrides
from deckland.shared.messages import ParamState, ParamUpdate, ParamUpdateResult
from deckland.shared.zenoh_config import add_zenoh_arguments, open_session, settings_from


def _add_options(p: argparse.ArgumentParser, suppress: bool = False) -> None:
    p.add_argument("--config", default=None, metavar="FILE", help="deckland TOML config file (its [zenoh] table)")
    p.add_argument("--timeout", type=float, default=3.0, metavar="S", help="seconds to wait for answers (default 3)")
    add_zenoh_arguments(p)
    if suppress:  # on a subcommand: given or not, never override what was given before the subcommand
        for action in p._actions:
            if action.dest != "help":
                action.default = argparse.SUPPRESS


def add_subcommands(p: argparse.ArgumentParser) -> None:
    """The options and subcommands of ``deckland params`` (also used for shell completion). The options go
    before or after the subcommand."""
    _add_options(p)
    sub = p.add_subparsers(dest="action")
    _add_options(sub.add_parser("list", help="every live service with parameters"), suppress=True)
    g = sub.add_parser("get", help="one service's parameters")
    g.add_argument("service", metavar="SERVICE", help="service name, or SCOPE/SERVICE")
    _add_options(g, suppress=True)
    s = sub.add_parser("set", help="change parameters of one service (all-or-nothing)")
    s.add_argument("service", metavar="SERVICE", help="service name, or SCOPE/SERVICE")
    s.add_argument("values", nargs="+", metavar="NAME=VALUE")
    _add_options(s, suppress=True)


def query_states(session: Any, timeout_s: float, target: str | None = None) -> list[ParamState]:
    """ParamStates answered to queries on all params keys, sorted by scope/service. A fresh session may not see
    the services' queryables at once: query again until something answers (and ``target`` is among the answers),
    then once more to collect late joiners, within ``timeout_s``."""
    found: dict[tuple[str, str], ParamState] = {}
    deadline = time.monotonic() + timeout_s
    extra_round = False
    while True:
        for reply in session.get(keys.ALL_PARAMS, timeout=max(0.1, min(1.0, deadline - time.monotonic()))):
            ok = reply.ok
            if ok is None:
                continue
            try:
                s = decode(ok.payload.to_bytes(), ParamState)
            except DecodeError as exc:
                print(f"deckland params: ignored a bad answer on {ok.key_expr}: {exc}", file=sys.stderr)
                continue
            found[(s.scope, s.service)] = s
        states = sorted(found.values(), key=lambda s: (s.scope, s.service))
        complete = bool(states) and (target is None or isinstance(pick(states, target), ParamState))
        if extra_round or time.monotonic() >= deadline:
            return states
        extra_round = complete
        time.sleep(0.2)


def pick(states: list[ParamState], target: str) -> ParamState | str:
    """The one state matching ``SERVICE`` or ``SCOPE/SERVICE``, else a message saying why not."""
    scope, _, service = target.rpartition("/")
    found = [s for s in states if s.service == service and (not scope or s.scope == scope)]
    if len(found) == 1:
        return found[0]
    live = ", ".join(f"{s.scope}/{s.service}" for s in states) or "none"
    if not found:
        return f"no live service {target!r} with parameters (live: {live})"
    return f"{target!r} runs in several scopes: name one as SCOPE/SERVICE ({live})"


def _fmt(v: Any) -> str:
    return ("true" if v else "false") if isinstance(v, bool) else str(v)


def show(state: ParamState) -> None:
    print(f"{state.scope}/{state.service} (revision {state.revision})")
    defs = {d.name: d for d in state.definitions}
    width = max((len(n) for n in state.values), default=4)
    for name, value in state.values.items():
        d = defs.get(name)
        extra = ""
        if d is not None:
            unit = f" {d.unit}" if d.unit else ""
            if d.choices:
                rng = " {" + ", ".join(d.choices) + "}"
            elif d.min is not None or d.max is not None:
                rng = f" [{_fmt(d.min) if d.min is not None else ''}, {_fmt(d.max) if d.max is not None else ''}]"
            else:
                rng = ""
            extra = f"{unit}{rng}  {d.description}"
        print(f"  {name:<{width}} = {_fmt(value)}{extra}")


def set_values(session: Any, state: ParamState, values: dict[str, Any], timeout_s: float) -> int:
    request_id = f"cli-{uuid.uuid4().hex[:12]}"
    done = threading.Event()
    result: list[ParamUpdateResult] = []

    def on_result(sample: Any) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), ParamUpdateResult)
        except DecodeError:
            return
        if msg.id == request_id:
            result.append(msg)
            done.set()

    sub = session.declare_subscriber(keys.params_result(state.scope, state.service), on_result)
    try:
        time.sleep(0.1)  # let the subscription reach the router before the service answers
        now = time.time()
        session.put(keys.params_set(state.scope, state.service),
                    encode(ParamUpdate(stamp_s=now, sample_time_s=now, id=request_id, values=values)))
        if not done.wait(timeout_s):
            print(f"deckland params: no answer from {state.scope}/{state.service} within {timeout_s:g} s",
                  file=sys.stderr)
            return 1
    finally:
        sub.undeclare()
    res = result[0]
    if not res.accepted:
        print(f"{state.scope}/{state.service}: refused, nothing changed", file=sys.stderr)
        for name, err in res.errors.items():
            print(f"  {name}: {err}", file=sys.stderr)
        return 1
    print(f"{state.scope}/{state.service}: accepted")
    for name in values:
        print(f"  {name} = {_fmt(res.values.get(name))}")
    return 0


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="deckland params", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 1)[1])
    add_subcommands(p)
    args = p.parse_args(argv)
    action = args.action or "list"
    try:
        if args.timeout <= 0:
            raise ConfigError(f"--timeout must be > 0 s, got {args.timeout:g}")
        bad = [v for v in getattr(args, "values", None) or [] if not v.partition("=")[0].strip() or "=" not in v]
        if bad:
            raise ConfigError(f"set expects NAME=VALUE, got {', '.join(map(repr, bad))}")
        values = parse_param_overrides(args.values) if action == "set" else {}
        cfg = load_config(args.config)
        zs = settings_from(args, cfg.get("zenoh"))
    except (ConfigError, ValueError) as exc:
        print(f"deckland params: {exc}", file=sys.stderr)
        return 2
    session = open_session(zs)
    try:
        states = query_states(session, args.timeout, None if action == "list" else args.service)
        if action == "list":
            if not states:
                print("deckland params: no live service answered", file=sys.stderr)
                return 1
            for s in states:
                print(f"{s.scope}/{s.service:<24} revision {s.revision:<4} {len(s.values)} parameters")
            return 0
        state = pick(states, args.service)
        if isinstance(state, str):
            print(f"deckland params: {state}", file=sys.stderr)
            return 1
        if action == "get":
            show(state)
            return 0
        return set_values(session, state, values, args.timeout)
    finally:
        session.close()
