"""platform-estimator and controller adapters over real loopback zenoh: rates, contents, live parameters (accepted,
echoed, refused with a message), malformed payloads counted while the service keeps publishing; the CLI path."""

from __future__ import annotations

import math
import threading
import time

import pytest
from conftest import wait_for
from deckland.services.estimator.params import EstimatorParams
from deckland.shared import keys
from deckland.shared.codec import decode, encode
from deckland.shared.deck import VEHICLE_HEIGHT_OFFSET_M
from deckland.shared.messages import (
    AutopilotOdometry,
    DeckState,
    FsmState,
    ParamState,
    ParamUpdate,
    ParamUpdateResult,
    RtkSolution,
    VelocityCommand,
)
from deckland.shared.service import ServiceContext
from deckland.shared.zenoh_config import ZenohSettings

V = "hexa1"


class Collector:
    def __init__(self, cls):
        self.cls = cls
        self.items: list[tuple[float, object]] = []
        self.lock = threading.Lock()

    def __call__(self, sample) -> None:
        msg = decode(sample.payload.to_bytes(), self.cls)
        with self.lock:
            self.items.append((time.time(), msg))

    def since(self, t0: float) -> list:
        with self.lock:
            return [m for t, m in self.items if t >= t0]

    def last(self):
        with self.lock:
            return self.items[-1][1] if self.items else None


class Running:
    """A service built by its adapter's build(ctx), run in a thread, always stopped."""

    def __init__(self, module, ctx: ServiceContext) -> None:
        self.svc, tick = module.build(ctx)
        self.thread = threading.Thread(target=self.svc.run, args=(tick, self.svc.params.rate_hz), daemon=True)
        self.thread.start()

    def stop(self) -> None:
        self.svc.stop()
        self.thread.join(5)
        assert not self.thread.is_alive()


def rate_hz(col: Collector, window_s: float = 2.0) -> float:
    t0 = time.time()
    time.sleep(window_s)
    return len(col.since(t0)) / window_s


def deck_rtk(now: float, t_rel: float) -> RtkSolution:
    h = 0.5 * math.sin(2 * math.pi / 8.0 * t_rel)
    return RtkSolution(stamp_s=now, sample_time_s=now - 0.05, rover="platform", fix="fix", quality=1, num_sats=14,
                       lat_deg=63.4, lon_deg=10.4, height_m=40.0, north_m=100.0 + 3.0 * t_rel, east_m=-20.0,
                       down_m=-2.0 - h, has_velocity=True, vn_mps=3.0, ve_mps=0.0, vd_mps=0.0, sd_north_m=0.01,
                       sd_east_m=0.01, sd_down_m=0.02, sd_vel_mps=0.05, age_s=0.5, ratio=8.0, source_format="llh")


def param_set(zsession, scope: str, service: str, rid: str, values: dict) -> None:
    zsession.put(keys.params_set(scope, service),
                 encode(ParamUpdate(stamp_s=time.time(), sample_time_s=time.time(), id=rid, values=values)))


