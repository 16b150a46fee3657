"""A scripted landing flown by a real ArduCopter SITL (``deckland sil --autopilot ardupilot``): SITL's own control
code, EKF and land detector, with the sim as its JSON physics backend. Runs when ``DECKLAND_ARDUPILOT_SITL`` names
an ArduCopter SITL binary (build/sitl/bin/arducopter of an ArduPilot tree, see the README), skipped otherwise."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
from conftest import run_sil_headless

pytestmark = [pytest.mark.process, pytest.mark.slow]

SITL = os.environ.get("DECKLAND_ARDUPILOT_SITL", "")
SCENARIO = ["--seed", "1", "--wind", "4", "--wind-dir", "45", "--sea-state", "4"]


@pytest.mark.skipif(not SITL, reason="DECKLAND_ARDUPILOT_SITL is not set (path of an ArduCopter SITL binary; "
                                     "see the README, 'Real ArduPilot in the loop')")
def test_real_arducopter_sitl_lands_on_the_moving_deck(tmp_path: Path) -> None:
    if not (Path(SITL).is_file() and os.access(SITL, os.X_OK)):
        pytest.fail(f"DECKLAND_ARDUPILOT_SITL={SITL} is not an executable file")
    report = tmp_path / "report.json"
    log_dir = tmp_path / "logs"
    timeout_s = 400.0  # ArduPilot's EKF needs ~40 s on the deck before it arms
    rc, rep, out = run_sil_headless(["--autopilot", "ardupilot", "--ardupilot-sitl", SITL, "--land-after", "20",
                                     "--no-record", *SCENARIO], report, log_dir, timeout_s)
    logs = "\n".join(f"--- {f.name}\n{f.read_text()[-2000:]}" for f in sorted(log_dir.glob("*.log")))
    assert rep["outcome"] == "landed", f"{json.dumps(rep, indent=1)}\n{logs}"
    assert rc == 0
    assert rep["autopilot"] == "ardupilot" and rep["touchdown_error_m"] < 0.5 and rep["touchdown_rel_vz_mps"] < 1.0
    states = rep["fsm_states"]
    names = [s["state"] for s in states]
    first_hover = names.index("HOVER")
    # before its EKF is ready ArduCopter refuses to arm: the launcher's takeoff is retried until it arms
    assert set(names[:first_hover]) == {"IDLE", "TAKEOFF"} and names[first_hover - 1] == "TAKEOFF", names
    assert all("arm refused" in s["reason"] for s in states[:first_hover] if s["state"] == "IDLE" and s["reason"]
               != "start"), states[:first_hover]
    assert rep["takeoff_accepted_sim_time_s"] > 20.0, "ArduPilot's EKF needs its time on the deck"
    assert names[first_hover:] == ["HOVER", "DESCENT", "FINAL", "TOUCHDOWN", "LANDED"], names[first_hover:]
    # ArduPilot's land detector ended the landing: a plain disarm after on_ground, or its own disarm
    assert "force" not in states[-1]["reason"] and "not confirmed" not in states[-1]["reason"], states[-1]
    assert (log_dir / "ardupilot-sitl" / "deckland.parm").is_file()
    for s in rep["services"]:  # every process stopped, SITL too
        assert subprocess.run(["kill", "-0", str(s["pid"])], capture_output=True).returncode != 0, s
