"""Memory of the five airborne services started together, as PSS (shared pages split among the processes that map
them, so a library shared by the five is counted once in the sum), next to the airborne board's budget.

    .venv/bin/python bench/bench_footprint.py [--settle 20] [--samples 10] [--fly]

Starts `deckland sil --headless --free-ports --no-record` (router, sim, both rtk-relays, estimator, controller,
fsm, gateway), waits ``--settle`` seconds (``--fly``: takes off and hovers, the services then run their flight
paths), then reads ``/proc/<pid>/smaps_rollup`` of each airborne service ``--samples`` times, 1 s apart, and prints
its largest PSS, USS (private pages) and RSS, and the sums.

Caveat, what PSS on this machine says about the board: in the SIL the sim, the platform's rtk-relay and the router
also map libpython, libzenoh and numpy, and take their share of those pages; on the airborne board the router and
the recorder do. So the sum here is a little below what the same five would show on the board (the USS sum is the
floor: pages no other process maps); and armv7 is 32-bit, so pointers and Python objects are smaller there.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

log = logging.getLogger("bench_footprint")

AIRBORNE = ("rtk-relay:hexa1", "platform-estimator", "controller", "fsm", "mavlink-gateway")
#: the airborne BeagleBone Black: 512 MB RAM; the systemd units' MemoryMax add up to this (deckland graph units)
BOARD_RAM_MB = 512
TARGET_MB = 120.0


def children(pid: int) -> list[int]:
    out: list[int] = []
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(x) for x in (task / "children").read_text().split()]
            except (FileNotFoundError, ProcessLookupError, PermissionError):
                continue
            out += kids
            todo += kids
    return out


def service_name(pid: int) -> str | None:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except (FileNotFoundError, ProcessLookupError):
        return None
    if "run" not in argv or argv.index("run") + 1 >= len(argv):
        return None
    name = argv[argv.index("run") + 1]
    if name == "rtk-relay" and "--rover" in argv:
        name += ":" + argv[argv.index("--rover") + 1]
    return name


def memory_kb(pid: int) -> dict[str, int]:
    """Pss, Rss and USS (Private_Clean + Private_Dirty) in kB from smaps_rollup."""
    vals: dict[str, int] = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].endswith(":") and parts[1].isdigit():
            vals[parts[0][:-1]] = int(parts[1])
    return {"pss": vals.get("Pss", 0), "rss": vals.get("Rss", 0),
            "uss": vals.get("Private_Clean", 0) + vals.get("Private_Dirty", 0)}


def budget_mb() -> dict[str, int]:
    """The airborne instances' MemoryMax (systemd) from the service graph, by label (rtk-relay:{vehicle} -> hexa1)."""
    from deckland.shared import graph

    return {inst.label.replace("{vehicle}", "hexa1"): inst.memory_max_mb for inst in graph.INSTANCES
            if inst.placement == "air" and "field" in inst.targets}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--settle", type=float, default=20.0, help="seconds after start before sampling")
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--fly", action="store_true", help="take off and hover while sampling")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    tmp = Path(tempfile.mkdtemp(prefix="deckland-footprint-"))
    cmd = [sys.executable, "-m", "deckland", "sil", "--headless", "--free-ports", "--no-record", "--quiet",
           "--log-dir", str(tmp / "logs")]
    if args.fly:
        cmd += ["--land-after", "600", "--timeout", "900"]
    launcher = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    peak: dict[str, dict[str, int]] = {}
    try:
        time.sleep(args.settle)
        for _ in range(args.samples):
            for pid in children(launcher.pid):
                name = service_name(pid)
                if name not in AIRBORNE:
                    continue
                try:
                    m = memory_kb(pid)
                except (FileNotFoundError, ProcessLookupError):
                    continue
                cur = peak.setdefault(name, {"pss": 0, "rss": 0, "uss": 0})
                for k, v in m.items():
                    cur[k] = max(cur[k], v)
            time.sleep(1.0)
    finally:
        os.killpg(launcher.pid, signal.SIGINT)
        try:
            launcher.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(launcher.pid, signal.SIGKILL)
            launcher.wait(5)
    missing = [n for n in AIRBORNE if n not in peak]
    if missing:
        log.error("not running: %s (see %s)", ", ".join(missing), tmp / "logs")
        return 1
    limits = budget_mb()
    log.info("%-20s %8s %8s %8s %12s", "service", "PSS MB", "USS MB", "RSS MB", "MemoryMax MB")
    tot = {"pss": 0, "uss": 0, "rss": 0}
    for name in AIRBORNE:
        m = peak[name]
        for k in tot:
            tot[k] += m[k]
        lim = limits.get(name, 0)
        log.info("%-20s %8.1f %8.1f %8.1f %12s", name, m["pss"] / 1024, m["uss"] / 1024, m["rss"] / 1024, lim or "-")
    log.info("%-20s %8.1f %8.1f %8.1f %12d", "sum (five)", tot["pss"] / 1024, tot["uss"] / 1024, tot["rss"] / 1024,
             sum(limits.get(n, 0) for n in AIRBORNE))
    log.info("target <= %.0f MB PSS for the five on this machine: %s; the board has %d MB, the airborne units' "
             "MemoryMax add up to %d MB (router and recorder included)", TARGET_MB,
             "met" if tot["pss"] / 1024 <= TARGET_MB else "NOT met", BOARD_RAM_MB, sum(limits.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
