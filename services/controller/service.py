"""controller: deck-relative velocity control (altitude PID + horizontal PI/velocity-P with deck feedforward) tracking
the landing FSM's reference; publishes VelocityCommand on ``deckland/<v>/controller/command`` at >= 20 Hz."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from deckland.shared import keys
from deckland.shared.messages import AutopilotOdometry, DeckState, FsmState, RtkSolution
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .core import Controller, ControllerInputs
from .params import ControllerParams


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
    fsm = svc.subscribe(keys.fsm_state(v), FsmState)
    deck = svc.subscribe(keys.platform_state(), DeckState)
    rtk = svc.subscribe(keys.rtk_solution(rover), RtkSolution)
    odo = svc.subscribe(keys.autopilot_odometry(v), AutopilotOdometry)
    out = svc.publisher(keys.controller_command(v))
    svc.on_params(core.set_params)

    seen = {"rtk": 0, "warned_s": 0.0}

    def tick(now: float) -> None:
        p = core.params
        msg, recv = rtk.latest()
        if msg is not None and rtk.count != seen["rtk"]:
            seen["rtk"] = rtk.count
            latency = recv - msg.sample_time_s
            if latency < -0.1 or latency > p.rtk_timeout_s:
                svc.counters["latency_out_of_range"] += 1
                if recv - seen["warned_s"] > 10.0:
                    seen["warned_s"] = recv
                    svc.log.warning("vehicle RTK epoch %.3f s %s its arrival: is this computer's clock synchronised "
                                    "to GNSS/UTC (chrony, PPS)?", abs(latency), "before" if latency > 0 else "after")
        # also drop by local receive time (the core checks the messages' own times)
        inputs = ControllerInputs(fsm=fsm.get(now, p.fsm_timeout_s), deck=deck.get(now, p.deck_timeout_s),
                                  rtk=rtk.get(now, p.rtk_timeout_s), odometry=odo.get(now, p.odometry_timeout_s))
        cmd = core.step(inputs, now)
        out.put(cmd)
        if core.mode in ("track", "touchdown", "idle"):
            svc.set_status("ok", core.mode)
        else:
            svc.set_status("degraded", core.mode)

    return svc, tick


def run(ctx: ServiceContext) -> int:
    svc, tick = build(ctx)
    return svc.run(tick, rate_hz=svc.params.rate_hz)
