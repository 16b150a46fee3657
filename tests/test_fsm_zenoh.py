"""The fsm adapter over real loopback zenoh: commands in, CommandResults and AutopilotCommands out, FsmState at >= 10 Hz,
a live parameter change echoed, a malformed command counted while the FSM keeps publishing; and the real
``deckland run fsm`` process publishing and stopping cleanly."""

from __future__ import annotations

import threading
import time

import pytest
from conftest import wait_for
from deckland.shared import graph, keys
from deckland.shared.codec import decode, encode
from deckland.shared.messages import (
    AutopilotCommand,
    AutopilotStatus,
    CommandResult,
    DeckState,
    FsmState,
    Health,
    OperatorCommand,
    ParamState,
    ParamUpdate,
    ParamUpdateResult,
    RtkSolution,
)
from deckland.shared.service import ServiceContext
from deckland.shared.zenoh_config import ZenohSettings

V = "fsmtest"


class FakeWorld:
    """Publishes deck, vehicle RTK and autopilot status at 20 Hz; answers AutopilotCommands like a gateway."""

    def __init__(self, zs) -> None:
        self.zs = zs
        self.mode, self.armed = "STABILIZE", False
        self.height_m = 0.0
        self.autopilot_cmds: list[AutopilotCommand] = []
        self._stop = threading.Event()
        self._sub = zs.declare_subscriber(keys.autopilot_command(V), self._on_cmd)
        self._pubs = {k: zs.declare_publisher(k) for k in (keys.platform_state(), keys.rtk_solution(V),
                                                            keys.autopilot_status(V), keys.autopilot_command_result(V))}
        # the services the FSM watches (their liveliness tokens): controller, gateway, the RTK relays, the estimator
        self.tokens = {key: zs.liveliness().declare_token(keys.alive(*key)) for key in graph.watched("fsm", V).values()}
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _on_cmd(self, sample) -> None:
        c = decode(sample.payload.to_bytes(), AutopilotCommand)
        self.autopilot_cmds.append(c)
        if c.action == "set_mode":
            self.mode = c.mode
        elif c.action == "arm":
            self.armed = True
        elif c.action == "takeoff":
            self.height_m = 1.0  # lifting off (stays below the handover height)
        now = time.time()
        self._pubs[keys.autopilot_command_result(V)].put(encode(CommandResult(
            stamp_s=now, sample_time_s=now, id=c.id, command=c.action, accepted=True, service="mavlink-gateway")))

    def _loop(self) -> None:
        while not self._stop.wait(0.05):
            now = time.time()
            deck = DeckState(stamp_s=now, sample_time_s=now, valid=True, north_m=0.0, east_m=0.0, down_m=-5.0,
                             vn_mps=0.0, ve_mps=0.0, vd_mps=0.0, down_filtered_m=-5.0, mean_down_m=-5.0,
                             heave_up_m=0.0, heave_sigma_m=0.0, heading_rad=0.0, speed_mps=0.0,
                             forecast_down_m=[-5.0] * 25, rtk_fix="fix", rtk_age_s=0.1)
            veh = RtkSolution(stamp_s=now, sample_time_s=now, rover=V, fix="fix", quality=1, num_sats=14,
                              lat_deg=63.0, lon_deg=10.0, height_m=50.0, north_m=0.0, east_m=0.0,
                              down_m=-5.0 - self.height_m, has_velocity=True, sd_north_m=0.01, sd_east_m=0.01,
                              sd_down_m=0.02, age_s=0.5, ratio=10.0, source_format="llh")
            st = AutopilotStatus(stamp_s=now, sample_time_s=now, connected=True, mode=self.mode, custom_mode=0,
                                 armed=self.armed, system_status=4,
                                 landed_state="on_ground" if self.height_m < 0.1 else "in_air")
            self._pubs[keys.platform_state()].put(encode(deck))
            self._pubs[keys.rtk_solution(V)].put(encode(veh))
            self._pubs[keys.autopilot_status(V)].put(encode(st))
            for sc, n in self.tokens:  # their heartbeats (the FSM's AliveWatch wants token and Health)
                self.zs.put(keys.health(sc, n), encode(Health(stamp_s=now, sample_time_s=now, service=n, scope=sc,
                                                             pid=1, uptime_s=1.0, status="ok")))

    def start(self) -> FakeWorld:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self._sub.undeclare()


def _collect(zs, key, cls, sink: list) -> object:
    return zs.declare_subscriber(key, lambda s: sink.append((time.monotonic(), decode(s.payload.to_bytes(), cls))))


def _command(zs, i: int, name: str) -> str:
    cid = f"op-{i}"
    zs.put(keys.fsm_command(V), encode(OperatorCommand(stamp_s=time.time(), sample_time_s=time.time(), id=cid,
                                                       command=name, source="test")))
    return cid


