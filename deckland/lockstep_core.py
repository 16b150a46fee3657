"""The lockstep's run loop: one landing's world and cores on one simulated clock (see :mod:`deckland.lockstep`).

Apart from :mod:`deckland.lockstep` (profiles, their validation, :func:`~deckland.lockstep.fly_landing`) because
this part runs on every physics step and so is compiled with the cores (``deckland/speedups.py``), which a module
holding msgspec Structs (``LockstepParams``) cannot be. Pure: no I/O, no clock reads."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgspec

from deckland.envelope_stats import LandingResult
from deckland.services.controller.core import Controller, ControllerInputs
from deckland.services.estimator.core import PlatformEstimator
from deckland.services.fsm.core import WIND_LIMIT_REASON, FsmInputs, LandingFsm
from deckland.services.fsm.service import LOOP_HZ as FSM_LOOP_HZ
from deckland.services.gateway.lockstep import LockstepGateway
from deckland.services.gateway.service import LOOP_RATE_HZ as GATEWAY_LOOP_HZ
from deckland.services.rtk_relay.core import RelayConfig, RelayCore
from deckland.services.sim.gnss import GnssEpoch, GnssReceiver, config_from_params
from deckland.services.sim.params import SimParams
from deckland.services.sim.world import World
from deckland.shared import graph as g
from deckland.shared.bus import LocalBus
from deckland.shared.deck import Deck
from deckland.shared.geodesy import NedFrame
from deckland.shared.messages import AutopilotOdometry, OperatorCommand, OperatorCommandName
from deckland.shared.native import mypyc_attr

#: simulated time 0 as UNIX seconds (2026-01-01T00:00:00Z): fixed, so a seed gives the same GNSS epochs every run
UNIX0_S = 1_767_225_600.0
VEHICLE = "hexa1"
#: the FSM's AliveWatch: a service not heard from (Health, 1 Hz) this long is not alive (shared/service.py)
PEER_HEARTBEAT_TIMEOUT_S = 2.5
#: the odometry rate the gateway asks the autopilot for (GatewayParams.local_position_rate_hz default)
ODOMETRY_RATE_HZ = 50.0


@dataclass
class Trace:
    """What a landing did (for tests and diagnostics)."""

    states: list[tuple[float, str, str]] = field(default_factory=list)  # (sim time, state, reason)
    takeoff_s: float | None = None
    hover_s: float | None = None
    land_s: float | None = None
    contacts_before_land: int = 0
    max_retries: int = 0


@mypyc_attr(allow_interpreted_subclasses=True)  # deckland/lockstep_faults.py: FaultLockstep
class Lockstep:
    """One landing's world and cores. ``run()`` flies it; see :mod:`deckland.lockstep`. ``built``: a
    :class:`deckland.lockstep.Built` (typed ``Any`` here: that module imports this one)."""

    def __init__(self, built: Any, *, wind_mps: float, wind_from_deg: float, sea_state: int, seed: int,
                 deck_radius_m: float, timeout_s: float) -> None:
        b = built
        ls = b.lockstep
        self.built, self.seed, self.timeout_s = b, seed, timeout_s
        # one deck for the world and the fsm: the sweep's radius replaces a profile's [fsm] deck_radius_m
        self.deck = Deck(radius_m=float(deck_radius_m))
        sim_values = dict(wind_mps=float(wind_mps), wind_from_deg=float(wind_from_deg) % 360.0,
                          sea_state=int(sea_state), ship_speed_mps=ls.ship_speed_mps, route=ls.route,
                          gusts=ls.gusts, turbulence=ls.turbulence, deck_radius_m=self.deck.radius_m)
        # the profile's [sim] table was validated once (validate_profile); the weather is checked here, cheaply
        # (msgspec.convert checks every range without building the parameter definitions again)
        self.sim_params = msgspec.convert({**msgspec.structs.asdict(b.sim_base), **sim_values}, SimParams)
        self.world = World(self.sim_params, seed)
        self.dt_s = 1.0 / ls.physics_rate_hz
        sp = self.sim_params
        self.frame = NedFrame(sp.origin_lat_deg, sp.origin_lon_deg, sp.origin_height_m)
        # GNSS receivers and the two relays, as the sim service and the launcher's rtk-relay instances
        self.receivers = {r: GnssReceiver(r, config_from_params(sp, r), seed) for r in ("vehicle", "platform")}
        self._next_epoch: dict[str, float] = {}
        self._pending: dict[str, deque[GnssEpoch]] = {r: deque() for r in self.receivers}
        self._gnss_due = -math.inf  # the earliest next epoch or pending line of any receiver (UNIX s)
        self.relays = {"vehicle": RelayCore(RelayConfig(rover=VEHICLE, source_format="llh", origin=self.frame)),
                       "platform": RelayCore(RelayConfig(rover="platform", source_format="llh", origin=self.frame))}
        # the cores; the fsm's deck is the world's (its cylinders follow it)
        fsm_params = self.deck.apply(b.fsm)
        self.estimator = PlatformEstimator(b.estimator)
        self.fsm = LandingFsm(fsm_params, id_prefix=f"fsm-{VEHICLE}-lockstep")
        self.controller = Controller(b.controller)
        self.gateway = LockstepGateway(b.gateway, self.world.autopilot)
        self.down: set[str] = set()  # services not running (killed or stopped): see deckland/lockstep_faults.py
        self.stopped: set[str] = set()  # of those, the ones stopped (SIGSTOP: state kept, input waits)
        self.stopped_s: dict[str, float] = {}  # when each was stopped (sim time)
        self._relay_names = {"vehicle": f"rtk-relay:{VEHICLE}", "platform": "rtk-relay:platform"}
        self._all_alive = dict.fromkeys(g.watched("fsm", VEHICLE), True)
        self._token_only = g.watched_across_the_link("fsm", VEHICLE)  # a stopped one there stays alive
        # the topics, on an in-process bus with the services' contract; each core subscribes and publishes what
        # its node declares in the graph (tests/test_graph.py holds the wiring to deckland.shared.graph)
        bus = self.bus = LocalBus()
        v = {"vehicle": VEHICLE}
        # fsm
        self.fsm_deck = bus.latest("fsm", g.DECK_STATE)
        self.fsm_rtk = bus.latest("fsm", g.RTK_SOLUTION, rover=VEHICLE)
        self.fsm_odo = bus.latest("fsm", g.AUTOPILOT_ODOMETRY, **v)
        self.fsm_status = bus.latest("fsm", g.AUTOPILOT_STATUS, **v)
        self.fsm_commands = bus.inbox("fsm", g.FSM_COMMAND, **v)
        self.fsm_ap_results = bus.inbox("fsm", g.AUTOPILOT_COMMAND_RESULT, **v)
        self.fsm_ap_params = bus.latest("fsm", g.AUTOPILOT_PARAMS, **v)
        # controller
        self.ctl_fsm = bus.latest("controller", g.FSM_STATE, **v)
        self.ctl_deck = bus.latest("controller", g.DECK_STATE)
        self.ctl_rtk = bus.latest("controller", g.RTK_SOLUTION, rover=VEHICLE)
        self.ctl_odo = bus.latest("controller", g.AUTOPILOT_ODOMETRY, **v)
        # estimator, gateway
        self.est_rtk = bus.inbox("platform-estimator", g.RTK_SOLUTION, rover="platform")
        self.gw_commands = bus.inbox("mavlink-gateway", g.AUTOPILOT_COMMAND, **v)
        self.gw_velocity = bus.latest("mavlink-gateway", g.VELOCITY_COMMAND, **v)
        # the operator's script (the launcher in `deckland sil`)
        self.t_fsm = bus.latest("operator", g.FSM_STATE, **v)
        bus.callback("operator", g.FSM_COMMAND_RESULT, lambda res, _now: self._op_results.__setitem__(res.id, res),
                     **v)
        self.pub_rtk = {"vehicle": bus.publisher("rtk-relay", g.RTK_SOLUTION, rover=VEHICLE),
                        "platform": bus.publisher("rtk-relay", g.RTK_SOLUTION, rover="platform")}
        self.pub_deck = bus.publisher("platform-estimator", g.DECK_STATE)
        self.pub_fsm_state = bus.publisher("fsm", g.FSM_STATE, **v)
        self.pub_ap_command = bus.publisher("fsm", g.AUTOPILOT_COMMAND, **v)
        self.pub_fsm_result = bus.publisher("fsm", g.FSM_COMMAND_RESULT, **v)
        self.pub_velocity = bus.publisher("controller", g.VELOCITY_COMMAND, **v)
        self.pub_odo = bus.publisher("mavlink-gateway", g.AUTOPILOT_ODOMETRY, **v)
        self.pub_status = bus.publisher("mavlink-gateway", g.AUTOPILOT_STATUS, **v)
        self.pub_ap_result = bus.publisher("mavlink-gateway", g.AUTOPILOT_COMMAND_RESULT, **v)
        self.pub_ap_params = bus.publisher("mavlink-gateway", g.AUTOPILOT_PARAMS, **v)
        self.pub_operator = bus.publisher("operator", g.FSM_COMMAND, **v)
        # the gateway's own telemetry from the autopilot (yaw for its setpoints, height for its climb-out)
        self._last_yaw_rad: float | None = None
        self._last_down_m: float | None = None
        self._op_seq = 0
        self._op_results: dict[str, Any] = {}
        # tick schedules (seconds of simulated time)
        self.periods = {"estimator": 1.0 / b.estimator.rate_hz, "fsm": 1.0 / FSM_LOOP_HZ,
                        "controller": 1.0 / b.controller.rate_hz, "gateway": 1.0 / GATEWAY_LOOP_HZ,
                        "odometry": 1.0 / ODOMETRY_RATE_HZ}
        self._next = dict.fromkeys(self.periods, 0.0)
        self._due = 0.0  # the earliest of self._next
        # (schedule, the service that must be up, its tick) in the fixed order of the module docstring; bound here,
        # so that a subclass's ticks (FaultLockstep) are the ones called
        self._ticks: list[tuple[str, str, Callable[[float], None]]] = [
            ("odometry", "mavlink-gateway", self._odometry), ("estimator", "platform-estimator", self._tick_estimator),
            ("fsm", "fsm", self._tick_fsm), ("controller", "controller", self._tick_controller),
            ("gateway", "mavlink-gateway", self._tick_gateway)]
        self.trace = Trace()

    # ------------------------------------------------------------------ sim side
    def _gnss(self, sim_t: float) -> None:
        """``SimLoop._gnss`` with the lines going to the relays' cores instead of TCP clients."""
        now_unix = UNIX0_S + sim_t
        if now_unix + 1e-9 < self._gnss_due:  # no epoch and no line due (9 physics steps in 10 at 100 Hz)
            return
        w = self.world
        due = math.inf
        for r, rx in self.receivers.items():
            nxt = self._next_epoch.get(r)
            if nxt is None:
                nxt = rx.next_epoch_after(now_unix - self.dt_s)
            while nxt <= now_unix + 1e-9:
                n, e, d, vn, ve, vd = w.antenna_truth(r)
                back = now_unix - nxt
                ep = rx.epoch(nxt, (n - vn * back, e - ve * back, d - vd * back, vn, ve, vd), w.frame)
                if ep is not None:
                    self._pending[r].append(ep)
                nxt = rx.next_epoch_after(nxt)
            self._next_epoch[r] = nxt
            q = self._pending[r]
            relay = self._relay_names[r]
            if relay in self.down:
                if relay not in self.stopped:  # a stopped relay reads its socket later: the lines wait, as in TCP
                    while q and q[0].emit_unix_s <= now_unix + 1e-9:
                        q.popleft()  # a dead relay's connection is gone: these lines are lost
            else:
                while q and q[0].emit_unix_s <= now_unix + 1e-9:
                    line = (q.popleft().line()).encode("ascii")
                    pub = self.pub_rtk[r]
                    for sol in self.relays[r].feed(line, now_unix):
                        pub.put(sol, now_unix)
            # a waiting line (stopped relay) keeps this due: checked again every step, as before
            due = min(due, nxt, q[0].emit_unix_s) if q else min(due, nxt)
        self._gnss_due = due

    def _odometry(self, now: float) -> None:
        w = self.world
        b, o = w.body, w.ekf_origin_ned
        self.pub_odo.put(AutopilotOdometry(
            stamp_s=now, sample_time_s=now, time_boot_s=w.t_s, north_m=b.n - o[0], east_m=b.e - o[1],
            down_m=b.d_ - o[2], vn_mps=b.vn, ve_mps=b.ve, vd_mps=b.vd, roll_rad=b.roll, pitch_rad=b.pitch,
            yaw_rad=b.yaw), now)
        self._last_yaw_rad, self._last_down_m = b.yaw, b.d_ - o[2]

    # ------------------------------------------------------------------ service ticks
    def _tick_estimator(self, now: float) -> None:
        for sol in self.est_rtk.drain():
            self.estimator.update(sol)
        self.pub_deck.put(self.estimator.step(now), now)

    def _tick_fsm(self, now: float) -> None:
        deck, rtk, odo, status = self.fsm_deck, self.fsm_rtk, self.fsm_odo, self.fsm_status
        inp = FsmInputs(deck=deck.msg, deck_recv_s=deck.recv_s, vehicle=rtk.msg, vehicle_recv_s=rtk.recv_s,
                        odometry=odo.msg, odometry_recv_s=odo.recv_s, status=status.msg,
                        status_recv_s=status.recv_s, commands=self.fsm_commands.drain(),
                        autopilot_results=self.fsm_ap_results.drain(), peers_alive=self._peers_alive(),
                        autopilot_params=self.fsm_ap_params.msg)
        out = self.fsm.step(inp, now)
        for cmd in out.autopilot_commands:
            self.pub_ap_command.put(cmd, now)
        for res in out.command_results:
            self.pub_fsm_result.put(res, now)
        t_sim = now - UNIX0_S
        for tr in out.transitions:
            self.trace.states.append((t_sim, tr.to_state.value, tr.reason))
        if out.publish:  # the core's PublishSchedule, as the adapter
            self.pub_fsm_state.put(out.state, now)

    def _peers_alive(self) -> dict[str, bool]:
        """What the FSM's AliveWatch sees: a killed service loses its token at once (its sockets close); a stopped
        one keeps its token but its 1 Hz heartbeat stops (counted from its last one, at most 1 s before the stop)."""
        if not self.down:
            return self._all_alive
        now = self.world.t_s
        return {n: n not in self.down or (n in self.stopped and (n in self._token_only or now - self.stopped_s.get(
                    n, now) + 1.0 <= PEER_HEARTBEAT_TIMEOUT_S))
                for n in self._all_alive}

    def _tick_controller(self, now: float) -> None:
        p = self.controller.params
        inp = ControllerInputs(fsm=self.ctl_fsm.get(now, p.fsm_timeout_s),
                               deck=self.ctl_deck.get(now, p.deck_timeout_s),
                               rtk=self.ctl_rtk.get(now, p.rtk_timeout_s),
                               odometry=self.ctl_odo.get(now, p.odometry_timeout_s),
                               # the controller's AliveWatch: a killed fsm's token goes at once, a stopped one's not
                               fsm_gone="fsm" in self.down and "fsm" not in self.stopped)
        self.pub_velocity.put(self.controller.step(inp, now), now)

    def _tick_gateway(self, now: float) -> None:
        v = self.gw_velocity
        out = self.gateway.step(now, velocity=v.msg, velocity_recv_s=v.recv_s if v.msg is not None else 0.0,
                                velocity_count=v.count, commands=self.gw_commands.drain(), yaw_rad=self._last_yaw_rad,
                                down_m=self._last_down_m,
                                # the gateway's AliveWatch: a killed controller's token goes at once, a stopped one's not
                                controller_gone="controller" in self.down and "controller" not in self.stopped)
        for res in out.results:
            self.pub_ap_result.put(res, now)
        if out.status is not None:
            self.pub_status.put(out.status, now)
        if out.params is not None:
            self.pub_ap_params.put(out.params, now)

    # ------------------------------------------------------------------ operator
    def command(self, name: OperatorCommandName, now: float) -> str:
        self._op_seq += 1
        cid = f"lockstep-{name}-{self._op_seq}"
        self.pub_operator.put(OperatorCommand(stamp_s=now, sample_time_s=now, id=cid, command=name,
                                              source="deckland-lockstep"), now)
        return cid

    def step(self) -> None:
        """One physics step, then every service whose tick is due (fixed order: relay, estimator, fsm, controller,
        gateway), at the step's end time."""
        w = self.world
        w.step(self.dt_s)
        t = w.t_s
        now = UNIX0_S + t
        self._gnss(t)
        te = t + 1e-9
        if te < self._due:  # nothing else due at this step (the common case at 100 Hz physics)
            return
        nx, per = self._next, self.periods
        eps = 1e-9
        down = self.down  # services killed or stopped (fault injection, deckland/lockstep_faults.py): no ticks
        for name, service, tick in self._ticks:
            if te >= nx[name]:
                if service not in down:
                    tick(now)
                nx[name] = max(nx[name] + per[name], t - eps)
        self._due = min(nx.values())

    def run(self, *, wind_mps: float, wind_from_deg: float, sea_state: int, deck_radius_m: float) -> LandingResult:
        ls = self.built.lockstep
        w = self.world
        fp = self.fsm.p
        tr = self.trace
        outcome: str | None = None
        contact = None
        takeoff_id: str | None = None
        land_id: str | None = None
        retry_at = 0.0
        aborts = 0
        n_states = 0
        detail = ""
        while w.t_s < self.timeout_s:
            self.step()
            t = w.t_s
            now = UNIX0_S + t
            f = self.t_fsm.msg
            if f is None:
                continue
            if len(tr.states) > n_states:
                if tr.land_s is not None:
                    aborts += sum(1 for s in tr.states[n_states:] if s[1] == "ABORT")
                n_states = len(tr.states)
            # the operator's script (deckland sil --land-after S --until-landed)
            if tr.takeoff_s is None:
                if takeoff_id is not None:
                    res = self._op_results.get(takeoff_id)
                    if res is not None and res.accepted:
                        tr.takeoff_s = t
                    elif (res is not None and t >= retry_at) or t - retry_at > 3.0:
                        takeoff_id = None  # refused (or no answer): try again, as the launcher does
                if takeoff_id is None and f.data_ok and t >= retry_at:
                    takeoff_id = self.command("takeoff", now)
                    retry_at = t + 1.0
                continue
            if f.reason.startswith(WIND_LIMIT_REASON):
                outcome = "aborted"  # the fsm says the vehicle cannot hold station: early, with the reason
                detail = f.reason
                break
            if tr.hover_s is None:
                if (f.state == "HOVER" and abs(f.height_above_deck_m - fp.hover_height_m) < ls.hover_height_tolerance_m
                        and f.horizontal_error_m < ls.hover_error_m):
                    tr.hover_s = t
                continue
            if tr.land_s is None:
                if t < tr.hover_s + ls.land_after_s:
                    continue
                if land_id is not None:
                    res = self._op_results.get(land_id)
                    if res is not None and res.accepted:
                        tr.land_s = t
                        tr.contacts_before_land = len(w.contacts)
                        n_states = len(tr.states)
                        continue
                    if (res is not None and t >= retry_at) or t - retry_at > 3.0:
                        land_id = None
                if land_id is None and t >= retry_at:
                    land_id = self.command("land", now)
                    retry_at = t + 1.0
                continue
            # landing: the first contact after the land command is the touchdown
            tr.max_retries = max(tr.max_retries, self.fsm.retries)
            if len(w.contacts) > tr.contacts_before_land:
                contact = w.contacts[tr.contacts_before_land]
                outcome = contact.outcome
                break
            if f.state in ("HOVER", "IDLE") and not f.land_requested:
                outcome = "aborted"
                detail = f.reason
                break
        if outcome is None:
            outcome = "timeout"
            f = self.t_fsm.msg
            where = (f"{f.state}, {f.height_above_deck_m:.1f} m above the deck, {f.horizontal_error_m:.1f} m off"
                     if f is not None else "no FsmState")
            if tr.takeoff_s is None:
                detail = f"takeoff never accepted ({where})"
            elif tr.hover_s is None:
                detail = f"never reached the hover point ({where})"
            elif tr.land_s is None:
                detail = f"land command never accepted ({where})"
            else:
                detail = f"no touchdown within {self.timeout_s:g} s ({where})"
        elif contact is not None:
            detail = contact.detail
        return LandingResult(
            profile=self.built.name, wind_mps=float(wind_mps), sea_state=int(sea_state), seed=self.seed,
            wind_from_deg=float(wind_from_deg), outcome=outcome,
            touchdown_error_m=contact.touchdown_error_m if contact else None,
            touchdown_rel_vz_mps=contact.touchdown_rel_vz_mps if contact else None,
            time_to_land_s=(contact.sim_time_s - tr.land_s) if (contact and tr.land_s is not None) else None,
            retries=max(tr.max_retries, self.fsm.retries) if tr.land_s is not None else 0, aborts=aborts,
            sim_seconds=w.t_s, detail=detail)
