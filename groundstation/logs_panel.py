"""A *Logs* tab for the ground station: the recorders' state (from their Health), the MCAP files in the log
directory, and for a chosen file its summary (`deckland log info`) and landing report (`deckland report`).

Wiring (in ``GroundStation._build_ui`` / ``_subscribe`` / ``tick``; all calls in the UI thread)::

    from deckland.groundstation.logs_panel import LogsPanel
    with side.add_tab("Logs", viser.Icon.DATABASE):
        self.logs = LogsPanel(gui, log_dir=Path("logs"), enqueue_ui=self.enqueue_ui)
    svc.subscribe(graph.HEALTH, scope=graph.ANY, service="recorder",
                  callback=lambda m, t: self.enqueue_ui(lambda: self.logs.on_health(m, t)))
    ...
    self.logs.tick(now)            # in tick(); rescans the directory at most once per second

Report and info run in a background thread (matplotlib takes a few seconds); results come back through
``enqueue_ui``. Nothing here touches zenoh. The pure parts (:func:`list_logs`, :func:`recorder_rows`,
:func:`report_html`) are tested without a browser.
"""

from __future__ import annotations

import html
import io
import threading
import time
from collections.abc import Callable
from contextlib import redirect_stdout
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deckland.shared.messages import Health

STALE_AFTER_S = 3.0


@dataclass
class LogFile:
    path: Path
    size_bytes: int
    modified_s: float
    recording: bool  # the file a recorder reports it is writing (its newest file, recently modified)

    @property
    def label(self) -> str:
        state = " (recording)" if self.recording else ""
        return f"{self.path.name}  {self.size_bytes / 1e6:.1f} MB{state}"


def list_logs(log_dir: Path, now: float, active_window_s: float = 3.0) -> list[LogFile]:
    """MCAP files in ``log_dir``, newest first; a file modified within ``active_window_s`` counts as recording."""
    out = []
    try:
        entries = list(log_dir.glob("*.mcap"))
    except OSError:
        return []
    for p in entries:
        try:
            st = p.stat()
        except OSError:
            continue
        out.append(LogFile(p, st.st_size, st.st_mtime, now - st.st_mtime < active_window_s))
    out.sort(key=lambda f: f.modified_s, reverse=True)
    return out


def recorder_rows(healths: dict[str, tuple[Health, float]], now: float) -> list[tuple[str, str, str]]:
    """(label, text, level) per recorder: level ok / bad / stale."""
    rows = []
    for scope in sorted(healths):
        h, recv = healths[scope]
        age = now - recv
        c = h.counters
        if age > STALE_AFTER_S:
            rows.append((f"recorder {scope}", f"STALE ({age:.0f} s)", "stale"))
            continue
        level = "ok" if h.status == "ok" else "bad"
        text = f"{h.status}: {c.get('recorded', 0)} msgs, {c.get('files_opened', 0)} file(s)"
        lost = c.get("lost", c.get("lost_write_error", 0) + c.get("dropped_queue_full", 0))
        if lost:
            text += f", {lost} lost"
        rows.append((f"recorder {scope}", text, level))
        if h.detail:
            rows.append(("", h.detail, level))
    if not rows:
        rows.append(("recorder", "none seen", "stale"))
    return rows


_COLOURS = {"ok": "#1a7f37", "bad": "#cf222e", "stale": "#6e7781"}


def rows_html(rows: list[tuple[str, str, str]]) -> str:
    out = ['<div style="font-size:0.85em;line-height:1.35"><table style="width:100%;border-collapse:collapse">']
    for label, text, level in rows:
        out.append(f'<tr><td style="opacity:0.75;padding-right:6px;white-space:nowrap">{html.escape(label)}</td>'
                   f'<td data-level="{level}" style="color:{_COLOURS.get(level, "#000")}">{html.escape(text)}'
                   "</td></tr>")
    out.append("</table></div>")
    return "".join(out)


def report_html(rep: dict[str, Any]) -> str:
    """The landing report's attempts as a small HTML table."""
    def f(x: Any, spec: str) -> str:
        return "-" if x is None else format(x, spec)
    out = ['<div style="font-size:0.85em"><table style="width:100%;border-collapse:collapse">',
           "<tr><th>#</th><th>outcome</th><th>error m</th><th>rel vz m/s</th><th>to land s</th><th>aborts</th></tr>"]
    for a in rep.get("attempts", []):
        colour = _COLOURS["ok"] if a["outcome"] == "landed" else _COLOURS["bad"]
        out.append(f'<tr><td>{a["attempt"]}</td><td style="color:{colour}">{html.escape(a["outcome"])}</td>'
                   f'<td>{f(a["touchdown_error_m"], ".3f")}</td><td>{f(a["touchdown_rel_vz_mps"], ".2f")}</td>'
                   f'<td>{f(a["time_to_land_s"], ".1f")}</td><td>{len(a["aborts"])}</td></tr>')
    if not rep.get("attempts"):
        out.append('<tr><td colspan="6">no landing attempt in this log</td></tr>')
    out.append("</table></div>")
    return "".join(out)


