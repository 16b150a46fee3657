"""Log tools on a recorded synthetic landing: log info, export (.mat, CSV), report, replay over real zenoh."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import time

import pytest
from deckland.services.recorder import export, logcli, report
from deckland.services.recorder.reader import read_log
from deckland.services.recorder.synthetic import (
    BINARY_KEY,
    SCHEMALESS_KEY,
    Landing,
    synthetic_landing,
    write_log,
)
from deckland.shared import keys

pytest.importorskip("mcap")

T0 = 1_797_000_000.0


@pytest.fixture
def landing_log(tmp_path):
    events = synthetic_landing(T0)
    path = write_log(events, tmp_path / "logs").files[0]
    return path, events


def _payloads(events, key):
    return [json.loads(p) for _, k, p in events if k == key]


def test_log_info_lists_topics_counts_rates_and_span(landing_log, capsys):
    path, events = landing_log
    assert logcli.main_log(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "complete" in out
    n_truth = sum(1 for _, k, _ in events if k == keys.sim_truth())
    line = next(ln for ln in out.splitlines() if ln.startswith(keys.sim_truth()))
    count, rate = line.split()[1:3]
    assert int(count) == n_truth and abs(float(rate) - Landing().rate_hz) < 0.05
    span = events[-1][0] - events[0][0]
    dur = float(next(ln for ln in out.splitlines() if ln.startswith("duration:")).split()[1])
    assert abs(dur - span) < 0.01
    assert BINARY_KEY not in out and SCHEMALESS_KEY in out


def test_log_info_on_a_truncated_file_says_so(landing_log, tmp_path, capsys):
    path, _ = landing_log
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert logcli.main_log(["info", str(cut)]) == 0
    assert "TRUNCATED" in capsys.readouterr().out


def test_export_mat_loads_back_with_the_same_values(landing_log, tmp_path):
    scipy_io = pytest.importorskip("scipy.io")
    path, events = landing_log
    assert export.main([str(path), "--format", "mat", "--out", str(tmp_path / "mat")]) == 0
    mat = scipy_io.loadmat(tmp_path / "mat" / (path.stem + ".mat"), squeeze_me=True, struct_as_record=False)
    topics = mat["deckland_topics"]
    assert topics.hexa1_fsm_state == keys.fsm_state("hexa1")
    fsm = mat["hexa1_fsm_state"]
    src = _payloads(events, keys.fsm_state("hexa1"))
    assert len(fsm.horizontal_error_m) == len(src)
    assert all(a == b["horizontal_error_m"] for a, b in zip(fsm.horizontal_error_m, src, strict=True))
    assert list(fsm.state) == [m["state"] for m in src]
    assert list(fsm.land_permission) == [float(m["land_permission"]) for m in src]
    assert all(abs(a - b["stamp_s"]) < 1e-6 for a, b in zip(fsm.publish_time_s, src, strict=True))
    deck = mat["platform_state"]
    dsrc = _payloads(events, keys.platform_state())
    assert deck.forecast_down_m.shape == (len(dsrc), 5)
    assert deck.forecast_down_m[7, 2] == dsrc[7]["forecast_down_m"][2]
    health = mat["hexa1_health_fsm"]
    assert list(health.counters_tx) == [m["counters"]["tx"] for m in _payloads(events, keys.health("hexa1", "fsm"))]
    contact = mat["sim_contact"]
    c = _payloads(events, keys.sim_contact())[0]
    assert contact.touchdown_error_m == c["touchdown_error_m"] and contact.outcome == "landed"


def test_export_csv_has_the_same_values(landing_log, tmp_path):
    path, events = landing_log
    out = tmp_path / "csv"
    assert export.main([str(path), "--format", "csv", "--out", str(out)]) == 0
    with (out / "sim_truth.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    src = _payloads(events, keys.sim_truth())
    assert len(rows) == len(src)
    for r, m in zip(rows, src, strict=True):
        assert float(r["vehicle_down_m"]) == m["vehicle_down_m"]
        assert r["mode"] == m["mode"] and int(r["on_deck"]) == int(m["on_deck"])
    with (out / "platform_state.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[3]["forecast_down_m_4"]) == _payloads(events, keys.platform_state())[3]["forecast_down_m"][4]
    assert (out / "test_raw.csv").exists() and not (out / "test_binary.csv").exists()


def test_report_on_the_synthetic_landing(landing_log, tmp_path, capsys):
    path, events = landing_log
    L = Landing()
    out = tmp_path / "report"
    assert report.main([str(path), "--out", str(out)]) == 0
    table = capsys.readouterr().out
    assert "landed" in table
    rep = json.loads((out / "report.json").read_text())
    assert len(rep["attempts"]) == 1
    a = rep["attempts"][0]
    contact = _payloads(events, keys.sim_contact())[0]
    assert a["outcome"] == "landed" and a["touchdown_source"] == "contact_event"
    assert round(a["touchdown_error_m"], 2) == round(contact["touchdown_error_m"], 2)
    assert a["touchdown_rel_vz_mps"] == pytest.approx(contact["touchdown_rel_vz_mps"], abs=0.005)
    assert a["time_to_land_s"] == pytest.approx(L.contact_t - L.land_command_t, abs=0.01)
    assert a["time_in_state_s"]["DESCENT"] == pytest.approx(L.final_t - L.descent_t, abs=0.06)
    assert a["time_in_state_s"]["FINAL"] == pytest.approx(L.touchdown_t - L.final_t, abs=0.06)
    fsm = _payloads(events, keys.fsm_state("hexa1"))
    assert a["max_horizontal_error_m_by_state"]["FINAL"] == pytest.approx(
        max(m["horizontal_error_m"] for m in fsm if m["state"] == "FINAL"), abs=1e-4)
    assert a["permission"]["first_granted_s"] == pytest.approx(L.permission_t, abs=0.06)
    assert [t["to"] for t in a["transitions"]] == ["HOVER", "DESCENT", "FINAL", "TOUCHDOWN", "LANDED"]
    assert a["aborts"] == []
    for name in ("horizontal_error.png", "altitude.png", "control.png", "fsm_timeline.png", "land_permission.png",
                 "attempt1_landing.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert sorted(rep["figures"]) == sorted(p.name for p in out.glob("*.png"))


def test_report_without_contact_event_falls_back_to_truth_then_fsm(tmp_path):
    events = [e for e in synthetic_landing(T0) if e[1] != keys.sim_contact()]
    rep = report.make_report(write_log(events, tmp_path / "a").files[0], tmp_path / "ra", with_figures=False)
    a = rep["attempts"][0]
    from deckland.services.recorder.synthetic import truth_at

    assert a["outcome"] == "landed" and a["touchdown_source"] == "sim_truth"
    assert a["touchdown_error_m"] == pytest.approx(truth_at(Landing().contact_t, Landing())["err"], abs=0.01)
    no_truth = [e for e in events if e[1] != keys.sim_truth()]
    rep = report.make_report(write_log(no_truth, tmp_path / "b").files[0], tmp_path / "rb", with_figures=False)
    a = rep["attempts"][0]
    assert a["touchdown_source"] == "fsm" and a["time_to_land_s"] == pytest.approx(
        Landing().landed_t - Landing().land_command_t, abs=0.06)


def test_report_counts_an_abort(tmp_path):
    from deckland.shared.codec import encode
    from deckland.shared.messages import FsmState

    events = []
    for t, k, p in synthetic_landing(T0):
        if k == keys.fsm_state("hexa1"):
            m = json.loads(p)
            if m["state"] in ("FINAL", "TOUCHDOWN", "LANDED"):
                m.update(state="ABORT", reason="deck data stale", engaged=True)
                p = encode(FsmState(**m))
        if k != keys.sim_contact():
            events.append((t, k, p))
    rep = report.make_report(write_log(events, tmp_path / "a").files[0], tmp_path / "r", with_figures=False)
    a = rep["attempts"][0]
    assert a["aborts"] and a["aborts"][0]["reason"] == "deck data stale"


@pytest.mark.process
def test_replay_keeps_timing_and_payloads(zenoh_router, zsession, tmp_path):
    L = Landing(land_command_t=0.2, permission_t=0.3, descent_t=0.5, final_t=1.5, touchdown_t=2.0, contact_t=2.2,
                landed_t=2.3, duration_s=3.0)
    events = synthetic_landing(T0, L=L)
    path = write_log(events, tmp_path / "logs").files[0]
    want = [m for m in read_log(path).messages if m.topic.startswith("deckland/sim/")]
    got: list[tuple[float, str, bytes]] = []
    other: list[str] = []
    sub = zsession.declare_subscriber("deckland/sim/**", lambda s: got.append(
        (time.monotonic(), str(s.key_expr), s.payload.to_bytes())))
    sub2 = zsession.declare_subscriber("deckland/hexa1/**", lambda s: other.append(str(s.key_expr)))
    r = subprocess.run([sys.executable, "-m", "deckland", "replay", str(path), "--connect", zenoh_router,
                        "--topics", "deckland/sim/**", "--log-level", "warning"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    time.sleep(0.3)
    sub.undeclare()
    sub2.undeclare()
    assert [(k, p) for _, k, p in got] == [(m.topic, m.data) for m in want]
    assert other == []  # --topics filter
    errs = []
    for i in range(1, len(want)):
        gap_log = (want[i].log_time_ns - want[i - 1].log_time_ns) * 1e-9
        gap_rx = got[i][0] - got[i - 1][0]
        errs.append(abs(gap_rx - gap_log))
    errs.sort()
    assert errs[len(errs) // 2] < 0.005, errs[-5:]  # median
    assert errs[int(len(errs) * 0.9)] < 0.06, errs[-5:]  # a shared 2-core machine: some scheduling noise
    total_log = (want[-1].log_time_ns - want[0].log_time_ns) * 1e-9
    assert math.isclose(got[-1][0] - got[0][0], total_log, abs_tol=0.05)


def test_a_rotated_chain_reports_and_exports_as_one_log(tmp_path):
    from deckland.services.recorder.params import RecorderParams

    events = synthetic_landing(T0)
    one = write_log(events, tmp_path / "one").files
    chain = write_log(events, tmp_path / "chain", params=RecorderParams(max_file_size_mb=0.1)).files
    assert len(one) == 1 and len(chain) >= 4
    r1 = report.make_report(one[0], tmp_path / "r1", with_figures=False)
    r2 = report.make_report(chain, tmp_path / "r2", with_figures=False)
    assert r1["attempts"] == r2["attempts"]
    t1 = {t.topic: t.columns for t in export.tables_of(one[0])}
    t2 = {t.topic: t.columns for t in export.tables_of(chain)}
    assert t1 == t2


def test_restamp_shifts_only_the_stamps():
    from deckland.services.recorder.replay import restamp

    out = json.loads(restamp(b'{"stamp_s": 10.0, "sample_time_s": 9.5, "north_m": 10.0, "ok": true}', 100.0))
    assert out == {"stamp_s": 110.0, "sample_time_s": 109.5, "north_m": 10.0, "ok": True}
    assert restamp(b"[1, 2]", 5.0) == b"[1, 2]" and restamp(b"\x00", 5.0) == b"\x00"


@pytest.mark.process
def test_replay_leaves_command_topics_out_unless_asked(zenoh_router, zsession, tmp_path):
    L = Landing(land_command_t=0.2, permission_t=0.3, descent_t=0.5, final_t=1.0, touchdown_t=1.2, contact_t=1.3,
                landed_t=1.4, duration_s=1.5)
    path = write_log(synthetic_landing(T0, L=L), tmp_path / "logs").files[0]
    cmd = keys.fsm_command("hexa1")
    assert any(m.topic == cmd for m in read_log(path).messages)
    for extra, expect in (([], False), (["--include-commands"], True)):
        got: list[str] = []
        sub = zsession.declare_subscriber("deckland/**", lambda s: got.append(str(s.key_expr)))  # noqa: B023
        r = subprocess.run([sys.executable, "-m", "deckland", "replay", str(path), "--connect", zenoh_router,
                            "--speed", "5", "--log-level", "warning", *extra],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        time.sleep(0.3)
        sub.undeclare()
        assert keys.sim_truth() in got
        assert (cmd in got) is expect, extra


def test_report_and_export_read_a_truncated_log_directly(landing_log, tmp_path):
    path, events = landing_log
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.95)])  # the contact (t = 8 s of 9.5) is in the kept part
    rep = report.make_report(cut, tmp_path / "r", with_figures=False)
    assert rep["log_state"].startswith("truncated")
    contact = _payloads(events, keys.sim_contact())[0]
    assert rep["attempts"][0]["touchdown_error_m"] == contact["touchdown_error_m"]
    tables = {t.topic: t for t in export.tables_of(cut)}
    assert 0 < tables[keys.sim_truth()].n < sum(1 for _, k, _ in events if k == keys.sim_truth())
