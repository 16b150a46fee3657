"""The emulated ArduCopter against a real ArduCopter SITL: replay the SITL probe's sequence into World directly
(no sockets) and compare the responses with the SITL's recorded CSVs (reference/ardupilot-sitl)."""

from __future__ import annotations

import csv
import io
import lzma
import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from conftest import DATA
from deckland.services.sim import autopilot as A
from deckland.services.sim.params import SimParams
from deckland.services.sim.world import World

SITL = DATA / "ardupilot-sitl"


def sitl_csv(name: str) -> csv.DictReader:
    """Rows of one of the SITL's CSVs (stored xz-compressed, unchanged); a missing file fails."""
    return csv.DictReader(io.StringIO(lzma.decompress((SITL / f"{name}.xz").read_bytes()).decode()))


#: probe time (s) at which the replay starts; the World's t = 0 is this probe time
T0 = 44.0
DT = 0.01


def _f(v: str) -> float | None:
    return float(v) if v not in ("", None) else None


def load_sitl_state() -> dict[str, np.ndarray]:
    rows = [r for r in sitl_csv("sitl_hexa_state.csv") if r["msg"] == "LOCAL_POSITION_NED"]
    att = [r for r in sitl_csv("sitl_hexa_state.csv") if r["msg"] == "ATTITUDE"]
    out = {k: np.array([float(r[k]) for r in rows]) for k in ("t_s", "x", "y", "z", "vx", "vy", "vz")}
    out["tb"] = np.array([float(r["time_boot_ms"]) / 1000.0 for r in rows])
    out["att_t"] = np.array([float(r["t_s"]) for r in att])
    out["att_tb"] = np.array([float(r["time_boot_ms"]) / 1000.0 for r in att])
    for k in ("roll", "pitch", "yaw"):
        out[k] = np.array([float(r[k]) for r in att])
    return out


def load_sitl_targets() -> dict[str, np.ndarray]:
    rows = list(sitl_csv("sitl_hexa_position_target.csv"))
    return {"t_s": np.array([float(r["t_s"]) for r in rows]), "vx": np.array([float(r["vx"]) for r in rows]),
            "mode": np.array([int(r["mode"]) for r in rows]), "phase": [r["phase"] for r in rows]}


def load_events() -> list[dict]:
    return list(sitl_csv("sitl_hexa_events.csv"))


@dataclass
class Replay:
    world: World
    t: list[float] = field(default_factory=list)  # probe-time axis
    log: dict[str, list[float]] = field(default_factory=dict)
    acks: list[tuple[float, str, int]] = field(default_factory=list)
    texts: list[tuple[float, int, str]] = field(default_factory=list)
    targets: list[tuple[float, dict | None]] = field(default_factory=list)
    modes: list[int] = field(default_factory=list)

    def arr(self, k: str) -> np.ndarray:
        return np.array(self.log[k])


def script_from_reference() -> list[tuple[float, str, tuple]]:
    """(probe t_s, action, args) from the SITL events (commands) and setpoints (as sent)."""
    acts: list[tuple[float, str, tuple]] = []
    import json

    for ev in load_events():
        t = float(ev["t_s"])
        if t < T0 or ev["kind"] != "COMMAND_LONG":
            continue
        d = json.loads(ev["detail"])
        cmd, prm = d["command"], d["params"]
        if cmd == 176:
            acts.append((t, "mode", (int(prm[1]),)))
        elif cmd == 400:
            acts.append((t, "arm", (prm[0] == 1, prm[1] == A.FORCE_DISARM_MAGIC)))
        elif cmd == 22:
            acts.append((t, "takeoff", (prm[6],)))
    for r in sitl_csv("sitl_hexa_setpoints_sent.csv"):
        t = float(r["t_s"])
        if T0 <= t < 235.0:
            acts.append((t, "sp", (int(r["frame"]), int(r["type_mask"]), float(r["sp_vx"]), float(r["sp_vy"]),
                                   float(r["sp_vz"]))))
    acts = [a for a in acts if a[0] < 235.0]
    acts.sort(key=lambda a: a[0])
    return acts


