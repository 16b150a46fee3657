"""Byte sources of the rtk-relay adapter, named in RTKLIB's own stream notation.

* ``tcpcli://HOST:PORT``: connect to rtkrcv's ``tcpsvr`` output; reconnect with a doubling backoff when it drops.
* ``tcpsvr://:PORT`` / ``tcpsvr://HOST:PORT``: listen for rtkrcv's ``tcpcli`` output; accept a new connection
  when the old one drops (a newer connection replaces an older one: rtkrcv reconnecting after a dead link).
* ``serial://DEVICE:BAUD[:BYTESIZE[:PARITY[:STOPBITS[:FLOW]]]]``: pyserial; ``ttyUSB0`` means ``/dev/ttyUSB0``;
  FLOW is off | rts | xon. Reopened with backoff after an error.
* ``file://PATH``: replayed at the recorded speed using the solutions' epoch times (a speed factor, or as fast as
  possible).

Each source is a thread that puts :class:`SourceEvent` items on a queue and has a stop path (``stop()``, then
``join()``). Stream I/O only: parsing is the core's job (the file pacing uses the pure epoch-time helpers).
"""

from __future__ import annotations

import logging
import os
import queue
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger("deckland.rtk-relay.source")

SOURCE_KINDS = ("tcpcli", "tcpsvr", "serial", "file")
SOURCE_HELP = ("tcpcli://HOST:PORT, tcpsvr://:PORT, tcpsvr://HOST:PORT, serial://DEVICE:BAUD "
               "(e.g. serial:///dev/ttyUSB0:115200 or serial://ttyUSB0:115200) or file://PATH")


@dataclass(frozen=True)
class SourceSpec:
    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    bytesize: int = 8
    parity: str = "N"
    stopbits: int = 1
    flow: str = "off"
    path: str = ""

    def describe(self) -> str:
        if self.kind in ("tcpcli", "tcpsvr"):
            return f"{self.kind}://{self.host}:{self.port}"
        if self.kind == "serial":
            return f"serial://{self.device}:{self.baud}"
        return f"file://{self.path}"


def _port(text: str, url: str) -> int:
    try:
        p = int(text)
    except ValueError:
        raise ValueError(f"source {url!r}: port {text!r} is not a number") from None
    if not 1 <= p <= 65535:
        raise ValueError(f"source {url!r}: port {p} out of range 1..65535")
    return p


def parse_source(url: str) -> SourceSpec:
    """Parse a source URL (see the module docstring); ValueError with the accepted forms otherwise."""
    kind, sep, rest = url.partition("://")
    if not sep or kind not in SOURCE_KINDS or not rest:
        raise ValueError(f"invalid source {url!r}: expected {SOURCE_HELP}")
    if kind in ("tcpcli", "tcpsvr"):
        rest = rest.rsplit("@", 1)[-1].split("/", 1)[0]  # RTKLIB allows user:passwd@host:port[/mntpnt]
        host, sep, port = rest.rpartition(":")
        if not sep:
            raise ValueError(f"invalid source {url!r}: missing :PORT (expected {SOURCE_HELP})")
        host = host.strip("[]")
        if kind == "tcpcli" and not host:
            raise ValueError(f"invalid source {url!r}: tcpcli needs a host, e.g. tcpcli://127.0.0.1:52001")
        return SourceSpec(kind, host=host, port=_port(port, url))
    if kind == "serial":
        parts = rest.split(":")
        if len(parts) < 2 or not parts[0]:
            raise ValueError(f"invalid source {url!r}: expected serial://DEVICE:BAUD, e.g. serial://ttyUSB0:115200")
        dev = parts[0] if parts[0].startswith("/") else "/dev/" + parts[0]
        try:
            baud = int(parts[1])
            bytesize = int(parts[2]) if len(parts) > 2 and parts[2] else 8
            parity = (parts[3] if len(parts) > 3 and parts[3] else "n").upper()[:1]
            stopbits = int(parts[4]) if len(parts) > 4 and parts[4] else 1
        except ValueError:
            raise ValueError(f"invalid source {url!r}: baud/bytesize/stopbits must be numbers") from None
        flow = parts[5].lower() if len(parts) > 5 and parts[5] else "off"
        if baud <= 0 or bytesize not in (5, 6, 7, 8) or parity not in "NEOMS" or stopbits not in (1, 2) or \
                flow not in ("off", "rts", "xon"):
            raise ValueError(f"invalid source {url!r}: serial://DEVICE:BAUD[:BYTESIZE:PARITY(n/e/o):STOPBITS:"
                             "FLOW(off/rts/xon)]")
        return SourceSpec(kind, device=dev, baud=baud, bytesize=bytesize, parity=parity, stopbits=stopbits,
                          flow=flow)
    path = rest.split("::", 1)[0]  # drop RTKLIB file options (::T, ::+S, ::xF)
    return SourceSpec(kind, path=path)


