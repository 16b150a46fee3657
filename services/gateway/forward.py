"""MAVLink forward: the autopilot link shared with ground stations (QGroundControl, MAVProxy) on UDP, so a crew can
watch and, if it wants, take over beside deckland on the same serial link (Debian has no mavlink-router).

    --forward udpout:HOST:PORT   (repeatable)

Every frame from the autopilot is sent, unchanged (its system id, sequence and signature kept), to every endpoint;
every well-formed frame a ground station sends back is written, unchanged, to the autopilot. Like MAVProxy's
``--out udpout:``: we send from an ephemeral port and take what comes back to it. Bytes that do not parse as MAVLink
(garbage, bad CRC) are counted and dropped, never sent to the autopilot. The gateway's own messages are not
forwarded (a GCS sees the autopilot, not the companion). One thread reads all endpoints; ``from_autopilot`` is
called from the link's reader thread and never blocks (UDP, non-blocking).
"""

from __future__ import annotations

import collections
import logging
import selectors
import socket
import threading
from collections.abc import Callable

from .mavcodec import new_mavlink


def parse_forward(url: str) -> tuple[str, int]:
    """``udpout:HOST:PORT`` -> (HOST, PORT). Raises ValueError."""
    url = url.strip()
    prefix = "udpout:"
    if not url.startswith(prefix):
        raise ValueError(f"invalid --forward {url!r}: expected udpout:HOST:PORT (a GCS listening on UDP, e.g. "
                         "QGroundControl's 14550)")
    host, sep, port = url[len(prefix):].rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"invalid --forward {url!r}: expected udpout:HOST:PORT")
    return host, int(port)


class _Endpoint:
    def __init__(self, url: str) -> None:
        self.url = url
        host, port = parse_forward(url)
        info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        self.addr = info[4]
        self.sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.parser = new_mavlink(255, 0)  # parses only; never sends


class Forwarder:
    """See the module docstring. ``to_autopilot(frame) -> bool`` writes one raw frame to the autopilot link."""

    def __init__(self, urls: list[str], to_autopilot: Callable[[bytes], bool],
                 log: logging.Logger | None = None) -> None:
        self.log = log or logging.getLogger("deckland.mavlink-gateway.forward")
        self.to_autopilot = to_autopilot
        self.endpoints = [_Endpoint(u) for u in urls]
        self.counters: collections.Counter[str] = collections.Counter()
        self._sel = selectors.DefaultSelector()
        for ep in self.endpoints:
            self._sel.register(ep.sock, selectors.EVENT_READ, ep)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        for ep in self.endpoints:
            self.log.info("MAVLink forward to %s", ep.url)
        self._thread = threading.Thread(target=self._run, name="mavlink-forward", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._sel.close()
        for ep in self.endpoints:
            ep.sock.close()

    def from_autopilot(self, frame: bytes) -> None:
        """One raw autopilot frame -> every endpoint (drops, never blocks)."""
        for ep in self.endpoints:
            try:
                ep.sock.sendto(frame, ep.addr)
                self.counters["to_gcs"] += 1
            except OSError:  # nobody listening (ICMP unreachable), buffer full: the GCS just misses a frame
                self.counters["to_gcs_dropped"] += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._sel.select(0.1):
                ep: _Endpoint = key.data
                try:
                    data = ep.sock.recv(65536)
                except OSError:  # e.g. ICMP port unreachable reported on the next read
                    continue
                self._from_gcs(ep, data)

    def _from_gcs(self, ep: _Endpoint, data: bytes) -> None:
        try:
            msgs = ep.parser.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raised on a malformed frame: count, resynchronise, continue
            self.counters["from_gcs_bad"] += 1
            self.log.warning("malformed MAVLink from %s: %s", ep.url, exc)
            ep.parser = new_mavlink(255, 0)
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.counters["from_gcs_bad"] += 1
                continue
            if self.to_autopilot(bytes(msg.get_msgbuf())):
                self.counters["from_gcs"] += 1
            else:
                self.counters["from_gcs_dropped"] += 1
