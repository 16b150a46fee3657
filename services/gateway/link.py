"""MAVLink transport: a pymavlink ``mavutil.mavlink_connection`` (TCP client, UDP in/out, serial), MAVLink 2,
one reader thread, reconnection with exponential backoff, counted malformed frames, a clean stop path.

Endpoints:
    tcp:HOST:PORT        connect to an autopilot / SITL / the deckland sim (SITL serves TCP 5760)
    udp:HOST:PORT        listen on HOST:PORT (same as udpin:, as in MAVProxy / SITL ``--out``)
    udpin:HOST:PORT      listen
    udpout:HOST:PORT     send to HOST:PORT (answers come back to our port)
    /dev/ttyXXX          serial port at ``baud`` (e.g. a PixHawk TELEM port, 921600 or 57600)

The reader thread parses bytes with its own MAVLink 2 parser and calls ``on_message(msg, recv_s)`` for every good
message (``recv_s`` = ``time.time()`` when the bytes arrived) and ``on_link(up, generation, detail)`` on every
connection change. Malformed bytes (bad prefix, bad CRC, garbage) are counted in ``counters["bad_data"]``, never
fatal. ``send(msg)`` is thread-safe; while the link is down messages are dropped and counted.
"""

from __future__ import annotations

import collections
import logging
import select
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from .mavcodec import new_mavlink

_CONNECT_LOCK = threading.Lock()


def parse_endpoint(url: str) -> tuple[str, str]:
    """Validate an endpoint; returns (kind, url) with kind in tcp, udp, serial. Raises ValueError."""
    url = url.strip()
    for prefix, kind in (("tcp:", "tcp"), ("udpin:", "udp"), ("udpout:", "udp"), ("udp:", "udp")):
        if url.startswith(prefix):
            host, sep, port = url[len(prefix):].rpartition(":")
            if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
                raise ValueError(f"invalid autopilot endpoint {url!r}: expected {prefix}HOST:PORT")
            return kind, url
    if url.startswith("serial:"):
        url = url[len("serial:"):]
    if url.startswith("/dev/") or url.upper().startswith("COM"):
        return "serial", url
    raise ValueError(f"invalid autopilot endpoint {url!r}: expected tcp:HOST:PORT, udp:HOST:PORT, "
                     "udpin:HOST:PORT, udpout:HOST:PORT or a serial device such as /dev/ttyACM0")


class _LinkDown(Exception):
    pass