def run_replay(params: SimParams | None = None, t_end: float = 235.0, dt: float = DT) -> Replay:
    # the SITL flew over flat ground at its home level: a very large 'ship deck' at rest plays the ground
    p = params or SimParams(ship_deck_radius_m=5000.0)
    w = World(p, seed=1)
    ap = w.autopilot
    rep = Replay(w)
    keys = ("n", "e", "d", "vn", "ve", "vd", "roll", "pitch", "yaw")
    rep.log = {k: [] for k in keys}
    acts = script_from_reference()
    i = 0
    steps = int(round((t_end - T0) / dt))
    log_every = max(1, int(round(0.02 / dt)))
    for k in range(steps):
        t_probe = T0 + w.t_s
        while i < len(acts) and acts[i][0] <= t_probe:
            _, kind, args = acts[i]
            if kind == "mode":
                rep.acks.append((t_probe, "mode", ap.set_mode(args[0])[0]))
            elif kind == "arm":
                rep.acks.append((t_probe, "arm" if args[0] else "disarm", ap.arm(args[0], args[1])[0]))
            elif kind == "takeoff":
                rep.acks.append((t_probe, "takeoff", ap.takeoff(args[0])[0]))
            else:
                frame, mask, vx, vy, vz = args
                ap.set_position_target_local_ned(frame, mask, 0, 0, 0, vx, vy, vz, 0, 0, 0, 0, 0)
            i += 1
        for sev, txt in ap.pop_statustexts():
            rep.texts.append((t_probe, sev, txt))
        w.step(dt)
        if k % log_every == 0:
            b = w.body
            o = w.ekf_origin_ned
            rep.t.append(T0 + w.t_s)
            for name, v in zip(keys, (b.n - o[0], b.e - o[1], b.d_ - o[2], b.vn, b.ve, b.vd, b.roll, b.pitch,
                                       b.yaw), strict=False):
                rep.log[name].append(v)
            rep.targets.append((T0 + w.t_s, ap.position_target()))
            rep.modes.append(ap.custom_mode)
    return rep


# ------------------------------------------------------------------------------------------------------ metrics
def step_metrics(t: np.ndarray, v: np.ndarray, t_step: float, v_step: float, window: float = 8.0) -> dict:
    """10/90 % times, first-order + dead-time fit (tau, delay) and 63 % time of a velocity step at t_step."""
    m = (t >= t_step - 0.5) & (t <= t_step + window)
    tt, vv = t[m] - t_step, v[m]
    v0 = float(np.mean(vv[(tt < 0) & (tt > -0.5)])) if np.any(tt < 0) else float(vv[0])
    y = (vv - v0) / v_step
    def first(frac: float) -> float:
        idx = np.nonzero((tt > 0) & (y >= frac))[0]
        return float(tt[idx[0]]) if len(idx) else math.nan
    pos = tt >= 0
    tp, yp = tt[pos], y[pos]

    def fit(delays: np.ndarray, taus: np.ndarray) -> tuple[float, float, float]:
        best = (math.inf, 0.0, 0.0)
        for delay in delays:
            for tau in taus:
                s = np.where(tp > delay, 1.0 - np.exp(-(tp - delay) / tau), 0.0)
                k = float(np.dot(s, yp) / max(float(np.dot(s, s)), 1e-9))
                err = float(np.mean((k * s - yp) ** 2))
                if err < best[0]:
                    best = (err, float(delay), float(tau))
        return best

    _, d0, t0 = fit(np.arange(0.0, 1.2, 0.04), np.arange(0.05, 2.0, 0.04))
    _, delay, tau = fit(np.arange(max(0.0, d0 - 0.04), d0 + 0.04, 0.004), np.arange(max(0.02, t0 - 0.04), t0 + 0.04, 0.004))
    return {"t10": first(0.1), "t90": first(0.9), "rise": first(0.9) - first(0.1), "t63": first(0.632),
            "delay": delay, "tau": tau, "overshoot_pct": 100.0 * (float(np.max(yp)) - 1.0)}


