"""The fault campaign (deckland/lockstep_faults.py) as the README's table: every case, what the vehicle did, the
worst height, distance and time. Prints markdown; no assertions (tests/test_faults.py holds the limits).

    .venv/bin/python bench/fault_campaign.py [--wind 4] [--sea-state 3] [--seed 3]
"""

from __future__ import annotations

import argparse
import time

from deckland.envelope import load_profile
from deckland.lockstep_faults import CAMPAIGN, fly_fault, violations


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--wind", type=float, default=4.0)
    ap.add_argument("--sea-state", type=int, default=3)
    ap.add_argument("--seed", type=int, default=3)
    a = ap.parse_args()
    prof = load_profile("default")
    print(f"wind {a.wind:g} m/s, sea state {a.sea_state}, seed {a.seed}, profile default, lockstep\n")
    print("| fault | state | what the vehicle did | height at fault / lowest unhealthy (m) | farthest off the deck "
          "while low (m) | back at the small cylinder's top (s) | touchdown | verdict |")
    print("|---|---|---|---|---|---|---|---|")
    t0 = time.process_time()
    for f in CAMPAIGN:
        r, res = fly_fault(prof, f, wind_mps=a.wind, sea_state=a.sea_state, seed=a.seed)
        path = " -> ".join(dict.fromkeys(s[1] for s in r.states))
        what = f"{f.kind} {f.service}" + (f" {f.down_s:g} s" if f.kind != "kill" else "")
        h0 = f"{r.height_at_fault_m:.1f}" if r.height_at_fault_m is not None else "-"
        low = f"{r.min_height_unhealthy_m:.1f}" if r.min_height_unhealthy_m is not None else "-"
        back = f"{r.back_safe_s:.1f}" if r.back_safe_s is not None else "-"
        bad = violations(r)
        print(f"| {what} | {f.in_state} | {path} | {h0} / {low} | {r.max_distance_low_m:.1f} | {back} | "
              f"{r.contact_outcome or 'none'} | {'; '.join(bad) or 'safe'} |", flush=True)
    print(f"\n{len(CAMPAIGN)} cases, {time.process_time() - t0:.0f} s CPU")


if __name__ == "__main__":
    main()
