"""Speed of `deckland envelope`: simulated seconds per wall second of a small sweep on N worker processes, CPU per
landing, and where one landing's time goes (cProfile, by core; for the compiled cores: bench/profile_envelope.py).

    .venv/bin/python bench/bench_envelope.py [--workers 2] [--winds 0,8] [--sea-states 0,4] [--seeds 2]
                                             [--profile default] [--physics-rate 100] [--pure]

Prints figures only (no assertions). The machine may be shared: read the CPU-based figure (simulated seconds per CPU
second) next to the wall-clock one. The compiled cores (``make speedups``, :mod:`deckland.speedups`) are used when
built from the current source, as ``deckland envelope`` uses them; ``--pure`` measures the pure Python.
"""

from __future__ import annotations

import argparse
import cProfile
import multiprocessing as mp
import os
import pstats
import sys
import time

from deckland import speedups
from deckland.envelope import _task, landing_seed, load_profile

#: part -> (file, function) whose cumulative time is that part's
PARTS = {
    "physics (World.step)": ("world.py", "step"),
    "GNSS model + rtk-relay parser": ("lockstep_core.py", "_gnss"),
    "estimator": ("lockstep_core.py", "_tick_estimator"),
    "fsm": ("lockstep_core.py", "_tick_fsm"),
    "controller": ("lockstep_core.py", "_tick_controller"),
    "gateway": ("lockstep_core.py", "_tick_gateway"),
    "odometry": ("lockstep_core.py", "_odometry"),
}


def breakdown(profile: dict, wind: float, sea: int, seed: int) -> None:
    from deckland.lockstep import fly_landing

    pr = cProfile.Profile()
    pr.enable()
    res = fly_landing(profile, wind_mps=wind, sea_state=sea, seed=seed)
    pr.disable()
    st = pstats.Stats(pr)
    total = 0.0
    found: dict[str, float] = {}
    for (fname, _line, func), (_cc, _nc, _tt, ct, _callers) in st.stats.items():  # type: ignore[attr-defined]
        if func == "fly_landing" and fname.endswith("lockstep.py"):
            total = ct
        for part, (file, f) in PARTS.items():
            if func == f and fname.endswith(file):
                found[part] = found.get(part, 0.0) + ct
    if speedups.active():
        print("\n(compiled cores: cProfile sees only the pure modules' functions; --pure for the pure Python's "
              "breakdown, bench/profile_envelope.py for the compiled cores)")
    print(f"\none landing under cProfile (wind {wind:g}, sea {sea}, seed {seed}: {res.outcome}, "
          f"{res.sim_seconds:.0f} simulated s, {total:.2f} s profiled):")
    for part, ct in sorted(found.items(), key=lambda kv: -kv[1]):
        print(f"  {part:32s} {ct:6.2f} s  {100 * ct / max(total, 1e-9):5.1f} %")
    rest = total - sum(found.values())
    print(f"  {'operator script, loop':32s} {rest:6.2f} s  {100 * rest / max(total, 1e-9):5.1f} %")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--winds", default="0,8")
    ap.add_argument("--sea-states", default="0,4")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--profile", default="default")
    ap.add_argument("--physics-rate", type=float, default=None, help="override [lockstep] physics_rate_hz")
    ap.add_argument("--no-breakdown", action="store_true")
    ap.add_argument("--pure", action="store_true", help="the pure Python cores even when compiled ones are built")
    a = ap.parse_args()
    if not a.pure:
        speedups.enable()
    else:
        speedups.pure()  # the workers (_task) stay pure too
    prof = load_profile(a.profile)
    if a.physics_rate is not None:
        prof["lockstep"] = {**prof.get("lockstep", {}), "physics_rate_hz": a.physics_rate}
    winds = [float(w) for w in a.winds.split(",")]
    seas = [int(s) for s in a.sea_states.split(",")]
    tasks = [(prof, w, s, landing_seed(1, w, s, k), 1.5, 240.0) for w in winds for s in seas for k in range(a.seeds)]
    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    t0, c0 = time.monotonic(), os.times()
    with ctx.Pool(a.workers) as pool:
        results = pool.map(_task, tasks, chunksize=1)
    wall, c1 = time.monotonic() - t0, os.times()
    cpu = (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)
    sim = sum(r["sim_seconds"] for r in results)
    outcomes: dict[str, int] = {}
    for r in results:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    rate = prof.get("lockstep", {}).get("physics_rate_hz", "default")
    cores = "compiled" if speedups.active() else "pure Python"
    print(f"profile {a.profile} (physics {rate} Hz, {cores} cores): {len(tasks)} landings on {a.workers} worker "
          f"processes ({os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f})")
    print(f"  {sim:.0f} simulated s in {wall:.1f} s wall: {sim / wall:.0f} simulated s per wall s "
          f"({sim / wall / a.workers:.0f} per worker)")
    print(f"  {cpu:.1f} s CPU in the workers: {sim / max(cpu, 1e-9):.0f} simulated s per CPU s; "
          f"{cpu / len(tasks):.2f} s CPU and {sim / len(tasks):.0f} simulated s per landing")
    print(f"  outcomes: {outcomes}")
    print(f"  -> a 500-landing sweep: ~{500 * cpu / len(tasks) / a.workers:.0f} s on {a.workers} free cores")
    if not a.no_breakdown:
        breakdown(prof, winds[-1], seas[-1], tasks[-1][3])
    return 0


if __name__ == "__main__":
    sys.exit(main())
