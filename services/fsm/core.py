"""The landing state machine: pure core (no I/O, no clock reads). ``LandingFsm(params).step(inputs, now) -> outputs``.

States (thesis sec 5.4.3 numbering in brackets) and what the controller is told (``FsmState``):

=========  ==================================================================================================
IDLE       on the deck / disarmed. Not engaged. ``takeoff`` starts TAKEOFF.
TAKEOFF    the autopilot takes off: set_mode GUIDED, arm, takeoff ``takeoff_alt_m`` above home, each waiting for its
           CommandResult (refused / no answer -> IDLE, disarm if armed, the reason reported). Not engaged (ArduPilot
           flies the takeoff). Once ``takeoff_handover_m`` above the deck -> HOVER.
HOVER [1]  engaged, filtered deck, reference ramps to ``hover_height_m``. Land flag set -> DESCENT.
           (HOVER, ABORT and FAILSAFE use the raw deck while below the small cylinder's top.)
DESCENT[2] reference lowered at ``descent_rate_mps`` (never faster than the autopilot's WPNAV_SPEED_DN once read)
           down to the small cylinder's top (never below it in DESCENT), filtered deck. ``outside_large_timeout_s``
           continuously outside the large cylinder -> go-around.
           ``inside_large_required_s`` continuously inside, at the small cylinder's top and inside its radius -> FINAL.
FINAL [3]  raw deck, reference lowered at ``final_descent_rate_mps`` to the hold height ``small_cylinder_bottom_m``
           and held. Leaving the small cylinder's radius -> back to DESCENT (a retry). Held at the hold height inside
           the radius for ``final_hold_s`` *and* land permission from the policy -> TOUCHDOWN.
TOUCHDOWN  [4] raw deck, ``touchdown`` set: the reference falls relative to the deck at the push rate, fixed at the
           push's start from the deck's heave (``policies.touchdown_rate_mps``: ``touchdown_descent_calm_mps`` on a
           calm deck, ``touchdown_descent_mps`` on a rough one).
           Contact (RTK height and closing speed, or the autopilot's on_ground) -> keep pushing down relative to the
           deck, in GUIDED, tracking the deck horizontally, until ArduPilot's land detector reports on_ground
           (EXTENDED_SYS_STATE; it needs 1 s at minimum throttle with a descent demanded), then a plain disarm ->
           LANDED. ArduCopter refuses a plain disarm before its detector has fired (it still thinks it flies), and
           a LAND switch would hold an earth-fixed position while the ship sails on. Last resort: no on_ground within
           ``land_detect_timeout_s`` (or the plain disarm refused) -> force_disarm, sent only while RTK still puts
           the vehicle on the deck; if RTK puts it clear of the deck before on_ground, the contact was a wrong
           guess (a bounce, the deck falling away) and the push goes on. Before contact: stale/unfixed data ->
           FAILSAFE (climb to the small cylinder's top, a new land command needed); leaving the deck radius, a
           hold/abort command or the timeout -> ABORT (climb). There *is* a way back (fix of "no way back").
LANDED     on the deck after a landing, disarmed. Not engaged. ``takeoff`` allowed again.
ABORT      go-around: climb at ``climb_rate_mps`` to the hover height, then HOVER (or FAILSAFE if data is unhealthy). If the land flag is still set, HOVER descends again.
FAILSAFE   stale deck/vehicle data, RTK fix worse than ``min_fix``, lost autopilot link or autopilot not GUIDED, a
           watched service not alive (liveliness: controller, gateway, the RTK relays, the estimator):
           never descend; reference = at least the small cylinder's top plus ``failsafe_heave_sigmas`` of the deck's
           heave (and at least the height on entry), raised at ``failsafe_climb_rate_mps``, held over the
           (predicted) deck. The land flag is cleared. Left only after everything has been healthy for
           ``failsafe_recover_s``, into HOVER; landing then needs a NEW land command.
=========  ==================================================================================================

Per-state timeouts (checked every tick, like PX4's PrecLand): TAKEOFF -> HOVER if airborne else IDLE; DESCENT, FINAL,
TOUCHDOWN -> go-around; ABORT -> HOVER anyway; contact without confirmed disarm -> LANDED with the reason. IDLE,
LANDED (on the ground, disarmed), HOVER (holding, waits for the operator) and FAILSAFE (holding safely, waits for
healthy data) are resting states without a timeout; the autopilot's own failsafes (battery, RC) remain in charge.
With the predictive policy a whole attempt has one too (``attempt_timeout_s``): not on the deck that long after its
land command -> HOVER, land flag cleared, "gave up: ..." (a rough sea where go-arounds and FINAL timeouts would
otherwise add up to minutes).

Rough seas (predictive policy, ``mean_hold``): over a deck heaving with a sigma of ``mean_hold_sigma_m`` or more,
FINAL holds ``mean_hold_clearance_sigmas`` sigmas + ``mean_hold_margin_m`` above the wave-filtered deck instead of
tracking the heave it cannot follow; the push from there descends at ``mean_push_rate_mps`` in the earth frame and
follows the deck only over its last ``mean_push_sync_height_m`` (``PredictivePermission.mean_push`` times it).
Only for a vehicle that cannot follow the heave: the landing is sized to the autopilot's WPNAV_ACCEL_Z as the gateway
read it (``vehicle_accel_from_autopilot``; ``vehicle_max_accel_mps2`` until then). Below ``mean_hold_below_accel_mps2``
(ArduPilot's default 1 m/s^2) the mean hold; deckland's vehicles (2.5) track the raw deck, and the quiescent window
never asks for more deck acceleration than the vehicle has.

Fixes of the thesis's defects (each tested in tests/test_fsm_core.py):

(a) stuck HOVER<->DESCENT loop (Fig 7.10): every back-transition of a landing attempt (go-around to ABORT, FINAL ->
    DESCENT, TOUCHDOWN -> ABORT, timeouts) counts as a retry. After ``max_retries`` of them the next failure gives up:
    HOVER with the land flag cleared and the reason; a new land command starts a new attempt.
(b) DESCENT jumping to TOUCHDOWN (Fig 6.16): TOUCHDOWN is entered only from FINAL, only after holding at the hold
    height inside the small cylinder for ``final_hold_s``; every state entry resets the state's timers and counters,
    and the permission policy is reset on entering FINAL.
(c)/(d) permission just before a surge / 20 s final descent: the push is fast on a heaving deck
    (``touchdown_descent_mps``, default 0.6 m/s relative to the deck, 3.3 s from 2 m; gentler on a calm one) and the
    "predictive" policy times it on the deck forecast, simulating the vehicle's vertical response.

Safety rules: the reference is never below the small cylinder's top while data is unhealthy (checked again on the
output of every tick), descending is decided from RTK only (the autopilot odometry, shifted into the RTK frame while
both are fresh, is used only for the height the FAILSAFE/ABORT logic holds), and the autopilot being disarmed in flight
ends in IDLE (not engaged).

Operator commands (each answered by a CommandResult, service "fsm"):
- ``takeoff``: IDLE/LANDED with healthy data and autopilot link; answered when the autopilot accepted the takeoff
  (or refused a step). ``land``: sets the land flag in HOVER; accepted and queued in TAKEOFF and ABORT (descends once
  in HOVER); a no-op in DESCENT/FINAL/TOUCHDOWN; refused on the ground, in FAILSAFE or with unhealthy data.
  A land command while the flag is already set (or while landing) is a no-op: only a land after the flag was
  cleared starts a new attempt (``attempt`` + 1, ``retries`` = 0). A command whose id was seen before is not
  executed again; its answer is repeated.
- ``abort``: accepted whenever airborne: ABORT, land flag cleared (not counted as a retry). During TAKEOFF before
  liftoff it cancels the takeoff (IDLE, disarm). ``hold``: clears the land flag (DESCENT/FINAL -> HOVER, TOUCHDOWN ->
  ABORT). ``disarm``: only in IDLE/LANDED, or in TAKEOFF while the autopilot reports on_ground; answered with the
  autopilot's result.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import msgspec
from deckland.shared.deck import within_deck
from deckland.shared.messages import (
    AutopilotAction,
    AutopilotCommand,
    AutopilotOdometry,
    AutopilotParams,
    AutopilotStatus,
    CommandResult,
    DeckState,
    FsmState,
    OperatorCommand,
    RtkSolution,
)
from deckland.shared.rtk import fix_at_least

from .params import FsmParams
from .policies import (
    PredictivePermission,
    ThesisPermission,
    deck_heave_sigma_m,
    make_policy,
    touchdown_rate_mps,
)

SERVICE = "fsm"


class State(StrEnum):
    IDLE = "IDLE"
    TAKEOFF = "TAKEOFF"
    HOVER = "HOVER"
    DESCENT = "DESCENT"
    FINAL = "FINAL"
    TOUCHDOWN = "TOUCHDOWN"
    LANDED = "LANDED"
    ABORT = "ABORT"
    FAILSAFE = "FAILSAFE"


ON_GROUND = frozenset({State.IDLE, State.LANDED})
#: exits common to several states, checked before the state's own tick (``LandingFsm._run_state``):
#: the autopilot disarmed in flight -> IDLE (not during TOUCHDOWN's contact)
DISARM_WATCHED = frozenset({State.HOVER, State.DESCENT, State.FINAL, State.TOUCHDOWN, State.ABORT, State.FAILSAFE})
#: unhealthy data, link or mode -> FAILSAFE
FLIGHT_WATCHED = frozenset({State.HOVER, State.DESCENT, State.FINAL})
#: lost link or not GUIDED, or a watched service dead -> FAILSAFE (not during TOUCHDOWN's contact)
LINK_WATCHED = frozenset({State.TOUCHDOWN, State.ABORT})
NEVER = -math.inf
TOUCHDOWN_REF_FLOOR_M = -0.5  # the TOUCHDOWN reference keeps falling a little below the deck: press on it
#: FsmState.reason starts with this when the vehicle cannot hold station (wind_limit_check)
WIND_LIMIT_REASON = "wind beyond the lean limit"
#: the states in which station keeping is watched (engaged, not on the deck)
STATION_WATCHED = frozenset({State.HOVER, State.DESCENT, State.FINAL, State.ABORT})
#: after a contact guess, RTK height above landed_height_m by more than this (and no on_ground): not on the deck
CONTACT_LOST_MARGIN_M = 0.3


@dataclass
class FsmInputs:
    """Everything one tick sees. ``*_recv_s`` are local receive times (same clock as ``now``)."""

    deck: DeckState | None = None
    deck_recv_s: float = NEVER
    vehicle: RtkSolution | None = None
    vehicle_recv_s: float = NEVER
    odometry: AutopilotOdometry | None = None
    odometry_recv_s: float = NEVER
    status: AutopilotStatus | None = None
    status_recv_s: float = NEVER
    commands: list[OperatorCommand] = field(default_factory=list)
    autopilot_results: list[CommandResult] = field(default_factory=list)
    #: liveliness of the services the landing needs besides this one (the controller, the gateway), by name;
    #: None: not watched (unit tests). A dead one makes the flight unhealthy: FAILSAFE, never descending.
    peers_alive: dict[str, bool] | None = None
    #: the autopilot's parameters as the gateway read them (ANGLE_MAX); None: not read yet
    autopilot_params: AutopilotParams | None = None


@dataclass(frozen=True)
class Transition:
    time_s: float
    from_state: State
    to_state: State
    reason: str


@dataclass
class FsmOutputs:
    state: FsmState
    autopilot_commands: list[AutopilotCommand] = field(default_factory=list)
    command_results: list[CommandResult] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    #: publish ``state`` now (:class:`PublishSchedule`: ``publish_rate_hz`` and at once on a transition)
    publish: bool = True


class PublishSchedule:
    """When FsmState goes out: on a fixed schedule at ``rate_hz`` and, in addition, on every transition.

    The schedule keeps the average rate exact although the loop rate is not a multiple of it; after a stall of more
    than one period it restarts from ``now`` (no burst). Pure: the time is the caller's ``now``."""

    def __init__(self) -> None:
        self.next_s = 0.0

    def due(self, now: float, rate_hz: float, transition: bool) -> bool:
        scheduled = now >= self.next_s
        if scheduled:
            period = 1.0 / rate_hz
            self.next_s = self.next_s + period if now - self.next_s < period else now + period
        return transition or scheduled