def test_platform_estimator_over_zenoh(zenoh_router, zsession):
    from deckland.services.estimator import service as est_service

    states = Collector(DeckState)
    results = Collector(ParamUpdateResult)
    pstates = Collector(ParamState)
    zsession.declare_subscriber(keys.platform_state(), states)
    zsession.declare_subscriber(keys.params_result("platform", "platform-estimator"), results)
    zsession.declare_subscriber(keys.params("platform", "platform-estimator"), pstates)
    ctx = ServiceContext(name="platform-estimator", scope="platform", vehicle=V,
                         zenoh=ZenohSettings(connect=[zenoh_router]), config={"heave_period_init_s": 8.0})
    run = Running(est_service, ctx)
    stop_feed = threading.Event()
    pub = zsession.declare_publisher(keys.rtk_solution("platform"))
    t_start = time.time()

    def feed() -> None:
        while not stop_feed.is_set():
            now = time.time()
            pub.put(encode(deck_rtk(now, now - t_start)))
            stop_feed.wait(0.1)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        wait_for(lambda: (m := states.last()) is not None and m.valid, 10.0, what="a valid DeckState")
        hz = rate_hz(states)
        print(f"DeckState rate {hz:.1f} Hz")
        assert hz >= 20.0
        st = states.last()
        t_rel = st.sample_time_s - t_start
        assert abs(st.north_m - (100.0 + 3.0 * t_rel)) < 0.3  # predicted to now
        assert abs(st.vn_mps - 3.0) < 0.3 and st.rtk_fix == "fix" and len(st.forecast_down_m) == 25

        # malformed payloads are counted and the service keeps publishing
        pub.put(b"{not json")
        pub.put(b'{"stamp_s": 1, "sample_time_s": 1}')
        wait_for(lambda: run.svc.counters["rejected"] >= 2, 5.0, what="rejected payloads counted")
        t0 = time.time()
        wait_for(lambda: len(states.since(t0)) >= 10, 5.0, what="DeckState after bad payloads")
        # an epoch 3 s before its arrival: counted (clock check) and rejected as out of order by the core
        pub.put(encode(deck_rtk(time.time() - 3.0, 0.0)))
        wait_for(lambda: run.svc.counters["latency_out_of_range"] >= 1, 5.0, what="latency counted")
        wait_for(lambda: run.svc.counters["rejected_out_of_order"] >= 1, 5.0, what="out-of-order counted")
        assert states.last().valid

        # live parameter: accepted and echoed; out of range: refused with a message
        param_set(zsession, "platform", "platform-estimator", "ok1", {"filter_time_constant_s": 3.5})
        wait_for(lambda: any(r.id == "ok1" for _, r in results.items), 5.0, what="result ok1")
        res = next(r for _, r in results.items if r.id == "ok1")
        assert res.accepted and res.values["filter_time_constant_s"] == 3.5
        wait_for(lambda: (p := pstates.last()) is not None and p.values["filter_time_constant_s"] == 3.5, 5.0,
                 what="ParamState echo")
        param_set(zsession, "platform", "platform-estimator", "bad1", {"stale_after_s": 100.0})
        wait_for(lambda: any(r.id == "bad1" for _, r in results.items), 5.0, what="result bad1")
        res = next(r for _, r in results.items if r.id == "bad1")
        assert not res.accepted and "stale_after_s" in res.errors and "[0.05, 10.0]" in res.errors["stale_after_s"]
        assert run.svc.params.stale_after_s == EstimatorParams().stale_after_s  # unchanged

        # the feed stops: the estimate turns invalid within stale_after_s (+ a tick)
        stop_feed.set()
        feeder.join(2)
        t_stop = time.time()
        wait_for(lambda: (m := states.last()) is not None and not m.valid, 3.0, what="invalid DeckState")
        assert time.time() - t_stop < 1.5
    finally:
        stop_feed.set()
        run.stop()


def _fsm(now: float, **kw) -> FsmState:
    d = dict(state="HOVER", time_in_state_s=3.0, land_requested=False, land_permission=False,
             permission_policy="thesis", retries=0, attempt=0, reason="test", data_ok=True, engaged=True,
             height_ref_m=10.0, descent_rate_mps=0.0, use_filtered_deck=True)
    d.update(kw)
    return FsmState(stamp_s=now, sample_time_s=now, **d)


