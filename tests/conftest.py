"""Shared fixtures: free ports, a real zenoh router on loopback, sessions connected to it, process cleanup."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from deckland import speedups

# the tests in this process import the pure cores, whatever a test calling `deckland envelope`'s main() would pick
# (compiled cores are tested in a subprocess: tests/test_speedups.py)
speedups.pure()

REPO = Path(__file__).resolve().parents[1]


#: reference data inside the project (RTKLIB logs and outputs, ArduPilot SITL responses): see tests/data/README.md
DATA = REPO / "tests" / "data"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def port() -> int:
    return free_port()


def _zenoh_conf(mode: str, listen: list[str] | None = None, connect: list[str] | None = None):
    from deckland.shared.zenoh_config import ZenohSettings, build_config

    return build_config(ZenohSettings(mode=mode, listen=listen or [], connect=connect or [], multicast=False))


@pytest.fixture
def zenoh_router() -> Iterator[str]:
    """A zenoh router session on a free loopback port; yields its endpoint string."""
    import zenoh

    ep = f"tcp/127.0.0.1:{free_port()}"
    sess = zenoh.open(_zenoh_conf("router", listen=[ep]))
    try:
        yield ep
    finally:
        sess.close()


@pytest.fixture
def zsession(zenoh_router: str):
    """A peer session connected to the test router."""
    import zenoh

    sess = zenoh.open(_zenoh_conf("peer", connect=[zenoh_router]))
    try:
        yield sess
    finally:
        sess.close()


def wait_for(pred, timeout_s: float = 10.0, period_s: float = 0.05, what: str = "condition"):
    """Poll ``pred()`` until truthy; return its value or fail the test with ``what``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(period_s)
    pytest.fail(f"timed out after {timeout_s:.1f} s waiting for {what}")


class Procs:
    """Start OS processes for a test and always stop them (SIGINT, then SIGKILL)."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, args: list[str], **kw) -> subprocess.Popen:
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.STDOUT)
        p = subprocess.Popen(args, start_new_session=True, **kw)
        self.procs.append(p)
        return p

    def deckland(self, *args: str, **kw) -> subprocess.Popen:
        return self.start([sys.executable, "-m", "deckland", *args], **kw)

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 10
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(5)


@pytest.fixture
def procs() -> Iterator[Procs]:
    ps = Procs()
    try:
        yield ps
    finally:
        ps.stop_all()


def run_sil_headless(args: list[str], report: Path, log_dir: Path, timeout_s: float) -> tuple[int, dict, str]:
    """``deckland sil --headless --free-ports ... --until-landed`` to its own end (Ctrl-C and a failure if it does
    not end by ``timeout_s`` + 60 s): its exit code, its report.json and its output."""
    cmd = [sys.executable, "-m", "deckland", "sil", "--headless", "--free-ports", "--until-landed", "--timeout",
           str(timeout_s), "--report", str(report), "--log-dir", str(log_dir), "--quiet", *args]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=timeout_s + 60)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGINT)
        out, _ = p.communicate(timeout=30)
        pytest.fail(f"deckland sil did not exit by itself:\n{out[-4000:]}")
    assert report.exists(), f"no report written:\n{out[-4000:]}"
    return p.returncode, json.loads(report.read_text()), out
