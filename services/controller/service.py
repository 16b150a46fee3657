"""controller: deck-relative velocity control (altitude PID + horizontal PI/velocity-P with deck feedforward) tracking
the landing FSM's reference; publishes VelocityCommand on ``deckland/<v>/controller/command`` at >= 20 Hz."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from deckland.shared import graph, keys
from deckland.shared.clocksync import ClockSyncCheck
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .core import Controller, ControllerInputs
from .params import ControllerParams

#: its live parameters (the rest of its config table)
PARAMS = ControllerParams
#: keys of this service's config table besides its parameters (deckland.cli checks config files with it)
CONFIG_OPTIONS = ("rover",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rover", default=None,
                   help="RTK rover name of the vehicle's antenna (default: config key `rover`, else the vehicle id)")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return vehicle


def build(ctx: ServiceContext) -> tuple[Service, Callable[[float], None]]:
    """The service and its tick (tests run ``svc.run(tick, rate)`` in a thread and stop it with ``svc.stop()``)."""
    config = dict(ctx.config)
    rover = str(config.pop("rover", ctx.vehicle))
    rover = getattr(ctx.args, "rover", None) or rover
    v = keys.check_segment(ctx.vehicle)
    keys.check_segment(rover)
    params = load(ControllerParams, config)  # ParamError -> clear message, exit 2
    svc = Service(ctx, params=params)
    core = Controller(params)
    fsm = svc.subscribe(graph.FSM_STATE, vehicle=v)
    deck = svc.subscribe(graph.DECK_STATE)
    rtk = svc.subscribe(graph.RTK_SOLUTION, rover=rover)
    odo = svc.subscribe(graph.AUTOPILOT_ODOMETRY, vehicle=v)
    out = svc.publisher(graph.VELOCITY_COMMAND, vehicle=v)
    peers = svc.watch_alive(graph.watched("controller", v))  # a dead fsm's token goes at once
    svc.on_params(core.set_params)

    seen = {"rtk": 0}
    clock = ClockSyncCheck(svc.log, "vehicle RTK epoch")

    def tick(now: float) -> None:
        p = core.params
        msg, recv = rtk.latest()
        if msg is not None and rtk.count != seen["rtk"]:
            seen["rtk"] = rtk.count
            if clock.check(msg.sample_time_s, recv, p.rtk_timeout_s):
                svc.counters["latency_out_of_range"] += 1
        # also drop by local receive time (the core checks the messages' own times)
        inputs = ControllerInputs(fsm=fsm.get(now, p.fsm_timeout_s), deck=deck.get(now, p.deck_timeout_s),
                                  rtk=rtk.get(now, p.rtk_timeout_s), odometry=odo.get(now, p.odometry_timeout_s),
                                  fsm_gone=peers.gone("fsm"))
        cmd = core.step(inputs, now)
        out.put(cmd)
        if core.mode in ("track", "touchdown", "idle"):
            svc.set_status("ok", core.mode)
        else:
            svc.set_status("degraded", core.mode)

    return svc, tick


def run(ctx: ServiceContext) -> int:
    svc, tick = build(ctx)
    rc: int = svc.run(tick, rate_hz=svc.params.rate_hz)
    return rc
