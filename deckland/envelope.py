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
import math
import multiprocessing as mp
import os
import signal
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

from deckland.envelope_stats import CellStats, LandingResult, cell_stats, verdict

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
    profile, wind, sea, seed, deck_radius, timeout_s = spec
    from deckland.lockstep import fly_landing

    res = fly_landing(profile, wind_mps=wind, sea_state=sea, seed=seed, deck_radius_m=deck_radius,
                      timeout_s=timeout_s)
    return res.to_dict()


def _init_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C


class Progress:
    def __init__(self, total: int, stream: Any = sys.stderr) -> None:
        self.total, self.done, self.t0, self.stream = total, 0, time.monotonic(), stream

    def step(self) -> None:
        self.done += 1
        el = time.monotonic() - self.t0
        eta = el / self.done * (self.total - self.done)
        width = 30
        fill = int(width * self.done / self.total)
        self.stream.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} "
                          f"{el:5.0f} s elapsed, ETA {eta:5.0f} s ")
        self.stream.flush()

    def close(self) -> None:
        self.stream.write("\n")


def write_outputs(out: Path, cells: list[CellStats], results: list[LandingResult], meta: dict[str, Any],
                  deck_radius: float) -> dict[str, str]:
    out.mkdir(parents=True, exist_ok=True)
    by_profile: dict[str, list[CellStats]] = {}
    for c in cells:
        by_profile.setdefault(c.profile, []).append(c)
    verdicts = {p: verdict(cs, deck_radius_m=deck_radius) for p, cs in by_profile.items()}
    doc = {**meta, "deck_radius_m": deck_radius, "verdicts": verdicts, "cells": [c.to_dict() for c in cells]}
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
        from deckland.envelope_plots import heatmaps

        heatmaps(out, by_profile, deck_radius)
    except ImportError as exc:
        log.warning("no heatmaps (%s): pip install -e '.[ground]'", exc)
    return verdicts


def print_table(cells: list[CellStats]) -> None:
    hdr = (f"{'profile':12s} {'wind':>5s} {'sea':>3s} {'n':>4s} {'success':>8s} {'min R m':>8s} {'vz p50':>7s} "
           f"{'vz p99':>7s} {'t p50':>6s} {'retry':>5s}  outcomes")
    print(hdr)
    for c in cells:
        def fmt(v: float | None, spec: str) -> str:
            return format(v, spec) if v is not None else format("-", f">{spec.split('.')[0]}")
        outs = " ".join(f"{k}={v}" for k, v in c.outcomes.items() if v)
        print(f"{c.profile:12s} {c.wind_mps:5.1f} {c.sea_state:3d} {c.n:4d} {100 * c.success_rate:7.1f}% "
              f"{fmt(c.min_deck_radius_m, '8.2f')} {fmt(c.closing_speed_p50_mps, '7.2f')} "
              f"{fmt(c.closing_speed_p99_mps, '7.2f')} {fmt(c.time_to_land_p50_s, '6.1f')} "
              f"{c.retries_per_landing:5.2f}  {outs}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="deckland envelope", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--winds", type=_floats, default=None, help="mean wind speeds, m/s (default 0,4,8,12,15)")
    p.add_argument("--sea-states", type=_ints, default=None, help="sea states 0-7 (default 0,2,4,6)")
    p.add_argument("--seeds", type=int, default=None, help="landings per cell (default 10)")
    p.add_argument("--seed", type=int, default=1, help="base seed")
    p.add_argument("--deck-radius", type=float, default=None, help="deck radius, m (default 1.5)")
    p.add_argument("--profile", default=None, help="profile name or .toml path (default: default)")
    p.add_argument("--compare", default=None, metavar="A,B", help="fly two (or more) profiles on identical weather")
    p.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    p.add_argument("--timeout", type=float, default=None, help="simulated seconds per landing before 'timeout'")
    p.add_argument("--grid", default=None, metavar="FILE", help="TOML with winds, sea_states, seeds, deck_radius, ...")
    p.add_argument("--out", default="envelope", help="output folder")
    return p


