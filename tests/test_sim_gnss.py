"""Simulated GNSS receivers: rtkrcv's llh line layout (against a real rtkrcv capture), error statistics per fix
state, fix scenarios, determinism, and the tcpsvr-like stream on a real socket."""

from __future__ import annotations

import math
import re
import socket
import threading
import time

import numpy as np
import pytest
from conftest import DATA
from deckland.services.sim.gnss import GnssConfig, GnssReceiver, config_from_params
from deckland.services.sim.params import SimParams
from deckland.services.sim.rtklib_format import LlhSolution, format_llh, parse_llh
from deckland.services.sim.service import SimLoop
from deckland.shared.geodesy import NedFrame
from deckland.shared.params import update
from deckland.shared.timebase import gpst_to_unix
from test_sim_mavlink import FakeWorld

RTKRCV_DIR = DATA / "rtklib" / "solutions" / "rtkrcv_tcp"
RTKRCV_LLH = RTKRCV_DIR / "rtkrcv_outstr1_llh_vel_tcpsvr52001.txt"
FRAME = NedFrame(63.45, 10.35, 45.0)
T0 = 1_800_000_000.0  # a UNIX time (2027)


def _real_lines() -> list[bytes]:
    data = RTKRCV_LLH.read_bytes()
    assert data.endswith(b"\r\n")
    return data.split(b"\r\n")[:-1]


def _field_ends(line: str) -> list[int]:
    return [m.end() for m in re.finditer(r"\S+", line)]


def _decimals(line: str) -> list[int]:
    return [len(f.split(".")[1]) if "." in f else 0 for f in line.split()]


def _run(rx: GnssReceiver, n: int, truth=(10.0, -5.0, -20.0, 1.0, 0.5, -0.2), t0: float = T0):
    out = []
    t = rx.next_epoch_after(t0)
    for _ in range(n):
        out.append(rx.epoch(t, truth, FRAME))
        t = rx.next_epoch_after(t)
    return out


# ---------------------------------------------------------------------------------------------- format


def test_formatter_reproduces_every_rtkrcv_line_byte_for_byte():
    lines = _real_lines()
    assert len(lines) == 62
    for raw in lines:
        assert not raw.startswith(b"%"), "tcpsvr clients get no header"
        text = raw.decode("ascii")
        assert format_llh(parse_llh(text)).encode() == raw + b"\r\n"


def test_simulated_line_has_rtkrcv_layout():
    real = _real_lines()[0].decode()
    rx = GnssReceiver("vehicle", GnssConfig(fix_mode="fix"), seed=3)
    ep = _run(rx, 5)[-1]
    line = ep.line()
    assert line.endswith("\r\n") and line.count("\n") == 1 and "\r" not in line[:-2]
    body = line[:-2]
    assert len(body.split()) == len(real.split()) == 24
    assert len(body) == len(real)
    assert _field_ends(body) == _field_ends(real)
    assert _decimals(body) == _decimals(real)
    f = body.split()
    assert f[5] == "1" and int(f[6]) >= 5
    week, tow = int(f[0]), float(f[1])
    assert gpst_to_unix(week, tow) == pytest.approx(ep.epoch_unix_s, abs=1e-3)
    assert tow * 10 == pytest.approx(round(tow * 10), abs=1e-6), "epochs aligned to the 10 Hz grid in GPST"


def test_llh_round_trip_of_the_position():
    rx = GnssReceiver("platform", GnssConfig(fix_mode="fix"), seed=1)
    for ep in _run(rx, 50, truth=(120.0, -40.0, -3.0, 0.0, 0.0, 0.0)):
        sol = parse_llh(ep.line())
        n, e, d = FRAME.llh_to_ned(sol.lat_deg, sol.lon_deg, sol.height_m)
        assert (n - 120.0, e + 40.0, d + 3.0) == pytest.approx(ep.error_ned_m, abs=2e-4)


def test_week_rollover_like_rtkrcv():
    sol = LlhSolution(week=2400, tow_s=604799.9996, lat_deg=1, lon_deg=2, height_m=3, quality=1, num_sats=9,
                      sdn_m=0, sde_m=0, sdu_m=0, sdne_m=0, sdeu_m=0, sdun_m=0, age_s=0, ratio=0)
    assert format_llh(sol).startswith("2401      0.000 ")


# ---------------------------------------------------------------------------------------------- statistics


