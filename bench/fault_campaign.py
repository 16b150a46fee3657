"""The fault campaign (deckland/lockstep_faults.py) as the README's table: every case, what the vehicle did, the
worst height, distance and time. Prints markdown; no assertions (tests/test_faults.py holds the limits).

    .venv/bin/python bench/fault_campaign.py [--wind 4] [--sea-state 3] [--seed 3]

``--seeds A-B`` flies the campaign (or the cases of ``--states``) on every seed from A to B and prints, instead of
the table, how many cases broke a rule and how far the vehicle sank below its height at the fault (one seed puts
each fault at one phase of the deck's heave; at sea state 5 the phase decides most of it). ``--fsm key=value``
(repeatable) sets an fsm parameter on the default profile, ``--set table.key=value`` one of any table (``sim``,
``controller``, ...), to compare a rule with and without:

    .venv/bin/python bench/fault_campaign.py --sea-state 5 --wind 8 --seeds 1-40 --states FINAL
    .venv/bin/python bench/fault_campaign.py --sea-state 5 --wind 8 --seeds 1-40 --states FINAL \\
        --fsm descent_rate_mps=1.0 --fsm final_descent_rate_mps=0.3 --fsm descent_brake_mps2=0
    .venv/bin/python bench/fault_campaign.py --sea-state 5 --wind 8 --seeds 1-40 --states TOUCHDOWN \
        --set sim.scr_enable=0 --set controller.failsafe_climb_mps=0 --fsm failsafe_heave_sigmas=0
"""

from __future__ import annotations

import argparse
import collections
import copy
import statistics
import sys
import time
import tomllib
from typing import Any

from deckland.envelope import load_profile
from deckland.lockstep_faults import CAMPAIGN, Fault, FaultReport, fly_fault, violations


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def _fsm_overrides(pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for kv in pairs:
        key, sep, value = kv.partition("=")
        if not sep:
            raise SystemExit(f"--fsm wants key=value, got {kv!r}")
        try:  # a TOML value, as a profile's [fsm] table takes it (1.0, true, "ABORT"); bare text as a string
            out[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = value
    return out


def _apply_sets(prof: dict[str, Any], pairs: list[str]) -> None:
    for kv in pairs:
        table, dot, rest = kv.partition(".")
        if not dot or "=" not in rest:
            raise SystemExit(f"--set wants table.key=value, got {kv!r}")
        prof.setdefault(table, {}).update(_fsm_overrides([rest]))


def _table(prof: dict[str, Any], cases: list[Fault], a: argparse.Namespace) -> None:
    print(f"wind {a.wind:g} m/s, sea state {a.sea_state}, seed {a.seed}, profile default, lockstep\n")
    print("| fault | state | what the vehicle did | height at fault / lowest unhealthy (m) | farthest off the deck "
          "while low (m) | back at the small cylinder's top (s) | touchdown | verdict |")
    print("|---|---|---|---|---|---|---|---|")
    t0 = time.process_time()
    for f in cases:
        r, _res = fly_fault(prof, f, wind_mps=a.wind, sea_state=a.sea_state, seed=a.seed)
        path = " -> ".join(dict.fromkeys(s[1] for s in r.states))
        what = f"{f.kind} {f.service}" + (f" {f.down_s:g} s" if f.kind != "kill" else "")
        h0 = f"{r.height_at_fault_m:.1f}" if r.height_at_fault_m is not None else "-"
        low = f"{r.min_height_unhealthy_m:.1f}" if r.min_height_unhealthy_m is not None else "-"
        back = f"{r.back_safe_s:.1f}" if r.back_safe_s is not None else "-"
        bad = violations(r)
        print(f"| {what} | {f.in_state} | {path} | {h0} / {low} | {r.max_distance_low_m:.1f} | {back} | "
              f"{r.contact_outcome or 'none'} | {'; '.join(bad) or 'safe'} |", flush=True)
    print(f"\n{len(cases)} cases, {time.process_time() - t0:.0f} s CPU")


def _over_seeds(prof: dict[str, Any], cases: list[Fault], seeds: list[int], a: argparse.Namespace) -> None:
    t0 = time.process_time()
    reports: list[FaultReport] = []
    broken = 0
    by_case: collections.Counter[str] = collections.Counter()
    for seed in seeds:
        for f in cases:
            r, _res = fly_fault(prof, f, wind_mps=a.wind, sea_state=a.sea_state, seed=seed)
            reports.append(r)
            if violations(r):
                broken += 1
                by_case[f"{f.kind} {f.service}" + (f" {f.down_s:g} s" if f.kind != "kill" else "")] += 1
    lows = sorted(r.min_height_unhealthy_m for r in reports if r.min_height_unhealthy_m is not None)
    sinks = sorted(r.height_at_fault_m - r.min_height_unhealthy_m for r in reports
                   if r.height_at_fault_m is not None and r.min_height_unhealthy_m is not None)
    touch = sum(1 for r in reports if r.contact_outcome not in (None, "landed"))
    print(f"wind {a.wind:g} m/s, sea state {a.sea_state}, seeds {seeds[0]}-{seeds[-1]}, {len(cases)} cases each, "
          f"overrides {[*a.fsm, *a.set] or 'none'}")
    print(f"  {len(reports)} cases: {broken} broke a rule, {touch} touched down off the deck or hard")
    if by_case:
        print("  broke a rule, by fault: " + ", ".join(f"{k} {n}" for k, n in by_case.most_common()))
    if lows and sinks:
        print(f"  lowest height on unhealthy data: min {lows[0]:.2f} m, 5th percentile {lows[len(lows) // 20]:.2f} m, "
              f"median {statistics.median(lows):.2f} m")
        print(f"  sank below the height at the fault: median {statistics.median(sinks):.2f} m, 95th percentile "
              f"{sinks[int(0.95 * (len(sinks) - 1))]:.2f} m, max {sinks[-1]:.2f} m")
    print(f"  {time.process_time() - t0:.0f} s CPU")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--wind", type=float, default=4.0)
    ap.add_argument("--sea-state", type=int, default=3)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--seeds", default=None, help="A-B: every seed from A to B, a summary instead of the table")
    ap.add_argument("--states", default=None, help="only the cases in these states (comma-separated, e.g. FINAL)")
    ap.add_argument("--fsm", action="append", default=[], help="key=value: an fsm parameter (repeatable)")
    ap.add_argument("--set", action="append", default=[], help="table.key=value: any profile table's (repeatable)")
    a = ap.parse_args()
    prof = copy.deepcopy(load_profile("default"))
    prof.setdefault("fsm", {}).update(_fsm_overrides(a.fsm))
    _apply_sets(prof, a.set)
    states = set(a.states.split(",")) if a.states else None
    cases = [f for f in CAMPAIGN if states is None or f.in_state in states]
    if not cases:
        print(f"no campaign case in {a.states}", file=sys.stderr)
        return 2
    if a.seeds:
        _over_seeds(prof, cases, _seeds(a.seeds), a)
    else:
        _table(prof, cases, a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
