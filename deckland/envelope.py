"""`deckland envelope`: fly many landings in lockstep (simulated time, no zenoh, no clock) over a weather grid and
find where the landing is safe, on which deck size; compare profiles (e.g. the 2019 thesis vs deckland's default).

    deckland envelope --winds 0,4,8,12,15 --sea-states 0,2,4,6 --seeds 20 --deck-radius 1.5 --out envelope/
    deckland envelope --compare thesis-2019,default --winds 0,4,8 --sea-states 0,2,4 --seeds 10 --out cmp/
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import os
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

from deckland import speedups
from deckland.envelope_run import LANDINGS_FILE
from deckland.envelope_stats import CellStats, LandingResult, cell_stats, landings_needed, verdict

log = logging.getLogger("deckland.envelope")

PROFILE_DIR = Path(__file__).with_name("profiles")


def load_profile(name_or_path: str) -> dict[str, Any]:
    """A profile is a TOML file with one table per core ([controller], [fsm], [estimator], [sim], [gateway]).
    ``name`` resolves to ``deckland/profiles/<name>.toml``; anything with a ``/`` or ``.toml`` is a path."""
    p = Path(name_or_path)
    if not (name_or_path.endswith(".toml") or "/" in name_or_path):
        p = PROFILE_DIR / f"{name_or_path}.toml"
    if not p.is_file():
        known = ", ".join(sorted(x.stem for x in PROFILE_DIR.glob("*.toml")))
        raise SystemExit(f"deckland envelope: unknown profile {name_or_path!r} (known: {known}; or give a .toml path)")
    with p.open("rb") as fh:
        data = tomllib.load(fh)
    data.setdefault("name", p.stem)
    # validate now, in the parent, so a typo fails before thousands of landings start
    from deckland.lockstep import validate_profile

    validate_profile(data)
    return data


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc


def _ints(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from exc


def landing_seed(base_seed: int, wind: float, sea: int, k: int) -> int:
    """Deterministic per-landing seed: the same weather and index give the same world in every profile."""
    return (base_seed * 1_000_003 + int(round(wind * 100)) * 7919 + sea * 104_729 + k * 15_485_863) % (2**31 - 1)


def _task(spec: tuple[dict[str, Any], float, int, int, float, float]) -> dict[str, Any]:
    """One landing from a (profile, wind, sea state, seed, deck radius, timeout) tuple (bench/bench_envelope.py)."""
    profile, wind, sea, seed, deck_radius, timeout_s = spec
    speedups.enable()
    from deckland.lockstep import fly_landing

    res = fly_landing(profile, wind_mps=wind, sea_state=sea, seed=seed, deck_radius_m=deck_radius,
                      timeout_s=timeout_s)
    return res.to_dict()


def fly_task(spec: dict[str, Any]) -> dict[str, Any]:
    """One landing of a sweep (runs in a worker process or on a Dask worker); returns the LandingResult as a dict."""
    speedups.enable()  # a spawned or Dask worker: the compiled cores if built (a no-op when already decided)
    from deckland.lockstep import fly_landing

    res = fly_landing(spec["profile"], wind_mps=spec["wind_mps"], sea_state=spec["sea_state"], seed=spec["seed"],
                      deck_radius_m=spec["deck_radius_m"], timeout_s=spec["timeout_s"],
                      wind_from_deg=spec.get("wind_from_deg"))
    d = res.to_dict()
    d["rel_wind_deg"] = spec.get("rel_wind_deg")
    d["wind_over_deck_mps"] = spec.get("wind_over_deck_mps")
    return d


def write_outputs(out: Path, cells: list[CellStats], results: list[LandingResult], meta: dict[str, Any],
                  deck_radius: float, *, target: float = 0.99, confidence: float = 0.95,
                  shol: dict[str, Any] | None = None) -> dict[str, str]:
    out.mkdir(parents=True, exist_ok=True)
    by_profile: dict[str, list[CellStats]] = {}
    for c in cells:
        by_profile.setdefault(c.profile, []).append(c)
    verdicts = ({} if shol is not None else
                {p: verdict(cs, deck_radius_m=deck_radius, threshold=target, confidence=confidence)
                 for p, cs in by_profile.items()})
    doc = {**meta, "deck_radius_m": deck_radius, "target": target, "confidence": confidence,
           "landings_needed_without_failure": landings_needed(target, confidence), "verdicts": verdicts,
           "cells": [c.to_dict() for c in cells]}
    if shol is not None:
        doc["shol"] = shol
    (out / "envelope.json").write_text(json.dumps(doc, indent=2) + "\n")
    with (out / "envelope.csv").open("w", newline="") as fh:
        fields = [k for k in cells[0].to_dict() if k != "outcomes"] + [f"n_{o}" for o in cells[0].outcomes] if cells else []
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for c in cells:
            row = {k: v for k, v in c.to_dict().items() if k != "outcomes"}
            row.update({f"n_{o}": v for o, v in c.outcomes.items()})
            w.writerow(row)
    with (out / "landings.csv").open("w", newline="") as fh:
        if results:
            w = csv.DictWriter(fh, fieldnames=list(results[0].to_dict()))
            w.writeheader()
            for r in results:
                w.writerow(r.to_dict())
    try:
        if shol is None:
            from deckland.envelope_plots import heatmaps

            heatmaps(out, by_profile, deck_radius)
        else:
            from deckland.envelope_plots import shol_charts

            for p, cs in by_profile.items():
                shol_charts(out, p, cs, shol[p]["deck_motion"])
    except ImportError as exc:
        log.warning("no charts (%s): pip install -e '.[ground]'", exc)
    return verdicts


def _fmt(v: float | None, spec: str) -> str:
    return format(v, spec) if v is not None else format("-", f">{spec.split('.')[0]}")


def print_table(cells: list[CellStats], *, shol: bool = False) -> None:
    c0 = cells[0]
    conf = f"{100 * c0.confidence:g}%"
    where = f"{'rel':>4s} {'wod':>5s}" if shol else f"{'wind':>5s}"
    print(f"success: rate, two-sided {conf} Clopper-Pearson interval, one-sided {conf} lower bound; decision against "
          f"{100 * c0.target:g}%; need: landings for the bound to reach it with the cell's failures "
          f"({landings_needed(c0.target, c0.confidence)} without a failure)")
    print(f"{'profile':12s} {where} {'sea':>3s} {'n':>4s} {'success':>8s} {'interval':>13s} {'lower':>6s} "
          f"{'decision':>9s} {'need':>5s} {'min R m':>8s} {'vz p50':>7s} {'vz p99':>7s} {'t p50':>6s} {'retry':>5s}"
          "  outcomes")
    for c in cells:
        outs = " ".join(f"{k}={v}" for k, v in c.outcomes.items() if v)
        w = f"{c.rel_wind_deg or 0.0:4.0f} {c.wind_over_deck_mps or 0.0:5.1f}" if shol else f"{c.wind_mps:5.1f}"
        print(f"{c.profile:12s} {w} {c.sea_state:3d} {c.n:4d} {100 * c.success_rate:7.1f}% "
              f"{100 * c.success_ci_low:5.1f}-{100 * c.success_ci_high:5.1f}% {100 * c.success_lower_bound:5.1f}% "
              f"{c.decision:>9s} {c.landings_needed:5d} "
              f"{_fmt(c.min_deck_radius_m, '8.2f')} {_fmt(c.closing_speed_p50_mps, '7.2f')} "
              f"{_fmt(c.closing_speed_p99_mps, '7.2f')} {_fmt(c.time_to_land_p50_s, '6.1f')} "
              f"{c.retries_per_landing:5.2f}  {outs}")


GRID_KEYS = ("winds", "sea_states", "seeds", "deck_radius", "timeout", "profile", "directions", "max_seeds")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="deckland envelope", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--winds", type=_floats, default=None,
                   help="mean wind speeds, m/s (default 0,4,8,12,15; --shol: wind over the deck, default 0,4,8,12)")
    p.add_argument("--sea-states", type=_ints, default=None, help="sea states 0-7 (default 0,2,4,6; --shol: 4,5)")
    p.add_argument("--seeds", type=int, default=None,
                   help="landings per cell (default 10); with --sequential the batch size")
    p.add_argument("--seed", type=int, default=1, help="base seed")
    p.add_argument("--deck-radius", type=float, default=None, help="deck radius, m (default 1.5)")
    p.add_argument("--profile", default=None, help="profile name or .toml path (default: default)")
    p.add_argument("--compare", default=None, metavar="A,B", help="fly two (or more) profiles on identical weather")
    p.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    p.add_argument("--timeout", type=float, default=None, help="simulated seconds per landing before 'timeout'")
    p.add_argument("--grid", default=None, metavar="FILE", help="TOML with " + ", ".join(GRID_KEYS))
    p.add_argument("--out", default="envelope", help="output folder")
    g = p.add_argument_group("statistics")
    g.add_argument("--target", type=float, default=0.99, help="success probability a cell must be shown to reach "
                   "(default 0.99)")
    g.add_argument("--confidence", type=float, default=0.95,
                   help="confidence of the one-sided Clopper-Pearson bounds and of the interval (default 0.95)")
    g.add_argument("--sequential", action="store_true",
                   help="fly each cell in batches of --seeds until it passes (lower bound >= target), fails (upper "
                   "bound < target) or reaches --max-seeds (undecided)")
    g.add_argument("--max-seeds", type=int, default=None,
                   help="--sequential: most landings per cell (default: what the target needs without a failure, "
                   "rounded up to whole batches)")
    s = p.add_argument_group("SHOL (ship helicopter operating limits)")
    s.add_argument("--shol", action="store_true",
                   help="fly relative wind direction (from the bow) x wind over the deck for each sea state on the "
                   "straight route; draws the polar limit chart and the deck-motion statistics")
    s.add_argument("--directions", type=_floats, default=None,
                   help="--shol: relative wind directions, deg clockwise from the bow (default every 30 deg)")
    s.add_argument("--waves-from-bow", type=float, default=None, metavar="DEG",
                   help="--shol: the waves come from this direction relative to the bow (default: the profile's "
                   "[sim] wave_from_deg against its ship_heading_deg; the defaults: 0, head seas)")
    w = p.add_argument_group("recovery course (the grid sweep)")
    w.add_argument("--wind-off-bow", type=float, default=None, metavar="DEG",
                   help="the ship steered for the recovery: every landing's true wind blows from DEG clockwise off "
                   "the bow (180: downwind, the least wind over the deck) on the straight route; default: the "
                   "wind direction drawn from each landing's seed on the profile's route")
    w.add_argument("--ship-speed", type=float, default=None, metavar="MPS",
                   help="the ship's speed for the recovery, m/s (0-15; default: each profile's [lockstep] "
                   "ship_speed_mps, 3 m/s): run downwind faster for less wind over the deck")
    c = p.add_argument_group("running")
    c.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="run the landings on a Dask distributed scheduler (e.g. tcp://10.0.0.5:8786)")
    c.add_argument("--resume", action="store_true",
                   help=f"continue an interrupted sweep from --out/{LANDINGS_FILE} (same profile and settings)")
    c.add_argument("--max-landings", type=int, default=None,
                   help="stop after this many new landings, as if interrupted (resume later with --resume)")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _read_grid(parser: argparse.ArgumentParser, path: str | None) -> dict[str, Any]:
    if not path:
        return {}
    try:
        with open(path, "rb") as fh:
            grid = tomllib.load(fh)
    except FileNotFoundError:
        parser.error(f"--grid {path}: no such file")
    except (OSError, tomllib.TOMLDecodeError) as exc:
        parser.error(f"--grid {path}: {exc}")
    unknown = sorted(set(grid) - set(GRID_KEYS))
    if unknown:
        parser.error(f"--grid {path}: unknown key(s) {', '.join(unknown)} (known: {', '.join(GRID_KEYS)})")
    return grid


def _pick(cli: Any, grid: dict[str, Any], key: str, default: Any) -> Any:
    """The command line wins over the grid file, the grid over the default; an explicit 0 is kept (and refused)."""
    if cli is not None:
        return cli
    return grid.get(key, default)


def main(argv: list[str] | None = None) -> int:
    from deckland.cli import setup_logging
    from deckland.envelope_run import DaskRunner, LandingStore, LocalRunner, SweepError, run_sweep

    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging("info")
    compiled = speedups.enable()  # the compiled cores (make speedups) when built from this source; before any import
    grid = _read_grid(parser, args.grid)
    shol = args.shol
    winds = [float(w) for w in _pick(args.winds, grid, "winds", [0.0, 4.0, 8.0, 12.0] if shol
                                     else [0.0, 4.0, 8.0, 12.0, 15.0])]
    seas = [int(s) for s in _pick(args.sea_states, grid, "sea_states", [4, 5] if shol else [0, 2, 4, 6])]
    directions = [float(d) for d in _pick(args.directions, grid, "directions", [30.0 * i for i in range(12)])]
    n_seeds = int(_pick(args.seeds, grid, "seeds", 10))
    deck_radius = float(_pick(args.deck_radius, grid, "deck_radius", 1.5))
    timeout_s = float(_pick(args.timeout, grid, "timeout", 240.0))
    if not winds or not seas or any(not 0 <= s <= 7 for s in seas):
        parser.error("--sea-states must be 0-7 (and --winds, --sea-states not empty)")
    if any(w < 0 or w > 30 for w in winds):
        parser.error("--winds must be 0-30 m/s")
    if n_seeds < 1:
        parser.error(f"--seeds must be >= 1 (got {n_seeds})")
    if deck_radius <= 0 or timeout_s <= 0:
        parser.error("--deck-radius and --timeout must be > 0")
    if args.workers is not None and args.workers < 1:
        parser.error(f"--workers must be >= 1 (got {args.workers}; leave it out for every core)")
    if not 0.0 < args.target < 1.0 or not 0.0 < args.confidence < 1.0:
        parser.error("--target and --confidence must be between 0 and 1 (e.g. 0.99 and 0.95)")
    if args.max_landings is not None and args.max_landings < 1:
        parser.error("--max-landings must be >= 1")
    if shol and (not directions or any(not 0 <= d < 360 for d in directions)):
        parser.error("--directions must be in [0, 360) deg from the bow")
    if (args.directions is not None or args.waves_from_bow is not None) and not shol:
        parser.error("--directions and --waves-from-bow need --shol")
    if args.wind_off_bow is not None and (shol or not 0.0 <= args.wind_off_bow < 360.0):
        parser.error("--wind-off-bow takes a bearing in [0, 360) deg from the bow, and not with --shol "
                     "(--shol flies every --directions)")
    if args.ship_speed is not None and not 0.0 <= args.ship_speed <= 15.0:
        parser.error(f"--ship-speed must be 0-15 m/s (got {args.ship_speed:g})")
    max_seeds_cli = _pick(args.max_seeds, grid, "max_seeds", None)
    if max_seeds_cli is not None and not args.sequential:
        parser.error("--max-seeds needs --sequential")
    if args.sequential:
        need = landings_needed(args.target, args.confidence)
        max_seeds = int(max_seeds_cli) if max_seeds_cli is not None else -(-need // n_seeds) * n_seeds
        if max_seeds < n_seeds:
            parser.error(f"--max-seeds ({max_seeds}) must be >= --seeds ({n_seeds}), the batch size")
    else:
        max_seeds = n_seeds
    if shol and args.compare:
        parser.error("--shol flies one profile at a time (no --compare)")
    if args.cluster and args.workers is not None:
        log.warning("--workers is ignored with --cluster (the cluster's workers fly the landings)")
    names = (args.compare.split(",") if args.compare else [args.profile or grid.get("profile") or "default"])
    try:
        profiles = [load_profile(n.strip()) for n in names]
    except ValueError as exc:  # ProfileError: names the section and every refused value
        print(f"deckland envelope: {exc}", file=sys.stderr)
        return 2
    shol_info: dict[str, Any] | None = None
    if shol:
        profiles = [shol_profile(p, args.waves_from_bow) for p in profiles]
    elif args.wind_off_bow is not None:
        profiles = [steered_profile(p, args.wind_off_bow) for p in profiles]
    if args.ship_speed is not None:
        profiles = [with_ship_speed(p, args.ship_speed) for p in profiles]
    plans = _plans(profiles, winds, seas, directions if shol else None, base_seed=args.seed,
                   deck_radius=deck_radius, timeout_s=timeout_s)
    settings = {"profiles": profiles, "deck_radius_m": deck_radius, "timeout_s": timeout_s, "base_seed": args.seed,
                "shol": shol}
    out = Path(args.out)
    runner: Any = None
    try:
        # the runner first: a cluster that cannot be reached must not truncate an earlier landings file
        runner = DaskRunner(args.cluster) if args.cluster else LocalRunner(args.workers or os.cpu_count() or 1)
        store = LandingStore(out, settings, resume=args.resume)
    except SweepError as exc:
        if runner is not None:
            runner.close(cancel=True)
        print(f"deckland envelope: {exc}", file=sys.stderr)
        return 2
    log.info("%d cells (%d profiles x %s%d winds x %d sea states), %s on %d %s (%s cores)", len(plans),
             len(profiles), f"{len(directions)} directions x " if shol else "", len(winds), len(seas),
             f"batches of {n_seeds} up to {max_seeds} landings" if args.sequential else f"{n_seeds} landings each",
             runner.workers, f"workers on {args.cluster}" if args.cluster else "worker processes",
             "compiled" if compiled else "pure Python")
    progress = _progress(args.no_progress)
    t0 = time.monotonic()
    try:
        res = run_sweep(plans, runner, store, seeds=n_seeds, sequential=args.sequential, max_seeds=max_seeds,
                        target=args.target, confidence=args.confidence, deck_radius_m=deck_radius, fn=fly_task,
                        max_landings=args.max_landings, progress=progress)
    finally:
        store.close()
        if progress is not None:
            progress.close()
    wall = time.monotonic() - t0
    cells = [cell_stats(rs, deck_radius_m=deck_radius, target=args.target, confidence=args.confidence)
             for _key, rs in sorted(res.results.items(), key=lambda kv: _sort_key(kv[0]))]
    for c in cells:
        d = res.decisions.get(_cell_key_of(c))
        if d is not None:
            c.decision = d  # sequential: the decision at the batch boundary (same rule, same numbers)
    if not cells:
        print("no complete cells", file=sys.stderr)
        return 130 if res.interrupted else 1
    results = [r for rs in res.results.values() for r in rs]
    sim_seconds = sum(r.sim_seconds for r in results)
    meta = {"sim_seconds": sim_seconds, "wall_seconds": wall, "workers": res.workers,
            "real_time_factor": (res.new_sim_seconds / wall if res.new_landings and wall > 0 else None),
            "new_landings": res.new_landings, "resumed_landings": len(store.results) - res.new_landings,
            "cluster": args.cluster, "profiles": [p["name"] for p in profiles], "winds": winds, "sea_states": seas,
            "seeds": n_seeds, "sequential": args.sequential, "max_seeds": max_seeds if args.sequential else None,
            "base_seed": args.seed, "interrupted": res.interrupted, "wind_off_bow_deg": args.wind_off_bow,
            "ship_speed_mps": args.ship_speed}
    if shol:
        meta["directions"] = directions
        shol_info = _shol_summary(profiles, cells, seas, base_seed=args.seed)
    print_table(cells, shol=shol)
    verdicts = write_outputs(out, cells, results, meta, deck_radius, target=args.target, confidence=args.confidence,
                             shol=shol_info)
    if len(profiles) > 1:
        print_comparison(cells, [p["name"] for p in profiles])
    for v in verdicts.values():
        print(v)
    if shol_info is not None:
        print_shol(shol_info, target=args.target, confidence=args.confidence)
    print(f"{len(results)} landings in the cells ({res.new_landings} flown now), {sim_seconds:.0f} simulated s; "
          f"{wall:.1f} s wall on {res.workers} workers; outputs in {args.out}/")
    return 130 if res.interrupted else 0


def _progress(off: bool) -> Any:
    if off:
        return None
    from tqdm import tqdm

    return tqdm(total=0, unit="landing", file=sys.stderr, mininterval=0.5, dynamic_ncols=True)


def _sort_key(key: tuple) -> tuple:
    p, w, s, rel = key
    return (p, -1.0 if rel is None else rel, w, s)


def _cell_key_of(c: CellStats) -> tuple:
    if c.rel_wind_deg is None:
        return (c.profile, c.wind_mps, c.sea_state, None)
    return (c.profile, c.wind_over_deck_mps, c.sea_state, c.rel_wind_deg)


def _plans(profiles: list[dict[str, Any]], winds: list[float], seas: list[int], directions: list[float] | None, *,
           base_seed: int, deck_radius: float, timeout_s: float) -> list[Any]:
    """One CellPlan per (profile, [direction], wind, sea state); a cell's k-th landing has the same seed in every
    profile and (SHOL) every direction: the same sea and gusts, only the wind's direction differs."""
    from deckland.envelope_deck import true_wind
    from deckland.envelope_run import CellPlan

    plans = []
    for prof in profiles:
        for rel in (directions if directions is not None else [None]):
            for w in winds:
                for s in seas:
                    base = {"profile": prof, "sea_state": int(s), "deck_radius_m": deck_radius,
                            "timeout_s": timeout_s}
                    if rel is None:
                        base.update(wind_mps=float(w))
                    else:
                        ls = prof.get("lockstep", {})
                        heading = float(prof.get("sim", {}).get("ship_heading_deg", 0.0))
                        speed, frm = true_wind(rel, w, heading, float(ls.get("ship_speed_mps", 3.0)))
                        base.update(wind_mps=speed, wind_from_deg=frm, rel_wind_deg=float(rel),
                                    wind_over_deck_mps=float(w))

                    def spec(k: int, base: dict = base, w: float = w, s: int = s) -> dict:
                        return {**base, "seed": landing_seed(base_seed, w, s, k)}

                    plans.append(CellPlan(key=(prof["name"], float(w), int(s), rel), spec=spec))
    return plans