@dataclass
class SourceEvent:
    kind: str  # "data" | "connected" | "disconnected" | "eof"
    t: float  # time.time() at the event
    data: bytes = b""
    detail: str = ""


class Source(threading.Thread):
    """Base: a daemon thread emitting SourceEvents; ``connected``, ``connections``, ``reconnects`` for health."""

    def __init__(self, spec: SourceSpec, out: queue.Queue[SourceEvent], backoff_min_s: float = 0.5,
                 backoff_max_s: float = 5.0) -> None:
        super().__init__(name=f"rtk-source-{spec.kind}", daemon=True)
        self.spec = spec
        self.out = out
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self._stop_ev = threading.Event()
        self.connected = False
        self.connections = 0
        self.failures = 0
        self.dropped_events = 0
        self.finished = False

    @property
    def reconnects(self) -> int:
        return max(0, self.connections - 1)

    def stop(self) -> None:
        self._stop_ev.set()

    @property
    def stopping(self) -> bool:
        return self._stop_ev.is_set()

    def _emit(self, kind: str, data: bytes = b"", detail: str = "") -> None:
        """Queue an event; blocks while the queue is full (back-pressure on the stream), gives up when stopping."""
        ev = SourceEvent(kind, time.time(), data, detail)
        while True:
            try:
                self.out.put(ev, timeout=0.5)
                return
            except queue.Full:
                if self.stopping:
                    self.dropped_events += 1
                    return

    def _on_connected(self, detail: str) -> None:
        self.connections += 1
        self.connected = True
        log.info("%s connected (%s)%s", self.spec.describe(), detail,
                 f", reconnect #{self.reconnects}" if self.reconnects else "")
        self._emit("connected", detail=detail)

    def _on_disconnected(self, reason: str) -> None:
        if self.connected:
            self.connected = False
            log.warning("%s disconnected: %s", self.spec.describe(), reason)
            self._emit("disconnected", detail=reason)

    def _next_backoff(self, current: float | None) -> float:
        lo, hi = self.backoff_min_s, max(self.backoff_min_s, self.backoff_max_s)
        return lo if current is None else min(hi, max(lo, current * 2.0))


