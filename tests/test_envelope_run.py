"""Sweep scheduling: sequential decisions independent of completion order, resume after an interruption, and the
same cells on a Dask cluster of two worker processes as on the local pool."""

from __future__ import annotations

import json
import queue
import random
import subprocess
import sys
from pathlib import Path

import pytest

from deckland.envelope_run import CellPlan, LandingStore, SweepError, run_sweep

REPO = Path(__file__).resolve().parents[1]


def _synthetic(spec: dict) -> dict:
    """A landing whose outcome is a function of its seed: cell 'bad' fails every 4th, 'rare' only its 7th."""
    k = spec["seed"]
    fail = {"good": False, "bad": k % 4 == 3, "rare": k == 6}[spec["cell"]]
    return dict(profile="p", wind_mps=float(spec["wind"]), sea_state=0, seed=k, wind_from_deg=0.0,
                outcome="hard_landing" if fail else "landed", touchdown_error_m=0.1, touchdown_rel_vz_mps=0.3,
                time_to_land_s=20.0, sim_seconds=60.0)


class ShuffledRunner:
    """Runs the landings in-process and hands them back in a random order among all outstanding ones (another
    scheduling of the workers)."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.done = self
        self.workers = 1
        self._ready: list = []

    def submit(self, fn, spec, tag) -> None:
        self._ready.append((tag, fn(spec)))

    def get(self, timeout: float) -> tuple:
        if not self._ready:
            raise queue.Empty
        return self._ready.pop(self.rng.randrange(len(self._ready)))

    def close(self, *, cancel: bool) -> None:
        pass


def _plans() -> list[CellPlan]:
    plans = []
    for i, name in enumerate(("good", "bad", "rare")):
        plans.append(CellPlan(key=("p", float(i), 0, None),
                              spec=lambda k, name=name, i=i: {"cell": name, "wind": i, "seed": k}))
    return plans


def _sweep(tmp: Path, runner, **kw):
    store = LandingStore(tmp, {"x": 1}, resume=kw.pop("resume", False))
    try:
        return run_sweep(_plans(), runner, store, fn=_synthetic, deck_radius_m=1.5, **kw), store
    finally:
        store.close()


@pytest.mark.parametrize("order_seed", [0, 1, 2])
def test_sequential_decisions_do_not_depend_on_completion_order(tmp_path, order_seed):
    rule = dict(seeds=10, sequential=True, max_seeds=30, target=0.9, confidence=0.95)
    res, _ = _sweep(tmp_path / str(order_seed), ShuffledRunner(order_seed), **rule)
    # 'good': 29 needed for 90 % at 95 % without a failure -> passes at the 30 boundary; 'bad' (every 4th fails):
    # 8/10 -> upper bound 96 %, open; 15/20 -> 89.6 % < 90 %: fails at 20; 'rare' (one failure; needs 46) undecided
    got = {k[1]: (v, len(res.results[k])) for k, v in res.decisions.items()}
    assert got == {0.0: ("pass", 30), 1.0: ("fail", 20), 2.0: ("undecided", 30)}


def test_resume_continues_where_it_stopped(tmp_path):
    rule = dict(seeds=10, sequential=True, max_seeds=30, target=0.9, confidence=0.95)
    full, _ = _sweep(tmp_path / "full", ShuffledRunner(0), **rule)
    part, store = _sweep(tmp_path / "part", ShuffledRunner(1), max_landings=17, **rule)
    assert part.interrupted and part.new_landings == 17
    lines = (tmp_path / "part" / "landings.jsonl").read_text().splitlines()
    assert len(lines) == 1 + 17
    # a torn last line (killed mid-write) is dropped
    with (tmp_path / "part" / "landings.jsonl").open("a") as fh:
        fh.write('{"cell": ["p", 0.0, 0, null], "k": 2')
    rest, _ = _sweep(tmp_path / "part", ShuffledRunner(2), resume=True, **rule)
    assert not rest.interrupted and rest.new_landings == 80 - 17
    assert rest.decisions == full.decisions
    assert {k: [r.to_dict() for r in v] for k, v in rest.results.items()} == \
        {k: [r.to_dict() for r in v] for k, v in full.results.items()}


def test_resume_refuses_other_settings(tmp_path):
    LandingStore(tmp_path, {"deck_radius_m": 1.5}, resume=False).close()
    with pytest.raises(SweepError, match="other settings"):
        LandingStore(tmp_path, {"deck_radius_m": 2.0}, resume=True)


# ------------------------------------------------------------------------------------------------ real landings
def _envelope(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deckland", "envelope", "--winds", "0,4", "--sea-states", "2",
                           "--seeds", "2", "--no-progress", "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=300, cwd=REPO)


def _cells(out: Path) -> list[dict]:
    return json.loads((out / "envelope.json").read_text())["cells"]


@pytest.mark.process
@pytest.mark.slow
def test_interrupted_sweep_resumes_to_the_same_cells(tmp_path):
    ref = _envelope(tmp_path / "ref", "--workers", "1")
    assert ref.returncode == 0, ref.stderr[-3000:]
    p = _envelope(tmp_path / "cut", "--workers", "1", "--max-landings", "3")
    assert p.returncode == 130, p.stderr[-3000:]
    assert len((tmp_path / "cut" / "landings.jsonl").read_text().splitlines()) == 1 + 3
    r = _envelope(tmp_path / "cut", "--workers", "2", "--resume")
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((tmp_path / "cut" / "envelope.json").read_text())
    assert doc["new_landings"] == 1 and doc["resumed_landings"] == 3
    assert _cells(tmp_path / "cut") == _cells(tmp_path / "ref")
    # resuming with another deck radius would mix landings of two settings: refused
    bad = _envelope(tmp_path / "cut", "--workers", "1", "--resume", "--deck-radius", "2.0")
    assert bad.returncode == 2 and "other settings" in bad.stderr


@pytest.mark.process
@pytest.mark.slow
def test_cluster_gives_the_local_pool_cells(tmp_path):
    from distributed import LocalCluster

    local = _envelope(tmp_path / "local", "--workers", "1")
    assert local.returncode == 0, local.stderr[-3000:]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = _envelope(tmp_path / "dask", "--cluster", cluster.scheduler_address)
    assert dask.returncode == 0, dask.stderr[-3000:]
    doc = json.loads((tmp_path / "dask" / "envelope.json").read_text())
    assert doc["workers"] == 2 and doc["cluster"] == cluster.scheduler_address
    assert _cells(tmp_path / "dask") == _cells(tmp_path / "local")


@pytest.mark.parametrize("extra, message", [
    (("--seeds", "0"), "--seeds must be >= 1"),
    (("--workers", "0"), "--workers must be >= 1"),
    (("--grid", "no-such-grid.toml"), "no such file"),
    (("--target", "1.5"), "--target"),
    (("--max-seeds", "20"), "needs --sequential"),
    (("--sequential", "--seeds", "10", "--max-seeds", "5"), "must be >= --seeds"),
    (("--cluster", "tcp://127.0.0.1:1", "--seeds", "1"), "cannot reach the scheduler"),
])
def test_bad_options_exit_2(tmp_path, extra, message):
    p = subprocess.run([sys.executable, "-m", "deckland", "envelope", "--out", str(tmp_path / "x"), *extra],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert p.returncode == 2, (p.stdout + p.stderr)[-2000:]
    assert message in p.stderr