def peak_accel(t: np.ndarray, vx: np.ndarray, vy: np.ndarray, t0: float, t1: float) -> float:
    m = (t >= t0) & (t <= t1)
    k = np.ones(5) / 5.0
    ax = np.gradient(np.convolve(vx[m], k, mode="same"), t[m])
    ay = np.gradient(np.convolve(vy[m], k, mode="same"), t[m])
    a = np.hypot(ax, ay)[3:-3]
    return float(np.max(a))


def sitl_time_axis(s: dict[str, np.ndarray], key: str = "tb", t_key: str = "t_s") -> np.ndarray:
    """The vehicle's own sample times (time_boot_ms) mapped onto the probe clock (median offset): no arrival jitter."""
    return s[key] + float(np.median(s[t_key] - s[key]))


# ------------------------------------------------------------------------------------------------------ fixtures
STEPS = [  # (phase, probe t_s of the step, sim log key, SITL key, step size)
    ("vx2", 74.297, "vn", "vx", 2.0),
    ("vx2_0", 89.298, "vn", "vx", -2.0),
    ("vy2", 104.298, "ve", "vy", 2.0),
    ("vy2_0", 119.299, "ve", "vy", -2.0),
    ("vz1", 134.299, "vd", "vz", 1.0),
    ("vx5", 149.3, "vn", "vx", 5.0),
    ("vx5_0", 164.3, "vn", "vx", -5.0),
]
T_LAST_SETPOINT = 187.201  # guided_timeout.t_last_setpoint_wall_s


@pytest.fixture(scope="module")
def sitl() -> dict[str, np.ndarray]:
    s = load_sitl_state()
    s["t"] = sitl_time_axis(s)
    s["att_t_fixed"] = sitl_time_axis(s, "att_tb", "att_t")
    return s


@pytest.fixture(scope="module")
def replay() -> Replay:
    return run_replay()


def _within(sim: float, ref: float, rel: float, abs_tol: float = 0.0) -> bool:
    return abs(sim - ref) <= rel * abs(ref) + abs_tol


# ------------------------------------------------------------------------------------------------------ tests
COMPARISON: list[str] = []


@pytest.mark.parametrize("phase,t_step,key,skey,dv", STEPS, ids=[s[0] for s in STEPS])
def test_velocity_step_matches_sitl(replay, sitl, phase, t_step, key, skey, dv):
    """Rise time (10-90 %), dead time and time constant of each velocity step within 15 % of the SITL's
    (vertical: 20 %, the SITL's throttle path has more lag than modelled)."""
    t = np.array(replay.t)
    sim = step_metrics(t, replay.arr(key), t_step, dv)
    ref = step_metrics(sitl["t"], sitl[skey], t_step, dv)
    rel = 0.20 if skey == "vz" else 0.15
    line = (f"{phase:6s} sim/SITL: t10 {sim['t10']:.3f}/{ref['t10']:.3f} s, rise10-90 {sim['rise']:.3f}/{ref['rise']:.3f}"
            f" s, delay {sim['delay']:.3f}/{ref['delay']:.3f} s, tau {sim['tau']:.3f}/{ref['tau']:.3f} s, overshoot "
            f"{sim['overshoot_pct']:.1f}/{ref['overshoot_pct']:.1f} %")
    COMPARISON.append(line)
    print(line)
    # the SITL's own analysis (metrics csv) agrees with this code on its data
    assert _within(ref["delay"], {"vx2": 0.391, "vx2_0": 0.390, "vy2": 0.392, "vy2_0": 0.393, "vz1": 0.356,
                                  "vx5": 0.558, "vx5_0": 0.602}[phase], 0.1)
    for q in ("rise", "delay", "tau"):
        assert _within(sim[q], ref[q], rel, 0.02), (q, sim[q], ref[q])
    assert _within(sim["t10"], ref["t10"], rel, 0.03)


