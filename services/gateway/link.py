"""MAVLink transport (TCP client, UDP in/out, serial: small socket/pyserial wrappers here), MAVLink 2 (pymavlink's
generated ardupilotmega dialect only: ``pymavlink.mavutil`` is not imported, it pulls in numpy and a second, MAVLink 1
dialect, about 16 MB of the gateway's memory), one reader thread, reconnection with exponential backoff, counted malformed frames, a clean stop path.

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

Identity: the autopilot's (system, component) id is configured (``autopilot``, default 1/1) and never learned;
good frames from any other id are dropped here, before the gateway sees them, and counted
(``rx_other_system``). Nothing on the link can become "the autopilot" by sending HEARTBEATs, at start or after a
silence.

Signing (optional, ``signing_key``: 32 bytes, see :func:`load_signing_key`): MAVLink 2 signing as ArduPilot does it
(SETUP_SIGNING / ``SIGNING`` parameters on the autopilot, the same secret). Every outgoing frame is signed with a
timestamp that never falls behind our clock; every incoming frame must carry a good signature with a timestamp
newer than the last one of its stream (link id, system, component): unsigned frames (``rx_unsigned_rejected``),
wrong signatures and replayed or stale timestamps (``rx_bad_signature``) are rejected and counted. The replay
state lives as long as the link object (across reconnects). The key itself is never logged.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import logging
import os
import select
import socket
import struct
import threading
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .mavcodec import new_mavlink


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


#: the largest UDP datagram read (MAVLink frames are at most 280 bytes; a datagram may carry several)
UDP_MAX_PACKET = 65535


class _TcpConn:
    """A TCP client socket (the autopilot, SITL or the sim serves TCP)."""

    def __init__(self, host: str, port: int, connect_timeout_s: float) -> None:
        self.port = socket.create_connection((host, port), timeout=connect_timeout_s)
        self.port.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def close(self) -> None:
        self.port.close()


class _UdpConn:
    """``udpin``/``udp``: listen on HOST:PORT and answer every address heard from (as MAVProxy and pymavlink do);
    ``udpout``: send to HOST:PORT (answers come back to our ephemeral port)."""

    def __init__(self, host: str, port: int, listen: bool) -> None:
        self.port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.listen = listen
        self.clients: list[tuple[str, int]] = []
        self.destination: tuple[str, int] | None = None
        if listen:
            self.port.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.port.bind((host, port))
        else:
            self.destination = (socket.gethostbyname(host), port)
        self.port.setblocking(False)

    def recv(self) -> bytes:
        try:
            data, addr = self.port.recvfrom(UDP_MAX_PACKET)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return b""
        if self.listen and addr not in self.clients:
            self.clients.append(addr)
        return data

    def write(self, buf: bytes) -> None:
        try:
            for addr in ([self.destination] if self.destination is not None else self.clients):
                self.port.sendto(buf, addr)
        except (BlockingIOError, ConnectionRefusedError):
            pass  # UDP: a full buffer or an ICMP "unreachable" from an earlier datagram drops this one

    def close(self) -> None:
        self.port.close()


class _SerialConn:
    def __init__(self, device: str, baud: int) -> None:
        import serial  # pyserial

        self.port = serial.Serial(device, baud, timeout=0, dsrdtr=False, rtscts=False, xonxoff=False)

    def close(self) -> None:
        self.port.close()


#: MAVLink 2 signing timestamps count 10 us units since 2015-01-01 00:00:00 UTC
SIGNING_EPOCH_UNIX_S = 1420070400
SIGNING_KEY_BYTES = 32


def signing_timestamp(unix_s: float) -> int:
    """The MAVLink 2 signing timestamp (10 us since 2015) of a UNIX time."""
    return int(max(0.0, unix_s - SIGNING_EPOCH_UNIX_S) * 100_000)


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing secret from a file: 32 raw bytes, or 64 hexadecimal digits (surrounding
    whitespace ignored; MAVProxy's ``signing setup`` passphrase key is sha256(passphrase): store that digest).
    Raises ValueError saying what is wrong with the file (never its content)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read the MAVLink signing key file {p}: {exc.strerror or exc}") from None
    if len(data) == SIGNING_KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * SIGNING_KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ValueError(f"MAVLink signing key file {p}: expected {SIGNING_KEY_BYTES} raw bytes or "
                     f"{2 * SIGNING_KEY_BYTES} hex digits, found {len(data)} bytes that are neither")


def key_file_is_private(path: str | Path) -> bool:
    """False if group or others may read the key file (the caller warns)."""
    return not (os.stat(path).st_mode & 0o077)


def new_signing(key: bytes, link_id: int = 0, unix_s: float | None = None) -> Any:
    """A pymavlink signing state: sign outgoing frames, accept only good signatures (no unsigned frame at all)."""
    if len(key) != SIGNING_KEY_BYTES:
        raise ValueError(f"a MAVLink signing key has {SIGNING_KEY_BYTES} bytes, not {len(key)}")
    if not 0 <= link_id <= 255:
        raise ValueError(f"MAVLink signing link id must be in 0..255, got {link_id}")
    sig = mavlink2.MAVLinkSigning()
    sig.secret_key = bytes(key)
    sig.sign_outgoing = True
    sig.link_id = link_id
    sig.allow_unsigned_callback = _refuse_unsigned
    sig.timestamp = signing_timestamp(time.time() if unix_s is None else unix_s)
    return sig


_SIGN_TS = struct.Struct("<IH")
#: a new stream may start at most this far (10 us units: 60 s) behind our timestamp, as in MAVLink's C library
_NEW_STREAM_SLACK = 6_000_000


def _check_signature(self: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """``MAVLink.check_signature`` with the signature verified *before* the stream's timestamp moves: pymavlink
    records the timestamp first, so one forged frame with a future timestamp would lock the genuine stream out."""
    sig = self.signing
    h = hashlib.sha256(sig.secret_key)
    h.update(msgbuf[:-6])
    if not hmac.compare_digest(h.digest()[:6], bytes(msgbuf[-6:])):
        return False
    tlow, thigh = _SIGN_TS.unpack(bytes(msgbuf[-12:-6]))
    timestamp = tlow + (thigh << 32)
    stream = (msgbuf[-13], src_system, src_component)
    last = sig.stream_timestamps.get(stream)
    if last is not None:
        if timestamp <= last:
            return False  # replayed (or reordered)
    elif timestamp + _NEW_STREAM_SLACK < sig.timestamp:
        return False  # a new stream that starts in the past: a recording
    sig.stream_timestamps[stream] = timestamp
    sig.timestamp = max(sig.timestamp, timestamp)
    return True


def attach_signing(mav: Any, signing: Any) -> Any:
    """Give a pymavlink ``MAVLink`` object a signing state (from :func:`new_signing`) and the corrected signature
    check; returns ``mav``."""
    mav.signing = signing
    mav.check_signature = types.MethodType(_check_signature, mav)
    return mav


def _refuse_unsigned(_mav: Any, _msg_id: int) -> bool:
    return False  # pymavlink counts it in signing.reject_count


def _frame_ids(frame: bytes) -> tuple[bool, int, int]:
    """(signed, sysid, compid) from a raw MAVLink frame's header (v2: 0xFD, v1: 0xFE)."""
    if len(frame) >= 7 and frame[0] == 0xFD:
        return bool(frame[2] & 0x01), frame[5], frame[6]
    if len(frame) >= 5 and frame[0] == 0xFE:
        return False, frame[3], frame[4]
    return False, -1, -1


