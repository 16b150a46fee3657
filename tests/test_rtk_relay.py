"""rtk-relay adapter: source URLs, replay pacing, health logic, serial over a pty, and the service as a process on
real loopback zenoh with real TCP streams (reconnect, tcpsvr, file replay at recorded speed, start errors)."""

from __future__ import annotations

import os
import queue
import socket
import threading
import time
from pathlib import Path

import pytest
from conftest import DATA, free_port, wait_for
from deckland.services.rtk_relay.core import health_status
from deckland.services.rtk_relay.sources import ReplayPacer, SerialSource, SourceEvent, parse_source
from deckland.shared import keys
from deckland.shared.codec import decode
from deckland.shared.geodesy import NedFrame
from deckland.shared.messages import Health, RtkSolution

RTK = DATA / "rtklib" / "solutions"
JD_BASE = NedFrame.from_ecef(3774696.5547, -596647.9083, 5089485.6511)
ORIGIN = f"{JD_BASE.lat_deg:.10f},{JD_BASE.lon_deg:.10f},{JD_BASE.height_m:.4f}"


# ------------------------------------------------------------------------------------------------ pure parts


def test_parse_source_forms():
    s = parse_source("tcpcli://127.0.0.1:52001")
    assert (s.kind, s.host, s.port) == ("tcpcli", "127.0.0.1", 52001)
    s = parse_source("tcpsvr://:52031")
    assert (s.kind, s.host, s.port) == ("tcpsvr", "", 52031)
    assert parse_source("tcpsvr://127.0.0.1:5").host == "127.0.0.1"
    s = parse_source("serial:///dev/ttyUSB0:115200")
    assert (s.device, s.baud, s.parity, s.flow) == ("/dev/ttyUSB0", 115200, "N", "off")
    s = parse_source("serial://ttyACM1:9600:7:e:2:rts")
    assert (s.device, s.baud, s.bytesize, s.parity, s.stopbits, s.flow) == ("/dev/ttyACM1", 9600, 7, "E", 2, "rts")
    assert parse_source("file:///tmp/a.pos").path == "/tmp/a.pos"
    assert parse_source("file://rel/a.pos::T::x2").path == "rel/a.pos"
    for bad in ("tcp://x:1", "tcpcli://:52001", "tcpcli://host", "tcpcli://h:0", "tcpcli://h:99999",
                "serial://ttyUSB0", "serial://ttyUSB0:fast", "serial://ttyUSB0:9600:9", "file://", "ntrip://a:1",
                "127.0.0.1:52001"):
        with pytest.raises(ValueError):
            parse_source(bad)


def test_replay_pacer():
    p = ReplayPacer(speed=4.0, max_gap_s=10.0)
    assert p.due(100.0, 50.0) == 50.0
    assert p.due(101.0, 50.01) == pytest.approx(50.25)
    assert p.due(101.0, 50.3) == pytest.approx(50.25)  # same epoch (RMC + GGA): same due time
    assert p.due(108.0, 51.0) == pytest.approx(52.0)  # a 7 s gap is kept
    assert p.due(208.0, 52.0) == pytest.approx(52.0)  # a 100 s gap is cut
    assert p.due(207.0, 52.0) == pytest.approx(52.0)  # a step back starts a new segment
    n = ReplayPacer(1.0)
    n.due(86399.0, 0.0)
    assert n.due(0.5, 0.0) == pytest.approx(1.5)  # NMEA time of day over midnight
    with pytest.raises(ValueError):
        ReplayPacer(0.0)


def test_health_status():
    kw = dict(stale_after_s=3.0, min_fix="float", now=100.0)
    assert health_status(connected=False, last_fix="fix", last_epoch_recv_s=99.9, **kw)[0] == "degraded"
    assert health_status(connected=True, last_fix=None, last_epoch_recv_s=None, **kw)[0] == "degraded"
    assert health_status(connected=True, last_fix="fix", last_epoch_recv_s=99.0, **kw) == ("ok", "fix fix")
    assert health_status(connected=True, last_fix="float", last_epoch_recv_s=99.0, **kw)[0] == "ok"
    st, detail = health_status(connected=True, last_fix="single", last_epoch_recv_s=99.0, **kw)
    assert st == "degraded" and "single" in detail
    assert health_status(connected=True, last_fix="fix", last_epoch_recv_s=90.0, **kw)[0] == "degraded"
    kw["min_fix"] = "fix"
    assert health_status(connected=True, last_fix="float", last_epoch_recv_s=99.0, **kw)[0] == "degraded"