def shol_profile(profile: dict[str, Any], waves_from_bow_deg: float | None = None) -> dict[str, Any]:
    """The profile on the straight route, so the relative wind (from the bow) is defined for the whole landing
    (the heading stays the profile's ``[sim] ship_heading_deg``); optionally the waves from a bearing off the bow."""
    p = json.loads(json.dumps(profile))
    if waves_from_bow_deg is not None:
        sim = dict(p.get("sim", {}))
        sim["wave_from_deg"] = (float(sim.get("ship_heading_deg", 0.0)) + waves_from_bow_deg) % 360.0
        p["sim"] = sim
    ls = dict(p.get("lockstep", {}))
    if ls.get("route", "straight") != "straight":
        log.info("%s flies the straight route (a relative wind needs a constant heading)", p["name"])
    ls["route"] = "straight"
    p["lockstep"] = ls
    return p


def steered_profile(profile: dict[str, Any], wind_off_bow_deg: float) -> dict[str, Any]:
    """The profile with the ship steered for the recovery, as ships are (a chosen relative wind, a steady course):
    the straight route and ``[lockstep] wind_off_bow_deg``; the waves keep their bearing off the bow."""
    p = shol_profile(profile)
    p["lockstep"]["wind_off_bow_deg"] = float(wind_off_bow_deg) % 360.0
    return p