class MavlinkLink:
    """One MAVLink connection to the autopilot, kept up by a reader thread. See the module docstring."""

    def __init__(self, url: str, *, on_message: Callable[[Any, float], None],
                 on_link: Callable[[bool, int, str], None] | None = None, baud: int = 921600,
                 source_system: int = 1, source_component: int = 191, reconnect_min_s: float = 0.2,
                 reconnect_max_s: float = 5.0, idle_timeout_s: float = 5.0, connect_timeout_s: float = 3.0,
                 autopilot: tuple[int, int] = (1, 1), signing_key: bytes | None = None, signing_link_id: int = 0,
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
        for name, v in zip(("system", "component"), autopilot, strict=True):
            if not 1 <= v <= 255:
                raise ValueError(f"autopilot {name} id must be in 1..255, got {v}")
        self.autopilot = (int(autopilot[0]), int(autopilot[1]))
        self.signing = signing_key is not None
        self._tx_mav = new_mavlink(source_system, source_component)
        #: receive-side signing state (stream timestamps: the replay protection), kept across parsers/reconnects
        self._rx_signing: Any = None
        if signing_key is not None:
            attach_signing(self._tx_mav, new_signing(signing_key, signing_link_id))
            self._rx_signing = new_signing(signing_key, signing_link_id)
        self._other_log_s = 0.0
        self._reject_log_s = 0.0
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
            if self.signing:  # never behind our clock (a new stream more than 60 s old is refused)
                sig = self._tx_mav.signing
                sig.timestamp = max(sig.timestamp, signing_timestamp(time.time()))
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

    def send_raw(self, frame: bytes) -> bool:
        """Write one already-packed frame unchanged (the MAVLink forward: a GCS's frames keep their own system id,
        sequence and signature). Thread-safe; False if dropped (link down, write error)."""
        with self._lock:
            conn = self._conn
            if conn is None:
                self.counters["tx_raw_dropped"] += 1
                return False
            try:
                if self.kind == "tcp":
                    conn.port.sendall(frame)
                elif self.kind == "udp":
                    conn.write(frame)
                else:
                    conn.port.write(frame)
            except OSError as exc:
                self.counters["tx_errors"] += 1
                self.log.warning("raw write to %s failed: %s", self.url, exc)
                return False
            self.counters["tx_raw"] += 1
            return True

    # ------------------------------------------------------------------ internals
    def _open(self) -> Any:
        kind, _, rest = self.url.partition(":")
        if self.kind in ("tcp", "udp"):
            host, _, port = rest.rpartition(":")
            if self.kind == "tcp":
                conn = _TcpConn(host, int(port), self.connect_timeout_s)
                conn.port.settimeout(2.0)  # writes may block up to 2 s; reads only after select()
                return conn
            return _UdpConn(host, int(port), listen=kind != "udpout")
        return _SerialConn(self.url, self.baud)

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

    def _new_parser(self) -> Any:
        parser = new_mavlink(self.source_system, self.source_component)
        if self._rx_signing is not None:
            attach_signing(parser, self._rx_signing)
        return parser

    def _read_loop(self, conn: Any) -> None:
        parser = self._new_parser()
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
            last_rx = time.monotonic()
            parser = self.feed(parser, data, time.time())

    def feed(self, parser: Any, data: bytes, recv_s: float) -> Any:
        """One chunk of bytes from the autopilot link through the parser, the signature and identity checks, to
        ``on_message``; never raises. Returns the parser to use next (a new one after a parser error)."""
        self.counters["rx_bytes"] += len(data)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raised on a malformed frame: count, resynchronise, continue
            self._bad(f"parser error: {exc}")
            return self._new_parser()
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                reason = getattr(msg, "reason", "bad data")
                if reason == "Invalid signature":
                    self._rejected(bytes(msg.data))
                else:
                    self._bad(reason)
                continue
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if src != self.autopilot:
                self._other(src, msg.get_type())
                continue
            self.counters["rx_messages"] += 1
            try:
                self.on_message(msg, recv_s)
            except Exception:  # a bug in the handler must not kill the link
                self.counters["handler_errors"] += 1
                self.log.exception("handling %s failed", msg.get_type())
        return parser

    def _other(self, src: tuple[int, int], mtype: str) -> None:
        self.counters["rx_other_system"] += 1
        now = time.monotonic()
        if now - self._other_log_s > 5.0:
            self._other_log_s = now
            self.log.warning("ignoring MAVLink %s from sysid %d compid %d on %s: the autopilot is sysid %d compid %d "
                             "(%d ignored so far)", mtype, *src, self.url, *self.autopilot,
                             self.counters["rx_other_system"])

    def _rejected(self, frame: bytes) -> None:
        signed, sysid, compid = _frame_ids(frame)
        what = "rx_bad_signature" if signed else "rx_unsigned_rejected"
        self.counters[what] += 1
        now = time.monotonic()
        if now - self._reject_log_s > 5.0:
            self._reject_log_s = now
            self.log.warning("rejected %s MAVLink frame from sysid %d compid %d on %s (%d unsigned, %d bad signature "
                             "or replayed timestamp so far)",
                             "a badly signed or replayed" if signed else "an unsigned", sysid, compid, self.url,
                             self.counters["rx_unsigned_rejected"], self.counters["rx_bad_signature"])

    def _bad(self, reason: str) -> None:
        self.counters["bad_data"] += 1
        now = time.monotonic()
        if now - self._bad_log_s > 5.0:
            self._bad_log_s = now
            self.log.warning("malformed MAVLink data from %s: %s (%d so far)", self.url, reason,
                             self.counters["bad_data"])
