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
        # the FINAL hold waits for a quiescent window of the heave: on a rough deck the jitter can give one of the
        # two the window the other lets pass (seed 3: lockstep 32.5 s, SIL 24.9 s), so up to a heave period apart
        assert abs(lock.time_to_land_s - sil["time_to_land_s"]) < (5.0 if sea < 4 else 10.0), (lock, sil)


@pytest.mark.process
def test_ctrl_c_keeps_the_finished_cells(tmp_path):
    import os
    import signal
    import threading
    import time

    out = tmp_path / "env"
    # eighteen cells: a compiled calm landing takes ~0.4 s, and tqdm redraws at most every 0.5 s (it may skip a
    # count); with nine, an idle machine had flown them all before the SIGINT arrived (exit 0)
    winds = ",".join(str(w) for w in range(18))
    proc = subprocess.Popen([sys.executable, "-m", "deckland", "envelope", "--winds", winds, "--sea-states", "0",
                             "--seeds", "1", "--workers", "1", "--out", str(out)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            # Ctrl-C as at a terminal: a test run started in the background by a shell without job
                            # control inherits SIGINT ignored, and Python then keeps it ignored
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen = bytearray()

    def read() -> None:
        assert proc.stderr is not None
        while ch := proc.stderr.read(1):
            seen.extend(ch)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 120
        started = re.compile(rb"\b[1-6]/18\b")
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
    assert 1 <= len(doc["cells"]) < 18
    assert all(c["n"] == 1 for c in doc["cells"])


def test_steered_profile_sets_the_recovery_course_and_leaves_the_original():
    from deckland.envelope import steered_profile

    base = load_profile("default")
    p = steered_profile(base, 180.0)
    assert p["lockstep"]["wind_off_bow_deg"] == 180.0 and p["lockstep"]["route"] == "straight"
    assert "wind_off_bow_deg" not in base.get("lockstep", {})  # the loaded profile is not changed
    assert steered_profile(base, 370.0)["lockstep"]["wind_off_bow_deg"] == pytest.approx(10.0)


@pytest.mark.process
def test_wind_off_bow_steers_every_landing(tmp_path):
    """--wind-off-bow 180: every landing's true wind blows from astern of the ship's heading (0), straight route."""
    out = tmp_path / "steer"
    p = subprocess.run([sys.executable, "-m", "deckland", "envelope", "--winds", "6", "--sea-states", "0",
                        "--seeds", "2", "--workers", "2", "--wind-off-bow", "180", "--ship-speed", "4.5",
                        "--no-progress", "--out", str(out)],
                       capture_output=True, text=True, timeout=300, cwd=REPO)
    assert p.returncode == 0, p.stderr[-3000:]
    rows = [json.loads(x) for x in (out / "landings.jsonl").read_text().splitlines()]
    header, landings = rows[0], [r["result"] for r in rows[1:]]
    prof = header["header"]["settings"]["profiles"][0]
    assert len(landings) == 2 and all(r["wind_from_deg"] == 180.0 for r in landings)
    assert prof["lockstep"]["route"] == "straight" and prof["lockstep"]["wind_off_bow_deg"] == 180.0
    assert prof["lockstep"]["ship_speed_mps"] == 4.5
    meta = json.loads((out / "envelope.json").read_text())
    assert meta["wind_off_bow_deg"] == 180.0 and meta["ship_speed_mps"] == 4.5


@pytest.mark.parametrize("extra", [["--wind-off-bow", "360"], ["--wind-off-bow", "-10"],
                                   ["--shol", "--wind-off-bow", "90"], ["--ship-speed", "-1"],
                                   ["--ship-speed", "16"]])
def test_bad_recovery_course_is_refused(extra, capsys):
    from deckland.envelope import main

    with pytest.raises(SystemExit) as exc:
        main(["--winds", "0", "--sea-states", "0", "--seeds", "1", *extra])
    assert exc.value.code == 2 and extra[-2] in capsys.readouterr().err


def test_ship_speed_sets_the_recovery_speed_the_ship_flies():
    """--ship-speed: the profile's [lockstep] ship_speed_mps, which the simulated ship runs at (the loaded profile is
    left as it was)."""
    from deckland.envelope import steered_profile, with_ship_speed
    from deckland.lockstep import fly_landing

    base = load_profile("default")
    p = with_ship_speed(steered_profile(base, 180.0), 5.0)
    assert p["lockstep"]["ship_speed_mps"] == 5.0 and p["lockstep"]["wind_off_bow_deg"] == 180.0
    assert "ship_speed_mps" not in base.get("lockstep", {})
    keep: list = []
    fly_landing(p, wind_mps=0.0, sea_state=0, seed=3, timeout_s=1.0, keep=keep)
    assert keep[0].world.ship.speed_mps == pytest.approx(5.0)


def test_the_default_profile_flies_the_vehicle_as_deckland_configures_it():
    """One vehicle configuration: the default profile's [sim], `deckland sil`'s emulation options and the
    deckland.parm written for real ArduCopter SITL (GUID_TIMEOUT 1 s, WPNAV_ACCEL_Z 250 cm/s^2)."""
    from deckland.services.sim.ardupilot_params import SPECS

    from deckland.sil import VEHICLE_PARAMS, deckland_sitl_params, vehicle_param_args

    sim = load_profile("default")["sim"]
    assert {k: sim[k] for k in VEHICLE_PARAMS} == VEHICLE_PARAMS
    parm = deckland_sitl_params(0.39)
    by_field = {s.field: s for s in SPECS if s.field}
    for field, value in VEHICLE_PARAMS.items():
        spec = by_field[field]
        assert parm[spec.name] == pytest.approx(value * spec.scale), spec.name
        assert f"{field}={value:g}" in vehicle_param_args()


def test_the_field_vehicles_parameter_file_is_the_one_sitl_gets():
    from deckland.sil import vehicle_ardupilot_params

    text = (REPO / "deploy" / "ardupilot" / "deckland-vehicle.parm").read_text()
    got = {k: float(v) for k, v in (ln.split() for ln in text.splitlines() if ln.strip() and not ln.startswith("#"))}
    assert got == {k: float(v) for k, v in vehicle_ardupilot_params().items()}