def test_fsm_adapter_over_zenoh(zenoh_router, zsession):
    from deckland.services.fsm.service import LOOP_HZ, build

    ctx = ServiceContext(name="fsm", scope=V, vehicle=V, zenoh=ZenohSettings(connect=[zenoh_router]))
    svc, tick, core = build(ctx)
    states: list = []
    results: list = []
    pstates: list = []
    presults: list = []
    subs = [_collect(zsession, keys.fsm_state(V), FsmState, states),
            _collect(zsession, keys.fsm_command_result(V), CommandResult, results),
            _collect(zsession, keys.params(V, "fsm"), ParamState, pstates),
            _collect(zsession, keys.params_result(V, "fsm"), ParamUpdateResult, presults)]
    world = FakeWorld(zsession).start()
    t = threading.Thread(target=svc.run, args=(tick, LOOP_HZ), daemon=True)
    t.start()
    try:
        wait_for(lambda: states and states[-1][1].data_ok, 10, what="FsmState with healthy data")
        # rate over 2 s
        n0 = len(states)
        time.sleep(2.0)
        rate = (len(states) - n0) / 2.0
        assert rate >= 10.0, f"FsmState at {rate:.1f} Hz"
        print(f"FsmState rate {rate:.1f} Hz (publish_rate_hz {core.p.publish_rate_hz:g})")
        m = states[-1][1]
        assert m.state == "IDLE" and not m.engaged and m.permission_policy == "predictive"

        # a command refused, with its reason
        cid = _command(zsession, 0, "land")
        res = wait_for(lambda: next((r for _, r in results if r.id == cid), None), 5, what="land result")
        assert not res.accepted and "ground" in res.reason and res.service == "fsm"

        # malformed commands: counted, the FSM keeps publishing
        zsession.put(keys.fsm_command(V), b"{not json")
        zsession.put(keys.fsm_command(V), b'{"stamp_s": 1, "sample_time_s": 1, "id": "x", "command": "jump"}')
        wait_for(lambda: svc.counters["rejected"] >= 2, 5, what="malformed commands counted")
        n1 = len(states)
        time.sleep(0.5)
        assert len(states) - n1 >= 5

        # takeoff: GUIDED, arm, takeoff in order, each after the previous result; then the accepted result
        cid = _command(zsession, 1, "takeoff")
        res = wait_for(lambda: next((r for _, r in results if r.id == cid), None), 5, what="takeoff result")
        assert res.accepted, res
        assert [c.action for c in world.autopilot_cmds] == ["set_mode", "arm", "takeoff"]
        assert world.autopilot_cmds[0].mode == "GUIDED"
        assert world.autopilot_cmds[2].altitude_m == pytest.approx(core.p.takeoff_alt_m)
        wait_for(lambda: states[-1][1].state == "TAKEOFF", 2, what="TAKEOFF state")

        # live parameter change: refused, then accepted and echoed (in ParamState and in FsmState)
        for i, values in enumerate(({"hover_height_m": 1000.0}, {"permission_policy": "thesis"})):
            zsession.put(keys.params_set(V, "fsm"), encode(ParamUpdate(stamp_s=1, sample_time_s=1, id=f"u{i}",
                                                                       values=values)))
        wait_for(lambda: len(presults) >= 2, 5, what="param results")
        assert [r.accepted for _, r in presults] == [False, True]
        assert "hover_height_m" in presults[0][1].errors
        wait_for(lambda: pstates and pstates[-1][1].values["permission_policy"] == "thesis", 5, what="ParamState")
        wait_for(lambda: states[-1][1].permission_policy == "thesis", 2, what="policy switched in FsmState")
    finally:
        svc.stop()
        t.join(5)
        world.stop()
        for s in subs:
            s.undeclare()
    assert not t.is_alive()
    assert svc.counters["commands_refused"] >= 1 and svc.counters["autopilot_commands"] == 3


@pytest.mark.process
def test_fsm_process_publishes_and_stops(zenoh_router, zsession, procs):
    states: list = []
    sub = _collect(zsession, keys.fsm_state(V), FsmState, states)
    try:
        p = procs.deckland("run", "fsm", "--vehicle", V, "--connect", zenoh_router, "--param", "publish_rate_hz=10")
        wait_for(lambda: len(states) >= 10, 20, what="FsmState from the process")
        assert states[-1][1].state == "IDLE" and not states[-1][1].data_ok  # no inputs at all
        ts = [t for t, _ in states[-10:]]
        assert 10 / (ts[-1] - ts[0]) >= 7.0  # ~10 Hz as asked (loose: a shared 2-core machine)
        procs.stop_all()
        assert p.returncode == 0, p.stdout.read().decode() if p.stdout else ""
    finally:
        sub.undeclare()


@pytest.mark.process
def test_fsm_process_refuses_a_bad_param(procs):
    p = procs.deckland("run", "fsm", "--vehicle", V, "--connect", "tcp/127.0.0.1:1", "--param", "max_retries=99")
    out, _ = p.communicate(timeout=30)
    assert p.returncode == 2 and b"max_retries" in out
