"""The ground station's Logs panel (groundstation/logs_panel.py): pure parts, and the panel on a real viser server."""

from __future__ import annotations

import os
import queue
import time

import pytest
from deckland.groundstation.logs_panel import LogsPanel, list_logs, recorder_rows, report_html
from deckland.services.recorder.synthetic import synthetic_landing, write_log
from deckland.shared.messages import Health


def _health(status="ok", detail="", **counters):
    return Health(stamp_s=1.0, sample_time_s=1.0, service="recorder", scope="ground", pid=1, uptime_s=1.0,
                  status=status, detail=detail, counters=counters)


def test_recorder_rows_show_errors_losses_and_staleness():
    rows = recorder_rows({"ground": (_health(recorded=10, files_opened=1), 100.0)}, 101.0)
    assert rows == [("recorder ground", "ok: 10 msgs, 1 file(s)", "ok")]
    rows = recorder_rows({"ground": (_health("error", "write failed on /x: disk full", recorded=5,
                                             lost_write_error=3), 100.0)}, 100.5)
    assert rows[0][2] == "bad" and "3 lost" in rows[0][1] and rows[1] == ("", "write failed on /x: disk full", "bad")
    assert recorder_rows({"ground": (_health(), 100.0)}, 110.0)[0][2] == "stale"
    assert recorder_rows({}, 0.0)[0][2] == "stale"


def test_list_logs_newest_first_and_recording(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    a.write_bytes(b"x" * 10)
    b.write_bytes(b"y" * 20)
    os.utime(a, (1000.0, 1000.0))
    os.utime(b, (2000.0, 2000.0))
    (tmp_path / "notes.txt").write_text("no")
    files = list_logs(tmp_path, now=2001.0)
    assert [f.path.name for f in files] == ["b.mcap", "a.mcap"]
    assert files[0].recording and not files[1].recording
    assert list_logs(tmp_path / "missing", now=0.0) == []


def test_report_html_lists_attempts():
    h = report_html({"attempts": [{"attempt": 1, "outcome": "landed", "touchdown_error_m": 0.2041,
                                   "touchdown_rel_vz_mps": 0.42, "time_to_land_s": 7.0, "aborts": []}]})
    assert "landed" in h and "0.204" in h and "7.0" in h
    assert "no landing attempt" in report_html({"attempts": []})


def test_panel_on_a_real_viser_server_runs_a_report(tmp_path):
    viser = pytest.importorskip("viser")
    from conftest import free_port

    path = write_log(synthetic_landing(1_797_000_000.0), tmp_path / "logs").files[0]
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    ui: queue.Queue = queue.Queue()
    try:
        with server.gui.add_folder("Logs"):
            panel = LogsPanel(server.gui, tmp_path / "logs", ui.put, report_dir=tmp_path / "reports")
        panel.on_health(_health(recorded=3, files_opened=1), time.time())
        panel.tick(time.time())
        assert panel.selected() == path
        assert "3 msgs" in panel.status.content
        panel._start(panel._report_job)
        deadline = time.monotonic() + 60
        while "landed" not in panel.output.content:
            assert time.monotonic() < deadline, panel.output.content
            try:
                ui.get(timeout=0.1)()
            except queue.Empty:
                pass
        assert (tmp_path / "reports" / (path.stem + "_report") / "report.json").exists()
        assert panel.image.visible
        panel._start(panel._info_job)
        deadline = time.monotonic() + 30
        while "deckland/sim/truth" not in panel.output.content:
            assert time.monotonic() < deadline, panel.output.content
            try:
                ui.get(timeout=0.1)()
            except queue.Empty:
                pass
    finally:
        server.stop()