@pytest.mark.parametrize("phase,t0,t1", [("vx2", 74.3, 80.0), ("vx2_0", 89.3, 95.0), ("vy2", 104.3, 110.0),
                                          ("vx5", 149.3, 156.0), ("vx5_0", 164.3, 170.0), ("vz1", 134.3, 138.0)])
def test_peak_acceleration_matches_sitl(replay, sitl, phase, t0, t1):
    t = np.array(replay.t)
    if phase == "vz1":
        sim = peak_accel(t, replay.arr("vd"), np.zeros(len(t)), t0, t1)
        ref = peak_accel(sitl["t"], sitl["vz"], np.zeros(len(sitl["t"])), t0, t1)
    else:
        sim = peak_accel(t, replay.arr("vn"), replay.arr("ve"), t0, t1)
        ref = peak_accel(sitl["t"], sitl["vx"], sitl["vy"], t0, t1)
    line = f"{phase:6s} peak accel sim/SITL {sim:.2f}/{ref:.2f} m/s^2"
    COMPARISON.append(line)
    print(line)
    assert _within(sim, ref, 0.15)


@pytest.mark.parametrize("phase,t0,t1,angle,which", [
    ("vx2", 74.3, 89.3, "pitch", "min"), ("vx2_0", 89.3, 104.3, "pitch", "max"), ("vy2", 104.3, 119.3, "roll", "max"),
    ("vx5", 149.3, 164.3, "pitch", "min"), ("vx5_0", 164.3, 179.3, "pitch", "max"),
    ("vx5", 149.3, 164.3, "pitch", "last5"), ("vx2", 74.3, 89.3, "pitch", "last5")])
def test_lean_angle_matches_sitl(replay, sitl, phase, t0, t1, angle, which):
    t = np.array(replay.t)
    at = sitl["att_t_fixed"]
    if which == "last5":
        m, ms = (t >= t1 - 5) & (t <= t1), (at >= t1 - 5) & (at <= t1)
        sim, ref = float(np.mean(replay.arr(angle)[m])), float(np.mean(sitl[angle][ms]))
    else:
        m, ms = (t >= t0) & (t <= t1), (at >= t0) & (at <= t1)
        f = np.min if which == "min" else np.max
        sim, ref = float(f(replay.arr(angle)[m])), float(f(sitl[angle][ms]))
    line = f"{phase:6s} {angle} {which} sim/SITL {math.degrees(sim):.1f}/{math.degrees(ref):.1f} deg"
    COMPARISON.append(line)
    print(line)
    assert _within(sim, ref, 0.15, math.radians(0.3))


def test_heading_turns_toward_travel_when_yaw_ignored(replay, sitl):
    t = np.array(replay.t)
    yaw = replay.arr("yaw")
    for t_end, want in ((89.3, 0.0), (119.3, 90.0), (164.3, 0.0)):
        sim = math.degrees(float(np.interp(t_end, t, yaw)))
        ref = math.degrees(float(np.interp(t_end, sitl["att_t_fixed"], sitl["yaw"])))
        assert abs(sim - want) < 2.0 and abs(ref - want) < 2.0, (t_end, sim, ref)
    # the turn toward +90 deg on vy2: yaw rate ~60 deg/s, starting once the speed passes 1 m/s (SITL: ~0.7 s)
    i0 = np.nonzero((t > 104.298) & (yaw > math.radians(5.0)))[0][0]
    i1 = np.nonzero((t > 104.298) & (yaw > math.radians(80.0)))[0][0]
    rate = math.degrees(yaw[i1] - yaw[i0]) / (t[i1] - t[i0])
    at = sitl["att_t_fixed"]
    j0 = np.nonzero((at > 104.298) & (sitl["yaw"] > math.radians(5.0)))[0][0]
    j1 = np.nonzero((at > 104.298) & (sitl["yaw"] > math.radians(80.0)))[0][0]
    ref_rate = math.degrees(sitl["yaw"][j1] - sitl["yaw"][j0]) / (at[j1] - at[j0])
    COMPARISON.append(f"vy2    yaw turn start sim/SITL {t[i0] - 104.298:.2f}/{at[j0] - 104.298:.2f} s, "
                      f"rate {rate:.0f}/{ref_rate:.0f} deg/s")
    assert _within(rate, ref_rate, 0.15)
    assert _within(t[i0] - 104.298, at[j0] - 104.298, 0.15, 0.05)