def _no_entry(from_state: State, now: float) -> None:
    return None


def _no_exit(now: float) -> None:
    return None


@dataclass(frozen=True)
class StateHandler:
    """One state's behaviour, as PX4's navigator modes: ``on_activation(from_state, now)`` on entry (after the
    state's timers were reset), ``on_active(now, dt, elapsed)`` every tick (decides the reference and the exits),
    ``on_inactivation(now)`` on leaving it."""

    on_active: Callable[[float, float, float], None]
    on_activation: Callable[[State, float], None] = _no_entry
    on_inactivation: Callable[[float], None] = _no_exit


@dataclass
class Health:
    deck_ok: bool = False
    vehicle_ok: bool = False
    link_ok: bool = False  # autopilot status fresh and connected
    guided: bool = False
    armed: bool | None = None  # None: unknown (no fresh status)
    on_ground: bool = False  # autopilot landed_state == on_ground (fresh)
    in_air: bool = False  # autopilot landed_state == in_air (fresh)
    peers_ok: bool = True  # every watched service is alive (liveliness; graph.watched)
    problems: list[str] = field(default_factory=list)

    @property
    def data_ok(self) -> bool:
        return self.deck_ok and self.vehicle_ok

    @property
    def flight_ok(self) -> bool:
        return self.data_ok and self.link_ok and self.guided and self.peers_ok

    def why(self) -> str:
        return "; ".join(self.problems) or "healthy"


@dataclass
class Geometry:
    horizontal_error_m: float | None = None  # from RTK (vehicle) and the deck estimate
    height_m: float | None = None  # height above the deck from RTK (descending decisions)
    height_filtered_m: float | None = None  # height above the wave-filtered deck (what DESCENT tracks)
    safety_height_m: float | None = None  # RTK, else autopilot odometry shifted into the RTK frame
    closing_mps: float | None = None  # vehicle down velocity minus deck down velocity (positive = approaching)


@dataclass
class _Pending:
    cmd: AutopilotCommand
    sent_s: float
    purpose: str  # takeoff | contact_disarm | operator_disarm | cleanup_disarm
    op_id: str = ""


