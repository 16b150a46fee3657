"""Pure-core tests of the landing state machine: transitions, back-transitions, timeouts, the thesis's defects
(a) and (b) made impossible, and the safety rules. A small synthetic world closes the loop: a deck heaving as a
sinusoid, a vehicle that follows the FSM's height reference with a first-order lag, and an autopilot that answers
commands like ArduCopter's GUIDED interface would."""

from __future__ import annotations

import math

import pytest
from deckland.services.fsm.core import FsmInputs, LandingFsm, State
from deckland.services.fsm.params import FsmParams
from deckland.services.fsm.policies import deck_heave_sigma_m
from deckland.shared import graph
from deckland.shared.messages import (
    DECK_FORECAST_LEN,
    DECK_FORECAST_STEP_S,
    AutopilotOdometry,
    AutopilotStatus,
    CommandResult,
    DeckState,
    OperatorCommand,
    RtkSolution,
)

DT = 0.05


class World:
    """Deck + vehicle + autopilot, in NED about the RTK origin. The deck's mean down is ``deck_mean_down``. The vehicle
    is its feet (``veh_down``); its RTK antenna and the autopilot's position are ``antenna_m`` above them (Run: the
    fsm's ``vehicle_height_offset_m``, so the fsm's heights are the feet's)."""

    def __init__(self, heave_amp_m: float = 0.0, heave_period_s: float = 8.0, error_m: float = 0.0,
                 t0: float = 1_000_000.0, tau_s: float = 0.4, antenna_m: float = 0.0) -> None:
        self.t = t0
        self.antenna_m = antenna_m
        self.amp, self.w = heave_amp_m, 2 * math.pi / heave_period_s
        self.deck_mean_down = -5.0  # the deck is 5 m above the origin
        self.error_m = error_m  # the vehicle sits this far north of the deck centre (controller error)
        self.tau = tau_s
        self.veh_down = self.deck_down(t0)
        self.veh_vd = 0.0
        self.armed, self.mode, self.on_deck = False, "STABILIZE", True
        self.takeoff_alt = 0.0
        self.home_down = self.veh_down
        self.refuse: set[str] = set()  # autopilot actions to refuse
        self.silent: set[str] = set()  # autopilot actions never answered
        self.results: list[CommandResult] = []
        self.sent: list = []
        self.deck_ok = self.vehicle_ok = self.status_ok = True
        self.fix = "fix"
        self.peers: dict[str, bool] | None = None  # liveliness of the controller and the gateway (None: unwatched)
        self.contact_vd: float | None = None
        self.status_period_s = 0.0  # > 0: the status refreshes only this often (lags the command results)
        self.ignore_mode = False  # the autopilot accepts set_mode but stays in its mode
        self._status = None
        self.report_landed_state = True  # False: the autopilot never reports on_ground (contact by height only)
        #: > 0: ArduCopter's land detector: on_ground only after resting this long, disarm refused before
        self.land_detect_s: float = 0.0
        self._on_deck_since: float | None = None
        self.odometry = False  # publish AutopilotOdometry (its local NED origin is 3 m below the RTK origin)
        #: True: a reference over the filtered deck is flown over the mean deck (as the controller does); False: every
        #: reference is flown over the raw deck (the older tests' simplification)
        self.filtered_is_mean = False

    def deck_down(self, t: float) -> float:
        return self.deck_mean_down - self.amp * math.sin(self.w * (t - 1_000_000.0))

    def deck_vd(self, t: float) -> float:
        return -self.amp * self.w * math.cos(self.w * (t - 1_000_000.0))

    def height(self) -> float:
        return self.deck_down(self.t) - self.veh_down

    def inputs(self, commands: list[OperatorCommand] | None = None) -> FsmInputs:
        t = self.t
        fc = [self.deck_down(t + k * DECK_FORECAST_STEP_S) for k in range(DECK_FORECAST_LEN)]
        deck = DeckState(stamp_s=t, sample_time_s=t, valid=True, north_m=0.0, east_m=0.0, down_m=self.deck_down(t),
                         vn_mps=0.0, ve_mps=0.0, vd_mps=self.deck_vd(t), down_filtered_m=self.deck_mean_down,
                         mean_down_m=self.deck_mean_down, heave_up_m=self.deck_mean_down - self.deck_down(t),
                         heave_sigma_m=self.amp / math.sqrt(2), heading_rad=0.0, speed_mps=0.0,
                         forecast_down_m=fc, rtk_fix="fix", rtk_age_s=0.1)
        veh = RtkSolution(stamp_s=t, sample_time_s=t, rover="hexa1", fix=self.fix, quality=1, num_sats=14,
                          lat_deg=63.0, lon_deg=10.0, height_m=50.0, north_m=self.error_m, east_m=0.0,
                          down_m=self.veh_down - self.antenna_m, has_velocity=True, vd_mps=self.veh_vd, sd_north_m=0.01,
                          sd_east_m=0.01, sd_down_m=0.02, age_s=0.5, ratio=10.0, source_format="llh")
        st = AutopilotStatus(stamp_s=t, sample_time_s=t, connected=True, mode=self.mode, custom_mode=4,
                             armed=self.armed, system_status=4,
                             landed_state=("on_ground" if self.landed() else "in_air") if self.report_landed_state
                             else "undefined")
        if self.status_period_s > 0:
            if self._status is None or t - self._status.stamp_s >= self.status_period_s - 1e-9:
                self._status = st
            st = self._status
        results, self.results = self.results, []
        odo = AutopilotOdometry(stamp_s=t, sample_time_s=t, time_boot_s=t - 999_000.0, north_m=self.error_m,
                                east_m=0.0, down_m=self.veh_down - self.antenna_m - 3.0, vn_mps=0.0, ve_mps=0.0,
                                vd_mps=self.veh_vd,
                                roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0) if self.odometry else None
        return FsmInputs(deck=deck, deck_recv_s=t if self.deck_ok else t - 100, vehicle=veh,
                         odometry=odo, odometry_recv_s=t,
                         vehicle_recv_s=t if self.vehicle_ok else t - 100, status=st,
                         status_recv_s=t if self.status_ok else t - 100, commands=commands or [],
                         autopilot_results=results, peers_alive=self.peers)

    def landed(self) -> bool:
        """What the autopilot's land detector says (instantly on the deck unless land_detect_s > 0)."""
        if not self.on_deck:
            return False
        return self._on_deck_since is None or self.t - self._on_deck_since >= self.land_detect_s - 1e-9

    def autopilot(self, cmds) -> None:
        for c in cmds:
            self.sent.append(c)
            if c.action in self.silent:
                continue
            ok = c.action not in self.refuse
            if ok:
                if c.action == "set_mode":
                    self.mode = self.mode if self.ignore_mode else c.mode
                elif c.action == "arm":
                    self.armed = True
                elif c.action == "takeoff":
                    ok = self.armed and (self.mode == "GUIDED" or self.ignore_mode)
                    self.takeoff_alt = c.altitude_m if ok else 0.0
                elif c.action == "disarm":
                    ok = self.landed()
                    self.armed = self.armed and not ok
                elif c.action == "force_disarm":
                    self.armed = False
            self.results.append(CommandResult(stamp_s=self.t, sample_time_s=self.t, id=c.id, command=c.action,
                                              accepted=ok, service="mavlink-gateway", result=0 if ok else 4,
                                              reason="" if ok else "refused"))

    def advance(self, fsm_state, dt: float = DT) -> None:
        self.t += dt
        prev = self.veh_down
        if not self.armed:
            target = self.veh_down
        elif fsm_state.engaged:
            tracked = self.deck_mean_down if (self.filtered_is_mean and fsm_state.use_filtered_deck) \
                else self.deck_down(self.t)
            target = tracked - fsm_state.height_ref_m
        elif self.takeoff_alt > 0:
            target = self.home_down - self.takeoff_alt
        else:
            target = self.veh_down
        if self.armed or not self.on_deck:
            self.veh_down += (target - self.veh_down) * min(1.0, dt / self.tau)
        # vertical speed limits of the hexa (Table 2.1)
        self.veh_down = min(max(self.veh_down, prev - 4.0 * dt), prev + 2.5 * dt)
        self.veh_vd = (self.veh_down - prev) / dt
        deck = self.deck_down(self.t)
        if self.veh_down >= deck:
            if not self.on_deck:
                self.contact_vd = self.veh_vd - self.deck_vd(self.t)
                self._on_deck_since = self.t if self.land_detect_s > 0 else None
            self.veh_down, self.on_deck = deck, True
            self.veh_vd = self.deck_vd(self.t)
        elif deck - self.veh_down > 0.05:
            self.on_deck = False


def cmd(name: str, i: int = 0) -> OperatorCommand:
    return OperatorCommand(stamp_s=0.0, sample_time_s=0.0, id=f"{name}-{i}", command=name, source="test")


