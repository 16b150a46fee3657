"""rtk-relay against a really running rtkrcv (RTKLIB 2.4.3) replaying the u-blox rover+base logs in real time.

rtkrcv fast-forwards the first 1300 s of the logs (``::+1300``), then plays at 1 Hz from GPST TOW ~218631.
The relays run as processes and publish on real loopback zenoh. Each test takes ~15 s."""

from __future__ import annotations

import lzma
import math
import os
import re
import shutil
import signal
import statistics
import subprocess
import time
from pathlib import Path

import pytest
from conftest import DATA, free_port, wait_for
from deckland.shared.geodesy import NedFrame
from deckland.shared.timebase import gpst_to_unix
from test_rtk_relay import Collector

RTKLIB = DATA / "rtklib"
#: the u-blox logs, cut after rtkrcv's 1300 s fast-forward plus 100 s of real time (tests/data/README.md)
JD = RTKLIB / "data" / "jdesbonnet_GNSS_RTK_data_20181009"
CONF = RTKLIB / "conf"
#: base position: the RTCM 1005 ARP of the base log (README)
BASE = NedFrame.from_ecef(3774696.5547, -596647.9083, 5089485.6511)
ORIGIN = f"{BASE.lat_deg:.10f},{BASE.lon_deg:.10f},{BASE.height_m:.4f}"
CAPTURE = RTKLIB / "solutions" / "rtkrcv_tcp"

pytestmark = [
    pytest.mark.process,
    pytest.mark.skipif(shutil.which("rtkrcv") is None, reason="rtkrcv (RTKLIB) is not on PATH: apt-get install rtklib"),
]


@pytest.fixture(scope="module")
def logs_dir(tmp_path_factory) -> Path:
    """The two raw logs unpacked, with their time-tag files beside them (for ``::T`` real-time playback)."""
    d = tmp_path_factory.mktemp("rtkrcv")
    for name in ("rover-20181009-1221.ubx", "base-20181009-1220.ubx"):
        with lzma.open(JD / f"{name}.xz", "rb") as src, (d / name).open("wb") as dst:
            shutil.copyfileobj(src, dst)
        shutil.copy(JD / f"{name}.tag", d / f"{name}.tag")
    return d


def write_conf(src: Path, dst: Path, **changes: str) -> Path:
    """Copy an rtkrcv conf with some ``key=value`` lines changed (keys with '-' given as '_')."""
    text = src.read_text()
    for key, value in changes.items():
        key = key.replace("_", "-")
        text, n = re.subn(rf"^{re.escape(key)}\s*=.*$", f"{key:<19}={value}", text, flags=re.M)
        assert n == 1, key
    dst.write_text(text)
    return dst


class Rtkrcv:
    """``rtkrcv -s -p PORT -o CONF`` in the logs folder; stopped with SIGTERM (README section 3)."""

    def __init__(self, procs, cwd: Path, conf: Path) -> None:
        self.out = (cwd / f"{conf.stem}.out").open("ab")
        self.p = procs.start(["rtkrcv", "-s", "-p", str(free_port()), "-o", str(conf)], cwd=cwd,
                             stdout=self.out, stderr=subprocess.STDOUT)

    def stop(self) -> None:
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGTERM)
            try:
                self.p.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait(5)
        self.out.close()


def relay(procs, router: str, rover: str, source: str, fmt: str, *extra: str):
    return procs.deckland("run", "rtk-relay", "--rover", rover, "--source", source, "--format", fmt,
                          "--connect", router, *extra)


def tow(s) -> float:
    return round(s.sample_time_s - gpst_to_unix(2022, 0.0, 18.0), 3)


def check_plausible(sols, realtime: bool = True) -> None:
    """Every solution: fix/float, GPST 2018-10-09, within 300 m of the base. In the real-time part (from TOW
    ~218631) the rover is 100-130 m north-west of the base; the fast-forward burst starts beside the base."""
    assert sols
    for s in sols:
        assert s.quality in (1, 2), s  # fix or float (kinematic RTK with a good base)
        assert 217300 < tow(s) < 219500, s  # GPST 2018-10-09 12:22 .. 12:58
        assert math.hypot(s.north_m, s.east_m) < 300.0 and abs(s.down_m) < 30.0, s
        assert s.num_sats >= 4 and s.sd_north_m > 0.0 and abs(s.age_s) < 31.0, s
        if realtime:
            assert tow(s) > 218625 and 60.0 < math.hypot(s.north_m, s.east_m) < 200.0, s
            assert s.north_m > 0.0 and s.east_m < 0.0 and s.num_sats >= 10, s