@pytest.mark.parametrize("state,q,sd_m,ratio_ok", [
    ("fix", 1, 0.01, lambda r: (r >= 3.0).all()),
    ("float", 2, 0.3, lambda r: ((r > 0.0) & (r < 3.0)).all()),
    ("single", 5, 1.5, lambda r: (r == 0.0).all()),
])
def test_error_statistics_per_fix_state(state, q, sd_m, ratio_ok):
    params = update(SimParams(), {"vehicle_fix": state})
    rx = GnssReceiver("vehicle", config_from_params(params, "vehicle"), seed=11)
    eps = _run(rx, 30000)  # 3000 s at 10 Hz
    err = np.array([e.error_ned_m for e in eps])
    sols = [parse_llh(e.line()) for e in eps]
    assert {s.quality for s in sols} == {q}
    std = err.std(axis=0)
    assert abs(err.mean(axis=0)[:2]).max() < 0.5 * sd_m
    assert std[0] == pytest.approx(sd_m, rel=0.35) and std[1] == pytest.approx(sd_m, rel=0.35)
    assert std[2] == pytest.approx(2 * sd_m, rel=0.35)
    sdn = np.array([s.sdn_m for s in sols])
    sdu = np.array([s.sdu_m for s in sols])
    assert sdn.mean() == pytest.approx(std[0], rel=0.4), "sd column consistent with the actual error"
    assert sdu.mean() == pytest.approx(std[2], rel=0.4)
    assert ratio_ok(np.array([s.ratio for s in sols]))
    ages = np.array([s.age_s for s in sols])
    if state == "single":
        assert (ages == 0.0).all()
    else:
        assert ages.min() >= 0.0 and ages.max() <= 1.2
    vel_err = np.array([[s.vn_mps - 1.0, s.ve_mps - 0.5, s.vu_mps - 0.2] for s in sols])
    assert vel_err.std(axis=0)[0] == pytest.approx(params.gnss_vel_sd_mps * {"fix": 1, "float": 1.5, "single": 7.5}[state],
                                                   rel=0.2)


def test_fix_better_than_float_better_than_single():
    res = {}
    for state in ("fix", "float", "single"):
        rx = GnssReceiver("vehicle", GnssConfig(fix_mode=state), seed=5)
        err = np.array([e.error_ned_m for e in _run(rx, 3000)])
        res[state] = float(np.sqrt((err[:, :2] ** 2).sum(axis=1).mean()))
    assert res["fix"] < 0.03 < res["float"] < 0.5 < res["single"] < 3.0, res


def test_deterministic_from_seed():
    a = [e.line() for e in _run(GnssReceiver("vehicle", GnssConfig(), seed=7), 300)]
    b = [e.line() for e in _run(GnssReceiver("vehicle", GnssConfig(), seed=7), 300)]
    c = [e.line() for e in _run(GnssReceiver("vehicle", GnssConfig(), seed=8), 300)]
    d = [e.line() for e in _run(GnssReceiver("platform", GnssConfig(), seed=7), 300)]
    assert a == b
    assert a != c and a != d


def test_scenarios_degrading_and_dropout():
    rx = GnssReceiver("vehicle", GnssConfig(fix_mode="degrading", degrade_after_s=10.0), seed=1)
    qs = [e.solution.quality for e in _run(rx, 300)]
    assert qs[:100] == [1] * 100 and set(qs[101:200]) == {2} and set(qs[201:]) == {5}
    rx = GnssReceiver("vehicle", GnssConfig(fix_mode="dropout", dropout_period_s=10.0, dropout_length_s=2.0), seed=1)
    eps = _run(rx, 400)
    missing = [i for i, e in enumerate(eps) if e is None]
    assert len(missing) == 3 * 20  # outages at 10, 20, 30 s, 2 s each
    assert missing[0] == 100 and all(e.solution.quality == 1 for e in eps if e is not None)
    rx = GnssReceiver("vehicle", GnssConfig(fix_mode="auto", single_duration_s=2.0, time_to_fix_s=5.0), seed=1)
    qs = [e.solution.quality for e in _run(rx, 100)]
    assert qs[0] == 5 and qs[30] == 2 and qs[60:] == [1] * 40


def test_latency_and_vertical_velocity_sign():
    rx = GnssReceiver("vehicle", GnssConfig(fix_mode="fix", latency_s=0.07), seed=1)
    ep = _run(rx, 1, truth=(0, 0, 0, 0, 0, 2.0))[0]  # descending at 2 m/s
    assert ep.emit_unix_s - ep.epoch_unix_s == pytest.approx(0.07)
    assert ep.solution.vu_mps == pytest.approx(-2.0, abs=0.1)


# ---------------------------------------------------------------------------------------------- TCP stream