class Run:
    """Close the loop between a LandingFsm and a World; records every state message and result."""

    def __init__(self, params: FsmParams | None = None, **world) -> None:
        self.p = params or FsmParams()
        self.fsm = LandingFsm(self.p)
        self.w = World(**{"antenna_m": self.p.vehicle_height_offset_m, **world})
        self.msgs = []
        self.results: list[CommandResult] = []
        self.queue: list[OperatorCommand] = []
        self.out = self.fsm.step(self.w.inputs(), self.w.t)

    def send(self, name: str, cid: str | None = None) -> None:
        self.n_sent = getattr(self, "n_sent", 0) + 1
        c = cmd(name, self.n_sent)
        if cid is not None:
            c = OperatorCommand(stamp_s=0.0, sample_time_s=0.0, id=cid, command=name, source="test")
        self.queue.append(c)

    def tick(self) -> None:
        inp = self.w.inputs(self.queue)
        self.queue = []
        self.out = self.fsm.step(inp, self.w.t)
        self.msgs.append(self.out.state)
        self.results.extend(self.out.command_results)
        self.w.autopilot(self.out.autopilot_commands)
        self.w.advance(self.out.state)

    def until(self, pred, timeout_s: float, what: str):
        n = int(timeout_s / DT)
        for _ in range(n):
            self.tick()
            if pred(self):
                return
        pytest.fail(f"timed out after {timeout_s} s waiting for {what}; state {self.fsm.state}, "
                    f"reason {self.fsm.reason!r}, transitions {self.path()}")

    def run(self, seconds: float) -> None:
        for _ in range(int(seconds / DT)):
            self.tick()

    def path(self) -> list[str]:
        return [tr.to_state.value for tr in self.fsm.transitions]

    def state(self) -> State:
        return self.fsm.state

    def to_hover(self) -> None:
        self.send("takeoff")
        self.until(lambda r: r.state() == State.HOVER, 30, "HOVER after takeoff")
        self.until(lambda r: r.w.height() > self.p.hover_height_m - 0.3, 40, "hover height")


def in_state(s: State):
    return lambda r: r.state() == s


# ---------------------------------------------------------------------------------------------- happy path


def test_happy_path_idle_to_landed_on_a_heaving_deck():
    # a 0.6 m/s push (3.3 s from 2 m): the default 0.4 m/s push (5 s) finds no window on this regular 8 s heave
    r = Run(FsmParams(touchdown_descent_mps=0.6), heave_amp_m=0.8, heave_period_s=8.0)
    assert r.state() == State.IDLE and not r.out.state.engaged
    r.to_hover()
    assert [c.action for c in r.w.sent[:3]] == ["set_mode", "arm", "takeoff"]
    assert r.w.sent[0].mode == "GUIDED" and r.w.sent[2].altitude_m == pytest.approx(r.p.takeoff_alt_m)
    tk = [x for x in r.results if x.command == "takeoff"]
    assert len(tk) == 1 and tk[0].accepted and tk[0].service == "fsm"
    r.send("land")
    r.until(in_state(State.LANDED), 120, "LANDED")
    assert r.path() == ["TAKEOFF", "HOVER", "DESCENT", "FINAL", "TOUCHDOWN", "LANDED"]
    assert not r.out.state.engaged and not r.w.armed
    # the references the controller got along the way
    by_state: dict[str, list] = {}
    for m in r.msgs:
        by_state.setdefault(m.state, []).append(m)
    assert all(m.use_filtered_deck for m in by_state["DESCENT"])
    assert max(m.descent_rate_mps for m in by_state["DESCENT"]) == pytest.approx(r.p.descent_rate_mps)
    assert min(m.height_ref_m for m in by_state["DESCENT"]) >= r.p.small_cylinder_top_m - 1e-9
    assert not any(m.use_filtered_deck for m in by_state["FINAL"])
    # a deck heaving 0.8 m (sigma 0.57 m >= rough_heave_sigma_m): FINAL holds at rough_hold_height_m, not 2 m
    assert min(m.height_ref_m for m in by_state["FINAL"]) == pytest.approx(r.p.rough_hold_height_m)
    assert all(m.touchdown and m.descent_rate_mps == r.p.touchdown_descent_mps for m in by_state["TOUCHDOWN"])
    assert by_state["TOUCHDOWN"][0].height_ref_m <= r.p.rough_hold_height_m + r.p.hold_tolerance_m
    # FINAL lasted at least the descent from 4 m to 2 m plus the hold
    assert len(by_state["FINAL"]) * DT >= (2.0 / r.p.final_descent_rate_mps) + r.p.final_hold_s - 0.5
    # a soft contact (the predictive policy avoided a rising deck)
    assert r.w.contact_vd is not None and r.w.contact_vd < r.p.max_closing_speed_mps + 0.2
    assert all(m.retries == 0 and m.attempt == 1 for m in by_state["LANDED"])
    assert all(m.data_ok for m in r.msgs)


def test_the_push_is_gentle_on_a_calm_deck():
    """On a still deck the push uses touchdown_descent_calm_mps (the heaving deck above: touchdown_descent_mps),
    longer than the 6 s forecast: the predictive policy takes the calm deck as still after the forecast's end."""
    r = Run(FsmParams(touchdown_descent_mps=0.6, touchdown_descent_calm_mps=0.3), heave_amp_m=0.0)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.LANDED), 150, "LANDED")
    td = [m for m in r.msgs if m.state == "TOUCHDOWN"]
    assert td and all(m.descent_rate_mps == pytest.approx(r.p.touchdown_descent_calm_mps) for m in td)
    assert r.p.touchdown_descent_calm_mps < r.p.touchdown_descent_mps
    assert r.w.contact_vd is not None and r.w.contact_vd < r.p.touchdown_descent_calm_mps + 0.15


def test_thesis_policy_also_lands_on_a_calm_deck_with_sim_time_from_zero():
    r = Run(FsmParams(permission_policy="thesis"), heave_amp_m=0.0, t0=0.0)  # lockstep: simulated seconds
    r.to_hover()
    r.send("land")
    r.until(in_state(State.LANDED), 120, "LANDED")
    assert r.out.state.permission_policy == "thesis"
    assert r.path()[-3:] == ["FINAL", "TOUCHDOWN", "LANDED"]
    hover = [m for m in r.msgs if m.state == "HOVER"]
    assert hover[-1].time_in_state_s > 5.0
    idle = LandingFsm(FsmParams())
    idle.step(FsmInputs(), 0.0)
    assert idle.step(FsmInputs(), 1.5).state.time_in_state_s == pytest.approx(1.5)


def test_force_disarm_when_a_normal_disarm_is_refused():
    r = Run()
    r.to_hover()
    r.w.refuse.add("disarm")
    r.send("land")
    r.until(in_state(State.LANDED), 120, "LANDED")
    actions = [c.action for c in r.w.sent]
    assert actions[-2:] == ["disarm", "force_disarm"] and not r.w.armed


# ---------------------------------------------------------------------------------------------- takeoff


@pytest.mark.parametrize("refused", ["set_mode", "arm", "takeoff"])
def test_takeoff_step_refused_returns_to_idle_with_reason(refused):
    r = Run()
    r.w.refuse.add(refused)
    r.send("takeoff")
    r.run(1.0)
    assert r.state() == State.IDLE
    tk = [x for x in r.results if x.command == "takeoff"]
    assert len(tk) == 1 and not tk[0].accepted and refused in tk[0].reason
    assert refused in r.out.state.reason
    if refused == "takeoff":  # it had armed: disarm again
        assert r.w.sent[-1].action == "disarm"


def test_takeoff_without_autopilot_answer_times_out_to_idle():
    r = Run()
    r.w.silent.add("arm")
    r.send("takeoff")
    r.run(r.p.autopilot_command_timeout_s + 0.5)
    assert r.state() == State.IDLE and "no answer" in r.fsm.reason


def test_takeoff_with_a_lagging_autopilot_status_still_hands_over():
    r = Run()
    r.w.status_period_s = 0.5  # the results arrive long before the status shows GUIDED and armed
    r.to_hover()
    assert r.path() == ["TAKEOFF", "HOVER"]


def test_takeoff_not_confirmed_by_the_status_returns_to_idle():
    r = Run(tau_s=1e9)  # stays on the deck
    r.w.ignore_mode = True  # set_mode "accepted" but the mode never changes
    r.send("takeoff")
    r.run(r.p.autopilot_command_timeout_s + 1.0)
    assert r.state() == State.IDLE and "did not confirm GUIDED" in r.fsm.reason
    assert r.w.sent[-1].action == "disarm"


def test_takeoff_refused_without_healthy_data():
    r = Run()
    r.w.fix = "float"
    r.send("takeoff")
    r.run(0.2)
    assert r.state() == State.IDLE and not r.results[0].accepted and "float" in r.results[0].reason


def test_takeoff_timeout_on_the_ground_goes_idle_and_disarms():
    p = FsmParams(takeoff_timeout_s=5.0)
    r = Run(p, tau_s=1e9)  # the autopilot accepts the takeoff but the vehicle never lifts off
    r.send("takeoff")
    r.run(5.5)
    assert r.state() == State.IDLE and "timeout" in r.fsm.reason and r.w.sent[-1].action == "disarm"
    assert "IDLE" in r.out.state.state and not r.out.state.engaged