def with_ship_speed(profile: dict[str, Any], ship_speed_mps: float) -> dict[str, Any]:
    """The profile with the ship at ``ship_speed_mps`` (``[lockstep] ship_speed_mps``): the recovery's speed, which
    with the course sets the wind over the deck (and the waves' encounter frequency)."""
    p = dict(profile)
    p["lockstep"] = {**p.get("lockstep", {}), "ship_speed_mps": float(ship_speed_mps)}
    return p


def _shol_summary(profiles: list[dict[str, Any]], cells: list[CellStats], seas: list[int], *, base_seed: int
                  ) -> dict[str, Any]:
    """Per profile: the deck motion of each sea state and, per sea state and direction, the largest wind over the
    deck up to which every cell passes (proven) or none fails (not refuted)."""
    import msgspec

    from deckland.envelope_deck import deck_motion
    from deckland.envelope_plots import shol_limits
    from deckland.lockstep import validate_profile

    info: dict[str, Any] = {}
    for prof in profiles:
        built = validate_profile(prof)
        mine = [c for c in cells if c.profile == prof["name"]]
        motion = {}
        for s in seas:
            sp = msgspec.structs.replace(built.sim_base, sea_state=s, ship_speed_mps=built.lockstep.ship_speed_mps,
                                         route=built.lockstep.route)
            motion[str(s)] = deck_motion(sp, landing_seed(base_seed, 0.0, s, 0)).to_dict()
        info[prof["name"]] = {"deck_motion": motion, "limits": {
            str(s): shol_limits([c for c in mine if c.sea_state == s]) for s in seas}}
    return info