def realtime_part(col: Collector, after_s: float):
    """(receive time, solution) received after ``after_s`` and past the fast-forward burst (TOW > 218632)."""
    return [(t, s) for t, s in col.sols if t > after_s and tow(s) > 218632]


def check_1hz(items) -> None:
    assert len(items) >= 4, len(items)
    recv = [t for t, _ in items]
    assert 0.8 < statistics.median(b - a for a, b in zip(recv, recv[1:], strict=False)) < 1.2
    st = [s.sample_time_s for _, s in items]
    assert all(b - a == pytest.approx(1.0, abs=0.01) for a, b in zip(st, st[1:], strict=False))


def compare(a: list, b: list, tol_m: float, same_quality: bool = True) -> int:
    bt = {round(s.sample_time_s, 2): s for s in b}
    common = [(s, bt[round(s.sample_time_s, 2)]) for s in a if round(s.sample_time_s, 2) in bt]
    for x, y in common:
        d = math.dist((x.north_m, x.east_m, x.down_m), (y.north_m, y.east_m, y.down_m))
        assert d < tol_m, (x, y, d)
        if same_quality:
            assert x.quality == y.quality
    return len(common)


def test_llh_and_nmea_from_rtkrcv_then_rtkrcv_restarts(procs, zenoh_router, zsession, logs_dir):
    p1, p2 = free_port(), free_port()
    conf = write_conf(CONF / "rtkrcv_llh_nmea.conf", logs_dir / "llh_nmea.conf", outstr1_path=f":{p1}",
                      outstr2_path=f":{p2}")
    llh, nmea = Collector(zsession, "rtk1"), Collector(zsession, "rtk2")
    try:
        relay(procs, zenoh_router, "rtk1", f"tcpcli://127.0.0.1:{p1}", "llh", "--origin", ORIGIN,
              "--param", "reconnect_max_s=0.5")
        relay(procs, zenoh_router, "rtk2", f"tcpcli://127.0.0.1:{p2}", "nmea", "--origin", ORIGIN)
        wait_for(lambda: llh.health and nmea.health, 15, what="both relays up")
        t_start = time.time()
        rtk = Rtkrcv(procs, logs_dir, conf)
        wait_for(lambda: len(llh.sols) >= 3 and len(nmea.sols) >= 3, 10, what="solutions from rtkrcv")
        time.sleep(7.0)
        rt = realtime_part(llh, t_start + 3.0)
        check_1hz(rt)
        check_1hz(realtime_part(nmea, t_start + 3.0))
        sols = [s for _, s in llh.sols]
        check_plausible(sols, realtime=False)
        check_plausible([s for _, s in rt])
        check_plausible([s for _, s in realtime_part(nmea, t_start + 3.0)])
        assert all(s.has_velocity and s.source_format == "llh" for s in sols)
        assert compare(sols, [s for _, s in nmea.sols], 0.01) >= 5  # NMEA (outstr2) agrees with llh (outstr1)
        # the captured stream of the same conf agrees: to a few cm, since rtkrcv's real-time pairing of base and
        # rover epochs depends on the machine's timing (on a loaded machine a float epoch moved 1.5 cm)
        cap = RelayCapture.parse(CAPTURE / "rtkrcv_outstr1_llh_vel_tcpsvr52001.txt", "llh")
        assert compare(sols, cap, 0.05, same_quality=False) >= 3
        h = llh.last_health()
        assert h.counters["connected"] == 1 and h.counters["lines_rejected"] == 0 and h.status == "ok"

        # kill rtkrcv mid-stream, start it again: the relay reconnects and resumes
        rtk.stop()
        wait_for(lambda: llh.last_health().counters.get("connected") == 0, 5, what="the relay sees the drop")
        assert llh.last_health().status == "degraded"
        n_before = len(llh.sols)
        t_restart = time.time()
        rtk = Rtkrcv(procs, logs_dir, conf)
        wait_for(lambda: len(llh.sols) >= n_before + 3, 10, what="solutions after rtkrcv restarted")
        wait_for(lambda: llh.last_health().counters.get("reconnects", 0) >= 1
                 and llh.last_health().counters.get("connected") == 1, 5, what="health reconnects >= 1")
        check_plausible([s for t, s in llh.sols if t > t_restart], realtime=False)
    finally:
        llh.close()
        nmea.close()
        for p in procs.procs:
            if p.args[0] == "rtkrcv" and p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)