def test_serial_source_over_a_pty():
    """A real tty (pty pair): pyserial opens the slave end, we write RTKLIB lines into the master end."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    events: queue.Queue[SourceEvent] = queue.Queue()
    src = SerialSource(parse_source(f"serial://{path}:115200"), events)
    src.start()
    try:
        ev = events.get(timeout=5)
        assert ev.kind == "connected" and src.connected
        data = (RTK / "rtkrcv_tcp/rtkrcv_outstr1_llh_vel_tcpsvr52001.txt").read_bytes()[:3000]
        os.write(master, data)
        got = b""
        deadline = time.monotonic() + 5
        while len(got) < len(data) and time.monotonic() < deadline:
            try:
                ev = events.get(timeout=0.5)
            except queue.Empty:
                continue
            if ev.kind == "data":
                got += ev.data
        assert got.replace(b"\r\n", b"\n") == data.replace(b"\r\n", b"\n")  # the tty may translate CR
    finally:
        src.stop()
        src.join(5)
        os.close(master)
        os.close(slave)
    assert not src.is_alive()


# ------------------------------------------------------------------------------------------------ helpers


class LineServer:
    """A stand-in for rtkrcv's tcpsvr output: serves lines to one client at ``rate_hz``; ``kill()`` drops it."""

    def __init__(self, port: int, lines: list[bytes], rate_hz: float = 20.0) -> None:
        self.lines = lines
        self.sent = 0
        self.rate_hz = rate_hz
        self._stop = threading.Event()
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen(1)
        self.sock.settimeout(0.2)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        conn = None
        try:
            while conn is None and not self._stop.is_set():
                try:
                    conn, _ = self.sock.accept()
                except TimeoutError:
                    continue
            while conn is not None and not self._stop.is_set() and self.sent < len(self.lines):
                conn.sendall(self.lines[self.sent])
                self.sent += 1
                self._stop.wait(1.0 / self.rate_hz)
            self._stop.wait()
        except OSError:
            pass
        finally:
            if conn is not None:
                conn.close()

    def kill(self) -> None:
        self._stop.set()
        self.thread.join(5)
        self.sock.close()


class Collector:
    def __init__(self, zsession, rover: str) -> None:
        self.sols: list[tuple[float, RtkSolution]] = []
        self.health: list[Health] = []
        self._subs = [
            zsession.declare_subscriber(keys.rtk_solution(rover), self._on_sol),
            zsession.declare_subscriber(keys.health(rover, "rtk-relay"), self._on_health),
        ]

    def _on_sol(self, sample) -> None:
        self.sols.append((time.time(), decode(sample.payload.to_bytes(), RtkSolution)))

    def _on_health(self, sample) -> None:
        self.health.append(decode(sample.payload.to_bytes(), Health))

    def last_health(self) -> Health | None:
        return self.health[-1] if self.health else None

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def relay(procs, router: str, *args: str):
    return procs.deckland("run", "rtk-relay", "--connect", router, *args)


def capture_lines(name: str) -> list[bytes]:
    return (RTK / "rtkrcv_tcp" / name).read_bytes().splitlines(keepends=True)


# ------------------------------------------------------------------------------------------------ processes