def _read_lines(port: int, duration_s: float, out: list[tuple[float, bytes]]) -> None:
    with socket.create_connection(("127.0.0.1", port), timeout=2) as s:
        s.settimeout(0.2)
        buf = b""
        t_end = time.monotonic() + duration_s
        while time.monotonic() < t_end:
            try:
                chunk = s.recv(4096)
            except TimeoutError:
                continue
            if not chunk:
                break
            buf += chunk
            while b"\r\n" in buf:
                line, buf = buf.split(b"\r\n", 1)
                out.append((time.monotonic(), line))


@pytest.mark.parametrize("rate_hz", [10.0, 5.0])
def test_tcp_clients_receive_lines_at_the_configured_rate(rate_hz):
    world = FakeWorld(update(SimParams(), {"gnss_rate_hz": rate_hz}))
    loop = SimLoop(world, mavlink_port=0, gnss_ports={"vehicle": 0, "platform": 0}, rate_hz=200.0)
    loop.open()
    th = threading.Thread(target=loop.run, daemon=True)
    th.start()
    try:
        got: dict[str, list] = {"vehicle": [], "platform": [], "vehicle2": []}
        readers = [threading.Thread(target=_read_lines, args=(loop.line_servers[r.rstrip("2")].port, 2.5, got[r]))
                   for r in got]
        for t in readers:
            t.start()
        for t in readers:
            t.join(10)
    finally:
        loop.stop()
        th.join(5)
        loop.close()
    assert loop.error is None
    for name, lines in got.items():
        tows = [float(line.split()[1]) for _, line in lines]
        assert len(lines) >= 2.0 * rate_hz - 2, (name, len(lines))
        assert len(lines) <= 2.5 * rate_hz + 3, (name, len(lines))  # +3: a late loop may catch up in a burst
        steps = np.diff(tows)
        assert steps == pytest.approx(np.full(len(steps), 1.0 / rate_hz), abs=1e-6), name
        assert all(len(line.split()) == 24 and line.split()[5] == b"1" for _, line in lines)
        wall = [t for t, _ in lines]
        # paced to the wall clock (loose: the machine may be loaded; the epoch grid above is exact)
        assert (wall[-1] - wall[0]) / (len(wall) - 1) == pytest.approx(1.0 / rate_hz, rel=0.3)
    assert math.isclose(float(got["vehicle"][0][1].split()[1]), float(got["vehicle2"][0][1].split()[1]), abs_tol=0.11)


def test_lines_match_the_world_antenna_truth_without_noise():
    """Real World (moving deck, flying nothing): with zero noise the platform line is the antenna's truth at the
    GNSS epoch, through the frame's geodesy; velocity columns are north, east, up."""
    from deckland.services.sim.world import World

    params = update(SimParams(), {"sea_state": 4, "ship_speed_mps": 5.0, "gnss_fix_sd_m": 0.0,
                                  "gnss_vel_sd_mps": 0.0, "gnss_latency_s": 0.05})
    world = World(params, seed=2)
    loop = SimLoop(world, rate_hz=200.0, unix0=T0 + 0.0123)
    sent: list[str] = []
    loop.line_servers["platform"].broadcast = lambda data: sent.append(data.decode())  # type: ignore[method-assign]
    hist: list[tuple[float, tuple]] = []
    for _ in range(600):  # 3 s
        loop.step_once()
        hist.append((loop.unix0 + world.t_s, world.antenna_truth("platform")))
    assert 28 <= len(sent) <= 30
    times = np.array([t for t, _ in hist])
    truth = np.array([v for _, v in hist])
    speeds = []
    for line in sent:
        sol = parse_llh(line)
        t = gpst_to_unix(sol.week, sol.tow_s)
        ref = [np.interp(t, times, truth[:, i]) for i in range(6)]
        n, e, d = world.frame.llh_to_ned(sol.lat_deg, sol.lon_deg, sol.height_m)
        assert (n, e, d) == pytest.approx(ref[:3], abs=2e-3)
        assert (sol.vn_mps, sol.ve_mps, sol.vu_mps) == pytest.approx((ref[3], ref[4], -ref[5]), abs=2e-3)
        speeds.append(math.hypot(sol.vn_mps, sol.ve_mps))
    assert np.mean(speeds) == pytest.approx(5.0, abs=0.5), "the ship's speed is in the velocity columns"


def test_a_new_scenario_starts_its_timeline_when_set():
    rx = GnssReceiver("vehicle", GnssConfig(fix_mode="fix", degrade_after_s=5.0), seed=1)
    eps = _run(rx, 200)  # 20 s fixed
    rx.set_fix_mode("degrading")
    qs = [e.solution.quality for e in _run(rx, 120, t0=eps[-1].epoch_unix_s)]
    assert qs[:50] == [1] * 50 and set(qs[51:100]) == {2} and set(qs[101:]) == {5}
