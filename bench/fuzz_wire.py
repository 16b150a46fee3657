"""Larger fuzz run of the wire's untrusted inputs (the targets of tests/test_fuzz_wire.py, seeded, no hypothesis).

Prints per target how many mutated inputs were accepted, rejected and escaped (an exception out of the relay's
feed or the codec's decode, a lost good line, or an out-of-range message getting through). Escaped must be 0;
exit code 1 otherwise.

    .venv/bin/python bench/fuzz_wire.py [--relay N] [--codec N] [--seed S]
"""

from __future__ import annotations

import argparse
import collections
import logging
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import wirefuzz  # noqa: E402

log = logging.getLogger("fuzz_wire")


def run(name: str, target, n: int, seed: int) -> collections.Counter[str]:
    rnd = random.Random(f"{seed}:{name}")
    counts: collections.Counter[str] = collections.Counter()
    t0 = time.perf_counter()
    for _ in range(n):
        try:
            counts[target(rnd)] += 1
        except Exception:  # noqa: BLE001 - counting escapes is the point
            counts["escaped"] += 1
            if counts["escaped"] <= 3:
                log.exception("escaped in %s", name)
    dt = time.perf_counter() - t0
    print(f"{name:34s} {n:8d} {counts['accepted']:9d} {counts['rejected']:9d} {counts['escaped']:8d} "
          f"{n / dt:9.0f}")
    return counts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--relay", type=int, default=50_000, help="mutated lines per relay format")
    ap.add_argument("--codec", type=int, default=20_000, help="mutated payloads per schema")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    print(f"{'target':34s} {'inputs':>8s} {'accepted':>9s} {'rejected':>9s} {'escaped':>8s} {'per s':>9s}")
    total: collections.Counter[str] = collections.Counter()
    for fmt in ("llh", "xyz", "enu", "nmea"):
        total += run(f"relay {fmt}", lambda r, f=fmt: wirefuzz.relay_target(f, r), args.relay, args.seed)
    for cls in wirefuzz.SCHEMAS:
        total += run(f"codec {cls.__name__}", lambda r, c=cls: wirefuzz.codec_target(c, r), args.codec, args.seed)
    print(f"{'total':34s} {sum(total.values()):8d} {total['accepted']:9d} {total['rejected']:9d} "
          f"{total['escaped']:8d}")
    return 1 if total["escaped"] else 0


if __name__ == "__main__":
    sys.exit(main())