@pytest.mark.process
def test_tcpcli_reconnects_after_the_server_drops(procs, zenoh_router, zsession):
    lines = capture_lines("rtkrcv_outstr1_llh_vel_tcpsvr52001.txt")
    port = free_port()
    col = Collector(zsession, "platform")
    srv = LineServer(port, lines[:20])
    p = relay(procs, zenoh_router, "--rover", "platform", "--source", f"tcpcli://127.0.0.1:{port}",
              "--format", "llh", "--origin", ORIGIN, "--param", "reconnect_max_s=1.0")
    try:
        wait_for(lambda: len(col.sols) >= 20, 15, what="20 solutions before the drop")
        h = wait_for(lambda: col.last_health() if col.last_health() and col.last_health().status == "ok" else None,
                     5, what="status ok")
        assert h.counters["connected"] == 1 and h.counters["reconnects"] == 0 and h.counters["lines_ok"] == 20
        srv.kill()  # rtkrcv killed mid-stream
        h = wait_for(lambda: col.last_health() if col.last_health().counters.get("connected") == 0 else None, 5,
                     what="relay notices the drop")
        assert h.status == "degraded" and "disconnected" in h.detail
        time.sleep(1.0)  # a few failed connection attempts
        srv = LineServer(port, lines[20:])  # rtkrcv restarted on the same port
        wait_for(lambda: len(col.sols) >= 62, 20, what="the rest of the stream after the reconnect")
        h = wait_for(lambda: col.last_health() if col.last_health().counters.get("reconnects", 0) >= 1
                     and col.last_health().counters.get("lines_ok") == 62 else None, 5, what="health after reconnect")
        assert h.status == "ok"
        assert h.counters["connected"] == 1 and h.counters["lines_ok"] == 62 and h.counters["lines_rejected"] == 0
        assert h.counters["connect_failures"] >= 1
        sols = [s for _, s in col.sols]
        assert [round(s.sample_time_s) for s in sols] == sorted({round(s.sample_time_s) for s in sols})
        last = sols[-1]
        assert last.rover == "platform" and last.fix == "fix" and last.has_velocity
        assert last.north_m == pytest.approx(96.4, abs=1.0) and last.east_m == pytest.approx(-58.0, abs=1.0)
    finally:
        srv.kill()
        col.close()
    procs.stop_all()
    assert p.returncode == 0


@pytest.mark.process
def test_tcpsvr_accepts_a_new_connection(procs, zenoh_router, zsession):
    lines = capture_lines("rtkrcv_outstr2_nmea_tcpsvr52002.txt")
    port = free_port()
    col = Collector(zsession, "hexa1")
    relay(procs, zenoh_router, "--rover", "hexa1", "--source", f"tcpsvr://127.0.0.1:{port}", "--format", "nmea",
          "--origin", ORIGIN)

    def connect() -> socket.socket:
        def attempt():
            try:
                return socket.create_connection(("127.0.0.1", port), timeout=1)
            except OSError:
                return None
        return wait_for(attempt, 10, what="the relay's tcpsvr port")

    try:
        c1 = connect()
        for ln in lines[:110]:  # 10 epochs of 11 sentences
            c1.sendall(ln)
        wait_for(lambda: len(col.sols) >= 10, 10, what="10 NMEA epochs on the first connection")
        c1.close()
        wait_for(lambda: col.last_health() and col.last_health().counters.get("connected") == 0, 5,
                 what="the drop")
        c2 = connect()
        blob = b"".join(lines[110:220])
        for i in range(0, len(blob), 77):  # split sentences and epochs across reads
            c2.sendall(blob[i:i + 77])
            time.sleep(0.002)
        wait_for(lambda: len(col.sols) >= 20, 10, what="10 more epochs on a new connection")
        h = wait_for(lambda: col.last_health() if col.last_health().counters.get("reconnects", 0) >= 1
                     and col.last_health().counters.get("epochs") == 20 else None, 5, what="health reconnects")
        assert h.counters["lines_rejected"] == 0 and h.counters["epochs"] == 20
        assert h.counters["lines_ignored"] == 20 * 9  # GSA/GSV: valid, unused, not errors
        c2.close()
        sols = [s for _, s in col.sols]
        assert all(s.source_format == "nmea" and s.has_velocity for s in sols)
        assert [s.sample_time_s for s in sols] == [s.sample_time_s for s in sorted(sols, key=lambda s: s.sample_time_s)]
    finally:
        col.close()


