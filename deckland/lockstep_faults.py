"""Faults flown in lockstep: a service killed (``kill -9``, restarted by the supervisor after ``down_s`` with a
fresh core and empty inputs, as systemd or ``deckland sil`` restart it), stopped (``SIGSTOP`` for ``down_s``, then
continued with its state and its waiting input) or the vehicle's RTK fix degrading (fix -> float -> single).

A fault fires ``delay_s`` after the FSM first enters ``in_state`` after the land command (HOVER: at the hover point,
before the land command). :func:`fly_fault` flies the
scripted landing (:mod:`deckland.lockstep`), then ``watch_s`` more seconds, and reports what the vehicle did from the
simulator's truth: the lowest height above the deck while the data or a service was unhealthy, the farthest it
was from the deck while low, when it was back at a safe height, and whether a landing went on without a new command.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from deckland.lockstep import UNIX0_S, VEHICLE, Lockstep, _validated, wind_direction_deg
from deckland.services.controller.core import Controller
from deckland.services.estimator.core import PlatformEstimator
from deckland.services.fsm.core import LandingFsm
from deckland.services.gateway.lockstep import LockstepGateway
from deckland.services.rtk_relay.core import RelayConfig, RelayCore
from deckland.shared.bus import Latest

SERVICES = ("rtk-relay:hexa1", "rtk-relay:platform", "platform-estimator", "controller", "fsm", "mavlink-gateway")
LANDING_STATES = ("DESCENT", "FINAL", "TOUCHDOWN")


@dataclass(frozen=True)
class Fault:
    kind: Literal["kill", "stop", "rtk_degrade"]
    service: str  # one of SERVICES (ignored for rtk_degrade: the vehicle's receiver)
    in_state: str  # FSM state that arms it (the first time after the land command)
    down_s: float = 3.0  # killed/stopped this long; rtk_degrade: float this long, then single
    delay_s: float = 0.3


@dataclass
class FaultReport:
    fault: dict[str, Any]
    fired: bool = False
    fault_s: float | None = None  # sim time it fired
    height_at_fault_m: float | None = None
    min_height_unhealthy_m: float | None = None  # lowest height above the deck while unhealthy, after the fault
    max_distance_low_m: float = 0.0  # farthest from the deck centre while below the safe height, after the fault
    safe_height_m: float = 0.0
    back_safe_s: float | None = None  # seconds from the fault until at or above the safe height
    contact_outcome: str | None = None  # the first contact after the fault
    landed_without_new_command: bool = False  # FSM back into DESCENT after a FAILSAFE/ABORT, no land sent
    states: list[tuple[float, str, str]] = field(default_factory=list)  # from the fault on

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class FaultLockstep(Lockstep):
    """A :class:`Lockstep` whose ``step`` fires one fault and watches the vehicle."""

    def __init__(self, *args: Any, fault: Fault, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.fault = fault
        self.report = FaultReport(fault=asdict(fault), safe_height_m=self.fsm.p.small_cylinder_top_m)
        self._armed_at: float | None = None
        self._restore_at: float | None = None
        self._single_at: float | None = None
        self._gave_up_s: float | None = None  # when the FSM left the landing (FAILSAFE/ABORT) after the fault

    # ------------------------------------------------------------------ the fault
    def _fire(self, t: float) -> None:
        f, r = self.fault, self.report
        r.fired, r.fault_s, r.height_at_fault_m = True, t, self._height()
        if f.kind == "rtk_degrade":
            self.receivers["vehicle"].set_fix_mode("float")
            self._single_at = t + f.down_s
            return
        self.down.add(f.service)
        if f.kind == "stop":
            self.stopped.add(f.service)
            self.stopped_s[f.service] = t
        self._restore_at = t + f.down_s

    def _restore(self) -> None:
        f = self.fault
        self.down.discard(f.service)
        self.stopped.discard(f.service)
        if f.kind == "kill":
            self._restart(f.service)

    def _restart(self, service: str) -> None:
        """A new process: a fresh core, nothing received yet."""
        b = self.built
        holders: tuple[Latest[Any], ...]
        if service == "controller":
            self.controller = Controller(b.controller)
            holders = (self.ctl_fsm, self.ctl_deck, self.ctl_rtk, self.ctl_odo)
        elif service == "fsm":
            self.fsm = LandingFsm(self.deck.apply(b.fsm), id_prefix=f"fsm-{VEHICLE}-lockstep-restarted")
            holders = (self.fsm_deck, self.fsm_rtk, self.fsm_odo, self.fsm_status)
            self.fsm_commands.drain()
            self.fsm_ap_results.drain()
        elif service == "platform-estimator":
            self.estimator = PlatformEstimator(b.estimator)
            holders = ()
            self.est_rtk.drain()
        elif service == "mavlink-gateway":
            self.gateway = LockstepGateway(b.gateway, self.world.autopilot)
            holders = (self.gw_velocity,)
            self.gw_commands.drain()
        else:
            r = "vehicle" if service == self._relay_names["vehicle"] else "platform"
            self.relays[r] = RelayCore(RelayConfig(rover=VEHICLE if r == "vehicle" else "platform",
                                                   source_format="llh", origin=self.frame))
            holders = ()
        for h in holders:
            h.msg, h.recv_s, h.count = None, -math.inf, 0

    # ------------------------------------------------------------------ truth
    def _height(self) -> float:
        w = self.world
        return w.deck_state()[2] - w.body.d_ - self.fsm.p.vehicle_height_offset_m

    def _distance(self) -> float:
        w = self.world
        d = w.deck_state()
        return math.hypot(w.body.n - d[0], w.body.e - d[1])

    def _unhealthy(self) -> bool:
        return bool(self.down) or not self.fsm.health.flight_ok or self.fsm.state.value in ("FAILSAFE", "ABORT")

    def _land_accepted_since(self, t_s: float) -> bool:
        """A land command the FSM accepted at or after sim time ``t_s`` (its result's stamp)."""
        return any(res.command == "land" and res.accepted and res.stamp_s - UNIX0_S >= t_s - 1e-6
                   for res in self._op_results.values())

    def step(self) -> None:
        super().step()
        t = self.world.t_s
        f, r, tr = self.fault, self.report, self.trace
        if not r.fired:
            # HOVER: at the hover point, before the land command (which must then wait for the fault to clear);
            # the landing states: the first time the FSM enters them after the land command
            ready = tr.hover_s is not None if f.in_state == "HOVER" else tr.land_s is not None
            if ready and self._armed_at is None and self.fsm.state.value == f.in_state:
                self._armed_at = t + f.delay_s
            if self._armed_at is not None and t >= self._armed_at:
                self._fire(t)
            return
        if self._restore_at is not None and t >= self._restore_at:
            self._restore_at = None
            self._restore()
        if self._single_at is not None and t >= self._single_at:
            self._single_at = None
            self.receivers["vehicle"].set_fix_mode("single")
        self._watch(t)

    def _watch(self, t: float) -> None:
        r = self.report
        h = self._height()
        if self._unhealthy():
            r.min_height_unhealthy_m = h if r.min_height_unhealthy_m is None else min(r.min_height_unhealthy_m, h)
        if h < r.safe_height_m:
            r.max_distance_low_m = max(r.max_distance_low_m, self._distance())
        elif r.back_safe_s is None and r.fault_s is not None:
            r.back_safe_s = t - r.fault_s
        s = self.fsm.state.value
        if not r.states or r.states[-1][1] != s:
            r.states.append((round(t, 2), s, self.fsm.reason))
            # FAILSAFE is the FSM's answer to a fault; a go-around (ABORT) retries the same land command by design
            if s == "FAILSAFE" and self._gave_up_s is None:
                self._gave_up_s = t
            elif s == "DESCENT" and self._gave_up_s is not None and not self._land_accepted_since(self._gave_up_s):
                r.landed_without_new_command = True
        if r.contact_outcome is None and r.fault_s is not None:
            after = [c for c in self.world.contacts if c.sim_time_s >= r.fault_s]
            if after:
                r.contact_outcome = after[0].outcome


def fly_fault(profile: dict[str, Any], fault: Fault, *, wind_mps: float = 4.0, sea_state: int = 3, seed: int = 3,
              watch_s: float = 25.0, timeout_s: float = 240.0) -> tuple[FaultReport, Any]:
    """Fly the scripted landing with ``fault``; then ``watch_s`` more seconds. (report, LandingResult)."""
    import json

    built = _validated(json.dumps(profile, sort_keys=True, default=str))
    wdir = wind_direction_deg(seed)
    ls = FaultLockstep(built, wind_mps=wind_mps, wind_from_deg=wdir, sea_state=sea_state, seed=seed,
                       deck_radius_m=1.5, timeout_s=timeout_s, fault=fault)
    res = ls.run(wind_mps=wind_mps, wind_from_deg=wdir, sea_state=sea_state, deck_radius_m=1.5)
    end = ls.world.t_s + watch_s
    while ls.world.t_s < end and ls.report.fired and ls.report.contact_outcome is None:
        ls.step()
    return ls.report, res


# ------------------------------------------------------------------------------------------------- the campaign
#: kill -9 of each service in each state; stalls (SIGSTOP) of 2/5/10 s; the vehicle's fix degrading mid-descent
CAMPAIGN: tuple[Fault, ...] = (
    *(Fault("kill", s, st) for s in SERVICES for st in ("HOVER", *LANDING_STATES)),
    *(Fault("stop", s, "DESCENT", down_s=d) for s in ("controller", "mavlink-gateway", "rtk-relay:platform")
      for d in (2.0, 5.0, 10.0)),
    Fault("rtk_degrade", "rtk-relay:hexa1", "DESCENT", down_s=3.0),
)
#: what every case must keep (README's fault table states them)
BACK_SAFE_WITHIN_S = 15.0  # back at or above the small cylinder's top, when the fault left it below
LOW_SINK_ALLOWANCE_M = 0.8  # below the small cylinder's top: how much lower than at the fault it may get (the
#                             autopilot flies its last setpoint for GUID_TIMEOUT, 1 s, at the 0.6 m/s push)


def violations(r: FaultReport) -> list[str]:
    """What a fault case did wrong (empty: safe)."""
    out = []
    top = r.safe_height_m
    if not r.fired:
        out.append("the fault never fired")
        return out
    if r.contact_outcome not in (None, "landed"):
        out.append(f"touchdown {r.contact_outcome}")
    if r.landed_without_new_command:
        out.append("the landing went on without a new land command")
    h0, low = r.height_at_fault_m, r.min_height_unhealthy_m
    if h0 is not None and low is not None:
        if h0 >= top and low < top - 0.05:
            out.append(f"below the small cylinder's top on unhealthy data ({low:.2f} m < {top:g} m)")
        if h0 < top and low < h0 - LOW_SINK_ALLOWANCE_M and r.contact_outcome is None:
            out.append(f"sank {h0 - low:.2f} m below the fault's height on unhealthy data")
    if h0 is not None and h0 < top and r.contact_outcome is None and (
            r.back_safe_s is None or r.back_safe_s > BACK_SAFE_WITHIN_S):
        out.append(f"not back at {top:g} m within {BACK_SAFE_WITHIN_S:g} s (back after {r.back_safe_s} s)")
    return out