def test_guided_timeout_like_sitl(replay):
    """Target velocity zero 3.0 s after the last setpoint; the vehicle then brakes and hovers; mode stays GUIDED;
    no STATUSTEXT. SITL: target < 1.95 at 3.02 s, vx falls from 3.30 s, < 0.2 m/s at 4.36 s, 7.42 m flown."""
    t = np.array(replay.t)
    vn = replay.arr("vn")
    tl = T_LAST_SETPOINT
    tz = next(tt for tt, d in replay.targets if tt > tl and d is not None and d["vx"] < 1.95)
    assert 2.98 <= tz - tl <= 3.04
    t_fall = t[np.nonzero((t > tl) & (vn < 1.9))[0][0]] - tl
    t_02 = t[np.nonzero((t > tl) & (vn < 0.2))[0][0]] - tl
    travel = float(np.interp(197.3, t, replay.arr("n")) - np.interp(tl, t, replay.arr("n")))
    COMPARISON.append(f"GUID_TIMEOUT sim/SITL: target 0 after {tz - tl:.2f}/3.02 s, decel from {t_fall:.2f}/3.30 s, "
                      f"<0.2 m/s after {t_02:.2f}/4.36 s, flown {travel:.2f}/7.42 m")
    assert _within(t_fall, 3.30, 0.1) and _within(t_02, 4.36, 0.1) and _within(travel, 7.42, 0.1)
    m = (t > tl + 6.0) & (t < 197.3)
    assert np.max(np.abs(vn[m])) < 0.05
    assert all(mode == A.GUIDED for tt, mode in zip(replay.t, replay.modes, strict=True) if tl < tt < 197.3)
    assert not [x for x in replay.texts if tl < x[0] < 197.3]


def test_setpoints_ignored_outside_guided(replay):
    t = np.array(replay.t)
    for t0, t1 in ((48.065, 50.065), (200.3, 206.3)):  # STABILIZE on the ground, BRAKE at 10 m
        m = (t >= t0) & (t <= t1)
        disp = math.hypot(replay.arr("n")[m][-1] - replay.arr("n")[m][0], replay.arr("e")[m][-1] - replay.arr("e")[m][0])
        assert disp < 0.05, (t0, disp)
    assert replay.world.autopilot.ignored_setpoints > 0


