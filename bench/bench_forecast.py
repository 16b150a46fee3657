"""Deck heave forecast error against horizon, per sea state: persistence, the heave oscillator, the AR model.

The deck is measured as in a landing: the lockstep's World (ship 3 m/s on the turning route, Pierson-Moskowitz sea
through the vessel response), its GNSS model and RTKLIB lines through the rtk-relay's parser into the platform
estimator (the vehicle stays on the deck). Every ``--every`` seconds after ``--warmup`` s, each model forecasts the
deck's down 1..8 s ahead from what it has seen; the error is against the true deck down (the platform antenna's).
Two estimators see the same solutions: ``forecast_model`` "oscillator" (the Kalman filter's free response) and
"ar" (the online AR model, ``services/estimator/forecast.py``); persistence holds the Kalman's down at now. Also the
fraction of errors inside the AR's published 1-sigma / 2-sigma band.

    python bench/bench_forecast.py [--seeds 3] [--seed 1000] [--duration 300] [--sea-states 3,4,5,6]
"""

from __future__ import annotations

import argparse
import logging
import math

import msgspec
from deckland.services.estimator.core import PlatformEstimator

from deckland.envelope import load_profile
from deckland.lockstep import UNIX0_S, Lockstep, validate_profile

log = logging.getLogger("bench_forecast")
HORIZONS = (1, 2, 3, 4, 5, 6, 7, 8)
STEP_S = 0.25


def run(sea_state: int, seed: int, duration_s: float, warmup_s: float, every_s: float,
        estimator_overrides: dict[str, object] | None = None) -> dict[str, dict[int, list[float]]]:
    built = validate_profile(load_profile("default"))
    ls = Lockstep(built, wind_mps=0.0, wind_from_deg=0.0, sea_state=sea_state, seed=seed, deck_radius_m=1.5,
                  timeout_s=duration_s)
    base = msgspec.structs.asdict(built.estimator) | dict(estimator_overrides or {})
    ests = {m: PlatformEstimator(msgspec.convert(base | {"forecast_model": m}, type(built.estimator)))
            for m in ("oscillator", "ar")}
    n = int(max(HORIZONS) / STEP_S) + 1
    pending: list[tuple[float, str, list[float], list[float]]] = []  # (t, model, forecast, sigma)
    truth: list[tuple[float, float]] = []
    next_t = [warmup_s]

    def tick(now: float) -> None:
        for sol in ls.est_rtk.drain():
            for e in ests.values():
                e.update(sol)
        t = now - UNIX0_S
        truth.append((t, ls.world.antenna_truth("platform")[2]))
        if t + 1e-9 >= next_t[0]:
            next_t[0] += every_s
            for m, e in ests.items():
                fc, sg = e.forecast(now, STEP_S, n)
                if fc:
                    pending.append((t, m, fc, sg))
            st = ests["oscillator"].step(now)
            pending.append((t, "persistence", [st.down_m] * n, []))

    ls._tick_estimator = tick  # type: ignore[method-assign]  # the bench's estimators instead of the service's
    while ls.world.t_s < duration_s:
        ls.step()
    # truth at the forecast times (the estimator ticks at 25 Hz: interpolate)
    tt = [x[0] for x in truth]
    dd = [x[1] for x in truth]

    def true_down(t: float) -> float | None:
        import bisect
        i = bisect.bisect_left(tt, t)
        if i <= 0 or i >= len(tt):
            return None
        f = (t - tt[i - 1]) / (tt[i] - tt[i - 1])
        return dd[i - 1] + f * (dd[i] - dd[i - 1])

    err: dict[str, dict[int, list[float]]] = {m: {h: [] for h in HORIZONS} for m in ("persistence", "oscillator", "ar")}
    band: dict[int, list[float]] = {h: [] for h in HORIZONS}  # |error| / sigma of the AR
    for t, m, fc, sg in pending:
        for h in HORIZONS:
            k = int(round(h / STEP_S))
            d = true_down(t + h)
            if d is None:
                continue
            e = fc[k] - d
            err[m][h].append(e)
            if m == "ar" and sg and sg[k] > 0:
                band[h].append(abs(e) / sg[k])
    err["_band"] = band
    return err


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sea-states", default="3,4,5,6")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1000, help="base seed (the envelope's tuning seeds start at 1)")
    ap.add_argument("--duration", type=float, default=300.0, help="simulated s per seed")
    ap.add_argument("--warmup", type=float, default=40.0, help="no forecast scored before this (s)")
    ap.add_argument("--every", type=float, default=1.0, help="s between two scored forecasts")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="estimator parameter override (tuning), e.g. ar_order=20")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    over: dict[str, object] = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        over[k] = float(v) if "." in v or "e" in v else int(v)
    log.info("forecast RMS error (m) against horizon; seeds %d..%d, %g s each, scored from %g s every %g s; %s",
             args.seed, args.seed + args.seeds - 1, args.duration, args.warmup, args.every, over or "defaults")
    log.info("| sea state | model | " + " | ".join(f"{h} s" for h in HORIZONS) + " |")
    log.info("|---|---|" + "---|" * len(HORIZONS))
    for ss in [int(x) for x in args.sea_states.split(",")]:
        acc: dict[str, dict[int, list[float]]] = {}
        for s in range(args.seed, args.seed + args.seeds):
            r = run(ss, s, args.duration, args.warmup, args.every, over)
            for m, per in r.items():
                for h, v in per.items():
                    acc.setdefault(m, {}).setdefault(h, []).extend(v)
        for m in ("persistence", "oscillator", "ar"):
            rms = [math.sqrt(sum(e * e for e in acc[m][h]) / len(acc[m][h])) if acc[m][h] else math.nan
                   for h in HORIZONS]
            log.info(f"| {ss} | {m} | " + " | ".join(f"{x:.2f}" for x in rms) + " |")
        b = acc["_band"]
        in1 = [sum(1 for x in b[h] if x <= 1.0) / len(b[h]) if b[h] else math.nan for h in HORIZONS]
        in2 = [sum(1 for x in b[h] if x <= 2.0) / len(b[h]) if b[h] else math.nan for h in HORIZONS]
        log.info(f"| {ss} | ar inside 1 / 2 sigma | " + " | ".join(f"{a:.0%} / {c:.0%}" for a, c in zip(in1, in2, strict=True))
                 + " |")


if __name__ == "__main__":
    main()
