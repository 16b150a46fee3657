"""Golden lockstep landings: the speed work on the cores and the lockstep glue must not change any result.

``tests/data/lockstep_golden.json`` holds a fully pinned profile (every parameter of every section written out, so a
change of a default elsewhere does not move it) and the results of three landings flown with it by the code of the
commit that wrote the file. A failure means the simulation or a core now computes something else: if that is
intended (a model or logic change, not an optimisation), regenerate the file and say so in the commit::

    .venv/bin/python tests/test_lockstep_golden.py --regen

Three landings, ~1.5 s of CPU."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from deckland.lockstep import fly_landing

GOLDEN = Path(__file__).parent / "data" / "lockstep_golden.json"
CASES = [(0.0, 0, 101), (4.0, 2, 202), (8.0, 6, 303)]  # (wind m/s, sea state, seed)
REL_TOL = 1e-6


def _pinned_profile() -> dict:
    import msgspec

    from deckland.envelope import load_profile
    from deckland.lockstep import SECTIONS, SIM_RESERVED, validate_profile

    b = validate_profile(load_profile("default"))
    prof: dict = {"name": "golden"}
    for name in SECTIONS:
        d = msgspec.structs.asdict(b.sim_base if name == "sim" else getattr(b, name))
        prof[name] = {k: v for k, v in d.items() if k not in SIM_RESERVED} if name == "sim" else d
    return prof


def _fly(profile: dict, wind: float, sea: int, seed: int) -> dict:
    return fly_landing(profile, wind_mps=wind, sea_state=sea, seed=seed).to_dict()


def _close(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=REL_TOL, abs_tol=1e-12)
    return a == b


@pytest.mark.parametrize("case", range(len(CASES)))
def test_landing_matches_golden(case):
    if not GOLDEN.is_file():
        pytest.fail(f"{GOLDEN} missing: run `python {Path(__file__).name} --regen`")
    data = json.loads(GOLDEN.read_text())
    want = data["results"][case]
    got = _fly(data["profile"], want["wind_mps"], want["sea_state"], want["seed"])
    bad = {k: (want[k], got[k]) for k in want if not _close(want[k], got[k])}
    assert not bad, f"landing {case} differs from the golden file (want, got): {bad}"


if __name__ == "__main__":
    if "--regen" not in sys.argv:
        sys.exit(f"usage: {sys.argv[0]} --regen")
    prof = _pinned_profile()
    results = [_fly(prof, w, s, seed) for w, s, seed in CASES]
    GOLDEN.write_text(json.dumps({"profile": prof, "results": results}, indent=1, sort_keys=True) + "\n")
    for r in results:
        print(r)