def test_takeoff_landing_and_acks_like_sitl(replay):
    t = np.array(replay.t)
    alt = -replay.arr("d")
    acks = {(round(tt, 1), kind): res for tt, kind, res in replay.acks}
    assert acks[(46.6, "takeoff")] == A.MAV_RESULT_FAILED  # takeoff while disarmed
    assert all(res == A.MAV_RESULT_ACCEPTED for (tt, kind), res in acks.items() if tt > 47.0)
    t_reach = t[np.nonzero((t > 50.576) & (alt > 14.7))[0][0]] - 50.576
    m = (t > 50.576) & (t < 64.0) & (alt > 2.0) & (alt < 13.0)
    climb = (alt[m][-1] - alt[m][0]) / (t[m][-1] - t[m][0])
    # LAND from 10 m: 0.5 m/s, touchdown, disarm ~2.1 s later
    ml = (t > 213.0) & (alt < 8.0) & (alt > 2.0)
    descent = -(alt[ml][-1] - alt[ml][0]) / (t[ml][-1] - t[ml][0])
    t_disarm = next(tt for tt, sev, txt in replay.texts if txt == "Disarming motors")
    t_touch = t[np.nonzero((t > 211.3) & (alt < 0.01))[0][0]]
    COMPARISON.append(f"takeoff 15 m: 14.7 m after {t_reach:.2f}/11.71 s, climb 2-13 m {climb:.2f}/2.29 m/s; LAND "
                      f"{descent:.2f}/0.50 m/s, disarm {t_disarm - t_touch:.2f}/2.09 s after touchdown")
    assert _within(t_reach, 11.71, 0.1) and _within(climb, 2.29, 0.1)
    assert _within(descent, 0.50, 0.05) and _within(t_disarm - t_touch, 2.09, 0.25)
    assert replay.world.autopilot.armed is False and replay.world.autopilot.custom_mode == A.LAND
    texts = [txt for _, _, txt in replay.texts]
    assert texts.count("Arming motors") == 1 and texts.count("Disarming motors") == 1


def test_print_comparison_table():
    """Prints the sim-vs-SITL table collected by the tests above (run with -s to see it)."""
    for line in COMPARISON:
        print(line)


# ------------------------------------------------------------------------------------------------------ interface
def _flying_world(alt: float = 10.0, **kw) -> World:
    w = World(SimParams(**kw), seed=3)
    ap = w.autopilot
    assert ap.set_mode(A.GUIDED)[0] == A.MAV_RESULT_ACCEPTED
    assert ap.arm(True) == (A.MAV_RESULT_ACCEPTED, "Arming motors")
    assert ap.takeoff(alt)[0] == A.MAV_RESULT_ACCEPTED
    for _ in range(int((6.0 + alt / 2.0) / 0.01)):
        w.step(0.01)
    assert not w.on_deck and abs(-w.snapshot().ap_down_m - alt) < 0.3
    return w


def _fly(w: World, seconds: float, sp: tuple | None = None, mask: int = 3527, yaw: float = 0.0,
         yaw_rate: float = 0.0, frame: int = 1) -> None:
    for k in range(int(round(seconds / 0.01))):
        if sp is not None and k % 10 == 0:
            w.autopilot.set_position_target_local_ned(frame, mask, 0, 0, 0, *sp, 0, 0, 0, yaw, yaw_rate)
        w.step(0.01)


def test_yaw_held_when_given_and_rate_followed():
    w = _flying_world()
    _fly(w, 8.0, (0.0, 2.0, 0.0), mask=2503, yaw=math.radians(-30.0))  # fly east, nose held at -30 deg
    assert abs(math.degrees(w.body.yaw) + 30.0) < 1.0
    assert abs(w.body.ve - 2.0) < 0.1
    _fly(w, 8.0, (0.0, 2.0, 0.0), mask=3527)  # yaw ignored: nose turns toward travel (east)
    assert abs(math.degrees(w.body.yaw) - 90.0) < 2.0
    y0 = w.body.yaw
    _fly(w, 2.0, (0.0, 0.0, 0.0), mask=1479, yaw_rate=math.radians(20.0))
    assert 30.0 < math.degrees(w.body.yaw - y0) < 45.0  # ~20 deg/s for 2 s (with the attitude lag)


def test_unsupported_frames_and_masks_are_ignored():
    w = _flying_world()
    n0 = w.autopilot.ignored_setpoints
    _fly(w, 3.0, (3.0, 0.0, 0.0), frame=8)  # BODY_NED: not supported here
    _fly(w, 3.0, (3.0, 0.0, 0.0), mask=0b110111111000)  # a position setpoint
    _fly(w, 3.0, (3.0, 0.0, 0.0), mask=3527 & ~(1024 | 2048) | 512)  # force
    assert w.autopilot.ignored_setpoints >= n0 + 30
    assert math.hypot(w.body.vn, w.body.ve) < 0.1
    _fly(w, 3.0, (3.0, 0.0, 0.0))
    assert abs(w.body.vn - 3.0) < 0.2