@pytest.mark.process
def test_file_replay_at_recorded_speed(procs, zenoh_router, zsession):
    path = RTK / "rnx2rtkp/jd_kin_llh_vel.pos"
    col = Collector(zsession, "platform")
    try:
        relay(procs, zenoh_router, "--rover", "platform", "--source", f"file://{path}", "--format", "llh",
              "--replay-speed", "8")
        wait_for(lambda: len(col.sols) >= 30, 15, what="30 replayed epochs")
        sols = list(col.sols)
        t0, s0 = sols[0][0], sols[0][1].sample_time_s
        # wall-clock spacing = recorded spacing / 8
        worst = max(abs((t - t0) - (s.sample_time_s - s0) / 8.0) for t, s in sols)
        assert worst < 0.15
        span = sols[-1][1].sample_time_s - s0
        assert span >= 29.0 and (sols[-1][0] - t0) == pytest.approx(span / 8.0, abs=0.15)
        # the origin came from the file's % ref pos header (no --origin)
        assert sols[0][1].north_m == pytest.approx(98.0893, abs=0.01)
    finally:
        col.close()
    procs.stop_all()

    col = Collector(zsession, "fast")
    try:
        t = time.time()
        relay(procs, zenoh_router, "--rover", "fast", "--source", f"file://{path}", "--format", "llh",
              "--replay-fast", "--origin", ORIGIN)
        wait_for(lambda: len(col.sols) >= 714, 20, what="every epoch, as fast as possible")
        assert col.sols[-1][0] - col.sols[0][0] < 5.0  # the 12-minute file is not paced
        h = wait_for(lambda: col.last_health() if col.last_health() and col.last_health().counters.get(
            "epochs") == 714 else None, 5, what="health after eof")
        assert h.status == "degraded" and "finished" in h.detail
        assert time.time() - t < 25
    finally:
        col.close()


@pytest.mark.process
def test_start_errors_are_clear(procs, tmp_path: Path):
    body = tmp_path / "nohdr.pos"
    body.write_bytes(b"".join(ln for ln in (RTK / "rnx2rtkp/jd_kin_llh_vel.pos").read_bytes().splitlines(True)
                              if not ln.startswith(b"%")))
    cases = [
        (["--source", "tcpcli://127.0.0.1:1", "--format", "llh"], "--origin"),
        (["--source", f"file://{body}", "--format", "xyz"], "--origin"),
        (["--source", "tcp://127.0.0.1:1", "--format", "enu"], "tcpcli://HOST:PORT"),
        (["--source", "file:///nonexistent.pos", "--format", "enu"], "not found"),
        (["--format", "enu"], "--source"),
        (["--source", "tcpcli://127.0.0.1:1", "--format", "llh", "--origin", "53,-8"], "LAT,LON,HEIGHT"),
        (["--source", "tcpcli://127.0.0.1:1", "--format", "enu", "--param", "min_fix=great"], "min_fix"),
        (["--source", "tcpcli://127.0.0.1:1", "--format", "enu", "--param", "nope=1"], "nope"),
    ]
    for args, needle in cases:
        p = procs.deckland("run", "rtk-relay", "--rover", "r1", *args)
        out, _ = p.communicate(timeout=30)
        assert p.returncode == 2, (args, out)
        assert needle in out.decode(), (args, out)
    # a port already taken for tcpsvr
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        p = procs.deckland("run", "rtk-relay", "--rover", "r1", "--source", f"tcpsvr://127.0.0.1:{port}",
                           "--format", "enu")
        out, _ = p.communicate(timeout=30)
        assert p.returncode == 2 and "cannot open source" in out.decode()