def test_takeoff_timeout_in_the_air_hands_over_to_the_controller():
    p = FsmParams(takeoff_timeout_s=5.0)
    r = Run(p)
    r.send("takeoff")
    r.run(0.3)
    r.w.takeoff_alt = 0.0  # the climb stalls about a metre up, below the handover height
    r.run(5.5)
    assert r.path() == ["TAKEOFF", "HOVER"] and "takeoff timeout" in r.fsm.reason
    assert r.out.state.engaged


def test_abort_during_takeoff_before_liftoff_cancels_it():
    r = Run(tau_s=1e9)
    r.w.silent.add("takeoff")  # still waiting for the takeoff's answer
    r.send("takeoff")
    r.run(0.3)
    r.send("abort")
    r.run(0.2)
    assert r.state() == State.IDLE and "cancelled" in r.fsm.reason
    res = {x.command: x for x in r.results}
    assert res["abort"].accepted and not res["takeoff"].accepted
    assert r.w.sent[-1].action == "disarm"


def test_land_during_takeoff_is_queued():
    r = Run()
    r.send("takeoff")
    r.run(0.5)
    r.send("land")
    r.run(0.2)
    assert r.results[-1].command == "land" and r.results[-1].accepted and "queued" in r.results[-1].reason
    r.until(in_state(State.DESCENT), 30, "DESCENT after the handover")
    assert "HOVER" in r.path()


# ---------------------------------------------------------------------------------------------- back-transitions


def test_descent_outside_large_cylinder_goes_around_and_defect_a_is_bounded():
    """Defect (a): the error held above the limit with the land flag on -> at most max_retries go-arounds."""
    p = FsmParams(max_retries=3)
    r = Run(p)
    r.to_hover()
    r.w.error_m = 4.0  # like the field test of Fig 7.10
    r.send("land")
    r.until(lambda r: not r.fsm.land_requested, 200, "giving up")
    r.run(30.0)  # and nothing more happens
    path = r.path()
    assert path.count("ABORT") == 3 and path.count("DESCENT") == 4
    assert r.state() == State.HOVER and not r.out.state.land_requested
    assert "gave up after 3" in r.out.state.reason
    assert r.out.state.retries == 3 and r.out.state.attempt == 1
    # a new land command starts a new attempt with fresh retries
    r.send("land")
    r.run(0.2)
    assert r.out.state.attempt == 2 and r.out.state.retries == 0 and r.state() == State.DESCENT


def test_repeated_land_during_a_go_around_does_not_reset_the_retries():
    r = Run(FsmParams(max_retries=1))
    r.to_hover()
    r.w.error_m = 4.0
    r.send("land")
    r.until(in_state(State.ABORT), 10, "first go-around")
    for _ in range(3):
        r.send("land")  # a UI resending land (new ids) during the climb
        r.tick()
    assert all(x.accepted and "already landing" in x.reason for x in r.results[-3:])
    r.until(lambda r: not r.fsm.land_requested, 60, "giving up")
    assert r.path().count("ABORT") == 1 and r.out.state.attempt == 1 and "gave up after 1" in r.fsm.reason


def test_a_resent_command_id_is_answered_again_not_executed_twice():
    r = Run()
    r.to_hover()
    r.send("land", cid="L1")
    r.tick()
    r.send("hold", cid="H1")
    r.tick()
    assert r.state() == State.HOVER and not r.fsm.land_requested
    r.send("land", cid="L1")  # the same land again (a retransmission): must not restart the landing
    r.tick()
    assert r.state() == State.HOVER and not r.fsm.land_requested and r.out.state.attempt == 1
    assert [x.id for x in r.results[-3:]] == ["L1", "H1", "L1"] and r.results[-1] == r.results[-3]


def test_go_around_climbs_back_to_hover_then_descends_again():
    r = Run()
    r.to_hover()
    r.send("land")
    r.until(lambda r: r.w.height() < 10.0, 30, "descending")
    r.w.error_m = 3.0
    r.until(in_state(State.ABORT), 5, "ABORT")
    assert "outside the large cylinder" in r.fsm.reason and r.out.state.retries == 1
    r.w.error_m = 0.2
    r.run(0.5)
    assert r.out.state.descent_rate_mps < 0 and not r.out.state.touchdown
    # the land flag is still on: HOVER hands over to DESCENT in the same tick
    r.until(lambda r: r.path()[-3:] == ["ABORT", "HOVER", "DESCENT"], 30, "HOVER then DESCENT after the climb")
    assert r.w.height() >= r.p.hover_height_m - r.p.abort_height_tolerance_m - 0.1
    assert r.out.state.retries == 1 and r.out.state.attempt == 1


def test_short_excursion_outside_large_cylinder_is_tolerated():
    r = Run()
    r.to_hover()
    r.send("land")
    r.run(2.0)
    r.w.error_m = 3.0
    r.run(r.p.outside_large_timeout_s - 0.5)
    r.w.error_m = 0.0
    r.run(1.0)
    assert r.state() == State.DESCENT and r.out.state.retries == 0


def test_descent_needs_three_continuous_seconds_inside_before_final():
    r = Run()
    r.to_hover()
    r.send("land")
    r.until(lambda r: r.w.height() < 4.6, 40, "near the small cylinder top")
    r.w.error_m = 2.0  # outside the large cylinder ...
    r.run(2.0)  # ... but less than the timeout
    r.w.error_m = 0.0
    r.run(r.p.inside_large_required_s - 0.5)
    assert r.state() == State.DESCENT  # not yet: the inside timer restarted
    assert r.out.state.height_ref_m >= r.p.small_cylinder_top_m - 1e-9
    r.until(in_state(State.FINAL), 2, "FINAL")


def test_final_leaving_small_cylinder_goes_back_to_descent():
    r = Run()
    r.to_hover()
    r.send("land")
    r.until(in_state(State.FINAL), 40, "FINAL")
    r.run(1.0)
    r.w.error_m = 1.8
    r.until(in_state(State.DESCENT), 2, "back to DESCENT")
    assert "left the small cylinder" in r.fsm.reason and r.out.state.retries == 1
    r.w.error_m = 0.0
    r.until(in_state(State.FINAL), 20, "FINAL again")
    assert r.path()[-3:] == ["FINAL", "DESCENT", "FINAL"]


def test_final_descent_loop_is_bounded_too():
    p = FsmParams(max_retries=2)
    r = Run(p)
    r.to_hover()
    r.send("land")
    for _ in range(3):
        r.until(in_state(State.FINAL), 60, "FINAL")
        r.w.error_m = 1.8
        r.until(lambda r: r.state() != State.FINAL, 2, "leaving FINAL")
        r.w.error_m = 0.0
    assert r.state() == State.HOVER and not r.fsm.land_requested and "gave up after 2" in r.fsm.reason


def test_land_flag_off_returns_to_hover_from_descent_and_final():
    for stop_in in (State.DESCENT, State.FINAL):
        r = Run()
        r.to_hover()
        r.send("land")
        r.until(lambda r, s=stop_in: r.state() == s and r.w.height() < 12.0, 60, stop_in.value)
        r.send("hold")
        r.run(0.2)
        assert r.state() == State.HOVER and not r.fsm.land_requested, stop_in
        assert r.results[-1].command == "hold" and r.results[-1].accepted
        # low down, HOVER tracks the raw deck until it is back above the small cylinder's top
        assert r.out.state.use_filtered_deck == (r.w.height() >= r.p.small_cylinder_top_m)
        r.run(1.0)
        assert r.out.state.descent_rate_mps == pytest.approx(-r.p.climb_rate_mps)


def test_operator_abort_from_final_climbs_and_clears_land():
    r = Run()
    r.to_hover()
    r.send("land")
    r.until(in_state(State.FINAL), 60, "FINAL")
    r.send("abort")
    r.run(0.2)
    assert r.state() == State.ABORT and not r.fsm.land_requested and r.out.state.retries == 0
    r.until(in_state(State.HOVER), 40, "HOVER")
    r.run(5.0)
    assert r.state() == State.HOVER


def test_final_timeout_without_permission_goes_around():
    # a deck that rises all the time: the predictive policy never permits
    p = FsmParams(final_timeout_s=8.0, max_retries=1)
    r = Run(p)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.FINAL), 60, "FINAL")
    r.w.deck_mean_down_rate = None
    base, t0 = r.w.deck_mean_down, r.w.t
    r.w.deck_down = lambda t: base - 0.5 * (t - t0)  # type: ignore[method-assign]
    r.w.deck_vd = lambda t: -0.5  # type: ignore[method-assign]
    r.until(in_state(State.ABORT), 10, "ABORT on the FINAL timeout")
    assert "FINAL timeout" in r.fsm.reason and not r.fsm.permission


def test_touchdown_leaving_the_deck_radius_aborts():
    # a slow push, to have time (the predictive policy refuses pushes slower than its forecast allows)
    p = FsmParams(touchdown_descent_mps=0.1, final_hold_s=0.5, permission_policy="thesis")
    r = Run(p)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 90, "TOUCHDOWN")
    r.w.error_m = 1.7
    r.until(in_state(State.ABORT), 2, "ABORT")
    assert "deck's edge" in r.fsm.reason
    r.run(1.0)
    assert r.out.state.descent_rate_mps < 0 and not r.out.state.touchdown


