"""The compiled cores (``make speedups``, deckland/speedups.py) compute exactly what the pure Python computes.

The golden landings (tests/test_lockstep_golden.py) are flown in a fresh process with the compiled cores and must give
the very results the pure modules give here (bit for bit, and within the golden file's tolerance). Skipped when the
cores are not built or are out of date (`make speedups`)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from test_lockstep_golden import GOLDEN, _close, _fly

from deckland import speedups

CHILD = """
import json, sys
from deckland import speedups
assert speedups.enable(), "compiled cores not enabled"
from deckland.lockstep import fly_landing
assert speedups.active(), "compiled cores not active"
cases = json.loads(sys.argv[1])
data = json.load(open(sys.argv[2]))
print(json.dumps([fly_landing(data["profile"], wind_mps=w, sea_state=s, seed=k).to_dict() for w, s, k in cases]))
"""


def test_check_reports_a_missing_or_current_build():
    files, why = speedups.check()
    assert (files is None) == bool(why)


def test_compiled_cores_give_identical_golden_results():
    files, why = speedups.check()
    if files is None:
        pytest.skip(f"compiled cores: {why}")
    data = json.loads(GOLDEN.read_text())
    cases = [(r["wind_mps"], r["sea_state"], r["seed"]) for r in data["results"]]
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(cases), str(GOLDEN)], capture_output=True,
                         text=True, timeout=240, check=False)
    assert out.returncode == 0, out.stderr
    compiled = json.loads(out.stdout.strip().splitlines()[-1])
    for want, got in zip(data["results"], compiled, strict=True):
        pure = _fly(data["profile"], want["wind_mps"], want["sea_state"], want["seed"])
        assert got == pure, {k: (pure[k], got[k]) for k in pure if pure[k] != got[k]}
        assert all(_close(want[k], got[k]) for k in want), "compiled result differs from the golden file"


def test_a_source_edited_after_the_build_means_pure_python(tmp_path, monkeypatch):
    man = {"python": sys.implementation.cache_tag, "library": "lib.so",
           "modules": {m: {"file": "x.so", "sha256": speedups._sha256(speedups.source_file(m))}
                       for m in speedups.MODULES}}
    man["modules"]["deckland.services.sim.world"]["sha256"] = "0" * 64  # world.py is not what was compiled
    (tmp_path / "manifest.json").write_text(json.dumps(man))
    monkeypatch.setattr(speedups, "BUILD_DIR", tmp_path)
    monkeypatch.setattr(speedups, "MANIFEST", tmp_path / "manifest.json")
    files, why = speedups.check()
    assert files is None and "deckland.services.sim.world" in why and "make speedups" in why
