"""The MCAP file writer of the recorder: channels per key, rotation, flush/fsync cadence, and write errors that
never escape (reported through :attr:`LogWriter.error` and the status callback, retried on a new file).

Time comes from the caller (``now``, UNIX seconds); the writer reads no clock. One thread only.
"""

from __future__ import annotations

import collections
import io
import logging
import os
import socket
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, IndexType, Writer

from .core import (
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    RotationPolicy,
    classify,
    log_file_name,
    schema_json,
    schema_name,
)
from .params import RecorderParams

log = logging.getLogger("deckland.recorder.writer")

#: every counter the writer keeps (fixed set: another thread may copy the dict while we write)
COUNTERS = ("recorded", "recorded_bytes", "schemaless", "invalid", "skipped_not_json", "lost_write_error",
            "write_errors", "files_opened", "files_closed", "rotations", "flushes", "fsyncs")

#: rough per-message overhead in the file (record header, message index entry) for the size estimate
_MSG_OVERHEAD_B = 40

Opener = Callable[[Path], IO[bytes]]


def _default_opener(path: Path) -> IO[bytes]:
    return open(path, "xb")  # noqa: SIM115 - closed by LogWriter


class LogWriter:
    """Writes received payloads into rotating MCAP files in ``output_dir``.

    ``on_status(status, detail)`` is called (in the writer's thread) when the writer enters an error state
    ("error", detail) or recovers from it ("ok", "").
    """

    def __init__(self, output_dir: str | Path, vehicle: str, scope: str, params: RecorderParams,
                 opener: Opener | None = None, on_status: Callable[[str, str], None] | None = None,
                 metadata: dict[str, str] | None = None) -> None:
        self.output_dir = Path(output_dir)
        self.vehicle = vehicle
        self.scope = scope
        self.params = params
        self._opener = opener or _default_opener
        self._on_status = on_status
        self._metadata = dict(metadata or {})
        self.stats: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self.error: str | None = None
        self.files: list[Path] = []  # every file opened, in order
        self._retry_at = 0.0
        self._index = 0
        self._fh: IO[bytes] | None = None
        self._mcap: Writer | None = None
        self._path: Path | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[type, int] = {}
        self._sequence: dict[int, int] = {}
        self._opened_s = 0.0
        self._last_flush_s = 0.0
        self._last_fsync_s = 0.0
        self._size_flushed = 0
        self._unflushed_bytes = 0
        self._unflushed_msgs = 0
        self._file_msgs = 0
        #: messages received while no file could be written, written first into the next file
        self._backlog: collections.deque[tuple[str, bytes, float]] = collections.deque(
            maxlen=params.backlog_max_messages)

    # ------------------------------------------------------------------ public
    @property
    def current_path(self) -> Path | None:
        return self._path

    def set_params(self, params: RecorderParams) -> None:
        """New parameters; size/duration/flush apply at once, chunk size at the next file."""
        self.params = params

    def _policy(self) -> RotationPolicy:
        p = self.params
        return RotationPolicy(int(p.max_file_size_mb * 1e6), p.max_file_duration_s, p.flush_period_s,
                              p.fsync_period_s)

    def write(self, key: str, payload: bytes, recv_s: float) -> None:
        """Record one payload received on ``key`` at ``recv_s``; never raises on I/O errors."""
        entry = classify(key, payload, self.params.validate)
        if entry is None:
            self.stats["skipped_not_json"] += 1
            return
        if self._mcap is not None and self._policy().rotate_due(self._size_flushed + self._unflushed_bytes,
                                                                self._opened_s, recv_s):
            self._rotate(recv_s)
        if self._mcap is None and not self._try_open(recv_s):
            if len(self._backlog) == self._backlog.maxlen:
                self.stats["lost_write_error"] += 1
            self._backlog.append((key, payload, recv_s))
            return
        try:
            assert self._mcap is not None
            cid = self._channels.get(entry.topic)
            if cid is None:
                cid = self._register(entry.topic, entry.schema)
            seq = self._sequence.get(cid, 0)
            self._sequence[cid] = seq + 1
            log_ns = int(recv_s * 1e9)
            pub_ns = int(entry.publish_time_s * 1e9) if entry.publish_time_s is not None else log_ns
            if pub_ns < 0:
                pub_ns = log_ns
            self._mcap.add_message(channel_id=cid, log_time=log_ns, data=payload, publish_time=pub_ns,
                                   sequence=seq)
        except (OSError, ValueError) as exc:
            self.stats["lost_write_error"] += 1
            self._fail(exc, recv_s)
            return
        self.stats["recorded"] += 1
        self.stats["recorded_bytes"] += len(payload)
        if entry.kind == "schemaless":
            self.stats["schemaless"] += 1
        elif entry.kind == "invalid":
            self.stats["invalid"] += 1
        self._unflushed_msgs += 1
        self._file_msgs += 1
        self._unflushed_bytes += len(payload) + len(entry.topic) // 8 + _MSG_OVERHEAD_B

    def tick(self, now: float) -> None:
        """Periodic work: flush + fsync on cadence, rotation by duration, retry after an error."""
        if self._mcap is None:
            if self.error is not None and now >= self._retry_at:
                self._try_open(now)
            return
        pol = self._policy()
        if pol.rotate_due(self._size_flushed + self._unflushed_bytes, self._opened_s, now):
            self._rotate(now)
            return
        if pol.flush_due(self._last_flush_s, now):
            self.flush(now, fsync=pol.fsync_due(self._last_fsync_s, now))

    def flush(self, now: float, fsync: bool = False) -> None:
        """Close the open chunk and write it out (and fsync if asked); checks the file still exists."""
        if self._mcap is None or self._fh is None:
            return
        try:
            self._mcap.flush()
            self._last_flush_s = now
            self.stats["flushes"] += 1
            if fsync:
                os.fsync(self._fh.fileno())
                self._last_fsync_s = now
                self.stats["fsyncs"] += 1
            if os.fstat(self._fh.fileno()).st_nlink == 0:
                self._unflushed_msgs = self._file_msgs  # the whole file is gone
                raise OSError(f"log file {self._path} was deleted while recording")
            self._size_flushed = self._fh.tell()
            self._unflushed_bytes = 0
            self._unflushed_msgs = 0
        except (OSError, ValueError) as exc:
            self._fail(exc, now)

    def close(self, now: float) -> None:
        """Finish the current file (summary, footer) and close it."""
        self._finish(now)

    # ------------------------------------------------------------------ internals
    def _register(self, topic: str, cls: type | None) -> int:
        assert self._mcap is not None
        sid = 0
        if cls is not None:
            sid = self._schemas.get(cls, 0)
            if not sid:
                sid = self._mcap.register_schema(schema_name(cls), SCHEMA_ENCODING, schema_json(cls))
                self._schemas[cls] = sid
        cid = self._mcap.register_channel(topic, MESSAGE_ENCODING, sid)
        self._channels[topic] = cid
        return cid

    def _next_path(self, now: float) -> Path:
        while True:
            path = self.output_dir / log_file_name(self.vehicle, self.scope, now, self._index)
            self._index += 1
            if not path.exists():
                return path

    def _try_open(self, now: float) -> bool:
        if self.error is not None and now < self._retry_at:
            return False
        fh = None
        path = None
        try:
            os.makedirs(self.output_dir, exist_ok=True)
            path = self._next_path(now)
            fh = self._opener(path)
            if isinstance(fh, io.RawIOBase):
                fh = io.BufferedWriter(fh)  # what the mcap Writer would do; we must flush the same object
            w = Writer(fh, chunk_size=self.params.chunk_size_bytes, compression=CompressionType.NONE,
                       index_types=IndexType.ALL)
            w.start(profile="", library="deckland-recorder")
            meta = {"vehicle": self.vehicle, "scope": self.scope, "host": socket.gethostname(),
                    "opened_unix_s": f"{now:.3f}", "file_index": str(self._index - 1),
                    "previous_file": self.files[-1].name if self.files else "", **self._metadata}
            w.add_metadata("deckland", meta)
            fh.flush()
        except (OSError, ValueError) as exc:
            if fh is not None:
                self._close_quietly(fh)
            self._fail(exc, now, path)
            return False
        self._fh, self._mcap, self._path = fh, w, path
        self._channels, self._schemas, self._sequence = {}, {}, {}
        self._opened_s = self._last_flush_s = self._last_fsync_s = now
        self._size_flushed = fh.tell()
        self._unflushed_bytes = self._unflushed_msgs = self._file_msgs = 0
        self.files.append(path)
        self.stats["files_opened"] += 1
        log.info("recording to %s", path)
        if self.error is not None:
            log.warning("recording again after write error (%s)", self.error)
            self.error = None
            if self._on_status:
                self._on_status("ok", "")
        while self._backlog and self._mcap is not None:
            self.write(*self._backlog.popleft())
        return True

    def _finish(self, now: float) -> None:
        if self._mcap is None or self._fh is None:
            return
        try:
            self._mcap.finish()
            self._fh.flush()
            if self.params.fsync_period_s > 0:
                os.fsync(self._fh.fileno())
            self._fh.close()
        except (OSError, ValueError) as exc:
            self._fail(exc, now)
            return
        log.info("closed %s", self._path)
        self.stats["files_closed"] += 1
        self._fh = self._mcap = None

    def _rotate(self, now: float) -> None:
        self._finish(now)
        if self.error is None:
            self.stats["rotations"] += 1
            self._try_open(now)

    def _fail(self, exc: BaseException, now: float, path: Path | None = None) -> None:
        where = path or self._path or self.output_dir
        detail = f"write failed on {where}: {exc}; retrying on a new file every {self.params.retry_period_s:g} s"
        self.stats["write_errors"] += 1
        self.stats["lost_write_error"] += self._unflushed_msgs
        self._unflushed_msgs = self._unflushed_bytes = 0
        if self._fh is not None:
            self._close_quietly(self._fh)
        self._fh = self._mcap = None
        self._retry_at = now + self.params.retry_period_s
        if self.error is None:
            log.error("%s", detail)
        else:
            log.debug("%s", detail)
        self.error = detail
        if self._on_status:
            self._on_status("error", detail)

    @staticmethod
    def _close_quietly(fh: Any) -> None:
        try:
            fh.close()
        except (OSError, ValueError):
            # close() flushes its buffer again and fails the same way: drop the buffer
            raw = getattr(fh, "raw", None)
            if raw is not None:
                try:
                    raw.close()
                except OSError:
                    pass
