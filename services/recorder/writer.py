"""The MCAP file writer of the recorder: channels per key, rotation, flush/fsync cadence, and write errors that
never escape (reported through :attr:`LogWriter.error` and the status callback, retried on a new file).

Every payload it is given ends up either in a file or in exactly one loss counter (:data:`LOSS_COUNTERS`):

- a write error (ENOSPC, EIO, the file deleted) truncates the file back to its last good flush, so what the file
  holds is exactly what was counted ``recorded`` minus what ``lost_write_error`` counts; a file left without any
  message is removed (no empty files);
- while no file can be written, messages wait in a backlog bounded in bytes (``backlog_max_mb``); the oldest are
  dropped beyond it (``dropped_backlog_full``), and what still waits when the writer closes is ``lost_at_stop``;
- the output file system keeps a reserve (``min_free_space_mb``): below it the file is closed cleanly, and a new one
  is opened only once twice the reserve is free (no file is created on a full disk).

Time comes from the caller (``now``, UNIX seconds); the writer reads no clock. One thread only.
"""

from __future__ import annotations

import collections
import errno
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
    Entry,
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
            "dropped_backlog_full", "lost_at_stop", "write_errors", "low_space", "files_opened", "files_closed",
            "files_removed_empty", "rotations", "flushes", "fsyncs", "backlog_messages", "backlog_bytes")
#: the writer's counters of messages given to it that are not in any file
LOSS_COUNTERS = ("lost_write_error", "dropped_backlog_full", "lost_at_stop")

#: rough per-message overhead in the file (record header, message index entry) for the size estimate
_MSG_OVERHEAD_B = 40
#: memory of one backlog entry beyond its payload and key (tuple, Entry, floats): for the backlog's byte bound
_BACKLOG_OVERHEAD_B = 64

Opener = Callable[[Path], IO[bytes]]
FreeSpace = Callable[[Path], int]


def _default_opener(path: Path) -> IO[bytes]:
    return open(path, "xb")  # noqa: SIM115 - closed by LogWriter


def free_bytes(path: Path) -> int:
    """Bytes an unprivileged writer may still use on the file system holding ``path``."""
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


class _DiskLow(OSError):
    """The output file system is below the free-space reserve."""