@pytest.mark.parametrize(("fraction", "error_m", "goes_around"),
                         [(0.8, 1.1, False), (0.8, 1.3, True), (1.0, 1.3, False), (1.0, 1.6, True)])
def test_touchdown_goes_around_at_its_edge_fraction_of_the_deck(fraction, error_m, goes_around):
    """The go-around comes at touchdown_edge_fraction of the 1.5 m deck radius, before the vehicle is past the edge."""
    p = FsmParams(touchdown_descent_mps=0.1, final_hold_s=0.5, permission_policy="thesis", deck_radius_m=1.5,
                  touchdown_edge_fraction=fraction)
    r = Run(p)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 90, "TOUCHDOWN")
    r.w.error_m = error_m
    r.run(1.5)
    assert (r.state() == State.ABORT) == goes_around, (r.state(), r.fsm.reason)
    if goes_around:
        assert f"{fraction:g} of the 1.5 m radius" in r.fsm.reason


def test_touchdown_timeout_without_contact_aborts():
    p = FsmParams(touchdown_timeout_s=3.0, touchdown_descent_mps=0.1, final_hold_s=0.5, permission_policy="thesis")
    r = Run(p)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 90, "TOUCHDOWN")
    r.until(in_state(State.ABORT), 4, "ABORT")
    assert "no contact within 3" in r.fsm.reason


def test_descent_timeout_goes_around():
    p = FsmParams(descent_timeout_s=8.0)
    r = Run(p)
    r.to_hover()
    r.send("land")
    r.run(1.0)
    r.w.tau = 1e9  # the vehicle stops following the reference
    r.until(lambda r: "ABORT" in r.path(), 9, "ABORT on the DESCENT timeout")
    # the vehicle is still near the hover height: ABORT -> HOVER -> DESCENT (land flag on) in one tick
    assert any(tr.to_state == State.ABORT and "DESCENT timeout" in tr.reason for tr in r.fsm.transitions)
    assert r.out.state.retries == 1


def test_hold_during_touchdown_aborts():
    p = FsmParams(touchdown_descent_mps=0.1, final_hold_s=0.5, permission_policy="thesis")
    r = Run(p)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 90, "TOUCHDOWN")
    r.send("hold")
    r.run(0.2)
    assert r.state() == State.ABORT and not r.fsm.land_requested and "land flag off" in r.fsm.reason


def test_touchdown_waits_for_the_autopilots_land_detector_then_disarms_plainly():
    """ArduCopter: on_ground 1.5 s after resting on the deck (its detector: 1 s at minimum throttle), a plain disarm
    refused before. The FSM detects contact by RTK, keeps pushing, disarms once on_ground: no force-disarm."""
    r = Run(FsmParams(landed_confirm_s=0.3))
    r.w.land_detect_s = 1.5
    r.to_hover()
    r.send("land")
    r.until(lambda r: r.fsm._contact_s is not None, 120, "contact")
    t_contact = r.w.t
    assert "waiting for the autopilot's land detector" in r.fsm.reason
    r.until(in_state(State.LANDED), 10, "LANDED")
    actions = [c.action for c in r.w.sent]
    assert "force_disarm" not in actions and actions[-1] == "disarm" and not r.w.armed
    disarm_t = next(c.stamp_s for c in reversed(r.w.sent) if c.action == "disarm")
    assert disarm_t - t_contact >= 1.0, "no disarm before the autopilot reported on_ground"
    assert r.out.state.height_ref_m >= -0.5 - 1e-9, "the push stops at the floor below the deck"


def test_after_contact_the_push_is_at_least_contact_push_mps():
    """A gentle 0.4 m/s push; once on the deck the FSM pushes at 0.6 m/s (what got ArduCopter SITL's land detector
    to fire), and with contact_push_mps 0 at the push's own rate."""
    for floor, want in ((0.6, 0.6), (0.0, 0.4)):
        r = Run(FsmParams(landed_confirm_s=0.3, touchdown_descent_mps=0.4, touchdown_descent_calm_mps=0.4,
                          contact_push_mps=floor))
        r.w.land_detect_s = 1.5
        r.to_hover()
        r.send("land")
        r.until(lambda r: r.state() == State.TOUCHDOWN and r.fsm._contact_s is None, 120, "the push")
        r.run(0.1)
        assert r.out.state.descent_rate_mps == pytest.approx(0.4)
        r.until(lambda r: r.fsm._contact_s is not None, 60, "contact")
        r.run(0.1)
        assert r.state() == State.TOUCHDOWN and r.out.state.descent_rate_mps == pytest.approx(want), floor


def test_force_disarm_is_the_last_resort_when_the_land_detector_stays_silent():
    p = FsmParams()
    r = Run(p)
    r.w.report_landed_state = False
    r.w.refuse.add("disarm")
    r.to_hover()
    r.send("land")
    r.until(lambda r: r.fsm._contact_s is not None, 120, "contact")
    t_contact = r.w.t
    r.until(lambda r: any(c.action == "force_disarm" for c in r.w.sent), 10, "force_disarm")
    assert r.w.t - t_contact >= p.land_detect_timeout_s - 0.05
    assert "last resort" in r.fsm.reason and "disarm" not in [c.action for c in r.w.sent][-3:-1]
    r.until(in_state(State.LANDED), 5, "LANDED")


def test_no_force_disarm_when_the_vehicle_is_clear_of_the_deck():
    """A contact guess, then RTK puts the vehicle well above the deck before on_ground: not landed, the push goes
    on, no disarm of any kind."""
    r = Run()
    r.w.report_landed_state = False
    r.to_hover()
    r.send("land")
    r.until(lambda r: r.fsm._contact_s is not None, 120, "contact")
    r.w.veh_down -= 1.0  # the deck fell away / a bounce: 1 m above it
    r.w.on_deck = False
    r.w.tau = 1e9  # and it stays there
    r.tick()
    assert r.fsm._contact_s is None and "contact lost" in r.fsm.reason and r.state() == State.TOUCHDOWN
    r.run(5.0)
    assert not any(c.action in ("disarm", "force_disarm") for c in r.w.sent)


def test_no_force_disarm_onto_a_vehicle_that_hovers_just_over_the_deck():
    """A contact guess, then the vehicle hangs 0.12 m over the deck (within the contact-lost margin, not resting: a
    push chasing a rising deck) while the land detector stays silent: at land_detect_timeout_s the guess is dropped
    with the reason and the push goes on, no force-disarm in the air (sea state 5, wind 12: it fell at 1.16 m/s)."""
    p = FsmParams()
    r = Run(p)
    r.w.report_landed_state = False
    r.to_hover()
    r.send("land")
    r.until(lambda r: r.fsm._contact_s is not None, 120, "contact")
    r.w.veh_down -= 0.12
    r.w.on_deck = False
    r.w.tau = 1e9
    r.run(p.land_detect_timeout_s + 0.5)
    assert not any(c.action in ("disarm", "force_disarm") for c in r.w.sent)
    assert r.state() == State.TOUCHDOWN and r.fsm._contact_s is None, r.path()
    assert any("contact not confirmed" in tr.reason for tr in r.fsm.transitions) or "contact not confirmed" in \
        r.fsm.reason, r.fsm.reason


def test_contact_detected_by_height_when_the_autopilot_does_not_report_it():
    r = Run()
    r.w.report_landed_state = False
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 90, "TOUCHDOWN")
    r.until(lambda r: r.fsm._contact_s is not None, 20, "contact")
    assert r.w.on_deck and "contact" in r.fsm.reason
    r.until(in_state(State.LANDED), 10, "LANDED")


def test_odometry_gives_the_abort_height_when_rtk_is_lost():
    p = FsmParams(abort_timeout_s=60.0)
    r = Run(p)
    r.w.odometry = True
    r.to_hover()
    r.send("land")
    r.until(lambda r: r.w.height() < 9.0, 30, "descending")
    r.send("abort")
    r.run(0.2)
    r.w.vehicle_ok = False  # RTK lost while climbing: ABORT keeps climbing, judged on the shifted odometry
    r.until(lambda r: r.state() != State.ABORT, 20, "end of the climb")
    assert r.state() == State.FAILSAFE and "climb done" in r.fsm.reason
    assert r.w.height() >= p.hover_height_m - p.abort_height_tolerance_m - 0.2
    assert r.out.state.height_above_deck_m == pytest.approx(r.w.height(), abs=0.2)  # from odometry
    assert not r.out.state.data_ok


def test_abort_timeout_goes_to_hover():
    p = FsmParams(abort_timeout_s=5.0)
    r = Run(p, tau_s=1e9)  # the vehicle does not move at all
    r.to_hover_fast = None
    r.w.veh_down = r.w.deck_down(r.w.t) - 8.0
    r.w.armed, r.w.mode, r.w.on_deck = True, "GUIDED", False
    r.fsm.state = State.HOVER  # start airborne, then the operator aborts
    r.tick()
    r.send("abort")
    r.run(0.2)
    assert r.state() == State.ABORT
    r.until(in_state(State.HOVER), 6, "HOVER after the ABORT timeout")
    assert "ABORT timeout" in r.fsm.reason


