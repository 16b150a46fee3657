"""A non-blocking TCP server driven by the caller's ``selectors`` loop (shared by the simulator's servers).

The listening socket and every client socket are registered on the caller's selector with ``data`` = a
callback ``(sock, mask) -> None``; the caller's loop calls it. Each client has an output buffer sent as the
socket accepts it; EVENT_WRITE interest is switched on only while bytes are pending.
Subclasses (``mavlink_server.MavlinkServer``, ``service.LineServer``) customise it through hooks:
:meth:`SelectorTcpServer._make_client`, :meth:`_on_listening`, :meth:`_on_accepted`, :meth:`_on_closed`,
:meth:`_on_data`, and the class attributes ``name``, ``recv_size``, ``max_out_buffer`` and the counter names.
Not thread-safe: call everything from the loop thread.
"""

from __future__ import annotations

import collections
import logging
import selectors
import socket
from typing import Any


class TcpClient:
    """One connected client: its socket, peer address, pending output and state."""

    def __init__(self, sock: socket.socket, addr: Any) -> None:
        self.sock = sock
        self.addr = addr
        self.out = bytearray()
        self.writing = False  # EVENT_WRITE interest registered
        self.closed = False


class SelectorTcpServer:
    """Listen on ``host:port`` (0 = any free port), accept clients, read them and flush their output.

    Attributes a subclass may set: ``name`` (in the "cannot listen" error), ``recv_size`` (bytes per read),
    ``max_out_buffer`` (a client with more pending after a flush is dropped; None = no limit),
    ``accepted_counter``, ``closed_counter``, ``slow_counter`` (names in ``counters``; None = not counted).
    """

    name = "TCP"
    recv_size = 4096
    max_out_buffer: int | None = None
    accepted_counter: str | None = None
    closed_counter: str | None = None
    slow_counter: str | None = None

    def __init__(self, host: str, port: int, counters: collections.Counter[str], log: logging.Logger) -> None:
        self.host = host
        self.requested_port = port
        self.counters = counters
        self.log = log
        self.clients: list[Any] = []
        self._listen: socket.socket | None = None
        self._sel: selectors.BaseSelector | None = None

    # ------------------------------------------------------------------ hooks
    def _make_client(self, conn: socket.socket, addr: Any) -> TcpClient:
        return TcpClient(conn, addr)

    def _on_listening(self) -> None:
        """Called once the server listens (``self.port`` is known)."""

    def _on_accepted(self, c: Any) -> None:
        """Called after a client was accepted, registered and counted (log it, send it its first bytes)."""

    def _on_closed(self, c: Any, why: str) -> None:
        """Called after a client was closed, removed and counted."""

    def _on_data(self, c: Any, data: bytes) -> None:
        """Bytes read from a client (never empty); discarded by default."""

    # ------------------------------------------------------------------ sockets
    @property
    def port(self) -> int:
        assert self._listen is not None, "open() first"
        return self._listen.getsockname()[1]

    def open(self, sel: selectors.BaseSelector) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, self.requested_port))
        except OSError as exc:
            s.close()
            raise ValueError(f"{self.name} server cannot listen on {self.host}:{self.requested_port}: {exc}") from exc
        s.listen(8)
        s.setblocking(False)
        self._listen, self._sel = s, sel
        sel.register(s, selectors.EVENT_READ, self._on_accept)
        self._on_listening()

    def close(self) -> None:
        for c in list(self.clients):
            self._drop(c, "server closing")
        if self._listen is not None and self._sel is not None:
            self._sel.unregister(self._listen)
            self._listen.close()
            self._listen = None

    def _on_accept(self, sock: socket.socket, mask: int) -> None:
        try:
            conn, addr = sock.accept()
        except OSError:
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        c = self._make_client(conn, addr)
        self.clients.append(c)
        assert self._sel is not None
        self._sel.register(conn, selectors.EVENT_READ, lambda s, m, c=c: self._on_client(c, m))
        if self.accepted_counter:
            self.counters[self.accepted_counter] += 1
        self._on_accepted(c)

    def _drop(self, c: TcpClient, why: str) -> None:
        if c.closed:
            return
        c.closed = True
        if self._sel is not None:
            try:
                self._sel.unregister(c.sock)
            except (KeyError, ValueError):
                pass
        try:
            c.sock.close()
        except OSError:
            pass
        if c in self.clients:
            self.clients.remove(c)
        if self.closed_counter:
            self.counters[self.closed_counter] += 1
        self._on_closed(c, why)

    def _on_client(self, c: TcpClient, mask: int) -> None:
        if mask & selectors.EVENT_READ:
            try:
                data = c.sock.recv(self.recv_size)
            except BlockingIOError:
                data = None
            except OSError as exc:
                self._drop(c, str(exc))
                return
            if data == b"":
                self._drop(c, "disconnected")
                return
            if data:
                self._on_data(c, data)
        if mask & selectors.EVENT_WRITE and not c.closed:
            self._flush(c)

    def _flush(self, c: TcpClient) -> None:
        """Send what the socket takes now; drop a client above ``max_out_buffer``; EVENT_WRITE while pending."""
        if c.closed:
            return
        while c.out:
            try:
                n = c.sock.send(c.out)
            except BlockingIOError:
                break
            except OSError as exc:
                self._drop(c, str(exc))
                return
            del c.out[:n]
        if self.max_out_buffer is not None and len(c.out) > self.max_out_buffer:
            if self.slow_counter:
                self.counters[self.slow_counter] += 1
            self._drop(c, f"not reading ({len(c.out)} bytes pending)")
            return
        want_write = bool(c.out)
        if want_write != c.writing and self._sel is not None:
            ev = selectors.EVENT_READ | (selectors.EVENT_WRITE if want_write else 0)
            self._sel.modify(c.sock, ev, lambda s, m, c=c: self._on_client(c, m))
            c.writing = want_write