class LogsPanel:
    """The Logs tab. Build it inside a tab/folder context of ``gui`` (a viser GuiApi)."""

    def __init__(self, gui: Any, log_dir: Path, enqueue_ui: Callable[[Callable[[], None]], None],
                 report_dir: Path | None = None) -> None:
        self.gui = gui
        self.log_dir = Path(log_dir)
        self.report_dir = report_dir
        self._enqueue = enqueue_ui
        self._healths: dict[str, tuple[Health, float]] = {}
        self._files: list[LogFile] = []
        self._last_scan = 0.0
        self._busy = False
        self.status = gui.add_html(rows_html(recorder_rows({}, time.time())))
        self.files = gui.add_dropdown("Log file", ("(none)",), initial_value="(none)")
        self.info_button = gui.add_button("Summary", hint="deckland log info")
        self.report_button = gui.add_button("Landing report", hint="deckland report: table, figures, report.json")
        self.output = gui.add_html("")
        import numpy as np

        self.image = gui.add_image(np.full((8, 8, 3), 255, dtype="uint8"), label="last attempt", format="png",
                                   visible=False)
        self.info_button.on_click(lambda _e: self._enqueue(lambda: self._start(self._info_job)))
        self.report_button.on_click(lambda _e: self._enqueue(lambda: self._start(self._report_job)))
        self._html_cache: dict[str, str] = {}

    # ------------------------------------------------------------------ inputs (UI thread)
    def on_health(self, h: Health, recv_s: float) -> None:
        self._healths[h.scope] = (h, recv_s)

    def tick(self, now: float) -> None:
        self._set(self.status, "status", rows_html(recorder_rows(self._healths, now)))
        if now - self._last_scan < 1.0:
            return
        self._last_scan = now
        files = list_logs(self.log_dir, now)
        if [(f.path, f.recording) for f in files] != [(f.path, f.recording) for f in self._files]:
            self._files = files
            current = self.selected()
            labels = tuple(f.label for f in files) or ("(none)",)
            self.files.options = labels
            keep = next((f.label for f in files if current is not None and f.path == current), None)
            self.files.value = keep or labels[0]

    def selected(self) -> Path | None:
        label = self.files.value
        for f in self._files:
            if f.label == label or label.startswith(f.path.name):
                return f.path
        return None

    # ------------------------------------------------------------------ jobs
    def _set(self, handle: Any, name: str, content: str) -> None:
        if self._html_cache.get(name) != content:
            self._html_cache[name] = content
            handle.content = content

    def _start(self, job: Callable[[Path], Callable[[], None]]) -> None:
        path = self.selected()
        if path is None or self._busy:
            return
        self._busy = True
        self._set(self.output, "output", f"<i>working on {html.escape(path.name)} ...</i>")

        def run() -> None:
            try:
                done = job(path)
            except Exception as exc:  # a broken file must not take the ground station down
                msg = f"<b>failed:</b> {html.escape(str(exc))}"
                done = lambda: self._set(self.output, "output", msg)  # noqa: E731

            def finish() -> None:
                done()
                self._busy = False

            self._enqueue(finish)
        threading.Thread(target=run, name="logs-panel", daemon=True).start()

    def _info_job(self, path: Path) -> Callable[[], None]:
        from deckland.services.recorder.logcli import info

        buf = io.StringIO()
        with redirect_stdout(buf):
            info(path, out=buf)
        text = f'<pre style="font-size:0.75em;white-space:pre-wrap">{html.escape(buf.getvalue())}</pre>'
        return lambda: self._set(self.output, "output", text)

    def _report_job(self, path: Path) -> Callable[[], None]:
        from deckland.services.recorder.report import make_report

        out = (self.report_dir / (path.stem + "_report")) if self.report_dir else path.with_name(
            path.stem + "_report")
        rep = make_report(path, out)
        table = report_html(rep) + f'<div style="font-size:0.75em;opacity:0.7">figures and report.json in ' \
                                   f"{html.escape(str(out))}</div>"
        image = None
        close_up = next((n for n in rep["figures"] if n.startswith("attempt")), None)
        if close_up:
            import matplotlib.image as mpimg
            import numpy as np

            arr = mpimg.imread(out / close_up)
            image = (np.clip(arr[..., :3], 0, 1) * 255).astype("uint8")

        def done() -> None:
            self._set(self.output, "output", table)
            if image is not None:
                self.image.image = image
                self.image.visible = True
        return done