# ---------------------------------------------------------------------------------------------- defect (b)


def test_defect_b_descent_never_jumps_to_touchdown():
    """All counters satisfied and permission given at 4 m: DESCENT goes to FINAL, never TOUCHDOWN, and FINAL
    still needs the 2 m hold (the thesis jumped 2 -> 4, Fig 6.16)."""
    p = FsmParams(permission_policy="thesis")
    r = Run(p)  # calm deck: the thesis policy permits all the time
    r.to_hover()
    r.send("land")
    r.until(lambda r: r.fsm.permission and r.w.height() < 5.0, 40, "permission during DESCENT")
    assert r.state() == State.DESCENT
    r.until(lambda r: r.state() != State.DESCENT, 10, "leaving DESCENT")
    assert r.state() == State.FINAL
    entered = r.w.t
    r.until(in_state(State.TOUCHDOWN), 60, "TOUCHDOWN")
    # the thesis policy was reset on entry (3 s) and the 4 m -> 2 m descent and the hold took longer
    assert r.w.t - entered >= 2.0 / p.final_descent_rate_mps + p.final_hold_s - 0.5
    assert "DESCENT" not in [tr.from_state.value for tr in r.fsm.transitions if tr.to_state == State.TOUCHDOWN]


def test_policy_is_reset_on_final_entry():
    p = FsmParams(permission_policy="thesis", final_hold_s=0.0, small_cylinder_bottom_m=3.9,
                  hold_tolerance_m=0.5)
    r = Run(p)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.FINAL), 40, "FINAL")
    assert not r.fsm.permission  # the policy starts over in FINAL
    entered = r.w.t
    r.until(in_state(State.TOUCHDOWN), 10, "TOUCHDOWN")
    assert r.w.t - entered >= (p.thesis_samples - 1) * p.thesis_sample_period_s - DT


# ---------------------------------------------------------------------------------------------- safety


@pytest.mark.parametrize("fault", ["deck_stale", "vehicle_stale", "float_fix"])
@pytest.mark.parametrize("during", [State.DESCENT, State.FINAL])
def test_unhealthy_data_never_below_small_cylinder_top(fault, during):
    r = Run()
    r.to_hover()
    r.send("land")
    r.until(in_state(during), 60, during.value)
    if during == State.FINAL:
        r.run(3.0)  # well below 4 m
    if fault == "deck_stale":
        r.w.deck_ok = False
    elif fault == "vehicle_stale":
        r.w.vehicle_ok = False
    else:
        r.w.fix = "float"
    r.tick()
    assert r.state() == State.FAILSAFE and not r.out.state.data_ok and not r.fsm.land_requested
    r.run(20.0)
    msgs = [m for m in r.msgs if m.state == "FAILSAFE"]
    assert all(m.height_ref_m >= r.p.small_cylinder_top_m - 1e-9 for m in msgs)
    assert all(m.descent_rate_mps <= 0 and m.engaged and not m.touchdown for m in msgs)
    assert r.state() == State.FAILSAFE
    assert r.w.height() >= r.p.small_cylinder_top_m - 0.2
    # land is refused in FAILSAFE
    r.send("land")
    r.tick()
    assert not r.results[-1].accepted and "FAILSAFE" in r.results[-1].reason


def test_failsafe_recovers_into_hover_only_after_healthy_time_and_needs_new_land():
    r = Run()
    r.to_hover()
    r.send("land")
    r.until(in_state(State.DESCENT), 10, "DESCENT")
    r.w.deck_ok = False
    r.run(1.0)
    assert r.state() == State.FAILSAFE
    r.w.deck_ok = True
    r.run(r.p.failsafe_recover_s - 0.5)
    assert r.state() == State.FAILSAFE
    r.w.deck_ok = False  # flaps: the healthy timer restarts
    r.tick()
    r.w.deck_ok = True
    r.run(r.p.failsafe_recover_s - 0.5)
    assert r.state() == State.FAILSAFE
    r.until(in_state(State.HOVER), 1.0, "HOVER")
    r.run(3.0)
    assert r.state() == State.HOVER and not r.fsm.land_requested
    r.send("land")
    r.until(in_state(State.DESCENT), 1, "DESCENT on a new land command")


def test_autopilot_not_guided_is_failsafe():
    r = Run()
    r.to_hover()
    r.send("land")
    r.until(in_state(State.DESCENT), 10, "DESCENT")
    r.w.mode = "LOITER"
    r.tick()
    assert r.state() == State.FAILSAFE and "LOITER" in r.fsm.reason
    r.w.mode = "GUIDED"
    r.until(in_state(State.HOVER), r.p.failsafe_recover_s + 1, "HOVER")


def test_touchdown_data_loss_is_failsafe_climbs_and_needs_a_new_land():
    p = FsmParams(touchdown_descent_mps=0.2, final_hold_s=0.5, permission_policy="thesis")
    r = Run(p)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 90, "TOUCHDOWN")
    r.run(1.0)
    h0 = r.w.height()
    r.w.deck_ok = False
    r.tick()
    assert r.state() == State.FAILSAFE and "data lost" in r.fsm.reason and not r.fsm.land_requested
    assert not r.out.state.touchdown and r.out.state.descent_rate_mps <= 0
    r.run(6.0)
    assert r.w.height() > h0 + 1.5
    refs = [m.height_ref_m for m in r.msgs if m.state == "FAILSAFE"]
    assert all(b >= a - 1e-9 for a, b in zip(refs, refs[1:], strict=False)) and refs[-1] >= p.small_cylinder_top_m
    r.w.deck_ok = True  # the data back: HOVER, and no descent without a new land command
    r.until(in_state(State.HOVER), p.failsafe_recover_s + 1, "HOVER")
    r.run(3.0)
    assert r.state() == State.HOVER


def test_fsm_restarted_low_in_flight_holds_in_failsafe():
    """A restarted FSM starts in IDLE; armed and in the air by the autopilot's landed state, even below the
    takeoff handover height (a restart during TOUCHDOWN), it is FAILSAFE at once: never IDLE over the sea."""
    r = Run()
    r.to_hover()
    r.w.veh_down = r.w.deck_mean_down - 1.0  # 1 m above the deck
    fresh = LandingFsm(r.p)
    r.fsm = fresh
    r.tick()
    r.tick()
    assert r.state() == State.FAILSAFE and "restarted" in r.fsm.reason


def test_disarmed_in_flight_goes_idle():
    r = Run()
    r.to_hover()
    r.w.armed = False
    r.tick()
    assert r.state() == State.IDLE and not r.out.state.engaged


# ---------------------------------------------------------------------------------------------- commands


def test_every_command_gets_a_result_and_bad_ones_are_refused():
    r = Run()
    for name in ("land", "abort", "hold"):
        r.send(name)
    r.tick()
    res = {x.command: x for x in r.results}
    assert not res["land"].accepted and "ground" in res["land"].reason
    assert not res["abort"].accepted and res["hold"].accepted
    r.to_hover()
    r.send("disarm")
    r.send("takeoff")
    r.tick()
    res = {x.command: x for x in r.results[-2:]}
    assert not res["disarm"].accepted and "airborne" in res["disarm"].reason
    assert not res["takeoff"].accepted
    assert all(x.service == "fsm" for x in r.results)
    assert len(r.results) == 6  # takeoff answered once (accepted) + the five above


def test_disarm_on_the_ground_is_answered_with_the_autopilot_result():
    r = Run()
    r.w.armed = True
    r.send("disarm")
    r.run(0.2)
    d = [x for x in r.results if x.command == "disarm"]
    assert len(d) == 1 and d[0].accepted and not r.w.armed
    r.w.armed, r.w.refuse = True, {"disarm"}
    r.send("disarm")
    r.run(0.2)
    d = [x for x in r.results if x.command == "disarm"]
    assert len(d) == 2 and not d[1].accepted and "autopilot" in d[1].reason


def test_live_param_change_and_policy_switch():
    r = Run()
    r.to_hover()
    from deckland.shared.params import update

    r.fsm.set_params(update(r.p, {"hover_height_m": 10.0, "permission_policy": "thesis"}))
    r.run(8.0)
    assert r.out.state.height_ref_m == pytest.approx(10.0) and r.out.state.permission_policy == "thesis"


def test_state_message_fields_are_filled():
    r = Run()
    r.to_hover()
    m = r.out.state
    assert m.state == "HOVER" and m.engaged and m.use_filtered_deck and m.data_ok
    assert m.height_above_deck_m == pytest.approx(r.w.height(), abs=0.2)
    assert m.in_large_cylinder and not m.in_small_cylinder and m.time_in_state_s > 0
    assert m.permission_policy == "predictive" and m.reason


