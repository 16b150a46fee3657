"""Mission recorder: subscribes to everything under ``deckland/**`` and writes MCAP files (one channel per key,
JSON Schema from the topic's definition, payloads unchanged), rotating by size and duration, flushing small chunks
every ``flush_period_s`` so a kill -9 loses at most about that much. Write errors and a full disk are reported on
its Health topic and retried on a new file; they never stop the recorder. Every message received is either in a
file or counted in exactly one of ``dropped_queue_full``, ``dropped_backlog_full``, ``lost_write_error``,
``lost_at_stop`` (their sum: ``lost``); the final counts are logged at stop.

Zenoh callbacks only enqueue (key, payload, receive time); one writer thread does all file work.
"""

from __future__ import annotations

import argparse
import queue
import threading
import time
from pathlib import Path
from typing import Any

from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .params import RecorderParams
from .writer import LOSS_COUNTERS, LogWriter

DEFAULT_OUTPUT_DIR = "logs"


#: its live parameters (the rest of its config table)
PARAMS = RecorderParams
#: keys of this service's config table besides its parameters (deckland.cli checks config files with it)
CONFIG_OPTIONS = ("output_dir",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scope", default=None,
                   help="key scope of this recorder: 'ground' (default) or the vehicle id when it runs on board")
    p.add_argument("--output-dir", default=None, metavar="DIR",
                   help=f"directory of the MCAP files (default ./{DEFAULT_OUTPUT_DIR}, or [recorder] output_dir)")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return getattr(args, "scope", None) or "ground"


class Recorder:
    """The adapter's moving parts, usable in-process (tests, bench) with an existing zenoh session."""

    def __init__(self, svc: Service, output_dir: str | Path, vehicle: str) -> None:
        self.svc = svc
        p: RecorderParams = svc.params
        self.queue: queue.Queue[tuple[str, bytes, float]] = queue.Queue(p.queue_max_messages)
        self.received = 0
        self.dropped_queue_full = 0
        self.writer_bugs = 0
        self._status: tuple[str, str] | None = None
        self._status_lock = threading.Lock()
        self.writer = LogWriter(output_dir, vehicle, svc.scope, p, on_status=self._writer_status)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._writer_loop, name="recorder-writer", daemon=True)
        self._sub: Any = None

    # zenoh thread: enqueue only
    def _on_sample(self, sample: Any) -> None:
        now = time.time()
        self.received += 1
        try:
            self.queue.put_nowait((str(sample.key_expr), sample.payload.to_bytes(), now))
        except queue.Full:
            self.dropped_queue_full += 1

    # writer thread
    def _writer_status(self, status: str, detail: str) -> None:
        with self._status_lock:
            self._status = (status, detail)

    def _guarded(self, fn, *args) -> None:
        try:
            fn(*args)
        except Exception:  # a bug must not stop the recording thread silently
            self.writer_bugs += 1
            self.svc.log.exception("recorder writer failed (%d so far)", self.writer_bugs)
            self._writer_status("error", "internal writer error (see the recorder's log)")

    #: the writer thread wakes this often and drains everything queued (no wake-up per message: cheaper CPU)
    DRAIN_PERIOD_S = 0.02

    def _drain(self) -> None:
        w = self.writer
        while True:
            try:
                item = self.queue.get_nowait()
            except queue.Empty:
                return
            self._guarded(w.write, *item)

    def _writer_loop(self) -> None:
        while not self._stop.wait(self.DRAIN_PERIOD_S):
            self._drain()
            self._guarded(self.writer.tick, time.time())
        # shutdown: everything received so far goes into the file
        self._drain()
        self._guarded(self.writer.close, time.time())

    def start(self) -> None:
        self._thread.start()
        self._sub = self.svc.session.declare_subscriber(self.svc.params.key_filter, self._on_sample)

    def stop(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:  # the session may be closed already
                pass
            self._sub = None
        self._stop.set()
        self._thread.join(30.0)

    @property
    def lost(self) -> int:
        """Messages received that are in no file."""
        return self.dropped_queue_full + sum(self.writer.stats[k] for k in LOSS_COUNTERS)

    def summary(self) -> str:
        st = self.writer.stats
        return (f"received {self.received}, recorded {st['recorded']}, lost {self.lost} (queue full "
                f"{self.dropped_queue_full}, backlog full {st['dropped_backlog_full']}, write errors "
                f"{st['lost_write_error']}, at stop {st['lost_at_stop']}), not JSON {st['skipped_not_json']}, "
                f"files {st['files_opened']}")

    # loop thread
    def poll_status(self) -> bool:
        """Copy counters into the service and apply a writer status change; True if the status changed."""
        c = self.svc.counters
        for k, v in self.writer.stats.items():
            c[k] = v
        c["rx"] = self.received
        c["dropped_queue_full"] = self.dropped_queue_full
        c["writer_bugs"] = self.writer_bugs
        c["queued"] = self.queue.qsize()
        c["lost"] = self.lost
        with self._status_lock:
            st, self._status = self._status, None
        if st is None:
            return False
        status, detail = st
        self.svc.set_status(status, detail)  # type: ignore[arg-type]
        return True


def run(ctx: ServiceContext) -> int:
    params = load(RecorderParams, {k: v for k, v in ctx.config.items() if k != "output_dir"})
    out = getattr(ctx.args, "output_dir", None) or ctx.config.get("output_dir") or DEFAULT_OUTPUT_DIR
    svc = Service(ctx, params=params)
    rec = Recorder(svc, out, ctx.vehicle)
    svc.on_params(rec.writer.set_params)
    rec.start()
    svc.log.info("recording %s into %s", params.key_filter, Path(out).resolve())

    def tick(now: float) -> None:
        if rec.poll_status():
            svc.publish_health()  # report a write error (or the recovery) at once, not at the next heartbeat

    try:
        return svc.run(tick, rate_hz=5.0)
    finally:
        rec.stop()
        (svc.log.warning if rec.lost else svc.log.info)("recorder stopped: %s", rec.summary())
