"""`deckland envelope` end to end (a tiny sweep in worker processes) and the lockstep against the zenoh SIL."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from deckland.envelope import load_profile
from deckland.lockstep import fly_landing

REPO = Path(__file__).resolve().parents[1]
CELL_FIELDS = ("profile", "wind_mps", "sea_state", "n", "success_rate", "min_deck_radius_m", "closing_speed_p99_mps",
               "time_to_land_p50_s", "outcomes")


def _envelope(out: Path, *extra: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deckland", "envelope", "--winds", "0,4", "--sea-states", "0,2",
                           "--seeds", "1", "--workers", "2", "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=timeout, cwd=REPO)


@pytest.mark.process
def test_tiny_sweep_writes_the_contract(tmp_path):
    out = tmp_path / "env"
    p = _envelope(out)
    assert p.returncode == 0, p.stderr[-3000:]
    doc = json.loads((out / "envelope.json").read_text())
    for k in ("sim_seconds", "wall_seconds", "workers"):
        assert k in doc
    assert doc["workers"] == 2 and doc["sim_seconds"] > 4 * 30.0 and doc["wall_seconds"] > 0
    cells = doc["cells"]
    assert {(c["wind_mps"], c["sea_state"]) for c in cells} == {(0.0, 0), (0.0, 2), (4.0, 0), (4.0, 2)}
    for c in cells:
        for k in CELL_FIELDS:
            assert k in c, k
        assert c["profile"] == "default" and c["n"] == 1 and sum(c["outcomes"].values()) == 1
    assert (out / "envelope.csv").is_file() and (out / "landings.csv").is_file()
    assert (out / "heatmap_default.png").stat().st_size > 1000
    assert "default: " in p.stdout and "of the time" in p.stdout
    # the same seeds give the same cells (the workers' order does not matter)
    out2 = tmp_path / "env2"
    assert _envelope(out2).returncode == 0
    cells2 = json.loads((out2 / "envelope.json").read_text())["cells"]
    assert cells2 == cells


@pytest.mark.process
def test_bad_profile_is_refused_before_flying(tmp_path):
    prof = tmp_path / "bad.toml"
    prof.write_text("[controller]\nkp_alt = -1.0\n")
    p = _envelope(tmp_path / "x", "--profile", str(prof), timeout=60.0)
    assert p.returncode != 0
    assert "kp_alt" in p.stderr and "refused" in p.stderr


@pytest.mark.process
@pytest.mark.slow
@pytest.mark.parametrize("seed, wind, wind_dir, sea", [(1, 4.0, 172.87, 2), (2, 0.0, 40.0, 4), (3, 8.0, 250.0, 4)])
def test_lockstep_agrees_with_the_zenoh_sil(tmp_path, seed, wind, wind_dir, sea):
    """The same landing flown by every service over zenoh in real time (`deckland sil`) and in lockstep.

    The SIL's processes tick at their own phases and zenoh adds ~1 ms: the worlds are the same (the seed) but the
    instants differ by tens of ms, so on a heaving deck the closing speed (which depends on the heave's phase at
    contact) agrees less well than the touchdown position (measured: 0.49 against 0.73 m/s at sea state 4, 8 m/s)."""
    land_after = 5.0

    def fly_sil(attempt: int) -> dict:
        report = tmp_path / f"sil{attempt}.json"
        cmd = [sys.executable, "-m", "deckland", "sil", "--headless", "--free-ports", "--quiet", "--no-record",
               "--land-after", str(land_after), "--until-landed", "--timeout", "200", "--seed", str(seed),
               "--wind", str(wind), "--wind-dir", str(wind_dir), "--sea-state", str(sea), "--report", str(report)]
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        try:
            _, err = proc.communicate(timeout=260)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        assert report.is_file(), err[-3000:]
        return json.loads(report.read_text())

    sil = fly_sil(1)
    if sil["outcome"] != "landed" and sil.get("sim_realtime", {}).get("resyncs", 0) > 0:
        # the real-time SIL lost real time (a starved machine: GNSS gaps the services rightly treat as stale data,
        # which the lockstep cannot have): not a sample of the same system; fly it once more
        sil = fly_sil(2)
    prof = load_profile("default")
    prof["lockstep"] = {**prof.get("lockstep", {}), "land_after_s": land_after}
    lock = fly_landing(prof, wind_mps=wind, sea_state=sea, seed=seed, wind_from_deg=wind_dir, timeout_s=200.0)
    assert lock.outcome == sil["outcome"], (lock, sil)
    if sil["touchdown_error_m"] is not None:
        assert abs(lock.touchdown_error_m - sil["touchdown_error_m"]) < 0.2, (lock, sil)
        if sea < 4:
            assert abs(lock.touchdown_rel_vz_mps - sil["touchdown_rel_vz_mps"]) < 0.35, (lock, sil)
        else:
            # on a rough deck the closing speed is the deck's heave rate at the instant of contact (up to ~1 m/s at
            # sea state 4): real-time jitter of a few tens of ms moves it by more than a calm deck's tolerance;
            # both must still be a landing's (the outcome above) and under the hard-landing limit
            assert max(lock.touchdown_rel_vz_mps, sil["touchdown_rel_vz_mps"]) < 1.0, (lock, sil)
        assert abs(lock.time_to_land_s - sil["time_to_land_s"]) < 5.0, (lock, sil)


@pytest.mark.process
def test_ctrl_c_keeps_the_finished_cells(tmp_path):
    import os
    import signal
    import threading
    import time

    out = tmp_path / "env"
    # nine cells: a compiled calm landing takes ~0.4 s, and tqdm redraws at most every 0.1 s (it may skip a count)
    proc = subprocess.Popen([sys.executable, "-m", "deckland", "envelope", "--winds", "0,1,2,3,4,5,6,7,8", "--sea-states", "0",
                             "--seeds", "1", "--workers", "1", "--out", str(out)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    seen = bytearray()

    def read() -> None:
        assert proc.stderr is not None
        while ch := proc.stderr.read(1):
            seen.extend(ch)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 120
        started = re.compile(rb"\b[1-6]/9\b")
        while not started.search(seen) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        assert started.search(seen), seen.decode(errors="replace")[-2000:]
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C does: the whole process group
        proc.wait(60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    reader.join(5)
    assert proc.returncode == 130, seen.decode(errors="replace")[-2000:]
    doc = json.loads((out / "envelope.json").read_text())
    assert doc["interrupted"] is True
    assert 1 <= len(doc["cells"]) < 9
    assert all(c["n"] == 1 for c in doc["cells"])
