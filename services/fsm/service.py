"""fsm: the landing state machine (IDLE, TAKEOFF, HOVER, DESCENT, FINAL, TOUCHDOWN, LANDED, ABORT, FAILSAFE).

Reads ``deckland/platform/state`` (DeckState), ``deckland/<rover>/rtk/solution`` (the vehicle's RtkSolution),
``deckland/<v>/autopilot/{status,odometry,command_result}`` and operator commands on ``deckland/<v>/fsm/command``;
publishes FsmState on ``deckland/<v>/fsm/state`` (``publish_rate_hz``), AutopilotCommands on
``deckland/<v>/autopilot/command`` and one CommandResult per operator command on ``deckland/<v>/fsm/command_result``.
The rules are in :mod:`deckland.services.fsm.core`.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

from deckland.shared import graph, keys
from deckland.shared.messages import HealthStatus
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .core import FsmInputs, LandingFsm
from .params import FsmParams

#: the core steps at this rate (commands are acted on within one period); FsmState goes out at publish_rate_hz
LOOP_HZ = 50.0


#: its live parameters (the rest of its config table)
PARAMS = FsmParams
#: keys of this service's config table besides its parameters (deckland.cli checks config files with it)
CONFIG_OPTIONS = ("rover",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rover", default=None,
                   help="RTK rover name of the vehicle's antenna (default: config key `rover`, else the vehicle id)")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return vehicle


def build(ctx: ServiceContext) -> tuple[Service, Callable[[float], None], LandingFsm]:
    """The service, its tick and the core (tests run ``svc.run(tick, LOOP_HZ)`` in a thread, stop with ``svc.stop()``)."""
    config = dict(ctx.config)
    rover = getattr(ctx.args, "rover", None) or str(config.pop("rover", ctx.vehicle))
    config.pop("rover", None)
    v = keys.check_segment(ctx.vehicle)
    keys.check_segment(rover)
    params = load(FsmParams, config)  # ParamError -> clear message, exit 2
    svc = Service(ctx, params=params)
    core = LandingFsm(params, id_prefix=f"fsm-{v}-{os.getpid()}-{int(time.time())}")
    deck = svc.subscribe(graph.DECK_STATE)
    rtk = svc.subscribe(graph.RTK_SOLUTION, rover=rover)
    odo = svc.subscribe(graph.AUTOPILOT_ODOMETRY, vehicle=v)
    status = svc.subscribe(graph.AUTOPILOT_STATUS, vehicle=v)
    commands = svc.subscribe_queue(graph.FSM_COMMAND, vehicle=v)
    ap_results = svc.subscribe_queue(graph.AUTOPILOT_COMMAND_RESULT, vehicle=v)
    ap_params = svc.subscribe(graph.AUTOPILOT_PARAMS, vehicle=v)
    peers = svc.watch_alive(graph.watched("fsm", v), token_only=graph.watched_across_the_link("fsm", v))
    state_pub = svc.publisher(graph.FSM_STATE, vehicle=v)
    ap_pub = svc.publisher(graph.AUTOPILOT_COMMAND, vehicle=v)
    result_pub = svc.publisher(graph.FSM_COMMAND_RESULT, vehicle=v)
    svc.on_params(core.set_params)
    last_status: list[Any] = [None, 0.0]

    def tick(now: float) -> None:
        d, d_s = deck.latest()
        r, r_s = rtk.latest()
        o, o_s = odo.latest()
        s, s_s = status.latest()
        cmds = [c for c, _ in commands.drain()]
        for c in cmds:
            svc.log.info("operator command %s %s from %s", c.id, c.command, c.source)
        inputs = FsmInputs(deck=d, deck_recv_s=d_s, vehicle=r, vehicle_recv_s=r_s, odometry=o, odometry_recv_s=o_s,
                           status=s, status_recv_s=s_s, commands=cmds,
                           autopilot_results=[x for x, _ in ap_results.drain()], peers_alive=peers.snapshot(),
                           autopilot_params=ap_params.latest()[0])
        out = core.step(inputs, now)
        for cmd in out.autopilot_commands:
            svc.log.info("autopilot command %s: %s %s", cmd.id, cmd.action, cmd.mode or "")
            ap_pub.put(cmd)
            svc.counters["autopilot_commands"] += 1
        for res in out.command_results:
            svc.counters["commands_accepted" if res.accepted else "commands_refused"] += 1
            svc.log.log(20 if res.accepted else 30, "command %s %s: %s (%s)", res.id, res.command,
                        "accepted" if res.accepted else "refused", res.reason)
            result_pub.put(res)
        for tr in out.transitions:
            svc.counters["transitions"] += 1
            svc.log.info("%s -> %s: %s", tr.from_state.value, tr.to_state.value, tr.reason)
        if out.publish:  # publish_rate_hz, and at once on a transition (the core's PublishSchedule)
            state_pub.put(out.state)
        health: HealthStatus = "ok" if out.state.data_ok or out.state.state in ("IDLE", "LANDED") else "degraded"
        if (health, out.state.state) != last_status[0] or now - last_status[1] > 5.0:
            last_status[:] = [(health, out.state.state), now]
            why = out.state.reason if health == "ok" else core.health.why()
            svc.set_status(health, f"{out.state.state}: {why}")

    return svc, tick, core


def run(ctx: ServiceContext) -> int:
    svc, tick, _core = build(ctx)
    rc: int = svc.run(tick, rate_hz=LOOP_HZ)
    return rc