def test_controller_over_zenoh(zenoh_router, zsession):
    from deckland.services.controller import service as ctl_service

    cmds = Collector(VelocityCommand)
    results = Collector(ParamUpdateResult)
    pstates = Collector(ParamState)
    zsession.declare_subscriber(keys.controller_command(V), cmds)
    zsession.declare_subscriber(keys.params_result(V, "controller"), results)
    zsession.declare_subscriber(keys.params(V, "controller"), pstates)
    ctx = ServiceContext(name="controller", scope=V, vehicle=V, zenoh=ZenohSettings(connect=[zenoh_router]),
                         config={"ki_horizontal": 0.0, "ki_alt": 0.0})
    run = Running(ctl_service, ctx)
    pubs = {k: zsession.declare_publisher(k) for k in (keys.platform_state(), keys.rtk_solution(V),
                                                      keys.autopilot_odometry(V), keys.fsm_state(V))}
    stop_feed, stop_fsm = threading.Event(), threading.Event()
    offset = (4.0, -3.0, 1.0)  # RTK NED - autopilot local NED

    def feed() -> None:
        while not stop_feed.is_set():
            now = time.time()
            pubs[keys.platform_state()].put(encode(DeckState(
                stamp_s=now, sample_time_s=now, valid=True, north_m=5.0, east_m=0.0, down_m=0.0, vn_mps=0.0,
                ve_mps=0.0, vd_mps=0.0, down_filtered_m=0.0, mean_down_m=0.0, heave_up_m=0.0, heave_sigma_m=0.1,
                heading_rad=0.0, speed_mps=0.0, rtk_fix="fix")))
            pubs[keys.rtk_solution(V)].put(encode(RtkSolution(
                stamp_s=now, sample_time_s=now - 0.05, rover=V, fix="fix", quality=1, num_sats=14, lat_deg=0.0,
                lon_deg=0.0, height_m=0.0, north_m=0.0, east_m=0.0, down_m=-10.0, has_velocity=True,
                sd_north_m=0.01, sd_east_m=0.01, sd_down_m=0.02, age_s=0.5, ratio=8.0, source_format="llh")))
            pubs[keys.autopilot_odometry(V)].put(encode(AutopilotOdometry(
                stamp_s=now, sample_time_s=now - 0.02, time_boot_s=100.0, north_m=-offset[0], east_m=-offset[1],
                down_m=-10.0 - offset[2], vn_mps=0.0, ve_mps=0.0, vd_mps=0.0, roll_rad=0.0, pitch_rad=0.0,
                yaw_rad=0.2)))
            if not stop_fsm.is_set():
                pubs[keys.fsm_state(V)].put(encode(_fsm(now, height_ref_m=4.0, descent_rate_mps=0.5)))
            stop_feed.wait(0.04)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        wait_for(lambda: (c := cmds.last()) is not None and c.engaged and c.vehicle_source == "rtk", 10.0,
                 what="engaged VelocityCommand")
        hz = rate_hz(cmds)
        print(f"VelocityCommand rate {hz:.1f} Hz")
        assert hz >= 20.0
        c = cmds.last()
        assert c.err_north_m == pytest.approx(5.0, abs=0.01) and c.horizontal_error_m == pytest.approx(5.0, abs=0.01)
        # the antenna 10 m above the deck: the feet (the default vehicle_height_offset_m below it) 9.85 m
        assert c.height_above_deck_m == pytest.approx(10.0 - VEHICLE_HEIGHT_OFFSET_M, abs=0.01)
        assert c.height_ref_m == 4.0
        assert c.vd_mps > 0.5  # 6 m above the reference: descend
        p = run.svc.params
        shaped = math.sqrt(2 * p.max_accel_horizontal_mps2 * 5.0)
        assert c.vn_mps == pytest.approx(min(p.kp_horizontal * 5.0, shaped), abs=0.01)

        # live gain change: accepted, echoed, and flown
        param_set(zsession, V, "controller", "g1", {"kp_horizontal": 0.3})
        wait_for(lambda: any(r.id == "g1" and r.accepted for _, r in results.items), 5.0, what="g1 accepted")
        wait_for(lambda: (s := pstates.last()) is not None and s.values["kp_horizontal"] == 0.3, 5.0,
                 what="ParamState echo")
        wait_for(lambda: abs(cmds.last().vn_mps - 1.5) < 0.01, 3.0, what="command with the new gain")
        # refused: out of range, with a message; nothing changes
        param_set(zsession, V, "controller", "g2", {"kp_alt": 99.0, "kd_alt": 0.1})
        wait_for(lambda: any(r.id == "g2" for _, r in results.items), 5.0, what="g2 result")
        res = next(r for _, r in results.items if r.id == "g2")
        assert not res.accepted and "kp_alt" in res.errors and "[0.0, 10.0]" in res.errors["kp_alt"]
        assert run.svc.params.kp_alt == pytest.approx(0.6) and run.svc.params.kd_alt == pytest.approx(0.4)

        # malformed payloads on two inputs: counted, commands keep coming
        zsession.put(keys.fsm_state(V), b"\xff\xfe")
        zsession.put(keys.platform_state(), b'{"stamp_s": 1}')
        wait_for(lambda: run.svc.counters["rejected"] >= 2, 5.0, what="rejected payloads counted")
        t0 = time.time()
        wait_for(lambda: len(cmds.since(t0)) >= 10, 5.0, what="commands after bad payloads")

        # the FSM goes silent: never descend, keep the height above the deck, still engaged
        stop_fsm.set()
        time.sleep(0.8)
        t0 = time.time()
        time.sleep(0.5)
        late = cmds.since(t0)
        assert late and all(c.engaged and c.vd_mps <= 1e-9 for c in late)
        assert all(c.height_ref_m == pytest.approx(10.0 - VEHICLE_HEIGHT_OFFSET_M, abs=0.1) for c in late)

        # RTK and odometry go silent too: zero velocity
        stop_feed.set()
        feeder.join(2)
        time.sleep(0.8)
        c = cmds.last()
        assert (c.vn_mps, c.ve_mps, c.vd_mps) == (0.0, 0.0, 0.0) and c.vehicle_source == "none"
    finally:
        stop_feed.set()
        run.stop()


@pytest.mark.process
def test_cli_refuses_bad_params_and_runs(procs, zenoh_router, zsession):
    states = Collector(DeckState)
    zsession.declare_subscriber(keys.platform_state(), states)
    bad = procs.deckland("run", "controller", "--connect", zenoh_router, "--param", "kp_alt=-1")
    out = bad.communicate(timeout=30)[0].decode()
    assert bad.returncode == 2 and "kp_alt" in out
    bad = procs.deckland("run", "platform-estimator", "--connect", zenoh_router, "--param", "min_fix=single")
    out = bad.communicate(timeout=30)[0].decode()
    assert bad.returncode == 2 and "min_fix" in out
    procs.deckland("run", "platform-estimator", "--connect", zenoh_router, "--rover", "deck1")
    wait_for(lambda: len(states.items) >= 5, 20.0, what="DeckState from the process")
    assert not states.last().valid  # no deck1 solutions: invalid, but published
