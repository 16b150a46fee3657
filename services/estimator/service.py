"""platform-estimator: the deck's state (Kalman filter, heave oscillator, wave filter, heave forecast) from the
platform rover's RTK solutions, predicted to now, published on ``deckland/platform/state`` at >= 20 Hz."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from deckland.shared import graph, keys
from deckland.shared.clocksync import ClockSyncCheck
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .core import PlatformEstimator
from .params import EstimatorParams

DEFAULT_ROVER = keys.PLATFORM


#: its live parameters (the rest of its config table)
PARAMS = EstimatorParams
#: keys of this service's config table besides its parameters (deckland.cli checks config files with it)
CONFIG_OPTIONS = ("rover",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rover", default=None,
                   help=f"RTK rover name of the deck antenna (default: config key `rover`, else {DEFAULT_ROVER})")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    platform: str = keys.PLATFORM
    return platform


def build(ctx: ServiceContext) -> tuple[Service, Callable[[float], None]]:
    """The service and its tick (tests run ``svc.run(tick, rate)`` in a thread and stop it with ``svc.stop()``)."""
    config = dict(ctx.config)
    rover = str(config.pop("rover", DEFAULT_ROVER))
    rover = getattr(ctx.args, "rover", None) or rover
    keys.check_segment(rover)
    params = load(EstimatorParams, config)  # ParamError -> clear message, exit 2
    svc = Service(ctx, params=params)
    core = PlatformEstimator(params)
    solutions = svc.subscribe_queue(graph.RTK_SOLUTION, rover=rover)
    out = svc.publisher(graph.DECK_STATE)
    svc.on_params(core.set_params)
    svc.log.info("estimating the deck from rover %r (%s)", rover, keys.rtk_solution(rover))

    clock = ClockSyncCheck(svc.log, "platform RTK epoch")

    def tick(now: float) -> None:
        for sol, recv in solutions.drain():
            if clock.check(sol.sample_time_s, recv, core.params.stale_after_s):
                svc.counters["latency_out_of_range"] += 1
            core.update(sol)
        for name, count in core.counters.items():
            svc.counters[name] = count
        if solutions.dropped:
            svc.counters["queue_dropped"] = solutions.dropped
        state = core.step(now)
        out.put(state)
        if state.valid:
            svc.set_status("ok", f"heave period {core.heave_period_s:.1f} s, sigma {state.heave_sigma_m:.2f} m")
        elif core.counters["accepted"] == 0:
            svc.set_status("degraded", f"no platform RTK solution yet on {keys.rtk_solution(rover)}")
        else:
            why = "stale" if state.rtk_age_s > core.params.stale_after_s else f"fix {state.rtk_fix}"
            svc.set_status("degraded", f"deck estimate invalid ({why})")  # stable text: logged once per change

    return svc, tick


def run(ctx: ServiceContext) -> int:
    svc, tick = build(ctx)
    rc: int = svc.run(tick, rate_hz=svc.params.rate_hz)
    return rc
