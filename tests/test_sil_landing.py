"""Process level: `deckland sil --headless` flies a whole landing through the separate services, and records it.

One SIL run (module fixture) serves every test here: the landing itself (issue: SIL core), and the MCAP log the
recorder wrote during it (issue: mission logs): both mcap readers read it completely, its schemas follow Foxglove's
JSON Schema rules, its report agrees with the SIL's report.json, and a replay of it drives the platform estimator
to the same output as live.
"""

from __future__ import annotations

import io
import json
import subprocess
import threading
import time
from pathlib import Path

import pytest
from conftest import Procs, free_port, run_sil_headless, wait_for
from deckland.shared import keys
from deckland.shared.codec import decode
from deckland.shared.graph import schema_for_key
from deckland.shared.messages import DeckState

pytestmark = [pytest.mark.process, pytest.mark.slow]

SCENARIO = ["--seed", "1", "--wind", "4", "--wind-dir", "45", "--sea-state", "4"]


class SilRun:
    def __init__(self, rc: int, report: dict, out: str, log_dir: Path) -> None:
        self.rc, self.report, self.out, self.log_dir = rc, report, out, log_dir

    def service_logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(self.log_dir.glob("*.log")))

    def mcap_files(self) -> list[Path]:
        return sorted(self.log_dir.glob("*.mcap"))


@pytest.fixture(scope="module")
def sil_run(tmp_path_factory) -> SilRun:
    tmp = tmp_path_factory.mktemp("sil")
    report = tmp / "report.json"
    log_dir = tmp / "logs"
    timeout_s = 300.0
    rc, rep, out = run_sil_headless(["--land-after", "20", "--record", *SCENARIO], report, log_dir, timeout_s)
    return SilRun(rc, rep, out, log_dir)


def test_sil_lands_in_wind_and_waves(sil_run):
    rep = sil_run.report
    assert rep["outcome"] == "landed", f"report: {json.dumps(rep, indent=1)}\n{sil_run.out[-3000:]}\n" \
                                       f"{sil_run.service_logs()}"
    assert sil_run.rc == 0
    assert rep["touchdown_error_m"] < 0.5, rep
    assert rep["touchdown_rel_vz_mps"] < 1.0, rep
    assert rep["deck_radius_m"] == pytest.approx(1.5)
    assert rep["time_to_land_s"] > 0
    assert (rep["wind_mps"], rep["sea_state"], rep["seed"]) == (4.0, 4, 1)
    states = [s["state"] for s in rep["fsm_states"]]
    assert states[:3] == ["IDLE", "TAKEOFF", "HOVER"] and states[-1] == "LANDED", states
    names = {s["name"] for s in rep["services"]}
    assert {"sim", "platform-estimator", "controller", "fsm", "mavlink-gateway", "rtk-relay:platform",
            "recorder"} <= names
    assert all(isinstance(s["pid"], int) for s in rep["services"])
    for s in rep["services"]:  # every process stopped
        assert subprocess.run(["kill", "-0", str(s["pid"])], capture_output=True).returncode != 0, s


def test_the_landing_log_reads_completely_with_both_mcap_readers(sil_run):
    from mcap import reader as mcap_reader
    from mcap.stream_reader import StreamReader

    files = sil_run.mcap_files()
    assert files, f"no MCAP file in {sil_run.log_dir}"
    for path in files:
        data = path.read_bytes()
        with open(path, "rb") as fh:
            seeking = mcap_reader.make_reader(fh)
            summary = seeking.get_summary()
            assert summary is not None, f"{path.name}: no summary (not closed cleanly?)"
            msgs = [(ch.topic, m.log_time, m.data) for _, ch, m in seeking.iter_messages(log_time_order=False)]
        assert len(msgs) == summary.statistics.message_count > 1000
        nonseek = mcap_reader.make_reader(io.BufferedReader(io.BytesIO(data)))  # type: ignore[arg-type]
        msgs2 = [(ch.topic, m.log_time, m.data) for _, ch, m in nonseek.iter_messages(log_time_order=False)]
        assert sorted(msgs2) == sorted(msgs)
        stream_count = sum(1 for r in StreamReader(io.BytesIO(data), validate_crcs=True).records
                           if type(r).__name__ == "Message")
        assert stream_count == len(msgs)
        topics = {t for t, _, _ in msgs}
        for expected in (keys.fsm_state("hexa1"), keys.platform_state(), keys.controller_command("hexa1"),
                         keys.sim_truth(), keys.sim_contact(), keys.rtk_solution("platform")):
            assert expected in topics, (expected, sorted(topics))
        # Foxglove's rules: jsonschema encoding, a JSON Schema object per channel, JSON messages
        for ch in summary.channels.values():
            assert ch.message_encoding == "json"
            if schema_for_key(ch.topic) is not None:
                sch = summary.schemas[ch.schema_id]
                assert sch.encoding == "jsonschema"
                doc = json.loads(sch.data)
                assert doc["type"] == "object" and "properties" in doc and "stamp_s" in doc["properties"]