def main(argv: list[str] | None = None) -> int:
    from deckland.cli import setup_logging

    args = build_parser().parse_args(argv)
    setup_logging("info")
    grid: dict[str, Any] = {}
    if args.grid:
        with open(args.grid, "rb") as fh:
            grid = tomllib.load(fh)
    winds = args.winds or grid.get("winds") or [0.0, 4.0, 8.0, 12.0, 15.0]
    seas = args.sea_states or grid.get("sea_states") or [0, 2, 4, 6]
    n_seeds = args.seeds or grid.get("seeds") or 10
    deck_radius = args.deck_radius or grid.get("deck_radius") or 1.5
    timeout_s = args.timeout or grid.get("timeout") or 240.0
    bad = [s for s in seas if not 0 <= s <= 7]
    if bad or any(w < 0 or w > 30 for w in winds) or n_seeds < 1 or deck_radius <= 0:
        print("deckland envelope: sea states must be 0-7, winds 0-30 m/s, --seeds >= 1, --deck-radius > 0",
              file=sys.stderr)
        return 2
    names = (args.compare.split(",") if args.compare else [args.profile or grid.get("profile") or "default"])
    try:
        profiles = [load_profile(n.strip()) for n in names]
    except ValueError as exc:  # ProfileError: names the section and every refused value
        print(f"deckland envelope: {exc}", file=sys.stderr)
        return 2
    workers = args.workers or os.cpu_count() or 1
    tasks = [(prof, float(w), int(s), landing_seed(args.seed, w, s, k), deck_radius, timeout_s)
             for w in winds for s in seas for k in range(n_seeds) for prof in profiles]
    log.info("%d landings (%d profiles x %d winds x %d sea states x %d seeds) on %d workers",
             len(tasks), len(profiles), len(winds), len(seas), n_seeds, workers)
    results: list[LandingResult] = []
    progress = Progress(len(tasks))
    t0 = time.monotonic()
    interrupted = False
    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    pool = ctx.Pool(workers, initializer=_init_worker)
    try:
        for d in pool.imap_unordered(_task, tasks, chunksize=1):
            results.append(LandingResult(**d))
            progress.step()
        pool.close()
    except KeyboardInterrupt:
        interrupted = True
        log.warning("interrupted: keeping the finished cells")
        pool.terminate()
    finally:
        pool.join()
        progress.close()
    wall = time.monotonic() - t0
    # cells: only complete ones (all seeds finished)
    groups: dict[tuple[str, float, int], list[LandingResult]] = {}
    for r in results:
        groups.setdefault((r.profile, r.wind_mps, r.sea_state), []).append(r)
    cells = [cell_stats(sorted(rs, key=lambda r: r.seed), deck_radius_m=deck_radius)
             for key, rs in sorted(groups.items()) if len(rs) == n_seeds]
    if not cells:
        print("no complete cells", file=sys.stderr)
        return 130 if interrupted else 1
    sim_seconds = sum(r.sim_seconds for r in results)
    meta = {"sim_seconds": sim_seconds, "wall_seconds": wall, "workers": workers,
            "real_time_factor": sim_seconds / wall if wall > 0 else math.inf,
            "profiles": [p["name"] for p in profiles], "winds": winds, "sea_states": seas, "seeds": n_seeds,
            "base_seed": args.seed, "interrupted": interrupted}
    print_table(cells)
    verdicts = write_outputs(Path(args.out), cells, results, meta, deck_radius)
    if len(profiles) > 1:
        print_comparison(cells, [p["name"] for p in profiles])
    for v in verdicts.values():
        print(v)
    print(f"{len(results)} landings, {sim_seconds:.0f} simulated s in {wall:.1f} s wall on {workers} workers "
          f"({sim_seconds / max(wall, 1e-9):.0f}x real time); outputs in {args.out}/")
    return 130 if interrupted else 0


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