def test_xyz_and_enu_zero_decimals_from_rtkrcv(procs, zenoh_router, zsession, logs_dir):
    p1, p2 = free_port(), free_port()
    conf = write_conf(CONF / "rtkrcv_xyz_enu.conf", logs_dir / "xyz_enu.conf", outstr1_path=f":{p1}",
                      outstr2_path=f":{p2}")
    xyz, enu = Collector(zsession, "rtk3"), Collector(zsession, "rtk4")
    rtk = None
    try:
        relay(procs, zenoh_router, "rtk3", f"tcpcli://127.0.0.1:{p1}", "xyz", "--origin", ORIGIN)
        relay(procs, zenoh_router, "rtk4", f"tcpcli://127.0.0.1:{p2}", "enu")  # enu needs no origin
        wait_for(lambda: xyz.health and enu.health, 15, what="both relays up")
        t_start = time.time()
        rtk = Rtkrcv(procs, logs_dir, conf)
        wait_for(lambda: len(xyz.sols) >= 3 and len(enu.sols) >= 3, 10, what="solutions from rtkrcv")
        time.sleep(6.0)
        check_1hz(realtime_part(xyz, t_start + 3.0))
        check_1hz(realtime_part(enu, t_start + 3.0))
        a, b = [s for _, s in xyz.sols], [s for _, s in enu.sols]
        check_plausible(a, realtime=False)
        check_plausible(b, realtime=False)
        check_plausible([s for _, s in realtime_part(xyz, t_start + 3.0)])
        assert all(s.has_velocity for s in a) and not any(s.has_velocity for s in b)
        assert compare(a, b, 0.005) >= 5  # ECEF about the base vs the enu baseline: same NED
        assert all(s.sample_time_s == round(s.sample_time_s) for s in b)  # outstr2: TOW with 0 decimals
    finally:
        xyz.close()
        enu.close()
        if rtk is not None:
            rtk.stop()


def test_tcpsvr_mode_rtkrcv_as_tcp_client(procs, zenoh_router, zsession, logs_dir):
    port = free_port()
    conf = write_conf(CONF / "rtkrcv_tcpcli.conf", logs_dir / "tcpcli.conf", outstr1_path=f"127.0.0.1:{port}")
    col = Collector(zsession, "rtk5")
    rtk = None
    try:
        relay(procs, zenoh_router, "rtk5", f"tcpsvr://127.0.0.1:{port}", "llh", "--origin", ORIGIN)
        wait_for(lambda: col.health, 15, what="relay up (listening)")
        t_start = time.time()
        rtk = Rtkrcv(procs, logs_dir, conf)
        wait_for(lambda: len(realtime_part(col, t_start)) >= 5, 15, what="real-time solutions (rtkrcv as tcp client)")
        check_1hz(realtime_part(col, t_start))
        check_plausible([s for _, s in col.sols], realtime=False)
        check_plausible([s for _, s in realtime_part(col, t_start)])
        h = wait_for(lambda: col.last_health() if col.last_health().counters.get("epochs", 0) >= 5 else None, 5,
                     what="health")
        # in tcpcli mode rtkrcv sends its 2 header lines: legend + column names
        assert h.counters["header_lines"] == 2 and h.counters["lines_rejected"] == 0
        assert h.counters["connected"] == 1 and h.status == "ok"
        rtk.stop()
        wait_for(lambda: col.last_health().counters.get("connected") == 0, 5, what="the drop")
        n = len(col.sols)
        rtk = Rtkrcv(procs, logs_dir, conf)  # rtkrcv connects again: a new connection is accepted
        wait_for(lambda: len(col.sols) >= n + 2, 10, what="solutions on the new connection")
        wait_for(lambda: col.last_health().counters.get("reconnects", 0) >= 1, 5, what="reconnects >= 1")
    finally:
        col.close()
        if rtk is not None:
            rtk.stop()


class RelayCapture:
    @staticmethod
    def parse(path: Path, fmt: str):
        from deckland.services.rtk_relay.core import RelayConfig, RelayCore

        core = RelayCore(RelayConfig(rover="c", source_format=fmt, origin=BASE))
        return core.feed(path.read_bytes(), 0.0)
