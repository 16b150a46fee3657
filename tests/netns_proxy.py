"""A TCP proxy that can stall or cut the radio link, for the two-namespace tests (netem is not in this kernel).

    python netns_proxy.py --listen HOST:PORT --target HOST:PORT [--fault-s 8]

Forwards every connection, both ways, byte for byte (the zenoh TLS session runs through it unchanged). Signals:
- SIGUSR1: **stall** for ``--fault-s`` seconds: nothing is forwarded, the bytes are held and then delivered late, in
  order (a link that stops and then delivers old data: the radio retrying);
- SIGUSR2: **drop** for ``--fault-s`` seconds: every open connection is closed and new ones are refused until it
  ends (a link that loses the TCP connection; zenoh reconnects after it).
Prints one JSON line per event (listening, connection, fault start/end) with UNIX times.
"""

from __future__ import annotations

import argparse
import logging
import selectors
import signal
import socket
import sys
import threading
import time

from netns import emit

log = logging.getLogger("netns_proxy")



class Proxy:
    def __init__(self, listen: tuple[str, int], target: tuple[str, int], fault_s: float) -> None:
        self.target = target
        self.fault_s = fault_s
        self.stall_until = 0.0
        self.drop_until = 0.0
        self.lock = threading.Lock()
        self.pairs: list[tuple[socket.socket, socket.socket]] = []
        self.srv = socket.socket()
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(listen)
        self.srv.listen(8)
        self.sel = selectors.DefaultSelector()
        self.buf: dict[socket.socket, bytearray] = {}  # pending bytes to write to this socket
        self.peer: dict[socket.socket, socket.socket] = {}

    def stall(self, *_: object) -> None:
        self.stall_until = time.time() + self.fault_s
        emit(kind="stall", until=self.stall_until)

    def drop(self, *_: object) -> None:
        self.drop_until = time.time() + self.fault_s
        emit(kind="drop", until=self.drop_until)

    def _close_pair(self, s: socket.socket) -> None:
        for x in (s, self.peer.get(s)):
            if x is None:
                continue
            try:
                self.sel.unregister(x)
            except (KeyError, ValueError):
                pass
            x.close()
            self.buf.pop(x, None)
            self.peer.pop(x, None)

    def run(self) -> None:
        self.srv.setblocking(False)
        self.sel.register(self.srv, selectors.EVENT_READ)
        emit(kind="listening")
        faulted = False
        while True:
            now = time.time()
            stalled = now < self.stall_until
            dropping = now < self.drop_until
            if (stalled or dropping) != faulted:
                faulted = stalled or dropping
                if not faulted:
                    emit(kind="fault_end", pending=sum(len(b) for b in self.buf.values()))
            if dropping and self.peer:
                for s in list(self.peer):
                    if s in self.peer:
                        self._close_pair(s)
                emit(kind="dropped_connections")
            for key, _ in self.sel.select(0.05):
                s = key.fileobj
                assert isinstance(s, socket.socket)
                if s is self.srv:
                    try:
                        c, addr = self.srv.accept()
                    except BlockingIOError:
                        continue
                    if time.time() < self.drop_until:
                        c.close()
                        emit(kind="refused", peer=f"{addr[0]}:{addr[1]}")
                        continue
                    try:
                        u = socket.create_connection(self.target, timeout=3)
                    except OSError as exc:
                        c.close()
                        emit(kind="target_unreachable", error=str(exc))
                        continue
                    for x in (c, u):
                        x.setblocking(False)
                        x.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                        self.buf[x] = bytearray()
                        self.sel.register(x, selectors.EVENT_READ)
                    self.peer[c], self.peer[u] = u, c
                    emit(kind="connection", peer=f"{addr[0]}:{addr[1]}")
                    continue
                if s not in self.peer:
                    continue
                try:
                    data = s.recv(65536)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    data = b""
                if not data:
                    self._close_pair(s)
                    continue
                self.buf[self.peer[s]] += data
            if time.time() >= self.stall_until:
                for s, b in list(self.buf.items()):
                    if b:
                        try:
                            n = s.send(b)
                        except (BlockingIOError, InterruptedError):
                            continue
                        except OSError:
                            self._close_pair(s)
                            continue
                        del b[:n]


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--listen", required=True)
    p.add_argument("--target", required=True)
    p.add_argument("--fault-s", type=float, default=8.0)
    a = p.parse_args()
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)

    def addr(s: str) -> tuple[str, int]:
        h, _, port = s.rpartition(":")
        return h, int(port)

    proxy = Proxy(addr(a.listen), addr(a.target), a.fault_s)
    signal.signal(signal.SIGUSR1, proxy.stall)
    signal.signal(signal.SIGUSR2, proxy.drop)
    try:
        proxy.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