def test_velocity_limits_of_table_6_7():
    w = _flying_world(alt=40.0)
    _fly(w, 6.0, (0.0, 0.0, -8.0))
    assert abs(w.body.vd + 4.0) < 0.15  # ascent 4 m/s
    _fly(w, 9.0, (0.0, 0.0, 8.0))  # 1 m/s^2 vertical: 6.5 s to reverse
    assert abs(w.body.vd - 2.5) < 0.15  # descent 2.5 m/s
    _fly(w, 8.0, (30.0, 0.0, 0.0))
    assert abs(math.hypot(w.body.vn, w.body.ve) - 10.0) < 0.3  # horizontal 10 m/s


def test_refusals_and_statustexts():
    w = World(SimParams(ekf_position_ok_after_s=5.0), seed=1)
    ap = w.autopilot
    assert ap.takeoff(10.0) == (A.MAV_RESULT_FAILED, None)  # disarmed
    ap.set_mode(A.GUIDED)
    assert ap.arm(True) == (A.MAV_RESULT_FAILED, "Arm: Need Position Estimate")
    assert ap.pop_statustexts() == [(2, "Arm: Need Position Estimate")]
    assert ap.base_mode() == 89 and not ap.armed
    ap.set_mode(A.LAND)
    assert ap.arm(True)[0] == A.MAV_RESULT_FAILED
    for _ in range(600):
        w.step(0.01)
    ap.set_mode(A.GUIDED)
    assert ap.arm(True) == (A.MAV_RESULT_ACCEPTED, "Arming motors")
    assert ap.base_mode() == 217 and ap.landed_state() == A.MAV_LANDED_STATE_ON_GROUND
    # setpoints while landed are ignored until a takeoff command
    _fly(w, 2.0, (1.0, 0.0, -1.0))
    assert w.on_deck and ap.ignored_setpoints >= 20
    assert ap.takeoff(10.0)[0] == A.MAV_RESULT_ACCEPTED
    assert ap.position_target()["type_mask"] == A.REPORT_MASK_POSITION
    _fly(w, 6.0)
    assert not w.on_deck and ap.landed_state() == A.MAV_LANDED_STATE_TAKEOFF
    assert ap.takeoff(10.0)[0] == A.MAV_RESULT_FAILED  # already flying
    # a velocity setpoint during the takeoff climb takes over
    _fly(w, 3.0, (0.0, 0.0, 0.0))
    assert abs(w.body.vd) < 0.2 and ap.landed_state() == A.MAV_LANDED_STATE_IN_AIR
    assert ap.position_target()["type_mask"] == A.REPORT_MASK_VELOCITY
    # disarm in the air: refused without force, accepted with 21196
    assert ap.arm(False) == (A.MAV_RESULT_FAILED, None)
    assert ap.armed
    ap.set_mode(A.BRAKE)
    assert ap.position_target() is None  # only sent in GUIDED
    assert ap.arm(False, force=True) == (A.MAV_RESULT_ACCEPTED, "Disarming motors")
    assert not ap.armed and ap.base_mode() == 89


def test_guided_landing_on_deck_then_auto_disarm():
    w = _flying_world(alt=5.0)
    _fly(w, 14.0, (0.0, 0.0, 0.5))
    ap = w.autopilot
    assert w.on_deck and w.contact is not None and w.contact.outcome == "landed"
    assert ap.land_complete and ap.armed and ap.landed_state() == A.MAV_LANDED_STATE_ON_GROUND
    _fly(w, 11.0)
    assert not ap.armed  # DISARM_DELAY 10 s