def test_the_log_report_agrees_with_the_sil_report(sil_run, tmp_path):
    from deckland.services.recorder.report import make_report

    rep = make_report(sil_run.mcap_files(), tmp_path / "report", vehicle="hexa1")
    attempts = [a for a in rep["attempts"] if a.get("touchdown_error_m") is not None]
    assert attempts, rep
    a = attempts[-1]
    sil = sil_run.report
    assert a["outcome"] == sil["outcome"]
    assert abs(a["touchdown_error_m"] - sil["touchdown_error_m"]) < 0.01  # to the centimetre
    assert abs(a["touchdown_rel_vz_mps"] - sil["touchdown_rel_vz_mps"]) < 0.01
    assert abs(a["time_to_land_s"] - sil["time_to_land_s"]) < 0.5
    assert (tmp_path / "report" / "report.json").exists()
    assert any(name.endswith(".png") for name in rep["figures"])


def test_replay_drives_the_estimator_to_the_live_output(sil_run, tmp_path):
    """Replay the platform's recorded RTK solutions into a fresh platform-estimator process and compare its deck
    states with the ones recorded live (same inputs, same core: the same estimate, up to timing jitter)."""
    from deckland.services.recorder.reader import read_logs
    from deckland.shared.zenoh_config import ZenohSettings, open_session

    log = read_logs(sil_run.mcap_files())
    by_topic = log.by_topic()
    live = [decode(m.data, DeckState) for m in by_topic[keys.platform_state()]]
    live = [d for d in live if d.valid]
    assert len(live) > 500
    ep = f"tcp/127.0.0.1:{free_port()}"
    procs = Procs()
    got: list[DeckState] = []
    lock = threading.Lock()
    try:
        procs.deckland("run", "router", "--listen", ep)
        time.sleep(0.5)
        sess = open_session(ZenohSettings(connect=[ep]))

        def on_deck(sample) -> None:
            with lock:
                got.append(decode(sample.payload.to_bytes(), DeckState))

        sub = sess.declare_subscriber(keys.platform_state(), on_deck)
        procs.deckland("run", "platform-estimator", "--connect", ep)
        wait_for(lambda: got, 20.0, what="the estimator to publish")
        # --restamp: the estimator judges freshness by the RTK epoch (sample_time_s), so the replay shifts stamps
        # and sample times to now; the deck track itself is unchanged
        rp = procs.deckland("replay", *map(str, sil_run.mcap_files()), "--connect", ep, "--topics",
                            keys.rtk_solution("platform"), "--restamp", "--speed", "1")
        rp.wait(200)
        assert rp.returncode == 0, rp.stdout.read().decode() if rp.stdout else ""
        time.sleep(0.5)
        sub.undeclare()
        sess.close()
    finally:
        procs.stop_all()
    with lock:
        replayed = [d for d in got if d.valid]
    assert len(replayed) > 100, len(replayed)
    # compare the deck's track shape: replayed and live positions sampled on the same RTK epochs. The replay
    # shifts times, so align on the recorded north/east of the deck (the ship moves 3 m/s: a unique key).
    import numpy as np

    live_ne = np.array([(d.north_m, d.east_m, d.down_m) for d in live])
    errs = []
    for d in replayed[len(replayed) // 4:]:  # after the filter has converged
        i = int(np.argmin((live_ne[:, 0] - d.north_m) ** 2 + (live_ne[:, 1] - d.east_m) ** 2))
        errs.append(abs(live_ne[i, 2] - d.down_m))
    errs_a = np.array(errs)
    assert np.median(errs_a) < 0.05 and np.percentile(errs_a, 95) < 0.15, (np.median(errs_a),
                                                                            np.percentile(errs_a, 95))
