"""Where a compiled landing's time goes: `perf` samples of lockstep landings, attributed to the cores' functions.

    .venv/bin/python bench/profile_envelope.py [--landings 4] [--rate 800] [--top 25]

``bench/bench_envelope.py``'s breakdown uses cProfile, which sees only interpreted functions: with the compiled cores
(``make speedups``) it is blind. This one records the landings with Linux ``perf`` (DWARF call graphs: mypyc's
functions are C symbols ``CPyDef_<module>___<Class>___<method>``) and prints, over the samples inside the lockstep's
run loop, the share of each kind of work (numpy, the Lua interpreter, msgspec, interpreted Python frames) and the
functions by their own time (with the interpreter's helpers they call, e.g. attribute lookups and float boxing) and
inclusive time. Figures only; it needs ``perf`` (Debian: linux-perf) and permission to sample
(kernel.perf_event_paranoid <= 2) and exits 2 without them.
"""

from __future__ import annotations

import argparse
import collections
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

RUN_LOOP = "Lockstep___run"
#: a kind of work: a sample counts for the first kind whose library is anywhere on its stack
KINDS = (("Lua (lupa + interpreter)", ("lua",)), ("numpy / OpenBLAS", ("_multiarray_umath", "openblas", "_umath_linalg")),
         ("msgspec", ("msgspec/_core",)))

CHILD = """
import sys
from deckland import speedups
if not speedups.enable():
    sys.exit("compiled cores not built from the current source: make speedups")
from deckland.envelope import load_profile
from deckland.lockstep import fly_landing
prof = load_profile("default")
for k in range({n}):
    fly_landing(prof, wind_mps=8.0, sea_state=4 + k % 3, seed=1 + k)
"""


def _frames(stack: str) -> list[tuple[str, str]]:
    """(symbol, library) of each frame of one `perf script -F ip,sym,dso` sample, innermost first."""
    out = []
    for line in stack.strip().splitlines():
        parts = line.split(None, 2)
        if len(parts) == 3:
            out.append((parts[1].replace("CPyPy_", "CPyDef_"), parts[2]))
    return out


def attribute(samples: list[str]) -> tuple[int, collections.Counter, collections.Counter, collections.Counter]:
    """Samples inside the run loop; by kind, by own function, by inclusive function."""
    kinds: collections.Counter = collections.Counter()
    own: collections.Counter = collections.Counter()
    incl: collections.Counter = collections.Counter()
    n = 0
    for stack in samples:
        frames = _frames(stack)
        if not any(RUN_LOOP in sym for sym, _ in frames):
            continue
        n += 1
        libs = " ".join(lib for _, lib in frames)
        kinds[next((k for k, keys in KINDS if any(key in libs for key in keys)), "compiled cores, CPython runtime")] += 1
        for sym, _ in frames:  # the innermost compiled function, or an interpreted frame
            if sym.startswith("CPyDef_") or sym == "_PyEval_EvalFrameDefault":
                own["(interpreted Python)" if sym == "_PyEval_EvalFrameDefault" else sym[7:]] += 1
                break
        for sym in {s for s, _ in frames if s.startswith("CPyDef_")}:
            incl[sym[7:]] += 1
    return n, kinds, own, incl


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--landings", type=int, default=4)
    ap.add_argument("--rate", type=int, default=800, help="samples per second")
    ap.add_argument("--top", type=int, default=25)
    a = ap.parse_args()
    if shutil.which("perf") is None:
        print("profile_envelope: needs Linux perf (Debian: apt install linux-perf)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="deckland-perf-") as tmp:
        data = Path(tmp, "perf.data")
        rec = subprocess.run(["perf", "record", "-q", "-F", str(a.rate), "--call-graph", "dwarf,16384", "-o",
                              str(data), sys.executable, "-c", CHILD.format(n=a.landings)],
                             capture_output=True, text=True)
        if rec.returncode != 0:
            print(f"profile_envelope: perf record failed ({rec.stderr.strip()[-300:]})", file=sys.stderr)
            return 2
        script = subprocess.run(["perf", "script", "-i", str(data), "-F", "ip,sym,dso"], capture_output=True,
                                text=True, errors="replace")
    n, kinds, own, incl = attribute(script.stdout.split("\n\n"))
    if n == 0:
        print("profile_envelope: no sample inside the lockstep's run loop (were the cores compiled?)", file=sys.stderr)
        return 2
    print(f"{a.landings} landings (wind 8 m/s, sea states 4-6), {n} samples in the run loop "
          f"({os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f})")
    print("by kind (a sample counts once, for the first library on its stack):")
    for k, v in kinds.most_common():
        print(f"  {100 * v / n:5.1f} %  {k}")
    print("by function, own time (with the interpreter's helpers it calls):")
    for k, v in own.most_common(a.top):
        print(f"  {100 * v / n:5.1f} %  {k}")
    print("by function, inclusive:")
    for k, v in incl.most_common(a.top):
        print(f"  {100 * v / n:5.1f} %  {k}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