def test_land_from_15_m_and_rtl():
    """LAND: 1.5 m/s above LAND_ALT_LOW (SITL 1.54 m/s between 14 and 11 m), 0.5 m/s below, disarms on touchdown.
    RTL (simplified): returns home at altitude and lands there."""
    w = _flying_world(alt=15.0)
    ap = w.autopilot
    ap.set_mode(A.LAND)
    alt, t = [], []
    for _ in range(int(30.0 / 0.01)):
        w.step(0.01)
        alt.append(-w.snapshot().ap_down_m if len(alt) % 10 == 0 else alt[-1])
        t.append(w.t_s)
    alt_a, t_a = np.array(alt), np.array(t)
    m = (alt_a < 14.0) & (alt_a > 11.0)
    rate = (alt_a[m][0] - alt_a[m][-1]) / (t_a[m][-1] - t_a[m][0])
    assert _within(rate, 1.54, 0.08), rate
    assert not ap.armed and w.contact.outcome == "landed"
    # RTL from 20 m east of home
    w = _flying_world(alt=8.0, ship_deck_radius_m=100.0)
    _fly(w, 10.0, (0.0, 2.0, 0.0))
    assert w.snapshot().ap_east_m > 15.0
    w.autopilot.set_mode(A.RTL)
    _fly(w, 60.0)
    s = w.snapshot()
    assert math.hypot(s.ap_north_m, s.ap_east_m) < 0.5 and not w.autopilot.armed and w.on_deck


def _fly_heave(w: World, seconds: float, amp_mps: float, period_s: float, mask: int) -> float:
    """Command a sinusoidal climb/descent rate at 25 Hz (the controller's rate), with its acceleration in afz
    (used only if the mask says so); returns the rms error of the vehicle's vd against the command."""
    errs = []
    om = 2.0 * math.pi / period_s
    for k in range(int(round(seconds / 0.01))):
        t = k * 0.01
        if k % 4 == 0:
            w.autopilot.set_position_target_local_ned(1, mask, 0, 0, 0, 0.0, 0.0, amp_mps * math.sin(om * t),
                                                      0.0, 0.0, amp_mps * om * math.cos(om * t), 0.0, 0.0)
        w.step(0.01)
        if t > period_s:  # after the first period
            errs.append(w.body.vd - amp_mps * math.sin(om * (t + 0.01)))
    return float(np.sqrt(np.mean(np.square(errs))))


def test_velocity_with_acceleration_follows_a_heave_with_less_lag():
    """type_mask 2055 (velocity + acceleration + yaw, ArduCopter's velaccel): the acceleration is fed forward
    through the shaper, so a heaving rate (1 m/s, 6 s period) is followed closer than with velocity alone (2503)."""
    alone = _fly_heave(_flying_world(alt=20.0), 18.0, 1.0, 6.0, mask=2503)
    with_acc = _fly_heave(_flying_world(alt=20.0), 18.0, 1.0, 6.0, mask=2055)
    assert with_acc < 0.6 * alone, (alone, with_acc)


def test_acceleration_moves_the_target_velocity_on_until_guid_timeout():
    """update_vel_accel: between setpoints the target velocity moves on with the acceleration; GUID_TIMEOUT
    zeroes both (the vehicle stops instead of accelerating on)."""
    w = _flying_world(alt=20.0, guided_timeout_s=1.0)
    w.autopilot.set_position_target_local_ned(1, 2055, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0)
    for _ in range(90):
        w.step(0.01)
    assert 0.25 < w.body.vd < 0.5  # ~0.45 m/s target after 0.9 s at 0.5 m/s^2, the vehicle lags it
    for _ in range(300):
        w.step(0.01)
    assert abs(w.body.vd) < 0.1 and w.autopilot.accepted_setpoints >= 1
    n0 = w.autopilot.ignored_setpoints
    w.autopilot.set_position_target_local_ned(1, 2055, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, 0.0, 0.0)
    assert w.autopilot.ignored_setpoints == n0 + 1  # a non-finite acceleration: ignored
