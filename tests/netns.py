"""Two computers on one machine: two Linux network namespaces joined by a veth pair (the radio link).

Needs root (CI runs as root). Everything created here (namespaces, the veth pair, processes started in the
namespaces) is removed by ``close()``, which the context manager calls even when the test fails.

    with Link() as link:
        p = link.start("air", ["deckland", "run", "router", ...], "air-router")
        link.down(); link.up(); link.limit_rate("1mbit")
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

log = logging.getLogger("tests.netns")

#: the TCP buffer settings both field computers get (deploy/sysctl): every link test runs with them
LINK_SYSCTL = Path(__file__).resolve().parent.parent / "deploy" / "sysctl" / "90-deckland-link.conf"


def available() -> str | None:
    """None if namespaces can be made here, else the reason (for pytest.skip)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2 (`ip`) not installed"
    probe = f"dlp{uuid.uuid4().hex[:8]}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create a network namespace: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


_EMIT_LOCK = threading.Lock()


def emit(**kw: object) -> None:
    """One JSON line on stdout, the helper scripts' report to their test. Whole lines under a lock: zenoh calls back
    from several threads, and print() writes the text and its newline separately (two events glued on one line were
    lost to the test's line parser)."""
    line = json.dumps({"t": time.time(), **kw}) + "\n"
    with _EMIT_LOCK:
        sys.stdout.write(line)
        sys.stdout.flush()


def _ip(*args: str, ns: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    cmd = ["ip", *(["-n", ns] if ns else []), *args]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr.strip()}")
    return r


@dataclass
class Proc:
    name: str
    ns: str
    popen: subprocess.Popen
    log_path: Path
    _thread: threading.Thread | None = None

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""


@dataclass
class Link:
    """Namespaces ``ground`` and ``air`` (unique names), addresses ``ground_ip``/``air_ip`` on a /30."""

    log_dir: Path | None = None
    #: a second veth pair that no fault touches: the simulator's "physical" wires to the vehicle (the autopilot's UART
    #: and the vehicle's GNSS receiver are on the airborne computer in the field, not behind the radio link)
    world: bool = False
    #: sysctl settings applied in both namespaces (they are per namespace: the host's own stay as they are)
    sysctl_file: Path | None = LINK_SYSCTL
    tag: str = field(default_factory=lambda: uuid.uuid4().hex[:6])
    procs: list[Proc] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.ns = {"ground": f"dl-g-{self.tag}", "air": f"dl-a-{self.tag}"}
        self.veth = {"ground": f"dlg{self.tag}", "air": f"dla{self.tag}"}  # <= 15 characters
        # a random /30 in 10.0.0.0/8: the namespaces are private, but a unique subnet keeps parallel runs apart
        a, b, c = random.randrange(1, 255), random.randrange(0, 256), random.randrange(0, 64) * 4
        self.addr = {"ground": f"10.{a}.{b}.{c + 1}", "air": f"10.{a}.{b}.{c + 2}"}
        w = (c + 128) % 256
        self.world_addr = {"ground": f"10.{a}.{b}.{w + 1}", "air": f"10.{a}.{b}.{w + 2}"}
        self.world_veth = {"ground": f"dlx{self.tag}", "air": f"dly{self.tag}"}
        self._created: list[str] = []

    @property
    def ground_ip(self) -> str:
        return self.addr["ground"]

    @property
    def air_ip(self) -> str:
        return self.addr["air"]

    def __enter__(self) -> Link:
        try:
            self.create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def create(self) -> None:
        for side in ("ground", "air"):
            _ip("netns", "add", self.ns[side])
            self._created.append(self.ns[side])
            _ip("link", "set", "lo", "up", ns=self.ns[side])
        _ip("link", "add", self.veth["ground"], "netns", self.ns["ground"], "type", "veth", "peer", "name",
            self.veth["air"], "netns", self.ns["air"])
        pairs = [(self.veth, self.addr)] + ([(self.world_veth, self.world_addr)] if self.world else [])
        for n, (veth, addr) in enumerate(pairs):
            if n:
                _ip("link", "add", veth["ground"], "netns", self.ns["ground"], "type", "veth", "peer", "name",
                    veth["air"], "netns", self.ns["air"])
            for side in ("ground", "air"):
                _ip("addr", "add", f"{addr[side]}/30", "dev", veth[side], ns=self.ns[side])
                _ip("link", "set", veth[side], "up", ns=self.ns[side])
        if self.sysctl_file is not None:
            self.sysctl(self.sysctl_file)

    def sysctl(self, path: Path) -> None:
        """Apply a sysctl.d file in both namespaces (net.* settings are per namespace)."""
        for side in ("ground", "air"):
            r = subprocess.run(["ip", "netns", "exec", self.ns[side], "sysctl", "-q", "-p", str(path)],
                               capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"sysctl -p {path} in {self.ns[side]} failed: {r.stderr.strip()}")

    # ------------------------------------------------------------------ faults
    def down(self, side: str = "air") -> None:
        _ip("link", "set", self.veth[side], "down", ns=self.ns[side])

    def up(self, side: str = "air") -> None:
        _ip("link", "set", self.veth[side], "up", ns=self.ns[side])

    def limit_rate(self, rate: str = "1mbit", burst: str = "32kbit", latency: str = "100ms") -> None:
        """Token bucket (tbf) on both ends' egress: the link carries at most ``rate`` each way."""
        for side in ("ground", "air"):
            subprocess.run(["ip", "netns", "exec", self.ns[side], "tc", "qdisc", "replace", "dev", self.veth[side],
                            "root", "tbf", "rate", rate, "burst", burst, "latency", latency], check=True,
                           capture_output=True)

    # ------------------------------------------------------------------ processes
    def start(self, side: str, argv: Sequence[str], name: str, env: dict[str, str] | None = None) -> Proc:
        assert self.log_dir is not None, "Link(log_dir=...) is needed to start processes"
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{side}-{name}.log"
        fh: IO[bytes] = log_path.open("wb")
        popen = subprocess.Popen(["ip", "netns", "exec", self.ns[side], *argv], stdout=fh, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
                                 start_new_session=True)
        fh.close()
        p = Proc(name, self.ns[side], popen, log_path)
        self.procs.append(p)
        return p

    def stop(self, p: Proc, timeout_s: float = 8.0) -> None:
        if p.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.popen.pid, signal.SIGINT)
            try:
                p.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.popen.pid, signal.SIGKILL)
                p.popen.wait(5)

    def close(self) -> None:
        for p in reversed(self.procs):
            if p.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.popen.pid, signal.SIGINT)
        for p in reversed(self.procs):
            self.stop(p, timeout_s=5.0)
        # anything still inside a namespace (a grandchild that left the process group) is killed by pid
        for ns in self._created:
            r = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True)
            for pid in r.stdout.split():
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
        for ns in reversed(self._created):
            _ip("netns", "del", ns, check=False)  # deleting a namespace removes its end of the veth pair, and so both
        self._created.clear()
