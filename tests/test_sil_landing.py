"""Process level: `deckland sil --headless` flies a whole landing through the separate services."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.process, pytest.mark.slow]


def _run_sil(tmp_path, *extra: str, timeout_s: float = 300.0) -> tuple[int, dict, str]:
    report = tmp_path / "report.json"
    cmd = [sys.executable, "-m", "deckland", "sil", "--headless", "--free-ports", "--land-after", "20",
           "--until-landed", "--timeout", str(timeout_s), "--report", str(report), "--log-dir", str(tmp_path / "logs"),
           "--quiet", *extra]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=timeout_s + 60)
    except subprocess.TimeoutExpired:
        import os
        import signal

        os.killpg(p.pid, signal.SIGINT)
        out, _ = p.communicate(timeout=30)
        pytest.fail(f"deckland sil did not exit by itself:\n{out[-4000:]}")
    assert report.exists(), f"no report written:\n{out[-4000:]}"
    return p.returncode, json.loads(report.read_text()), out


def test_sil_lands_in_wind_and_waves(tmp_path):
    rc, rep, out = _run_sil(tmp_path, "--seed", "1", "--wind", "4", "--wind-dir", "45", "--sea-state", "4")
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted((tmp_path / "logs").glob("*.log")))
    assert rep["outcome"] == "landed", f"report: {json.dumps(rep, indent=1)}\n{out[-3000:]}\n{logs}"
    assert rc == 0
    assert rep["touchdown_error_m"] < 0.5, rep
    assert rep["touchdown_rel_vz_mps"] < 1.0, rep
    assert rep["deck_radius_m"] == pytest.approx(1.5)
    assert rep["time_to_land_s"] > 0
    assert (rep["wind_mps"], rep["sea_state"], rep["seed"]) == (4.0, 4, 1)
    names = {s["name"] for s in rep["services"]}
    assert {"sim", "platform-estimator", "controller", "fsm", "mavlink-gateway", "rtk-relay:platform"} <= names
    assert all(isinstance(s["pid"], int) for s in rep["services"])
    # no process left behind
    for s in rep["services"]:
        assert subprocess.run(["kill", "-0", str(s["pid"])], capture_output=True).returncode != 0, s