class MavlinkLink:
    """One MAVLink connection to the autopilot, kept up by a reader thread. See the module docstring."""

    def __init__(self, url: str, *, on_message: Callable[[Any, float], None],
                 on_link: Callable[[bool, int, str], None] | None = None, baud: int = 921600,
                 source_system: int = 1, source_component: int = 191, reconnect_min_s: float = 0.2,
                 reconnect_max_s: float = 5.0, idle_timeout_s: float = 5.0, connect_timeout_s: float = 3.0,
                 log: logging.Logger | None = None) -> None:
        self.kind, self.url = parse_endpoint(url)
        self.baud = baud
        self.source_system = source_system
        self.source_component = source_component
        self.reconnect_min_s = reconnect_min_s
        self.reconnect_max_s = reconnect_max_s
        self.idle_timeout_s = idle_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.log = log or logging.getLogger("deckland.mavlink-gateway.link")
        self.on_message = on_message
        self.on_link = on_link
        self.counters: collections.Counter[str] = collections.Counter()
        self.generation = 0
        self._tx_mav = new_mavlink(source_system, source_component)
        self._lock = threading.Lock()
        self._conn: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bad_log_s = 0.0

    # ------------------------------------------------------------------ public
    @property
    def connected(self) -> bool:
        return self._conn is not None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="mavlink-link", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 3.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._close()

    def send(self, msg: Any) -> bool:
        """Pack (MAVLink 2, our sysid/compid, next sequence number) and write one message. False if dropped."""
        with self._lock:
            conn = self._conn
            if conn is None:
                self.counters["tx_dropped"] += 1
                return False
            buf = msg.pack(self._tx_mav)
            try:
                if self.kind == "tcp":
                    conn.port.sendall(buf)
                elif self.kind == "udp":
                    conn.write(buf)
                else:
                    conn.port.write(buf)
            except OSError as exc:
                self.counters["tx_errors"] += 1
                self.log.warning("write to %s failed: %s", self.url, exc)
                if self.kind == "tcp":
                    try:
                        conn.port.shutdown(socket.SHUT_RDWR)  # the reader sees it and reconnects
                    except OSError:
                        pass
                return False
            self.counters["tx_messages"] += 1
            return True

    # ------------------------------------------------------------------ internals
    def _open(self) -> Any:
        if self.kind == "tcp":
            with _CONNECT_LOCK:  # pymavlink connects a blocking socket: bound the wait
                old = socket.getdefaulttimeout()
                socket.setdefaulttimeout(self.connect_timeout_s)
                try:
                    conn = mavutil.mavlink_connection(self.url, source_system=self.source_system,
                                                      source_component=self.source_component, retries=0,
                                                      autoreconnect=False)
                finally:
                    socket.setdefaulttimeout(old)
            conn.port.settimeout(2.0)  # writes may block up to 2 s; reads only after select()
            return conn
        if self.kind == "udp":
            return mavutil.mavlink_connection(self.url, source_system=self.source_system,
                                              source_component=self.source_component)
        # mavserial directly: mavlink_connection() would take a path with ':' (/dev/serial/by-path/...) for UDP
        return mavutil.mavserial(self.url, baud=self.baud, source_system=self.source_system,
                                 source_component=self.source_component, autoreconnect=False)

    def _close(self) -> None:
        with self._lock:
            conn, self._conn = self._conn, None
        if conn is not None:
            try:
                conn.close()
            except OSError:
                pass

    def _run(self) -> None:
        backoff = self.reconnect_min_s
        failures = 0
        while not self._stop.is_set():
            try:
                conn = self._open()
            except (OSError, ValueError) as exc:
                failures += 1
                self.counters["connect_failures"] += 1
                if failures == 1 or failures % 20 == 0:
                    self.log.warning("cannot open %s (%s); retrying (attempt %d, next in %.1f s)",
                                     self.url, exc, failures, backoff)
                if self._stop.wait(backoff):
                    break
                backoff = min(backoff * 2.0, self.reconnect_max_s)
                continue
            failures = 0
            with self._lock:
                self._conn = conn
            self.generation += 1
            if self.generation > 1:
                self.counters["reconnects"] += 1
            self.log.info("autopilot link %s up (connection %d)", self.url, self.generation)
            started = time.monotonic()
            detail = "stopped"
            if self.on_link is not None:
                self.on_link(True, self.generation, self.url)
            try:
                self._read_loop(conn)
            except (OSError, _LinkDown) as exc:
                detail = str(exc) or type(exc).__name__
                self.counters["link_lost"] += 1
                self.log.warning("autopilot link %s lost: %s", self.url, detail)
            finally:
                self._close()
                if self.on_link is not None:
                    self.on_link(False, self.generation, detail)
            if time.monotonic() - started > 5.0:
                backoff = self.reconnect_min_s
            if self._stop.wait(backoff):
                break
            backoff = min(backoff * 2.0, self.reconnect_max_s)

    def _read_chunk(self, conn: Any) -> bytes:
        if self.kind == "tcp":
            try:
                data = conn.port.recv(65536)
            except (BlockingIOError, TimeoutError):
                return b""
            if not data:
                raise _LinkDown("peer closed the connection")
            return data
        if self.kind == "udp":
            return bytes(conn.recv() or b"")
        port = conn.port
        return bytes(port.read(max(1, port.in_waiting)))

    def _read_loop(self, conn: Any) -> None:
        parser = new_mavlink(self.source_system, self.source_component)
        fd = conn.port.fileno()
        last_rx = time.monotonic()
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                if (self.kind == "tcp" and self.idle_timeout_s > 0
                        and time.monotonic() - last_rx > self.idle_timeout_s):
                    raise _LinkDown(f"no data for {self.idle_timeout_s:g} s")
                continue
            data = self._read_chunk(conn)
            if not data:
                continue
            recv_s = time.time()
            last_rx = time.monotonic()
            self.counters["rx_bytes"] += len(data)
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception as exc:  # pymavlink raised on a malformed frame: count, resynchronise, continue
                self._bad(f"parser error: {exc}")
                parser = new_mavlink(self.source_system, self.source_component)
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self._bad(getattr(msg, "reason", "bad data"))
                    continue
                self.counters["rx_messages"] += 1
                try:
                    self.on_message(msg, recv_s)
                except Exception:  # a bug in the handler must not kill the link
                    self.counters["handler_errors"] += 1
                    self.log.exception("handling %s failed", msg.get_type())

    def _bad(self, reason: str) -> None:
        self.counters["bad_data"] += 1
        now = time.monotonic()
        if now - self._bad_log_s > 5.0:
            self._bad_log_s = now
            self.log.warning("malformed MAVLink data from %s: %s (%d so far)", self.url, reason,
                             self.counters["bad_data"])