class LandingFsm:
    """The landing state machine. See the module docstring for states, rules and commands."""

    def __init__(self, params: FsmParams | None = None, id_prefix: str = "fsm") -> None:
        self.p = params or FsmParams()
        self.id_prefix = id_prefix
        self.policy: ThesisPermission | PredictivePermission = make_policy(self.p)
        #: the vehicle's vertical acceleration limit the landing is sized to (the autopilot's WPNAV_ACCEL_Z when read)
        self.vehicle_accel_mps2 = self.p.vehicle_max_accel_mps2
        self._ap_accel_mps2: float | None = None  # WPNAV_ACCEL_Z as the gateway read it
        #: DESCENT's (and the climbs' downward) reference rate: descent_rate_mps, never faster than the autopilot's
        #: WPNAV_SPEED_DN once read (ArduCopter clips GUIDED descents to it: a faster reference runs away below)
        self.descent_rate_mps = self.p.descent_rate_mps
        self._ap_speed_dn_mps: float | None = None  # WPNAV_SPEED_DN as the gateway read it
        self.state = State.IDLE
        self.reason = "start"
        self.land_requested = False
        self.permission = False
        self.retries = 0
        self.attempt = 0
        self.transitions: list[Transition] = []  # all of them, for tests and logs (bounded)
        self._entered_s: float | None = None
        self._last_now: float | None = None
        self._ref_m = 0.0
        self._rate_mps = 0.0
        self._engaged = False
        self._filtered = True
        self._touchdown = False
        self._t: dict[str, float] = {}  # per-state timers, reset on entry
        self._target_m = 0.0  # FAILSAFE hold height (set on entry)
        self._hold_m = self.p.small_cylinder_bottom_m  # FINAL hold height (set on entry: rough_hold_height_m)
        self._mean_hold = False  # FINAL holds over the filtered deck (set on entry: mean_hold)
        self._attempt_s: float | None = None  # when the current attempt's land command came (attempt_timeout_s)
        self.wind_limited = False  # wind_limit_check: the vehicle cannot hold station (land refused)
        self._wind_why = ""  # its reason (published as FsmState.reason while wind_limited, airborne)
        self._station_s = 0.0  # time at the lean limit beyond station_error_m, not closing in
        self._station_ok_s = 0.0  # time holding station again (clears wind_limited)
        self._station_err: tuple[float, float] | None = None  # (time, error) ~1 s ago, for the error's trend
        self.lean_rad = 0.0
        self._cmd_seq = 0
        self._pending: dict[str, _Pending] = {}
        self._seen: dict[str, CommandResult | None] = {}  # operator command id -> its answer (None: pending)
        self._takeoff_steps: list[AutopilotCommand] = []
        self._takeoff_op = ""  # operator command id answered when the takeoff is accepted
        self._takeoff_accepted = False
        self._takeoff_accepted_s = 0.0
        self._takeoff_confirmed = False
        self._armed_by_us = False
        self._contact_s: float | None = None
        self._odo_offset_down_m: float | None = None
        self._last_height: tuple[float, float] | None = None  # (time, height) for a closing-speed fallback
        self._deck_seen: DeckState | None = None  # the fresh deck estimate of this tick (None: not healthy)
        self._deck_last_good: DeckState | None = None  # the last healthy one (how much the deck heaves, once lost)
        self._out_cmds: list[AutopilotCommand] = []
        self._out_results: list[CommandResult] = []
        self._out_transitions: list[Transition] = []
        self.health = Health()
        self.geo = Geometry()
        self.large_radius_m = self.small_radius_m = 0.0
        self._apply_geometry()
        self._schedule = PublishSchedule()
        self._handlers = self._make_handlers()

    # ------------------------------------------------------------------ parameters
    def set_params(self, params: FsmParams) -> None:
        """Apply new parameters (live); a policy change takes effect at once (the new policy starts fresh)."""
        old = self.p.permission_policy
        self.p = params
        self._apply_geometry()
        if params.permission_policy != old:
            self.policy = make_policy(params)
        self._size_to_vehicle(None, force=True)

    def _size_to_vehicle(self, ap: AutopilotParams | None, *, force: bool = False) -> None:
        """The policy's vehicle model takes the autopilot's WPNAV_ACCEL_Z once read (vehicle_accel_from_autopilot);
        the descents its WPNAV_SPEED_DN (never faster)."""
        if ap is not None and ap.wpnav_accel_z_mps2 is not None and ap.wpnav_accel_z_mps2 > 0.0:
            self._ap_accel_mps2 = ap.wpnav_accel_z_mps2
        if ap is not None and ap.wpnav_speed_dn_mps is not None and ap.wpnav_speed_dn_mps > 0.0:
            self._ap_speed_dn_mps = ap.wpnav_speed_dn_mps
        p = self.p
        dn = self._ap_speed_dn_mps
        self.descent_rate_mps = min(p.descent_rate_mps, dn) if dn is not None else p.descent_rate_mps
        accel = (self._ap_accel_mps2 if p.vehicle_accel_from_autopilot and self._ap_accel_mps2 is not None
                 else p.vehicle_max_accel_mps2)
        if accel == self.vehicle_accel_mps2 and not force:
            return
        self.vehicle_accel_mps2 = accel
        self.policy.set_params(msgspec.structs.replace(p, vehicle_max_accel_mps2=accel)
                               if accel != p.vehicle_max_accel_mps2 else p)

    def _apply_geometry(self) -> None:
        """The cylinders follow the deck: each radius is its parameter clamped to ``deck_radius_m`` (never wider than
        the deck; the defaults, all 1.5 m, are the thesis's platform)."""
        p = self.p
        self.large_radius_m = within_deck(p.large_cylinder_radius_m, p.deck_radius_m)
        self.small_radius_m = within_deck(p.small_cylinder_radius_m, p.deck_radius_m)

    # ------------------------------------------------------------------ helpers
    def _go(self, state: State, reason: str, now: float) -> None:
        """Leave the current state (its ``on_inactivation``), enter ``state`` (timers reset, its ``on_activation``)."""
        old = self.state
        tr = Transition(now, old, state, reason)
        self.transitions.append(tr)
        if len(self.transitions) > 1000:
            del self.transitions[:500]
        self._out_transitions.append(tr)
        self._handlers[old].on_inactivation(now)
        self.state, self.reason, self._entered_s = state, reason, now
        self._t = {}  # fix (b): timers and counters of the new state start from zero
        self._handlers[state].on_activation(old, now)

    def _fail(self, reason: str, now: float, back_to: State = State.ABORT) -> None:
        """A failed landing step: go around (counted), or give up after max_retries (fix (a))."""
        if back_to == State.ABORT and self.p.go_around_state == "HOVER":
            back_to = State.HOVER  # the thesis's go-around: straight back to State 1
        if not self.p.unbounded_retries and self.retries >= self.p.max_retries:
            self.land_requested = False
            self._go(State.HOVER, f"gave up after {self.retries} go-arounds: {reason}; land again to retry", now)
        else:
            self.retries += 1
            self._go(back_to, f"go-around {self.retries}/{self.p.max_retries}: {reason}", now)

    def _timer(self, name: str, cond: bool, dt: float) -> float:
        """Continuous time ``cond`` has held in this state (reset to 0 when it does not hold)."""
        v = self._t.get(name, 0.0) + dt if cond else 0.0
        self._t[name] = v
        return v

    def _ramp(self, target: float, dt: float, down_mps: float, up_mps: float) -> None:
        """Move the height reference toward ``target``; the published rate is positive down."""
        if self._ref_m > target:
            self._ref_m = max(target, self._ref_m - down_mps * dt)
            self._rate_mps = down_mps if self._ref_m > target else 0.0
        elif self._ref_m < target:
            self._ref_m = min(target, self._ref_m + up_mps * dt)
            self._rate_mps = -up_mps if self._ref_m < target else 0.0
        else:
            self._rate_mps = 0.0

    def _send(self, action: AutopilotAction, now: float, purpose: str, op_id: str = "", **kw: Any) -> AutopilotCommand:
        self._cmd_seq += 1
        cmd = AutopilotCommand(stamp_s=now, sample_time_s=now, id=f"{self.id_prefix}-{self._cmd_seq}",
                               action=action, source="fsm", **kw)
        self._pending[cmd.id] = _Pending(cmd, now, purpose, op_id)
        self._out_cmds.append(cmd)
        return cmd

    def _answer(self, op_id: str, command: str, accepted: bool, reason: str, now: float) -> None:
        res = CommandResult(stamp_s=now, sample_time_s=now, id=op_id, command=command, accepted=accepted,
                            service=SERVICE, result=0 if accepted else 4, reason=reason)
        self._seen[op_id] = res
        self._out_results.append(res)

    # ------------------------------------------------------------------ perception
    def _assess(self, inp: FsmInputs, now: float) -> None:
        p = self.p
        hl = Health()
        deck, veh = inp.deck, inp.vehicle
        if deck is None:
            hl.problems.append("no deck estimate")
        elif now - inp.deck_recv_s > p.deck_timeout_s:
            hl.problems.append(f"deck estimate stale ({now - inp.deck_recv_s:.1f} s)")
        elif not deck.valid:
            hl.problems.append("deck estimate not valid")
        elif deck.rtk_age_s > p.deck_max_rtk_age_s:
            hl.problems.append(f"deck RTK {deck.rtk_age_s:.1f} s old (link?)")
        elif not fix_at_least(deck.rtk_fix, p.min_fix):
            hl.problems.append(f"deck RTK {deck.rtk_fix} (need {p.min_fix})")
        else:
            hl.deck_ok = True
        veh_fresh = veh is not None and now - inp.vehicle_recv_s <= p.vehicle_timeout_s
        if veh is None:
            hl.problems.append("no vehicle RTK")
        elif not veh_fresh:
            hl.problems.append(f"vehicle RTK stale ({now - inp.vehicle_recv_s:.1f} s)")
        elif not fix_at_least(veh.fix, p.min_fix):
            hl.problems.append(f"vehicle RTK {veh.fix} (need {p.min_fix})")
        else:
            hl.vehicle_ok = True
        st = inp.status
        if st is None:
            hl.problems.append("no autopilot status")
        elif now - inp.status_recv_s > p.status_timeout_s:
            hl.problems.append(f"autopilot status stale ({now - inp.status_recv_s:.1f} s)")
        elif not st.connected or st.heartbeat_age_s > p.status_timeout_s:
            hl.problems.append("autopilot link lost")
        else:
            hl.link_ok = True
            hl.armed = st.armed
            hl.on_ground = st.landed_state == "on_ground"
            hl.in_air = st.landed_state == "in_air"
            hl.guided = st.mode == "GUIDED"
            if not hl.guided and self.state not in ON_GROUND:
                hl.problems.append(f"autopilot in {st.mode}, not GUIDED")
        for name, alive in (inp.peers_alive or {}).items():
            if not alive:
                hl.peers_ok = False
                hl.problems.append(f"{name} not alive")
        self.health = hl

        # geometry (NED about the RTK origin)
        g = Geometry()
        odo_fresh = inp.odometry is not None and now - inp.odometry_recv_s <= p.vehicle_timeout_s
        if deck is not None:
            if veh_fresh:
                assert veh is not None
                lag = max(-0.5, min(0.5, veh.sample_time_s - deck.sample_time_s))  # deck at the vehicle's epoch
                dn = deck.north_m + deck.vn_mps * lag - veh.north_m
                de = deck.east_m + deck.ve_mps * lag - veh.east_m
                g.horizontal_error_m = math.hypot(dn, de)
                g.height_m = deck.down_m + deck.vd_mps * lag - veh.down_m - p.vehicle_height_offset_m
                g.height_filtered_m = deck.down_filtered_m - veh.down_m - p.vehicle_height_offset_m
                g.safety_height_m = g.height_m
                if veh.has_velocity:
                    g.closing_mps = veh.vd_mps - deck.vd_mps
                if odo_fresh:
                    assert inp.odometry is not None
                    self._odo_offset_down_m = veh.down_m - inp.odometry.down_m
            elif odo_fresh and self._odo_offset_down_m is not None:
                assert inp.odometry is not None
                g.safety_height_m = (deck.down_m - (inp.odometry.down_m + self._odo_offset_down_m)
                                     - p.vehicle_height_offset_m)
                g.closing_mps = inp.odometry.vd_mps - deck.vd_mps
        if g.height_m is not None and g.closing_mps is None:
            if self._last_height is not None and now > self._last_height[0]:
                g.closing_mps = -(g.height_m - self._last_height[1]) / (now - self._last_height[0])
            self._last_height = (now, g.height_m)
        self.geo = g

    def _in_large(self) -> bool:
        e = self.geo.horizontal_error_m
        return e is not None and e <= self.large_radius_m

    def _in_small_radius(self) -> bool:
        e = self.geo.horizontal_error_m
        return e is not None and e <= self.small_radius_m

    # ------------------------------------------------------------------ autopilot results
    def _handle_results(self, inp: FsmInputs, now: float) -> None:
        results = [(r.id, r.accepted, r.reason or f"MAV_RESULT {r.result}") for r in inp.autopilot_results]
        for pid, waiting in list(self._pending.items()):
            if now - waiting.sent_s > self.p.autopilot_command_timeout_s:
                results.append((pid, False, f"no answer from the autopilot in {self.p.autopilot_command_timeout_s:g} s"))
        for rid, accepted, reason in results:
            pend: _Pending | None = self._pending.pop(rid, None)
            if pend is None:
                continue  # not ours, or answered already
            action = pend.cmd.action
            if pend.purpose == "takeoff":
                self._on_takeoff_result(pend, accepted, reason, now)
            elif pend.purpose == "contact_disarm":
                if accepted:
                    self._go(State.LANDED, f"contact, {action} accepted", now)
                elif self.state == State.TOUCHDOWN:
                    # refused: TOUCHDOWN's last resort (force, while RTK says on the deck) after land_detect_timeout_s
                    self._t[f"{action}_refused"] = now
                    self.reason = f"{action} refused by the autopilot ({reason}): waiting for its land detector"
            elif pend.purpose == "operator_disarm":
                self._answer(pend.op_id, "disarm", accepted, "disarmed" if accepted else f"autopilot: {reason}", now)

    def _on_takeoff_result(self, pend: _Pending, accepted: bool, reason: str, now: float) -> None:
        if self.state != State.TAKEOFF:
            return
        action = pend.cmd.action
        if not accepted:
            self._abandon_takeoff(f"takeoff failed: {action} refused: {reason}", now)
            return
        if action == "arm":
            self._armed_by_us = True
        if action == "takeoff":
            self._takeoff_accepted = True
            self._takeoff_accepted_s = now
            if self._takeoff_op:
                self._answer(self._takeoff_op, "takeoff", True, f"taking off to {self.p.takeoff_alt_m:g} m", now)
                self._takeoff_op = ""
        elif self._takeoff_steps:
            nxt = self._takeoff_steps.pop(0)
            self._send(nxt.action, now, "takeoff", mode=nxt.mode, altitude_m=nxt.altitude_m)

    def _abandon_takeoff(self, reason: str, now: float) -> None:
        if self._takeoff_op:
            self._answer(self._takeoff_op, "takeoff", False, reason, now)
            self._takeoff_op = ""
        for pid in [k for k, v in self._pending.items() if v.purpose == "takeoff"]:
            del self._pending[pid]
        self._takeoff_steps = []
        if self._armed_by_us or self.health.armed:
            self._send("disarm", now, "cleanup_disarm")
        self.land_requested = False
        self._go(State.IDLE, reason, now)

    # ------------------------------------------------------------------ operator commands
    def _handle_command(self, cmd: OperatorCommand, now: float) -> None:
        s, hl = self.state, self.health
        name = cmd.command

        def answer(ok: bool, why: str) -> None:
            self._answer(cmd.id, name, ok, why, now)

        if name == "takeoff":
            if s not in ON_GROUND:
                return answer(False, f"not on the ground ({s.value})")
            if not hl.data_ok or not hl.link_ok or not hl.peers_ok:
                return answer(False, f"unhealthy: {hl.why()}")
            self._takeoff_op = cmd.id
            self._takeoff_accepted = False
            self._takeoff_confirmed = False
            self._armed_by_us = False
            self.land_requested = False
            steps = [AutopilotCommand(stamp_s=now, sample_time_s=now, id="", action="arm"),
                     AutopilotCommand(stamp_s=now, sample_time_s=now, id="", action="takeoff",
                                      altitude_m=self.p.takeoff_alt_m)]
            self._takeoff_steps = steps
            self._go(State.TAKEOFF, f"operator takeoff ({cmd.source})", now)
            self._send("set_mode", now, "takeoff", mode="GUIDED")
            return None
        if name == "land":
            if s in ON_GROUND:
                return answer(False, f"on the ground ({s.value}): take off first")
            if s == State.FAILSAFE:
                return answer(False, f"FAILSAFE ({hl.why()}): land again once in HOVER")
            if s in (State.DESCENT, State.FINAL, State.TOUCHDOWN) or self.land_requested:
                # not a new attempt: a repeated land must not reset the go-around count (fix (a))
                return answer(True, f"already landing ({s.value}, attempt {self.attempt}, retries {self.retries})")
            if not hl.data_ok or not hl.peers_ok:
                return answer(False, f"unhealthy: {hl.why()}")
            if self.wind_limited:
                return answer(False, self._wind_why)
            self.land_requested = True
            self.attempt += 1
            self.retries = 0
            self._attempt_s = now
            if s == State.HOVER:
                return answer(True, f"landing attempt {self.attempt}")
            return answer(True, f"landing attempt {self.attempt} queued until HOVER ({s.value})")
        if name == "abort":
            if s in ON_GROUND:
                return answer(False, f"not airborne ({s.value})")
            self.land_requested = False
            if s == State.TAKEOFF and not self._takeoff_accepted:
                self._abandon_takeoff(f"operator abort ({cmd.source}): takeoff cancelled", now)
                return answer(True, "takeoff cancelled")
            if s == State.TOUCHDOWN and self._contact_s is not None:
                return answer(False, "on the deck (contact): disarming")
            if s == State.FAILSAFE:
                return answer(True, "in FAILSAFE: holding above the small cylinder, land flag cleared")
            if s != State.ABORT:
                self._go(State.ABORT, f"operator abort ({cmd.source})", now)
            return answer(True, "aborting: climbing to the hover height")
        if name == "hold":
            was = self.land_requested
            self.land_requested = False
            if s in (State.DESCENT, State.FINAL):
                self._go(State.HOVER, f"land flag off ({cmd.source})", now)
            elif s == State.TOUCHDOWN and self._contact_s is None:
                self._go(State.ABORT, f"land flag off during touchdown ({cmd.source})", now)
            return answer(True, "land flag cleared" if was else "no land request")
        if name == "disarm":
            on_ground_takeoff = s == State.TAKEOFF and hl.on_ground
            if s not in ON_GROUND and not on_ground_takeoff:
                return answer(False, f"airborne ({s.value}): disarm only on the ground")
            if on_ground_takeoff:
                if self._takeoff_op:
                    self._answer(self._takeoff_op, "takeoff", False, "cancelled by disarm", now)
                    self._takeoff_op = ""
                for pid in [k for k, v in self._pending.items() if v.purpose == "takeoff"]:
                    del self._pending[pid]
                self._takeoff_steps = []
                self._go(State.IDLE, f"operator disarm ({cmd.source}) during takeoff on the ground", now)
            self._send("disarm", now, "operator_disarm", op_id=cmd.id)
            return None  # answered with the autopilot's result
        return answer(False, f"unknown command {name!r}")

    # ------------------------------------------------------------------ the tick
    def step(self, inputs: FsmInputs, now: float) -> FsmOutputs:
        """Advance the machine to ``now`` (seconds, same clock as the receive times in ``inputs``)."""
        self._out_cmds, self._out_results, self._out_transitions = [], [], []
        if self._entered_s is None:
            self._entered_s = now
        dt = 0.0 if self._last_now is None else max(0.0, min(0.5, now - self._last_now))
        self._last_now = now
        self._assess(inputs, now)
        self._handle_results(inputs, now)
        for cmd in inputs.commands:
            if cmd.id in self._seen:
                # a resent command (same id) is not executed twice: answered again, or later if still pending
                prev = self._seen[cmd.id]
                if prev is not None:
                    self._out_results.append(prev)
                continue
            self._seen[cmd.id] = None
            while len(self._seen) > 200:
                self._seen.pop(next(iter(self._seen)))
            self._handle_command(cmd, now)
        self._station_keeping(inputs, now, dt)
        self._size_to_vehicle(inputs.autopilot_params)
        deck_fresh = inputs.deck if self.health.deck_ok else None
        self._deck_seen = deck_fresh
        if deck_fresh is not None:
            self._deck_last_good = deck_fresh
        if isinstance(self.policy, PredictivePermission):
            g = self.geo
            veh_vd = (g.closing_mps + deck_fresh.vd_mps) if (deck_fresh is not None and g.closing_mps is not None) \
                else None
            if self.state == State.FINAL and self._mean_push_on() and g.height_m is not None:
                policy_ok, self.policy.detail = self.policy.mean_push(deck_fresh, now, g.height_m, self._vehicle_vd(),
                                                                      started=False)
            else:
                policy_ok = self.policy.step(deck_fresh, now, height_m=g.height_m, vehicle_vd_mps=veh_vd,
                                             hold_m=self._push_start_height())
        else:
            policy_ok = self.policy.step(deck_fresh, now)
        self.permission = True if self.state == State.TOUCHDOWN else policy_ok
        # a transition inside a tick runs the new state once more (dt = 0), so that the published reference
        # always belongs to the published state
        for i in range(4):
            before = len(self._out_transitions)
            self._run_state(now, dt if i == 0 else 0.0)
            if len(self._out_transitions) == before:
                break
        self._enforce_safety()
        publish = self._schedule.due(now, self.p.publish_rate_hz, bool(self._out_transitions))
        return FsmOutputs(state=self._message(inputs, now), autopilot_commands=self._out_cmds,
                          command_results=self._out_results, transitions=self._out_transitions, publish=publish)

    def _station_keeping(self, inp: FsmInputs, now: float, dt: float) -> None:
        """wind_limit_check: the vehicle leans at ``lean_limit_fraction`` of ANGLE_MAX or more while its horizontal
        error is above ``station_error_m`` and not shrinking, for ``station_keeping_timeout_s``: it cannot hold
        station (wind plus the ship's speed beyond what its lean limit holds). The land flag is cleared (DESCENT and
        FINAL go to HOVER, not counted as a go-around), land commands are refused with the reason, and the reason
        starts with :data:`WIND_LIMIT_REASON`. Cleared after holding station again for twice the timeout. Only with
        the predictive policy (as every rough-sea rule: the thesis-2019 profile keeps the 2019 behaviour)."""
        p, g = self.p, self.geo
        o = inp.odometry
        if o is None or now - inp.odometry_recv_s > p.vehicle_timeout_s:
            return
        self.lean_rad = math.acos(max(-1.0, min(1.0, math.cos(o.roll_rad) * math.cos(o.pitch_rad))))
        if not p.wind_limit_check or p.permission_policy != "predictive":
            return  # a rule of deckland's predictive landing: the thesis's 2019 system has none
        ap = inp.autopilot_params
        limit_deg = ap.angle_max_deg if ap is not None and ap.angle_max_deg else p.lean_limit_default_deg
        e = g.horizontal_error_m
        if self.state not in STATION_WATCHED or e is None:
            self._station_s, self._station_err = 0.0, None
            return
        prev = self._station_err
        if prev is None or now - prev[0] >= 1.0:
            self._station_err = (now, e)
        growing = prev is None or e >= prev[1] - 0.05 * max(now - prev[0], 0.0)  # not closing in at 5 cm/s
        at_limit = math.degrees(self.lean_rad) >= p.lean_limit_fraction * limit_deg
        if at_limit and e > p.station_error_m and growing:
            self._station_s += dt
            self._station_ok_s = 0.0
        else:
            self._station_s = 0.0
            if e <= p.station_error_m:
                self._station_ok_s += dt
        if self.wind_limited and self._station_ok_s >= 2.0 * p.station_keeping_timeout_s:
            self.wind_limited = False
        if self._station_s >= p.station_keeping_timeout_s and not self.wind_limited:
            self.wind_limited = True
            why = self._wind_why = (f"{WIND_LIMIT_REASON}: leaning {math.degrees(self.lean_rad):.0f} deg (ANGLE_MAX {limit_deg:g}) "
                   f"for {self._station_s:.1f} s and still {e:.1f} m off the deck, not closing in: landing refused")
            self.land_requested = False
            if self.state in (State.DESCENT, State.FINAL):
                self._go(State.HOVER, why, now)
            else:
                self.reason = why

    # ------------------------------------------------------------------ per-state handlers
    def _make_handlers(self) -> dict[State, StateHandler]:
        ground = StateHandler(self._active_ground)
        return {
            State.IDLE: ground,
            State.LANDED: ground,
            State.TAKEOFF: StateHandler(self._active_takeoff),
            State.HOVER: StateHandler(self._active_hover, on_activation=self._activate_hover),
            State.DESCENT: StateHandler(self._active_descent),
            State.FINAL: StateHandler(self._active_final, on_activation=self._activate_final),
            State.TOUCHDOWN: StateHandler(self._active_touchdown, on_inactivation=self._inactivate_touchdown),
            State.ABORT: StateHandler(self._active_abort, on_activation=self._activate_abort),
            State.FAILSAFE: StateHandler(self._active_failsafe, on_activation=self._activate_failsafe),
        }

    def _run_state(self, now: float, dt: float) -> None:
        """One tick of the current state: the exits common to the airborne states, then its ``on_active``."""
        hl = self.health
        s = self.state
        contact = s == State.TOUCHDOWN and self._contact_s is not None  # on the deck: disarming, no way back
        if s in DISARM_WATCHED and hl.link_ok and hl.armed is False and not contact:
            self._go(State.IDLE, "autopilot disarmed", now)
        elif s in FLIGHT_WATCHED and not hl.flight_ok:
            self._go(State.FAILSAFE, hl.why(), now)
        elif s in LINK_WATCHED and (not hl.link_ok or not hl.guided or not hl.peers_ok) and not contact:
            self._go(State.FAILSAFE, hl.why(), now)
        elif self._attempt_expired(now):
            self.land_requested = False
            self._go(State.HOVER, f"gave up: not landed {self.p.attempt_timeout_s:g} s after the land command "
                                  f"({self.retries} go-arounds, last: {self.reason}); land again to retry", now)
        elapsed = now - (self._entered_s if self._entered_s is not None else now)
        self._handlers[self.state].on_active(now, dt, elapsed)

    def _attempt_expired(self, now: float) -> bool:
        """attempt_timeout_s (predictive policy): the land command's attempt is still in the air after it (and not
        pushing)."""
        p = self.p
        if (not p.attempt_timeout_s or p.permission_policy != "predictive" or not self.land_requested
                or self._attempt_s is None or now - self._attempt_s <= p.attempt_timeout_s):
            return False
        # a push under way is not broken off (it has its own window go-around and timeout): the next state is
        return self.state in (State.HOVER, State.DESCENT, State.FINAL, State.ABORT)

    def _airborne(self) -> bool:
        """Common to the engaged states; True when the wave-filtered deck may be tracked: HOVER, ABORT and FAILSAFE
        track it only at or above the small cylinder's top (lower, the filter's lag, about 1.2 s, would let a rising
        deck close in on the vehicle)."""
        self._engaged = True
        self._touchdown = False
        sh = self.geo.safety_height_m
        return sh is None or sh >= self.p.small_cylinder_top_m

    # IDLE, LANDED
    def _active_ground(self, now: float, dt: float, elapsed: float) -> None:
        p, hl, g = self.p, self.health, self.geo
        self._engaged, self._touchdown, self._filtered = False, False, True
        self._ref_m = g.safety_height_m if g.safety_height_m is not None else 0.0
        self._rate_mps = 0.0
        # a restart in flight: the autopilot says it flies (armed, in the air), or the vehicle is well above the deck
        if self.state == State.IDLE and hl.link_ok and hl.armed and not hl.on_ground and (
                hl.in_air or g.safety_height_m is not None and g.safety_height_m > p.takeoff_handover_m):
            self._go(State.FAILSAFE, "airborne while IDLE (service restarted in flight?): holding", now)

    # TAKEOFF
    def _active_takeoff(self, now: float, dt: float, elapsed: float) -> None:
        p, hl, g = self.p, self.health, self.geo
        self._engaged, self._touchdown, self._filtered = False, False, True
        self._ref_m = g.safety_height_m if g.safety_height_m is not None else 0.0
        self._rate_mps = 0.0
        if self._takeoff_accepted and not self._takeoff_confirmed:
            # the status (2-10 Hz) lags the command results: wait for it to show GUIDED and armed
            if hl.link_ok and hl.guided and hl.armed:
                self._takeoff_confirmed = True
            elif now - self._takeoff_accepted_s > p.autopilot_command_timeout_s:
                why = f"autopilot status did not confirm GUIDED and armed ({hl.why()})"
                if hl.link_ok and hl.armed and not hl.on_ground:
                    self._go(State.FAILSAFE, f"during takeoff: {why}", now)
                else:
                    self._abandon_takeoff(f"takeoff failed: {why}", now)
                return
        if self._takeoff_confirmed:
            if not hl.link_ok or not hl.guided:
                self._go(State.FAILSAFE, f"during takeoff: {hl.why()}", now)
            elif g.safety_height_m is not None and g.safety_height_m >= p.takeoff_handover_m:
                if hl.data_ok:
                    self._go(State.HOVER, f"takeoff handover at {g.safety_height_m:.1f} m", now)
                else:
                    self._go(State.FAILSAFE, f"takeoff handover with unhealthy data: {hl.why()}", now)
        if self.state == State.TAKEOFF and elapsed > p.takeoff_timeout_s:
            airborne = (g.safety_height_m is not None and g.safety_height_m > p.landed_height_m + 0.5) or (
                hl.link_ok and hl.armed and not hl.on_ground and self._takeoff_accepted)
            if airborne:
                self._go(State.HOVER if hl.flight_ok else State.FAILSAFE,
                         f"takeoff timeout ({p.takeoff_timeout_s:g} s): controller takes over", now)
            else:
                self._abandon_takeoff(f"takeoff timeout ({p.takeoff_timeout_s:g} s) on the ground", now)

    # HOVER [1]
    def _activate_hover(self, from_state: State, now: float) -> None:
        if from_state == State.TAKEOFF:
            h = self.geo.safety_height_m
            self._ref_m = h if h is not None else self.p.takeoff_handover_m

    def _active_hover(self, now: float, dt: float, elapsed: float) -> None:
        p = self.p
        self._filtered = self._airborne()
        self._ramp(p.hover_height_m, dt, self.descent_rate_mps, p.climb_rate_mps)
        if self.land_requested:
            self._go(State.DESCENT, f"land requested (attempt {self.attempt}, retries {self.retries})", now)

    # DESCENT [2]
    def _braked_descent_rate(self) -> float:
        """DESCENT's rate, braked at ``descent_brake_mps2`` to FINAL's as the reference nears the small cylinder's
        top: a vehicle still coming down at 1.5 m/s when FINAL starts sinks a metre further if a fault strikes
        then (its stopping distance, and GUID_TIMEOUT on its last setpoint when the gateway is gone)."""
        p = self.p
        if p.descent_brake_mps2 <= 0.0:
            return self.descent_rate_mps
        left = max(0.0, self._ref_m - p.small_cylinder_top_m)
        return min(self.descent_rate_mps, max(p.final_descent_rate_mps, math.sqrt(2.0 * p.descent_brake_mps2 * left)))

    def _active_descent(self, now: float, dt: float, elapsed: float) -> None:
        p, g = self.p, self.geo
        self._airborne()
        self._filtered = True
        # the height it tracks: above the wave-filtered deck (the raw one heaves under it)
        hf = g.height_filtered_m if g.height_filtered_m is not None else g.height_m
        self._ramp(p.small_cylinder_top_m, dt, self._braked_descent_rate(), p.climb_rate_mps)
        inside = self._in_large()
        outside_s = self._timer("outside", not inside, dt)
        inside_s = self._timer("inside", inside, dt)
        if outside_s >= p.outside_large_timeout_s:
            self._fail(f"outside the large cylinder for {p.outside_large_timeout_s:g} s "
                       f"(error {g.horizontal_error_m or math.nan:.1f} m > {self.large_radius_m:g} m)", now)
        elif (hf is not None and hf <= p.small_cylinder_top_m + p.cylinder_height_tolerance_m
              and inside_s >= p.inside_large_required_s and self._in_small_radius()):
            self._go(State.FINAL, f"at the small cylinder's top ({hf:.1f} m above the filtered deck), "
                                  f"inside for {inside_s:.1f} s", now)
        elif elapsed > p.descent_timeout_s:
            self._fail(f"DESCENT timeout ({p.descent_timeout_s:g} s)", now)

    # FINAL [3]
    def final_hold_height_m(self, deck: DeckState | None) -> float:
        """FINAL's hold height: ``small_cylinder_bottom_m``, or with ``rough_hold_height_m`` set (predictive policy)
        lower over a rough deck: interpolated in the deck's heave sigma from ``small_cylinder_bottom_m`` at
        ``calm_heave_sigma_m`` to ``rough_hold_height_m`` at ``rough_heave_sigma_m`` (a shorter push, which the
        forecast times better)."""
        p = self.p
        if not p.rough_hold_height_m or p.permission_policy != "predictive":
            return p.small_cylinder_bottom_m
        sigma = deck_heave_sigma_m(deck)
        if sigma is None or sigma >= p.rough_heave_sigma_m:
            return p.rough_hold_height_m
        if sigma <= p.calm_heave_sigma_m:
            return p.small_cylinder_bottom_m
        f = (sigma - p.calm_heave_sigma_m) / (p.rough_heave_sigma_m - p.calm_heave_sigma_m)
        return p.small_cylinder_bottom_m + f * (p.rough_hold_height_m - p.small_cylinder_bottom_m)

    def mean_hold_height_m(self, deck: DeckState | None) -> float | None:
        """With ``mean_hold`` (predictive policy) over a deck heaving with sigma >= ``mean_hold_sigma_m``: FINAL's hold
        height above the wave-filtered deck, ``mean_hold_clearance_sigmas`` sigmas + ``mean_hold_margin_m``, within
        [:meth:`final_hold_height_m`, ``mean_hold_max_m``]. None: hold over the raw deck as before."""
        p = self.p
        sigma = deck_heave_sigma_m(deck)
        if (not p.mean_hold or p.permission_policy != "predictive" or sigma is None or sigma < p.mean_hold_sigma_m
                or self.vehicle_accel_mps2 >= p.mean_hold_below_accel_mps2):
            return None
        clear = p.mean_hold_clearance_sigmas * sigma + p.mean_hold_margin_m
        return min(max(self.final_hold_height_m(deck), clear), max(p.mean_hold_max_m, self.final_hold_height_m(deck)))

    def _mean_push_on(self) -> bool:
        """The push from this FINAL's hold over the filtered deck descends at ``mean_push_rate_mps`` (earth frame)."""
        return self._mean_hold and self.p.mean_push_rate_mps > 0.0 and isinstance(self.policy, PredictivePermission)

    def _vehicle_vd(self) -> float:
        """The vehicle's down velocity (NED) from the closing speed and the deck's; 0 when unknown."""
        d, c = self._deck_seen, self.geo.closing_mps
        return c + d.vd_mps if d is not None and c is not None else 0.0

    def _push_start_height(self) -> float:
        """The height above the deck a push would start from: the hold height, or over a mean hold (which does not
        follow the heave) the measured height."""
        h = self.geo.height_m
        return h if self._mean_hold and self.state == State.FINAL and h is not None else self._hold_m

    def _activate_final(self, from_state: State, now: float) -> None:
        mean = self.mean_hold_height_m(self._deck_seen)
        self._mean_hold = mean is not None
        self._hold_m = mean if mean is not None else self.final_hold_height_m(self._deck_seen)
        hf = self.geo.height_filtered_m
        if self._mean_hold and hf is not None:
            self._ref_m = hf  # from wherever the reference was (over the raw deck after a push): where it is
        if self.p.reset_permission_on_final:
            self.policy.reset()
            self.permission = False  # a permission computed before the entry does not count

    def _active_final(self, now: float, dt: float, elapsed: float) -> None:
        p, g = self.p, self.geo
        h = g.height_m
        self._airborne()
        self._filtered = self._mean_hold
        if self._mean_hold:
            h = g.height_filtered_m if g.height_filtered_m is not None else h
        hold = self._hold_m
        self._ramp(hold, dt, p.final_descent_rate_mps, p.climb_rate_mps)
        out_s = self._timer("outside_small", not self._in_small_radius(), dt)
        holding = (self._ref_m <= hold + 1e-9 and h is not None
                   and abs(h - hold) <= p.hold_tolerance_m and self._in_small_radius())
        hold_s = self._timer("hold", holding, dt)
        if out_s > p.small_cylinder_exit_s or (out_s > 0 and p.small_cylinder_exit_s == 0):
            self._fail(f"left the small cylinder (error {g.horizontal_error_m or math.nan:.1f} m > "
                       f"{self.small_radius_m:g} m)", now, back_to=State.DESCENT)
        elif self.permission and hold_s >= p.final_hold_s and self._lean_allows_push():
            self._go(State.TOUCHDOWN, f"land permission ({self.policy.name}: {self.policy.detail}) "
                                      f"after holding {hold_s:.1f} s", now)
        elif elapsed > p.final_timeout_s:
            why = ("without permission" if not self.permission or self._lean_allows_push() else
                   f"waiting for a lull: leaning {math.degrees(self.lean_rad):.0f} deg > "
                   f"{p.push_start_max_lean_deg:g} deg (wind over the deck)")
            self._fail(f"FINAL timeout ({p.final_timeout_s:g} s) {why}", now)

    def _lean_allows_push(self) -> bool:
        """``push_start_max_lean_deg`` (predictive policy): no push while the vehicle leans beyond it."""
        p = self.p
        return (not p.push_start_max_lean_deg or not isinstance(self.policy, PredictivePermission)
                or math.degrees(self.lean_rad) <= p.push_start_max_lean_deg)

    # TOUCHDOWN [4]
    def _inactivate_touchdown(self, now: float) -> None:
        self._contact_s = None

    def _active_touchdown(self, now: float, dt: float, elapsed: float) -> None:
        p, hl, g = self.p, self.health, self.geo
        h = g.height_m
        self._airborne()
        self._filtered = False
        self._touchdown = True
        if self._t.get("started") is None:
            self._t["started"] = 1.0
            if self._mean_push_on():
                self._t["mean"] = 1.0  # until the contact: a fixed-rate descent over the filtered deck
            elif self._mean_hold and h is not None:
                self._ref_m = h  # from a reference over the filtered deck to one over the raw deck
            else:
                self._ref_m = min(self._ref_m, h) if h is not None else self._ref_m
        if "rate" not in self._t:  # the push's rate, fixed at its start (as the permission predicted it)
            self._t["rate"] = p.mean_push_rate_mps if "mean" in self._t else touchdown_rate_mps(p, self._deck_seen)
        rate = self._t["rate"]
        if "mean" in self._t and (self._contact_s is not None
                                  or h is not None and h <= p.mean_push_sync_height_m):
            del self._t["mean"]  # low (or on the deck): follow the deck, closing at mean_push_closing_mps
            self._ref_m = h if h is not None else 0.0
            self._t["rate"] = rate = p.mean_push_closing_mps
        if self._contact_s is not None:
            rate = max(rate, p.contact_push_mps)  # on the deck: firmly enough for the autopilot's land detector
        if "mean" in self._t:
            self._filtered, self._touchdown = True, False  # the controller holds the rate, not the heave
            self._ref_m = max(-p.mean_hold_max_m, self._ref_m - rate * dt)
        else:
            self._ref_m = max(TOUCHDOWN_REF_FLOOR_M, self._ref_m - rate * dt)
        self._rate_mps = rate
        if self._contact_s is not None:
            self._after_contact(now, h, dt)
            return
        contact_now = hl.link_ok and hl.on_ground
        if not contact_now and h is not None and g.closing_mps is not None:
            contact_now = self._timer("low", self._contact_rule(h), dt) >= p.landed_confirm_s
        if contact_now:
            self._contact_s = now
            if "mean" in self._t:
                del self._t["mean"]
                self._ref_m = h if h is not None else 0.0
                self._filtered, self._touchdown = False, True
            for k in ("disarm_sent", "force_disarm_sent", "disarm_refused", "force_disarm_refused"):
                self._t.pop(k, None)
            self.reason = (f"contact at {h if h is not None else math.nan:.2f} m: waiting for the autopilot's land "
                           "detector")
            self._after_contact(now, h, dt)
            return
        edge_m = p.touchdown_edge_fraction * p.deck_radius_m
        out_s = self._timer("outside_deck", g.horizontal_error_m is None or g.horizontal_error_m > edge_m, dt)
        if not hl.data_ok:
            # unhealthy data: FAILSAFE (climb to the small cylinder's top, land flag cleared: a new land command
            # is needed), not a go-around that would descend again by itself once the data is back
            self._go(State.FAILSAFE, f"data lost before contact: {hl.why()}", now)
        elif not p.touchdown_go_around:
            pass  # the thesis's State 4: no way back (data loss above still goes around)
        elif (self._window_closed(h, rate, dt, now) or self._leaning_too_far(h, dt, now)
              or self._deck_falls_away(h, dt, now)):
            pass  # gone around
        elif out_s > p.small_cylinder_exit_s or (out_s > 0 and p.small_cylinder_exit_s == 0):
            self._fail(f"near the deck's edge before contact (error {g.horizontal_error_m or math.nan:.2f} m > "
                       f"{edge_m:.2f} m, {p.touchdown_edge_fraction:g} of the {p.deck_radius_m:g} m radius)", now)
        elif elapsed > p.touchdown_timeout_s:
            self._fail(f"no contact within {p.touchdown_timeout_s:g} s", now)

    def _window_closed(self, h: float | None, rate: float, dt: float, now: float) -> bool:
        """TOUCHDOWN above ``touchdown_commit_height_m`` with ``touchdown_window_go_around`` (predictive policy): the
        newest forecast no longer shows the rest of the push in a quiescent window for 0.2 s -> go-around."""
        p = self.p
        if (not p.touchdown_window_go_around or not isinstance(self.policy, PredictivePermission) or h is None
                or h <= p.touchdown_commit_height_m):
            return False
        if "mean" in self._t:
            ok, why = self.policy.mean_push(self._deck_seen, now, h, self._vehicle_vd(), started=True,
                                            tolerance=p.touchdown_window_tolerance)
        else:
            ok, why = self.policy.window_open(self._deck_seen, now, h, rate)
        if self._timer("window_closed", not ok, dt) >= 0.2:
            back = State.FINAL if p.touchdown_window_back_to == "FINAL" else State.ABORT
            self._fail(f"window closed at {h:.1f} m: {why}", now, back_to=back)
            return True
        return False

    def _deck_falls_away(self, h: float | None, dt: float, now: float) -> bool:
        """TOUCHDOWN (predictive policy), ``touchdown_fall_away_mps``: the deck falling away faster than that for
        0.2 s -> back to the FINAL hold (a retry), not a chase the lagging vehicle ends at the trough."""
        p, deck = self.p, self._deck_seen
        if not p.touchdown_fall_away_mps or not isinstance(self.policy, PredictivePermission) or deck is None:
            return False
        if self._timer("falls_away", deck.vd_mps > p.touchdown_fall_away_mps, dt) >= 0.2:
            where = f"{h:.2f} m above it" if h is not None else "near it"
            self._fail(f"the deck falls away at {deck.vd_mps:.1f} m/s > {p.touchdown_fall_away_mps:g} m/s, "
                       f"{where}: back to the hold, not chasing it", now, back_to=State.FINAL)
            return True
        return False

    def _leaning_too_far(self, h: float | None, dt: float, now: float) -> bool:
        """TOUCHDOWN (predictive policy): the vehicle leans more than ``touchdown_max_lean_deg`` above
        ``touchdown_commit_height_m``, or ``committed_max_lean_deg`` below it, for 0.3 s -> back to the FINAL hold (a
        retry). In strong wind over the deck the lean plus the deck's pitch at contact tipped the vehicle over (35 deg
        relative tilt), also in a committed push that stalled just over the deck in a gust."""
        p = self.p
        if not isinstance(self.policy, PredictivePermission) or h is None:
            return False
        limit = p.touchdown_max_lean_deg if h > p.touchdown_commit_height_m else p.committed_max_lean_deg
        lean_deg = math.degrees(self.lean_rad)
        if self._timer("leaning", bool(limit) and lean_deg > limit, dt) >= 0.3:
            self._fail(f"leaning {lean_deg:.0f} deg > {limit:g} deg at {h:.2f} m before contact "
                       "(wind over the deck): a touchdown could tip over", now, back_to=State.FINAL)
            return True
        return False

    def _contact_rule(self, h: float | None) -> bool:
        """RTK shows the vehicle on the deck: below ``landed_height_m`` with |closing| below ``landed_speed_mps``
        (held for ``landed_confirm_s``: the contact guess, and the force-disarm's resting vehicle)."""
        c = self.geo.closing_mps
        return h is not None and c is not None and h <= self.p.landed_height_m and abs(c) <= self.p.landed_speed_mps

    def _after_contact(self, now: float, h: float | None, dt: float) -> None:
        """On the deck (a contact guess): push on until the autopilot's land detector says on_ground, then a plain
        disarm; the force-disarm only as the last resort (see the module docstring), and only onto a vehicle that
        RTK shows resting on the deck (the contact rule still holding): a guess on a vehicle chasing a rising deck
        0.1 m above it was force-disarmed in the air and fell onto the deck at 1.16 m/s (sea state 5, wind 12)."""
        p, hl, t = self.p, self.health, self._t
        since = now - (self._contact_s or now)
        resting = self._timer("resting", self._contact_rule(h), dt) >= p.landed_confirm_s
        if hl.link_ok and hl.armed is False:
            self._go(State.LANDED, f"contact, autopilot disarmed {since:.1f} s after it", now)
            return
        if since > p.disarm_timeout_s:
            self._go(State.LANDED, f"contact, disarm not confirmed within {p.disarm_timeout_s:g} s", now)
            return
        if any(v.purpose == "contact_disarm" for v in self._pending.values()):
            return  # waiting for the autopilot's answer
        rtk_on_deck = h is not None and h <= p.landed_height_m + CONTACT_LOST_MARGIN_M
        if "disarm_sent" not in t and "force_disarm_sent" not in t:
            if hl.link_ok and hl.on_ground:
                t["disarm_sent"] = now
                self.reason = f"autopilot landed (on_ground) {since:.1f} s after contact: disarming"
                self._send("disarm", now, "contact_disarm")
                return
            if h is not None and not rtk_on_deck:
                self._contact_s = None  # a wrong guess: the vehicle is clear of the deck; TOUCHDOWN goes on
                self.reason = f"contact lost ({h:.2f} m above the deck, autopilot not on_ground): pushing on"
                return
        if "force_disarm_sent" in t:
            return
        if since >= p.land_detect_timeout_s:
            if h is not None and "disarm_sent" not in t and not resting and not (hl.link_ok and hl.on_ground):
                self._contact_s = None  # a wrong guess: never disarm a vehicle that may be in the air
                self.reason = (f"contact not confirmed {since:.1f} s after it (RTK {h:.2f} m above the deck, not "
                               "resting; autopilot not on_ground): pushing on")
                return
            if rtk_on_deck:
                t["force_disarm_sent"] = now
                self.reason = (f"last resort: force-disarm, the autopilot's land detector silent "
                               f"{since:.1f} s after contact, RTK {h:.2f} m above the deck")
                self._send("force_disarm", now, "contact_disarm")

    # ABORT
    def _climb_from_vehicle(self) -> None:
        h = self.geo.safety_height_m
        if h is not None and h > self._ref_m:
            self._ref_m = h  # climb from where the vehicle is, never pull it down first

    def _activate_abort(self, from_state: State, now: float) -> None:
        self._climb_from_vehicle()

    def _active_abort(self, now: float, dt: float, elapsed: float) -> None:
        p, hl = self.p, self.health
        self._filtered = self._airborne()
        self._ramp(p.hover_height_m, dt, self.descent_rate_mps, p.climb_rate_mps)
        sh = self.geo.safety_height_m
        done = sh is not None and sh >= p.hover_height_m - p.abort_height_tolerance_m
        if done or elapsed > p.abort_timeout_s:
            why = "climb done" if done else f"ABORT timeout ({p.abort_timeout_s:g} s)"
            if hl.flight_ok:
                self._go(State.HOVER, why, now)
            else:
                self._go(State.FAILSAFE, f"{why}; {hl.why()}", now)

    # FAILSAFE
    def failsafe_height_m(self) -> float:
        """FAILSAFE's least height: the small cylinder's top, ``failsafe_heave_sigmas`` of the last healthy deck's
        heave above it (the hold is over the mean deck; the crests rise that far toward it)."""
        sigma = deck_heave_sigma_m(self._deck_last_good)
        return self.p.small_cylinder_top_m + self.p.failsafe_heave_sigmas * (sigma or 0.0)

    def _activate_failsafe(self, from_state: State, now: float) -> None:
        self.land_requested = False
        h = self.geo.safety_height_m
        self._target_m = max(self.failsafe_height_m(), self._ref_m, h if h is not None else 0.0)
        self._climb_from_vehicle()

    def _active_failsafe(self, now: float, dt: float, elapsed: float) -> None:
        p, hl = self.p, self.health
        self._filtered = self._airborne()
        self._ramp(self._target_m, dt, self.descent_rate_mps, p.failsafe_climb_rate_mps)
        ok_s = self._timer("healthy", hl.flight_ok, dt)
        if hl.flight_ok and ok_s >= p.failsafe_recover_s:
            self._go(State.HOVER, f"data healthy for {p.failsafe_recover_s:g} s: land again to land", now)

    def _enforce_safety(self) -> None:
        """Never a reference below the small cylinder's top on unhealthy data (outside TOUCHDOWN contact)."""
        if not self._engaged:
            return
        if self.state == State.TOUCHDOWN and self._contact_s is not None:
            return
        if not self.health.data_ok and self._ref_m < self.p.small_cylinder_top_m:
            self._ref_m = self.p.small_cylinder_top_m
            self._rate_mps = min(self._rate_mps, 0.0)
            self._touchdown = False

    def _message(self, inp: FsmInputs, now: float) -> FsmState:
        p, g = self.p, self.geo
        e = g.horizontal_error_m
        h = g.height_m if g.height_m is not None else g.safety_height_m
        tol = p.cylinder_height_tolerance_m
        in_large = e is not None and h is not None and e <= self.large_radius_m and (
            -tol <= h <= p.hover_height_m + tol)
        in_small = e is not None and h is not None and e <= self.small_radius_m and (
            p.small_cylinder_bottom_m - tol <= h <= p.small_cylinder_top_m + tol)
        return FsmState(
            stamp_s=now, sample_time_s=inp.vehicle.sample_time_s if inp.vehicle is not None else now,
            state=self.state.value,
            time_in_state_s=now - (self._entered_s if self._entered_s is not None else now),
            land_requested=self.land_requested, land_permission=self.permission,
            permission_policy=self.policy.name, retries=self.retries, attempt=self.attempt,
            reason=self._wind_why if self.wind_limited and self.state in STATION_WATCHED else self.reason,
            data_ok=self.health.data_ok, engaged=self._engaged, height_ref_m=self._ref_m,
            descent_rate_mps=self._rate_mps, use_filtered_deck=self._filtered, touchdown=self._touchdown,
            horizontal_error_m=e if e is not None else 0.0, height_above_deck_m=h if h is not None else 0.0,
            in_large_cylinder=in_large, in_small_cylinder=in_small, failsafe_height_m=self.failsafe_height_m())
