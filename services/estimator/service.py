"""platform-estimator: the deck's state (Kalman filter, heave oscillator, wave filter, heave forecast) from the
platform rover's RTK solutions, predicted to now, published on ``deckland/platform/state`` at >= 20 Hz."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from deckland.shared import keys
from deckland.shared.messages import RtkSolution
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .core import PlatformEstimator
from .params import EstimatorParams

DEFAULT_ROVER = keys.PLATFORM


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rover", default=None,
                   help=f"RTK rover name of the deck antenna (default: config key `rover`, else {DEFAULT_ROVER})")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return keys.PLATFORM


def build(ctx: ServiceContext) -> tuple[Service, Callable[[float], None]]:
    """The service and its tick (tests run ``svc.run(tick, rate)`` in a thread and stop it with ``svc.stop()``)."""
    config = dict(ctx.config)
    rover = str(config.pop("rover", DEFAULT_ROVER))
    rover = getattr(ctx.args, "rover", None) or rover
    keys.check_segment(rover)
    params = load(EstimatorParams, config)  # ParamError -> clear message, exit 2
    svc = Service(ctx, params=params)
    core = PlatformEstimator(params)
    solutions = svc.subscribe_queue(keys.rtk_solution(rover), RtkSolution)
    out = svc.publisher(keys.platform_state())
    svc.on_params(core.set_params)
    svc.log.info("estimating the deck from rover %r (%s)", rover, keys.rtk_solution(rover))

    last_clock_warn = [0.0]

    def tick(now: float) -> None:
        for sol, recv in solutions.drain():
            latency = recv - sol.sample_time_s
            if latency < -0.1 or latency > core.params.stale_after_s:
                svc.counters["latency_out_of_range"] += 1
                if recv - last_clock_warn[0] > 10.0:
                    last_clock_warn[0] = recv
                    svc.log.warning("platform RTK epoch %.3f s %s its arrival: is this computer's clock synchronised "
                                    "to GNSS/UTC (chrony, PPS)?", abs(latency),
                                    "before" if latency > 0 else "after")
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
    return svc.run(tick, rate_hz=svc.params.rate_hz)