class LogWriter:
    """Writes received payloads into rotating MCAP files in ``output_dir``.

    ``on_status(status, detail)`` is called (in the writer's thread) when the writer enters an error state
    ("error", detail) or recovers from it ("ok", ""). ``free_space(dir)`` (default :func:`free_bytes`) is asked
    before a file is opened and at every flush.
    """

    def __init__(self, output_dir: str | Path, vehicle: str, scope: str, params: RecorderParams,
                 opener: Opener | None = None, on_status: Callable[[str, str], None] | None = None,
                 metadata: dict[str, str] | None = None, free_space: FreeSpace | None = None) -> None:
        self.output_dir = Path(output_dir)
        self.vehicle = vehicle
        self.scope = scope
        self.params = params
        self._opener = opener or _default_opener
        self._free_space = free_space or free_bytes
        self._on_status = on_status
        self._metadata = dict(metadata or {})
        self.stats: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self.error: str | None = None
        self.files: list[Path] = []  # every file opened and still holding messages, in order
        self._retry_at = 0.0
        self._index = 0
        self._fh: IO[bytes] | None = None
        self._mcap: Writer | None = None
        self._path: Path | None = None
        self._ident: tuple[int, int] | None = None  # (st_dev, st_ino) of the open file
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
        #: messages received while no file could be written (key, payload, recv_s, entry, size), oldest first
        self._backlog: collections.deque[tuple[str, bytes, float, Entry, int]] = collections.deque()

    # ------------------------------------------------------------------ public
    @property
    def current_path(self) -> Path | None:
        return self._path

    @property
    def lost(self) -> int:
        """Messages given to :meth:`write` that are in no file (and will not be)."""
        return sum(self.stats[k] for k in LOSS_COUNTERS)

    def set_params(self, params: RecorderParams) -> None:
        """New parameters; size/duration/flush/backlog/reserve apply at once, chunk size at the next file."""
        self.params = params
        self._trim_backlog(0)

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
        if self._mcap is None:
            self._try_open(recv_s)
        if self._backlog and self._mcap is not None:
            self._drain_backlog()
        if self._mcap is None or self._backlog or not self._record(key, payload, recv_s, entry):
            self._keep(key, payload, recv_s, entry)

    def tick(self, now: float) -> None:
        """Periodic work: flush + fsync on cadence (and the free-space check), rotation by duration, retry after
        an error (then the backlog goes into the new file)."""
        if self._mcap is None:
            if self.error is not None and now >= self._retry_at:
                self._try_open(now)
            if self._mcap is None:
                return
        if self._backlog:
            self._drain_backlog()
            if self._mcap is None:
                return
        pol = self._policy()
        if pol.rotate_due(self._size_flushed + self._unflushed_bytes, self._opened_s, now):
            self._rotate(now)
            return
        if pol.flush_due(self._last_flush_s, now):
            self.flush(now, fsync=pol.fsync_due(self._last_fsync_s, now))

    def flush(self, now: float, fsync: bool = False) -> None:
        """Close the open chunk and write it out (and fsync if asked); checks the file still exists and that the
        file system keeps its free-space reserve (below it: the file is finished and closed)."""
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
            return
        self._check_space(now)

    def close(self, now: float) -> None:
        """Finish the current file (summary, footer) and close it. The backlog goes into a file first if one can be
        written (a last attempt, whatever the retry period); what cannot be written is counted ``lost_at_stop``."""
        if self._backlog:
            if self._mcap is None:
                self._retry_at = now
                self._try_open(now)
            self._drain_backlog()
        self._finish(now)
        if self._backlog:
            n = len(self._backlog)
            self.stats["lost_at_stop"] += n
            self._backlog.clear()
            self._backlog_changed(0, 0)
            log.error("%d messages kept in memory could not be written before stopping (%s)", n, self.error)

    # ------------------------------------------------------------------ backlog
    def _keep(self, key: str, payload: bytes, recv_s: float, entry: Entry) -> None:
        size = len(payload) + len(key) + _BACKLOG_OVERHEAD_B
        if not self._trim_backlog(size):
            self.stats["dropped_backlog_full"] += 1  # larger than the whole backlog
            return
        self._backlog.append((key, payload, recv_s, entry, size))
        self._backlog_changed(1, size)

    def _trim_backlog(self, room: int) -> bool:
        """Drop the oldest backlog entries (counted) until ``room`` more bytes fit; False if they never can."""
        limit = int(self.params.backlog_max_mb * 1e6)
        if room > limit:
            return False
        while self._backlog and self.stats["backlog_bytes"] + room > limit:
            *_, size = self._backlog.popleft()
            self._backlog_changed(-1, -size)
            self.stats["dropped_backlog_full"] += 1
        return True

    def _backlog_changed(self, d_msgs: int, d_bytes: int) -> None:
        if not self._backlog:  # exact zero when empty
            self.stats["backlog_messages"] = self.stats["backlog_bytes"] = 0
            return
        self.stats["backlog_messages"] += d_msgs
        self.stats["backlog_bytes"] += d_bytes

    def _drain_backlog(self) -> None:
        """Write the backlog, oldest first, while a file is open."""
        while self._backlog and self._mcap is not None:
            key, payload, recv_s, entry, size = self._backlog.popleft()
            self._backlog_changed(-1, -size)
            if not self._record(key, payload, recv_s, entry):  # no file any more (rotation failed): back in front
                self._backlog.appendleft((key, payload, recv_s, entry, size))
                self._backlog_changed(1, size)

    # ------------------------------------------------------------------ internals
    def _record(self, key: str, payload: bytes, recv_s: float, entry: Entry) -> bool:
        """Add one message to the open file. False (nothing counted) if no file is open after a due rotation; True
        when the message was recorded or counted lost."""
        if self._mcap is not None and self._policy().rotate_due(self._size_flushed + self._unflushed_bytes,
                                                                self._opened_s, recv_s):
            self._rotate(recv_s)
        if self._mcap is None:
            return False
        try:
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
            return True
        self.stats["recorded"] += 1
        self.stats["recorded_bytes"] += len(payload)
        if entry.kind == "schemaless":
            self.stats["schemaless"] += 1
        elif entry.kind == "invalid":
            self.stats["invalid"] += 1
        self._unflushed_msgs += 1
        self._file_msgs += 1
        self._unflushed_bytes += len(payload) + len(entry.topic) // 8 + _MSG_OVERHEAD_B
        return True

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

    def _reserve_bytes(self) -> int:
        return int(self.params.min_free_space_mb * 1e6)

    def _check_space(self, now: float) -> None:
        """Below the reserve: finish the file (it keeps everything recorded) and wait for space."""
        reserve = self._reserve_bytes()
        if reserve <= 0 or self._mcap is None:
            return
        try:
            free = self._free_space(self.output_dir)
        except OSError:
            return  # the next write will tell
        if free >= reserve:
            return
        self.stats["low_space"] += 1
        where = self._path
        self._finish(now)
        if self.error is None:  # finished cleanly
            self._enter_error(f"disk nearly full: {free / 1e6:.2f} MB free below the {reserve / 1e6:g} MB "
                              f"reserve; closed {where}, keeping up to {self.params.backlog_max_mb:g} MB in memory "
                              f"until {2 * reserve / 1e6:g} MB are free", now)

    def _try_open(self, now: float) -> bool:
        if self.error is not None and now < self._retry_at:
            return False
        fh = None
        path = None
        try:
            os.makedirs(self.output_dir, exist_ok=True)
            need = 2 * self._reserve_bytes()
            if need > 0:
                free = self._free_space(self.output_dir)
                if free < need:
                    raise _DiskLow(errno.ENOSPC, f"{free / 1e6:.2f} MB free, a new file needs {need / 1e6:g} MB "
                                                 "(twice min_free_space_mb)")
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
            st = os.fstat(fh.fileno())
        except (OSError, ValueError) as exc:
            if fh is not None:
                self._close_quietly(fh)
                self._discard(path, None, 0, 0)  # what we created, whatever reached it
            self._fail(exc, now, path)
            return False
        self._fh, self._mcap, self._path = fh, w, path
        self._ident = (st.st_dev, st.st_ino)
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
        return True

    def _finish(self, now: float) -> None:
        if self._mcap is None or self._fh is None:
            return
        try:
            self._mcap.add_metadata("deckland_recorder_counters", {k: str(v) for k, v in self.stats.items()})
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
        self._path = self._ident = None
        self._unflushed_msgs = self._unflushed_bytes = self._file_msgs = 0  # all in the closed file

    def _rotate(self, now: float) -> None:
        self._finish(now)
        if self.error is None:
            self.stats["rotations"] += 1
            self._try_open(now)

    def _discard(self, path: Path | None, ident: tuple[int, int] | None, keep_bytes: int, kept_msgs: int) -> None:
        """After a write error: cut our file back to ``keep_bytes`` (its last good flush), or remove it if it
        holds no message. Only the file we opened (same device and inode), never another one by that name."""
        if path is None:
            return
        try:
            st = os.stat(path)
            if ident is not None and (st.st_dev, st.st_ino) != ident:
                return
            if not os.path.isfile(path):
                return
            if kept_msgs == 0:
                os.unlink(path)
                if path in self.files:
                    self.files.remove(path)
                self.stats["files_removed_empty"] += 1
                log.info("removed %s: no message reached it", path)
            elif st.st_size > keep_bytes:
                os.truncate(path, keep_bytes)
        except OSError as exc:
            log.debug("cannot clean up %s after the write error: %s", path, exc)

    def _fail(self, exc: BaseException, now: float, path: Path | None = None) -> None:
        where = path or self._path or self.output_dir
        detail = f"write failed on {where}: {exc}; retrying on a new file every {self.params.retry_period_s:g} s"
        if isinstance(exc, _DiskLow):
            self.stats["low_space"] += 1
            detail = f"disk full on {self.output_dir}: {exc.strerror}; retrying every {self.params.retry_period_s:g} s"
        else:
            self.stats["write_errors"] += 1
        self.stats["lost_write_error"] += self._unflushed_msgs
        kept = self._file_msgs - self._unflushed_msgs
        self._unflushed_msgs = self._unflushed_bytes = 0
        if self._fh is not None:
            self._close_quietly(self._fh)
            self._discard(self._path, self._ident, self._size_flushed, kept)
        self._fh = self._mcap = None
        self._path = self._ident = None
        self._enter_error(detail, now)

    def _enter_error(self, detail: str, now: float) -> None:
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