def test_bad_params_are_refused_with_a_message():
    from deckland.shared.params import ParamError, update

    with pytest.raises(ParamError):
        update(FsmParams(), {"small_cylinder_top_m": 20.0})
    with pytest.raises(ParamError):
        update(FsmParams(), {"max_retries": -1})
    with pytest.raises(ValueError):
        FsmParams(small_cylinder_bottom_m=5.0)


# ---------------------------------------------------------------------------------------------- liveliness
WATCHED = tuple(graph.watched("fsm", "hexa1"))


def test_the_fsm_watches_its_actors_and_the_producers_of_its_data():
    assert set(WATCHED) == {"controller", "mavlink-gateway", "rtk-relay:hexa1", "rtk-relay:platform",
                            "platform-estimator"}


@pytest.mark.parametrize("peer", WATCHED)
@pytest.mark.parametrize("during", [State.HOVER, State.DESCENT, State.FINAL, State.TOUCHDOWN])
def test_a_dead_watched_service_is_failsafe_at_once_and_needs_a_new_land(peer, during):
    """Its token goes with the process: FAILSAFE on the next tick, while its last data still look fresh (a dead
    estimator's deck is 0.5 s from stale, the crests of a heaving deck rise 0.75 m meanwhile)."""
    p = FsmParams(touchdown_descent_mps=0.2, final_hold_s=0.5, permission_policy="thesis")
    r = Run(p)
    r.w.peers = dict.fromkeys(WATCHED, True)
    r.to_hover()
    if during != State.HOVER:
        r.send("land")
        r.until(in_state(during), 90, during.value)
    r.w.peers = {**r.w.peers, peer: False}
    r.tick()
    assert r.state() == State.FAILSAFE and f"{peer} not alive" in r.fsm.reason and not r.fsm.land_requested
    r.run(5.0)
    msgs = [m for m in r.msgs if m.state == "FAILSAFE"]
    refs = [m.height_ref_m for m in msgs]
    assert all(b >= a - 1e-9 for a, b in zip(refs, refs[1:], strict=False)) and all(m.descent_rate_mps <= 0 for m in msgs)
    assert refs[-1] >= p.small_cylinder_top_m - 1e-9  # from a low TOUCHDOWN: climbs to the small cylinder's top
    r.send("land")
    r.tick()
    assert not r.results[-1].accepted
    r.w.peers = {**r.w.peers, peer: True}
    r.until(in_state(State.HOVER), p.failsafe_recover_s + 1, "HOVER once both are back")
    r.run(2.0)
    assert r.state() == State.HOVER and not r.fsm.land_requested  # the landing resumes only on a new command
    r.send("land")
    r.until(in_state(State.DESCENT), 2, "DESCENT on the new land command")


def test_takeoff_refused_without_the_controller():
    r = Run()
    r.w.peers = {"controller": False, "mavlink-gateway": True}
    r.send("takeoff")
    r.tick()
    assert not r.results[-1].accepted and "controller not alive" in r.results[-1].reason


# ---------------------------------------------------------------------------------------------- rough seas, wind


def test_touchdown_goes_back_to_final_when_the_quiescent_window_closes():
    """A push permitted into a quiet heave; the sea turns violent above the commit height: the window closes and
    the FSM goes back up to the FINAL hold (a retry), never pushing on into a deck rising at 2.5 m/s."""
    r = Run(heave_amp_m=0.3, heave_period_s=8.0)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 120, "TOUCHDOWN")
    assert "quiescent" in r.fsm.reason
    r.run(0.1)
    assert r.w.height() > r.p.touchdown_commit_height_m
    r.w.amp, r.w.w = 2.0, 2 * math.pi / 5.0
    r.until(in_state(State.FINAL), 5, "back to FINAL")
    tr = r.fsm.transitions[-1]
    assert tr.from_state == State.TOUCHDOWN and "window closed" in tr.reason and r.fsm.retries == 1


def test_window_go_around_off_keeps_the_old_touchdown():
    r = Run(FsmParams(touchdown_window_go_around=False), heave_amp_m=0.3, heave_period_s=8.0)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 120, "TOUCHDOWN")
    r.run(0.1)
    r.w.amp, r.w.w = 2.0, 2 * math.pi / 5.0
    r.run(1.5)
    assert all(t.from_state != State.TOUCHDOWN or t.to_state == State.LANDED for t in r.fsm.transitions)


def test_rough_hold_height_lowers_the_final_hold_over_a_rough_deck_only():
    from deckland.shared.messages import DeckState as Ds

    def deck(sigma: float) -> Ds:
        return Ds(stamp_s=0.0, sample_time_s=0.0, valid=True, north_m=0.0, east_m=0.0, down_m=0.0, vn_mps=0.0,
                  ve_mps=0.0, vd_mps=0.0, down_filtered_m=0.0, mean_down_m=0.0, heave_up_m=0.0,
                  heave_sigma_m=sigma, heading_rad=0.0, speed_mps=0.0)

    p = FsmParams(rough_hold_height_m=1.2)
    f = LandingFsm(p)
    assert f.final_hold_height_m(deck(0.0)) == pytest.approx(p.small_cylinder_bottom_m)
    assert f.final_hold_height_m(deck(1.0)) == pytest.approx(1.2)
    mid = 0.5 * (p.calm_heave_sigma_m + p.rough_heave_sigma_m)
    assert f.final_hold_height_m(deck(mid)) == pytest.approx(0.5 * (p.small_cylinder_bottom_m + 1.2))
    assert LandingFsm(FsmParams()).final_hold_height_m(deck(1.0)) == pytest.approx(1.05)  # the default (at the feet)
    assert LandingFsm(FsmParams(rough_hold_height_m=0.0)).final_hold_height_m(deck(1.0)) == pytest.approx(2.0)  # off
    assert LandingFsm(FsmParams(rough_hold_height_m=1.2, permission_policy="thesis")).final_hold_height_m(
        deck(1.0)) == pytest.approx(2.0)


def test_mean_hold_over_a_rough_deck_holds_clear_of_the_heave_then_lands():
    """mean_hold: over a deck heaving 1.4 m (sigma 1 m) FINAL holds 3.5 sigma + 0.5 m = 4 m above the filtered deck,
    not 2 m above the raw one: the heave never comes within 2 m of the vehicle (tracking it, a vehicle that cannot
    follow it is where the hard landings were); the push then descends from there at a fixed rate, follows the deck
    over the last 1.5 m and lands softly."""
    r = Run(FsmParams(), heave_amp_m=1.4, heave_period_s=10.0)
    r.w.filtered_is_mean = True
    r.to_hover()
    r.send("land")
    r.until(in_state(State.FINAL), 120, "FINAL")
    # the sigma is the larger of the running one (1.4 / sqrt 2) and the forecast window's, which depends on the phase
    sigma = deck_heave_sigma_m(r.fsm._deck_seen)
    assert sigma >= 1.4 / math.sqrt(2) - 1e-9 and r.fsm._hold_m == pytest.approx(3.5 * sigma + 0.5)
    lowest = math.inf
    while r.state() == State.FINAL:
        assert r.out.state.use_filtered_deck
        lowest = min(lowest, r.w.height())
        r.tick()
    assert r.state() == State.TOUCHDOWN and lowest > 2.0
    td = []
    while r.state() == State.TOUCHDOWN:
        td.append(r.out.state)
        r.tick()
    assert r.state() == State.LANDED, r.path()
    # a fixed-rate descent over the filtered deck, then (within mean_push_sync_height_m) the deck followed
    assert td[0].use_filtered_deck and not td[0].touchdown and td[0].descent_rate_mps == pytest.approx(0.5)
    assert td[-1].touchdown and td[-1].descent_rate_mps == pytest.approx(r.p.mean_push_closing_mps)
    assert r.w.contact_vd is not None and r.w.contact_vd < 0.6


def test_mean_hold_only_over_a_rough_deck_and_never_for_the_thesis_policy():
    from deckland.shared.messages import DeckState as Ds

    def deck(sigma: float) -> Ds:
        return Ds(stamp_s=0.0, sample_time_s=0.0, valid=True, north_m=0.0, east_m=0.0, down_m=0.0, vn_mps=0.0,
                  ve_mps=0.0, vd_mps=0.0, down_filtered_m=0.0, mean_down_m=0.0, heave_up_m=0.0,
                  heave_sigma_m=sigma, heading_rad=0.0, speed_mps=0.0)

    assert LandingFsm(FsmParams(mean_hold=False)).mean_hold_height_m(deck(1.0)) is None
    assert LandingFsm(FsmParams(permission_policy="thesis")).mean_hold_height_m(deck(1.0)) is None
    on = LandingFsm(FsmParams(mean_hold_sigma_m=0.4, mean_hold_clearance_sigmas=3.0, mean_hold_max_m=4.0))
    assert on.mean_hold_height_m(deck(0.1)) is None  # calm: tracks the raw deck as before
    assert on.mean_hold_height_m(deck(0.5)) == pytest.approx(2.0)  # never below the FINAL hold height
    assert on.mean_hold_height_m(deck(5.0)) == pytest.approx(4.0)  # never above mean_hold_max_m
    dflt = LandingFsm(FsmParams())
    assert dflt.mean_hold_height_m(deck(0.6)) is None  # sea state 5: the raw-deck hold
    assert dflt.mean_hold_height_m(deck(1.2)) == pytest.approx(3.5 * 1.2 + 0.5)  # sea state 6