def _keepalive(sock: socket.socket) -> None:
    """Detect a dead peer (pulled cable, radio gone) within ~10 s instead of hours."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    for name, value in (("TCP_KEEPIDLE", 4), ("TCP_KEEPINTVL", 2), ("TCP_KEEPCNT", 3)):
        if hasattr(socket, name):
            sock.setsockopt(socket.IPPROTO_TCP, getattr(socket, name), value)


class TcpClientSource(Source):
    """Connects to HOST:PORT (rtkrcv tcpsvr); reconnects with a doubling backoff."""

    def run(self) -> None:
        delay: float | None = None
        last_fail_log = 0.0
        while not self.stopping:
            try:
                sock = socket.create_connection((self.spec.host, self.spec.port), timeout=2.0)
            except OSError as exc:
                self.failures += 1
                now = time.monotonic()
                if now - last_fail_log > 10.0:
                    last_fail_log = now
                    log.warning("%s: connect failed: %s (retrying)", self.spec.describe(), exc)
                delay = self._next_backoff(delay)
                self._stop_ev.wait(delay)
                continue
            _keepalive(sock)
            sock.settimeout(0.25)
            self._on_connected(f"to {self.spec.host}:{self.spec.port}")
            t_conn = time.monotonic()
            reason = "stopping"
            try:
                while not self.stopping:
                    try:
                        data = sock.recv(65536)
                    except TimeoutError:
                        continue
                    except OSError as exc:
                        reason = str(exc)
                        break
                    if not data:
                        reason = "closed by the server"
                        break
                    self._emit("data", data)
            finally:
                sock.close()
                self._on_disconnected(reason)
            if time.monotonic() - t_conn > 10.0:
                delay = None  # a healthy connection resets the backoff
            if not self.stopping:
                delay = self._next_backoff(delay)
                self._stop_ev.wait(delay)


class TcpServerSource(Source):
    """Listens on HOST:PORT (rtkrcv tcpcli connects to it); one client at a time, the newest wins."""

    def __init__(self, spec: SourceSpec, out: queue.Queue[SourceEvent], **kw: Any) -> None:
        super().__init__(spec, out, **kw)
        self.listener = socket.socket(socket.AF_INET6 if ":" in spec.host else socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((spec.host, spec.port))  # "" = every interface, as RTKLIB's ":PORT"
        except OSError:
            self.listener.close()
            raise
        self.listener.listen(4)
        self.listener.settimeout(0.25)
        self.replaced = 0

    def run(self) -> None:
        import select

        client: socket.socket | None = None
        try:
            while not self.stopping:
                rlist = [self.listener] + ([client] if client is not None else [])
                try:
                    ready, _, _ = select.select(rlist, [], [], 0.25)
                except OSError as exc:
                    log.warning("select failed: %s", exc)
                    break
                if self.listener in ready:
                    try:
                        new, addr = self.listener.accept()
                    except OSError:
                        new = None
                    if new is not None:
                        if client is not None:
                            self.replaced += 1
                            client.close()
                            self._on_disconnected("replaced by a new connection")
                        client = new
                        _keepalive(client)
                        client.setblocking(False)
                        self._on_connected(f"from {addr[0]}:{addr[1]}")
                        continue
                if client is not None and client in ready:
                    try:
                        data = client.recv(65536)
                    except BlockingIOError:
                        continue
                    except OSError as exc:
                        data, reason = b"", str(exc)
                    else:
                        reason = "closed by the client"
                    if data:
                        self._emit("data", data)
                    else:
                        client.close()
                        client = None
                        self._on_disconnected(reason)
        finally:
            if client is not None:
                client.close()
                self._on_disconnected("stopping")
            self.listener.close()


class SerialSource(Source):
    """Reads a serial port with pyserial; reopens it with backoff after an error."""

    def run(self) -> None:
        import serial  # pyserial

        s = self.spec
        delay: float | None = None
        last_fail_log = 0.0
        while not self.stopping:
            try:
                port = serial.Serial(port=s.device, baudrate=s.baud, bytesize=s.bytesize, parity=s.parity,
                                     stopbits=s.stopbits, rtscts=s.flow == "rts", xonxoff=s.flow == "xon",
                                     timeout=0.25)
            except (serial.SerialException, OSError, ValueError) as exc:
                self.failures += 1
                now = time.monotonic()
                if now - last_fail_log > 10.0:
                    last_fail_log = now
                    log.warning("%s: open failed: %s (retrying)", s.describe(), exc)
                delay = self._next_backoff(delay)
                self._stop_ev.wait(delay)
                continue
            self._on_connected(f"{s.device} at {s.baud} baud")
            reason = "stopping"
            t_open = time.monotonic()
            try:
                while not self.stopping:
                    try:
                        data = port.read(4096)
                    except (serial.SerialException, OSError) as exc:
                        reason = str(exc)
                        break
                    if data:
                        self._emit("data", data)
            finally:
                port.close()
                self._on_disconnected(reason)
            if time.monotonic() - t_open > 10.0:
                delay = None
            if not self.stopping:
                delay = self._next_backoff(delay)
                self._stop_ev.wait(delay)


class ReplayPacer:
    """Pure pacing of a recorded stream: the wall time at which each epoch is due.

    Gaps between epochs are kept (divided by ``speed``) up to ``max_gap_s``; larger gaps and steps back in time
    are shortened to 0 (a new segment). Time-of-day epochs (NMEA) wrap at midnight."""

    def __init__(self, speed: float, max_gap_s: float = 30.0) -> None:
        if not speed > 0.0:
            raise ValueError(f"replay speed must be > 0, got {speed}")
        self.speed = speed
        self.max_gap_s = max_gap_s
        self._last_epoch: float | None = None
        self._last_due = 0.0

    def due(self, epoch_s: float, wall_s: float) -> float:
        if self._last_epoch is None:
            self._last_epoch, self._last_due = epoch_s, wall_s
            return wall_s
        dt = epoch_s - self._last_epoch
        if dt < -43200.0:
            dt += 86400.0
        if dt < 0.0 or dt > self.max_gap_s:
            dt = 0.0
        self._last_epoch = epoch_s
        self._last_due += dt / self.speed
        return self._last_due


class FileSource(Source):
    """Replays a recorded solution file: at ``speed`` x the recorded rate, or as fast as possible (speed None)."""

    def __init__(self, spec: SourceSpec, out: queue.Queue[SourceEvent], epoch_of_line: Callable[[str], float | None],
                 speed: float | None = 1.0, max_gap_s: float = 30.0, **kw: Any) -> None:
        super().__init__(spec, out, **kw)
        self.epoch_of_line = epoch_of_line
        self.speed = speed
        self.max_gap_s = max_gap_s
        self.lines_sent = 0
        if not Path(spec.path).is_file():
            raise FileNotFoundError(f"source file not found: {spec.path}")

    def run(self) -> None:
        try:
            data = Path(self.spec.path).read_bytes()
        except OSError as exc:
            log.error("cannot read %s: %s", self.spec.path, exc)
            self.finished = True
            self._emit("eof", detail=str(exc))
            return
        self._on_connected(f"{len(data)} bytes, " + ("as fast as possible" if self.speed is None
                                                     else f"speed x{self.speed:g}"))
        if self.speed is None:
            for i in range(0, len(data), 65536):
                if self.stopping:
                    break
                self._emit("data", data[i:i + 65536])
            self.lines_sent = data.count(b"\n")
        else:
            pacer = ReplayPacer(self.speed, self.max_gap_s)
            pending: list[bytes] = []
            for raw in data.splitlines(keepends=True):
                if self.stopping:
                    break
                epoch = self.epoch_of_line(raw.decode("ascii", "replace").strip())
                if epoch is not None:
                    due = pacer.due(epoch, time.monotonic())
                    wait = due - time.monotonic()
                    if wait > 0.0:
                        if pending:
                            self._emit("data", b"".join(pending))
                            pending = []
                        if self._stop_ev.wait(wait):
                            break
                pending.append(raw)
                self.lines_sent += 1
            if pending and not self.stopping:
                self._emit("data", b"".join(pending))
        self.connected = False
        self.finished = True
        self._emit("eof", detail="end of file")


def make_source(spec: SourceSpec, out: queue.Queue[SourceEvent], *, epoch_of_line: Callable[[str], float | None],
                replay_speed: float | None = 1.0, backoff_min_s: float = 0.5, backoff_max_s: float = 5.0) -> Source:
    """Build (not start) the source for ``spec``. A tcpsvr source binds here: OSError if the port is taken."""
    kw: dict[str, Any] = {"backoff_min_s": backoff_min_s, "backoff_max_s": backoff_max_s}
    if spec.kind == "tcpcli":
        return TcpClientSource(spec, out, **kw)
    if spec.kind == "tcpsvr":
        return TcpServerSource(spec, out, **kw)
    if spec.kind == "serial":
        if not os.path.exists(spec.device):
            log.warning("serial device %s does not exist (yet); will keep trying", spec.device)
        return SerialSource(spec, out, **kw)
    return FileSource(spec, out, epoch_of_line, speed=replay_speed, **kw)
