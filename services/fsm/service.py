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

from deckland.shared import keys
from deckland.shared.messages import (
    AutopilotOdometry,
    AutopilotStatus,
    CommandResult,
    DeckState,
    OperatorCommand,
    RtkSolution,
)
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .core import FsmInputs, LandingFsm
from .params import FsmParams

#: the core steps at this rate (commands are acted on within one period); FsmState goes out at publish_rate_hz
LOOP_HZ = 50.0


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
    deck = svc.subscribe(keys.platform_state(), DeckState)
    rtk = svc.subscribe(keys.rtk_solution(rover), RtkSolution)
    odo = svc.subscribe(keys.autopilot_odometry(v), AutopilotOdometry)
    status = svc.subscribe(keys.autopilot_status(v), AutopilotStatus)
    commands = svc.subscribe_queue(keys.fsm_command(v), OperatorCommand)
    ap_results = svc.subscribe_queue(keys.autopilot_command_result(v), CommandResult)
    state_pub = svc.publisher(keys.fsm_state(v))
    ap_pub = svc.publisher(keys.autopilot_command(v))
    result_pub = svc.publisher(keys.fsm_command_result(v))
    svc.on_params(core.set_params)
    next_pub = [0.0]
    last_status: list = [None, 0.0]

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
                           autopilot_results=[x for x, _ in ap_results.drain()])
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
        period = 1.0 / core.p.publish_rate_hz
        if out.transitions or now >= next_pub[0]:
            state_pub.put(out.state)  # a transition goes out at once
            if now >= next_pub[0]:
                # a fixed schedule keeps the average rate exact although the loop rate is not a multiple of it
                next_pub[0] = next_pub[0] + period if now - next_pub[0] < period else now + period
        health = "ok" if out.state.data_ok or out.state.state in ("IDLE", "LANDED") else "degraded"
        if (health, out.state.state) != last_status[0] or now - last_status[1] > 5.0:
            last_status[:] = [(health, out.state.state), now]
            why = out.state.reason if health == "ok" else core.health.why()
            svc.set_status(health, f"{out.state.state}: {why}")

    return svc, tick, core


def run(ctx: ServiceContext) -> int:
    svc, tick, _core = build(ctx)
    return svc.run(tick, rate_hz=LOOP_HZ)