def test_an_attempt_that_cannot_land_gives_up_with_the_reason_after_attempt_timeout_s():
    """A deck heaving too fast for any window (2 m, 5 s period) and FINAL's own timeout out of the way: 40 s after
    the land command the FSM gives up (HOVER, land flag cleared, the reason), rather than holding until an outside
    timeout. The thesis's policy has no such rule."""
    r = Run(FsmParams(attempt_timeout_s=40.0, final_timeout_s=600.0), heave_amp_m=2.0, heave_period_s=5.0)
    r.to_hover()
    t_land = r.w.t
    r.send("land")
    r.until(lambda r: not r.fsm.land_requested and r.state() == State.HOVER, 60, "the give-up")
    assert 40.0 <= r.w.t - t_land <= 41.0
    assert r.fsm.reason.startswith("gave up: not landed 40 s after the land command"), r.fsm.reason
    assert State.TOUCHDOWN not in [t.to_state for t in r.fsm.transitions]
    th = Run(FsmParams(permission_policy="thesis", attempt_timeout_s=40.0, final_timeout_s=600.0, final_hold_s=0.0,
                       thesis_max_rise_m=0.0), heave_amp_m=2.0, heave_period_s=5.0)
    th.to_hover()
    th.send("land")
    th.run(60.0)
    assert th.fsm.land_requested and th.state() == State.FINAL


def _leaning_run(params: FsmParams, lean_deg: float, drift_mps: float, angle_max_deg: float | None) -> Run:
    """HOVER with a land command, then the vehicle leans ``lean_deg`` and drifts off at ``drift_mps``."""
    import msgspec
    from deckland.shared.messages import AutopilotParams

    r = Run(params)
    r.w.odometry = True
    r.to_hover()
    base = r.w.inputs

    def inputs(commands=None):
        inp = base(commands)
        if getattr(r, "leaning", False):
            inp.odometry = msgspec.structs.replace(inp.odometry, roll_rad=math.radians(lean_deg))
        if angle_max_deg is not None:
            inp.autopilot_params = AutopilotParams(stamp_s=r.w.t, sample_time_s=r.w.t, angle_max_deg=angle_max_deg)
        return inp

    r.w.inputs = inputs
    r.send("land")
    r.run(0.5)
    r.leaning = True
    for _ in range(int(12.0 / DT)):
        r.w.error_m += drift_mps * DT
        r.tick()
    return r


def test_wind_beyond_the_lean_limit_stops_the_landing_early_with_the_reason():
    from deckland.services.fsm.core import WIND_LIMIT_REASON

    r = _leaning_run(FsmParams(), lean_deg=29.0, drift_mps=0.5, angle_max_deg=30.0)
    assert r.fsm.wind_limited and not r.fsm.land_requested
    assert r.out.state.reason.startswith(WIND_LIMIT_REASON) and "ANGLE_MAX 30" in r.out.state.reason
    # (the drift out of the large cylinder went around once first: the climb back may still be under way)
    r.until(in_state(State.HOVER), 30, "HOVER")
    r.send("land")
    r.tick()
    res = [x for x in r.results if x.command == "land"][-1]
    assert not res.accepted and res.reason.startswith(WIND_LIMIT_REASON)


def test_wind_check_needs_the_lean_limit_and_a_growing_error():
    # a larger ANGLE_MAX: 29 deg is not the limit
    assert not _leaning_run(FsmParams(), 29.0, 0.5, angle_max_deg=45.0).fsm.wind_limited
    # at the limit but closing in (the error shrinks): not refused
    assert not _leaning_run(FsmParams(), 29.0, -0.2, angle_max_deg=30.0).fsm.wind_limited
    # off: the old behaviour
    assert not _leaning_run(FsmParams(wind_limit_check=False), 29.0, 0.5, angle_max_deg=30.0).fsm.wind_limited
    # ANGLE_MAX not read yet: lean_limit_default_deg (30)
    assert _leaning_run(FsmParams(), 29.0, 0.5, angle_max_deg=None).fsm.wind_limited


def _with_wpnav_accel_z(r: Run, accel_mps2: float) -> None:
    """The gateway's AutopilotParams with WPNAV_ACCEL_Z read (m/s^2) in every tick's inputs."""
    from deckland.shared.messages import AutopilotParams

    base = r.w.inputs

    def inputs(commands=None):
        inp = base(commands)
        inp.autopilot_params = AutopilotParams(stamp_s=r.w.t, sample_time_s=r.w.t, wpnav_accel_z_mps2=accel_mps2)
        return inp

    r.w.inputs = inputs


@pytest.mark.parametrize("accel, mean", [(2.5, False), (1.0, True)])
def test_the_landing_is_sized_to_the_autopilots_wpnav_accel_z(accel, mean):
    """Over a deck heaving 1.4 m (sigma 1 m): a vehicle whose WPNAV_ACCEL_Z follows the heave (deckland's 2.5 m/s^2)
    holds over the raw deck in FINAL and the permission's vehicle model uses 2.5; ArduPilot's default 1 m/s^2 holds
    over the mean deck, as before."""
    r = Run(FsmParams(), heave_amp_m=1.4, heave_period_s=10.0)
    r.w.filtered_is_mean = True
    _with_wpnav_accel_z(r, accel)
    r.to_hover()
    assert r.fsm.vehicle_accel_mps2 == accel and r.fsm.policy.p.vehicle_max_accel_mps2 == accel
    r.send("land")
    r.until(in_state(State.FINAL), 120, "FINAL")
    r.run(1.0)
    assert r.out.state.use_filtered_deck is mean and r.fsm._mean_hold is mean


def test_wpnav_accel_z_is_not_taken_when_switched_off_and_survives_a_parameter_change():
    import msgspec

    r = Run(FsmParams(vehicle_accel_from_autopilot=False))
    _with_wpnav_accel_z(r, 2.5)
    r.to_hover()
    assert r.fsm.vehicle_accel_mps2 == 1.0 and r.fsm.policy.p.vehicle_max_accel_mps2 == 1.0
    r.fsm.set_params(msgspec.structs.replace(r.fsm.p, vehicle_accel_from_autopilot=True))
    assert r.fsm.vehicle_accel_mps2 == 2.5  # what the autopilot said is kept
    r.fsm.set_params(msgspec.structs.replace(r.fsm.p, hover_height_m=14.0))  # another live change keeps it too
    assert r.fsm.vehicle_accel_mps2 == 2.5 and r.fsm.policy.p.vehicle_max_accel_mps2 == 2.5
    assert r.fsm.policy.p.hover_height_m == 14.0


def _altered_inputs(r: Run, when, alter) -> None:
    """``alter(inputs)`` changes the fsm's inputs while ``when(run)`` holds."""
    base = r.w.inputs

    def inputs(commands=None):
        inp = base(commands)
        if when(r):
            alter(inp)
        return inp

    r.w.inputs = inputs


def _leaning_from(r: Run, lean_deg: float, when) -> None:
    """The vehicle's odometry leans ``lean_deg`` (roll) while ``when(run)`` holds."""
    import msgspec

    r.w.odometry = True

    def lean(inp):
        inp.odometry = msgspec.structs.replace(inp.odometry, roll_rad=math.radians(lean_deg))

    _altered_inputs(r, when, lean)


def _deck_falling_from(r: Run, vd_mps: float, when) -> None:
    """The deck estimate reports a heave rate of ``vd_mps`` (down) while ``when(run)`` holds."""
    import msgspec

    def fall(inp):
        if inp.deck is not None:
            inp.deck = msgspec.structs.replace(inp.deck, vd_mps=vd_mps)

    _altered_inputs(r, when, fall)


def _push_goes_around_or_lands(r: Run, gone_around: bool, reason: str) -> None:
    """Land; one second into TOUCHDOWN it is back at the FINAL hold (one retry, ``reason``), or it lands."""
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 120, "TOUCHDOWN")
    r.run(1.0)
    if gone_around:
        assert r.state() == State.FINAL and r.fsm.retries == 1
        assert reason in r.fsm.transitions[-1].reason
    else:
        r.until(in_state(State.LANDED), 60, "LANDED")


def _in_touchdown(r: Run) -> bool:
    return r.fsm.state == State.TOUCHDOWN


@pytest.mark.parametrize("lean_deg, gone_around", [(28.0, True), (20.0, False)])
def test_touchdown_goes_around_when_the_vehicle_leans_too_far(lean_deg, gone_around):
    """A lean beyond touchdown_max_lean_deg (26) in TOUCHDOWN above the commit height goes back to the FINAL hold
    with the reason (a retry); 20 deg lands."""
    r = Run(FsmParams())
    _leaning_from(r, lean_deg, _in_touchdown)
    _push_goes_around_or_lands(r, gone_around, "leaning 28 deg > 26 deg")