def print_shol(info: dict[str, Any], *, target: float, confidence: float) -> None:
    from deckland.envelope_deck import HEAVE_RATE_RMS_LIMIT_MPS, PITCH_RMS_LIMIT_DEG, ROLL_RMS_LIMIT_DEG

    for prof, d in info.items():
        for s, lim in d["limits"].items():
            m = d["deck_motion"][s]
            print(f"{prof} sea state {s}: deck (10 min) heave rate RMS {m['heave_rate_rms_mps']:.2f} m/s "
                  f"(limit {HEAVE_RATE_RMS_LIMIT_MPS:g}), max {m['heave_rate_max_mps']:.2f} m/s, roll RMS "
                  f"{m['roll_rms_deg']:.2f} deg (limit {ROLL_RMS_LIMIT_DEG:g}), pitch RMS {m['pitch_rms_deg']:.2f} "
                  f"deg (limit {PITCH_RMS_LIMIT_DEG:g}), heave peak-to-peak {m['heave_peak_to_peak_m']:.2f} m: "
                  f"{'within' if m['within_stanag_4154'] else 'OUTSIDE'} STANAG 4154")
            row = ", ".join(f"{float(k):g}: {_fmt(v['proven_mps'], '.0f').strip()}/"
                            f"{_fmt(v['not_refuted_mps'], '.0f').strip()}" for k, v in lim.items())
            print(f"  wind over deck limit per direction from the bow, deg: proven ({100 * target:g}% at "
                  f"{100 * confidence:g}%) / not refuted, m/s: {row}")


def print_comparison(cells: list[CellStats], names: list[str]) -> None:
    a, b = names[0], names[1]
    idx = {(c.profile, c.wind_mps, c.sea_state): c for c in cells}
    print(f"\ncomparison {b} / {a} (success rate ratio; min deck radius ratio)")
    for (p, w, s), ca in sorted(idx.items()):
        if p != a or (b, w, s) not in idx:
            continue
        cb = idx[(b, w, s)]
        sr = "inf" if ca.success_rate == 0 and cb.success_rate > 0 else (
            "-" if ca.success_rate == 0 else f"{cb.success_rate / ca.success_rate:.2f}")
        rr = ("-" if not (ca.min_deck_radius_m and cb.min_deck_radius_m)
              else f"{cb.min_deck_radius_m / ca.min_deck_radius_m:.2f}")
        print(f"  wind {w:5.1f} sea {s}: success {100 * ca.success_rate:5.1f}% -> {100 * cb.success_rate:5.1f}% "
              f"(x{sr}); min radius x{rr}")


if __name__ == "__main__":
    sys.exit(main())