@pytest.mark.process
def test_options_and_params_from_the_config_file(procs, zenoh_router, zsession, tmp_path: Path):
    from deckland.shared.messages import ParamState

    path = RTK / "rnx2rtkp/jd_kin_enu.pos"
    cfg = tmp_path / "deckland.toml"
    cfg.write_text(f'vehicle = "hexa9"\n\n[rtk-relay.deck]\nsource = "file://{path}"\nformat = "enu"\n'
                   f'origin = [{JD_BASE.lat_deg!r}, {JD_BASE.lon_deg!r}, {JD_BASE.height_m!r}]\n'
                   'replay_fast = true\nstale_after_s = 12.5\nmin_fix = "fix"\n')
    col = Collector(zsession, "deck")
    states: list[ParamState] = []
    sub = zsession.declare_subscriber(keys.params("deck", "rtk-relay"),
                                      lambda s: states.append(decode(s.payload.to_bytes(), ParamState)))
    try:
        procs.deckland("run", "rtk-relay", "--config", str(cfg), "--rover", "deck", "--connect", zenoh_router)
        # replay_fast from the file shows as a fast replay (a real-time one gives 1 epoch/s); that every epoch
        # arrives is the file-replay test's (on a drop-QoS topic a fast replay on a loaded machine may lose some)
        wait_for(lambda: len(col.sols) >= 100, 20, what="a fast replay of the enu file")
        s = col.sols[0][1]
        # header ref pos (9 decimals) vs the configured origin: sub-mm apart, so sub-mm of shift
        assert (s.north_m, s.east_m, s.down_m) == pytest.approx((98.0893, -41.3733, -11.7346), abs=1e-3)
        assert s.lat_deg == pytest.approx(53.283574912, abs=1e-8)  # lat/lon from the origin + baseline
        wait_for(lambda: states, 10, what="the params state")
        assert states[-1].values["stale_after_s"] == 12.5 and states[-1].values["min_fix"] == "fix"
    finally:
        sub.undeclare()
        col.close()


@pytest.mark.process
def test_health_thresholds_are_live_params(procs, zenoh_router, zsession):
    from deckland.shared.codec import encode
    from deckland.shared.messages import ParamUpdate, ParamUpdateResult

    lines = [ln for ln in (RTK / "rnx2rtkp/jd_single_llh_vel.pos").read_bytes().splitlines(keepends=True)
             if not ln.startswith(b"%")]
    port = free_port()
    col = Collector(zsession, "single")
    results: list[ParamUpdateResult] = []
    sub = zsession.declare_subscriber(keys.params_result("single", "rtk-relay"),
                                      lambda s: results.append(decode(s.payload.to_bytes(), ParamUpdateResult)))
    srv = LineServer(port, lines[:30], rate_hz=6.0)
    try:
        relay(procs, zenoh_router, "--rover", "single", "--source", f"tcpcli://127.0.0.1:{port}", "--format", "llh",
              "--origin", ORIGIN, "--param", "stale_after_s=1.5")
        wait_for(lambda: len(col.sols) >= 3, 10, what="single-point solutions")
        h = wait_for(lambda: col.last_health() if col.last_health().counters.get("epochs", 0) >= 3 else None, 5,
                     what="health")
        assert h.status == "degraded" and "single worse than float" in h.detail  # default min_fix = float
        pub = zsession.declare_publisher(keys.params_set("single", "rtk-relay"))
        now = time.time()
        pub.put(encode(ParamUpdate(stamp_s=now, sample_time_s=now, id="t1", values={"min_fix": "single"})))
        wait_for(lambda: results, 5, what="param result")
        assert results[-1].accepted and results[-1].id == "t1"
        wait_for(lambda: col.last_health().status == "ok", 5, what="ok with min_fix=single")
        pub.put(encode(ParamUpdate(stamp_s=now, sample_time_s=now, id="t2", values={"min_fix": "best"})))
        wait_for(lambda: len(results) >= 2, 5, what="second param result")
        assert not results[-1].accepted and "min_fix" in results[-1].errors
        # the server stays connected but sends nothing more: stale after stale_after_s
        wait_for(lambda: len(col.sols) >= 30, 15, what="all 30 lines")
        h = wait_for(lambda: col.last_health() if "no solution" in col.last_health().detail else None, 5,
                     what="stale status")
        assert h.status == "degraded" and h.counters["connected"] == 1
        pub.undeclare()
    finally:
        sub.undeclare()
        srv.kill()
        col.close()