@pytest.mark.parametrize("vd_mps, limit, gone_around", [(1.5, 1.0, True), (0.5, 1.0, False), (1.5, 0.0, False)])
def test_touchdown_goes_back_to_the_hold_when_the_deck_falls_away(vd_mps, limit, gone_around):
    """touchdown_fall_away_mps: a deck falling away faster than it (0.2 s) in TOUCHDOWN sends the vehicle back to
    the FINAL hold with the reason (a retry), not after it; slower, or the rule off (0): it lands."""
    r = Run(FsmParams(touchdown_fall_away_mps=limit))
    _deck_falling_from(r, vd_mps, _in_touchdown)
    _push_goes_around_or_lands(r, gone_around, "the deck falls away at 1.5 m/s > 1 m/s")


@pytest.mark.parametrize("lean_deg, limit_deg, gone_around", [(30.0, 28.0, True), (27.0, 28.0, False),
                                                             (30.0, 0.0, False)])
def test_a_committed_push_goes_around_when_the_vehicle_leans_beyond_committed_max_lean_deg(lean_deg, limit_deg,
                                                                                            gone_around):
    """committed_max_lean_deg: a gust's lean that starts below the 0.45 m commit height (where touchdown_max_lean_deg,
    26, no longer holds) goes back to the FINAL hold (a retry) beyond 28 deg; 27 deg, or the rule off (0, the tenth
    round), lands leaning."""
    r = Run(FsmParams(committed_max_lean_deg=limit_deg))
    low = r.p.touchdown_commit_height_m - 0.05
    _leaning_from(r, lean_deg, lambda r: _in_touchdown(r) and r.w.height() < low)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.TOUCHDOWN), 120, "TOUCHDOWN")
    r.until(lambda r: r.w.height() < low, 30, "below the commit height")
    r.until(lambda r: r.state() != State.TOUCHDOWN, 30, "leaving TOUCHDOWN")
    if gone_around:
        assert r.state() == State.FINAL and r.fsm.retries == 1, r.path()
        assert "leaning 30 deg > 28 deg at 0." in r.fsm.transitions[-1].reason, r.fsm.transitions[-1].reason
    else:
        assert r.state() == State.LANDED, r.path()


def test_the_lean_rule_is_off_at_zero_and_for_the_thesis_policy():
    for params in (FsmParams(touchdown_max_lean_deg=0.0, committed_max_lean_deg=0.0),
                   FsmParams(permission_policy="thesis")):
        r = Run(params)
        _leaning_from(r, 40.0, lambda r: r.fsm.state == State.TOUCHDOWN)
        r.to_hover()
        r.send("land")
        r.until(in_state(State.TOUCHDOWN), 200, "TOUCHDOWN")
        r.until(lambda r: r.state() != State.TOUCHDOWN, 60, "leaving TOUCHDOWN")
        assert r.state() == State.LANDED, r.path()


def test_no_push_starts_while_the_vehicle_leans_beyond_push_start_max_lean_deg():
    """push_start_max_lean_deg: FINAL holds while the vehicle leans 24 deg (> 22), with the permission given, and
    starts the push once the gust has passed (the lean back at 0)."""
    r = Run(FsmParams(push_start_max_lean_deg=22.0))
    gust = {"on": True}
    _leaning_from(r, 24.0, lambda r: gust["on"])
    r.to_hover()
    r.send("land")
    r.until(in_state(State.FINAL), 120, "FINAL")
    r.until(lambda r: r.fsm.permission, 60, "permission")
    r.run(5.0)
    assert r.state() == State.FINAL and r.fsm.retries == 0
    gust["on"] = False
    r.until(in_state(State.TOUCHDOWN), 10, "TOUCHDOWN after the gust")
    r.until(in_state(State.LANDED), 60, "LANDED")


def test_the_final_timeout_says_it_waited_for_a_lull():
    r = Run(FsmParams(push_start_max_lean_deg=22.0, final_timeout_s=8.0))
    _leaning_from(r, 25.0, lambda r: True)
    r.to_hover()
    r.send("land")
    r.until(lambda r: any(t.from_state == State.FINAL for t in r.fsm.transitions), 200, "leaving FINAL")
    why = next(t.reason for t in r.fsm.transitions if t.from_state == State.FINAL)
    assert "waiting for a lull: leaning 25 deg > 22 deg" in why, why


def _descent_msgs(p: FsmParams, setup=None) -> list:
    """The FsmState messages of DESCENT in a landing from the hover point to FINAL (``setup(run)`` first)."""
    r = Run(p)
    if setup is not None:
        setup(r)
    r.to_hover()
    r.send("land")
    r.until(in_state(State.FINAL), 120, "FINAL")
    return [m for m in r.msgs if m.state == "DESCENT"]


def test_descent_never_outruns_the_autopilots_wpnav_speed_dn():
    """ArduCopter clips GUIDED descents to WPNAV_SPEED_DN: once the gateway has read a limit below descent_rate_mps
    (1.5 m/s, ArduCopter's default limit), DESCENT lowers its reference no faster than the vehicle may follow; a
    higher limit leaves descent_rate_mps as it is."""
    from deckland.shared.messages import AutopilotParams

    def descent_rates(speed_dn_mps: float) -> list[float]:
        def with_limit(r: Run) -> None:
            base = r.w.inputs

            def inputs(commands=None):
                inp = base(commands)
                inp.autopilot_params = AutopilotParams(stamp_s=r.w.t, sample_time_s=r.w.t,
                                                       wpnav_speed_dn_mps=speed_dn_mps)
                return inp

            r.w.inputs = inputs

        return [m.descent_rate_mps for m in _descent_msgs(FsmParams(), with_limit)]

    assert max(descent_rates(1.0)) == pytest.approx(1.0)
    assert max(descent_rates(3.0)) == pytest.approx(FsmParams().descent_rate_mps)


def test_descent_brakes_to_the_final_rate_by_the_small_cylinders_top():
    """descent_brake_mps2: DESCENT's reference comes down at descent_rate_mps, then, over the last
    v^2 / (2 a) metres, no faster than sqrt(2 a d) at d metres above the small cylinder's top (never slower than
    FINAL's rate), so that FINAL starts at FINAL's rate; 0 keeps the full rate to the top (the thesis)."""
    p = FsmParams()
    msgs = _descent_msgs(p)
    top, a = p.small_cylinder_top_m, p.descent_brake_mps2
    assert max(m.descent_rate_mps for m in msgs) == pytest.approx(p.descent_rate_mps)
    for m in msgs:
        if m.descent_rate_mps > 0.0:
            d = m.height_ref_m - top
            braked = max(p.final_descent_rate_mps, math.sqrt(2.0 * a * (d + m.descent_rate_mps * DT)))
            assert m.descent_rate_mps <= braked + 1e-9
    assert [m.descent_rate_mps for m in msgs if m.descent_rate_mps > 0.0][-1] == pytest.approx(p.final_descent_rate_mps)
    unbraked = _descent_msgs(FsmParams(descent_brake_mps2=0.0))
    assert [m.descent_rate_mps for m in unbraked if m.descent_rate_mps > 0.0][-1] == pytest.approx(p.descent_rate_mps)


@pytest.mark.parametrize("fault", ["deck_stale", "vehicle_stale"])
def test_failsafe_holds_the_heaves_crests_below_the_small_cylinders_top(fault):
    """A rough deck (sigma 0.71 m): FAILSAFE climbs at failsafe_climb_rate_mps to the small cylinder's top plus
    failsafe_heave_sigmas of the last healthy deck's heave, also once the deck data went (the crests still rise);
    failsafe_heave_sigmas 0 (thesis-2019) holds at the top itself."""
    for sigmas in (2.5, 0.0):
        r = Run(FsmParams(failsafe_heave_sigmas=sigmas), heave_amp_m=1.0, heave_period_s=8.0)
        r.to_hover()
        r.send("land")
        r.until(in_state(State.FINAL), 90, "FINAL")
        sigma = deck_heave_sigma_m(r.fsm._deck_seen)
        assert sigma is not None and sigma > 0.6
        setattr(r.w, "deck_ok" if fault == "deck_stale" else "vehicle_ok", False)
        r.tick()
        assert r.state() == State.FAILSAFE
        want = r.p.small_cylinder_top_m + sigmas * sigma
        assert r.fsm.failsafe_height_m() == pytest.approx(want, abs=0.05)
        t0, ref0 = r.w.t, r.fsm._ref_m
        r.run(0.5)
        if sigmas:  # ramping at failsafe_climb_rate_mps (2 m/s), not climb_rate_mps (1 m/s)
            assert ref0 < want - 1.0
            assert (r.fsm._ref_m - ref0) / (r.w.t - t0) == pytest.approx(r.p.failsafe_climb_rate_mps, rel=0.1)
        r.run(10.0)
        refs = [m.height_ref_m for m in r.msgs if m.state == "FAILSAFE"]
        assert max(refs) == pytest.approx(max(want, ref0), abs=0.05)
        assert r.msgs[-1].failsafe_height_m == pytest.approx(r.fsm.failsafe_height_m())  # published: the controller climbs there
        assert all(ref >= r.p.small_cylinder_top_m - 1e-9 for ref in refs)
