"""Lockstep landings: the SIL's scenario flown in simulated time, in one process, with the very cores the services run.

``fly_landing(profile, wind_mps=..., sea_state=..., seed=..., deck_radius_m=..., timeout_s=...) -> LandingResult``
builds a :class:`~deckland.services.sim.world.World` with the scenario ``deckland sil`` starts (ship 3 m/s on the
turning route, Dryden gusts on, light turbulence, the wind direction, the seed), and wires the cores exactly as their
adapters (``services/*/service.py``) do, but on one simulated clock instead of zenoh and the wall clock:

===================  ============================================================================================
sim (physics)        ``World.step`` at ``physics_rate_hz`` (200 Hz as ``deckland run sim``; ``[lockstep]`` may
                     coarsen it); GNSS epochs exactly as ``SimLoop._gnss`` does (GnssReceiver per rover, aligned to
                     GPST, sampled at the epoch, emitted ``gnss_latency_s`` later).
rtk-relay x2         every emitted RTKLIB llh line goes through ``RelayCore.feed(bytes, now)`` (the real parser and
                     the geodesy) when it is emitted, like the relay reading its TCP socket.
platform-estimator   ``PlatformEstimator``: drains the platform solutions, ``step(now)`` at ``rate_hz`` (25 Hz).
fsm                  ``LandingFsm.step`` at the service's loop rate (50 Hz), FsmState "published" at
                     ``publish_rate_hz`` and on every transition (as the adapter).
controller           ``Controller.step`` at ``rate_hz`` (25 Hz), inputs dropped when older than its timeouts.
mavlink-gateway      ``LockstepGateway`` (the GatewayCore driving the World's ArduCopterModel directly) at 50 Hz;
                     AutopilotOdometry from the autopilot's local NED at 50 Hz (LOCAL_POSITION_NED + ATTITUDE).
operator             what ``deckland sil --land-after S --until-landed`` scripts: takeoff once the FSM has valid data,
                     wait for the hover point (HOVER, within 1 m of the hover height and 1.5 m of the deck centre),
                     land ``land_after_s`` later, until the touchdown, the FSM giving up, or the timeout.
===================  ============================================================================================

Time: ``now`` = ``UNIX0_S + sim time`` (a fixed UNIX epoch, so GNSS time tags and GPST alignment are realistic and
deterministic). Messages published at ``now`` are seen by every consumer ticking at or after ``now`` (zenoh on
loopback: ~1 ms). The touchdown is the first World contact *after* the land command (a bounce at takeoff on a heaving
deck is not a landing).

A profile (``deckland/profiles/<name>.toml``) has one table per core: ``[controller]``, ``[fsm]``, ``[estimator]``,
``[gateway]``, ``[sim]`` (SimParams other than the weather) and ``[lockstep]``
(:class:`LockstepParams`: physics rate, land-after delay, hover check). Each table is validated by that service's own
Params class, so a profile can say exactly what a config file could.
"""

from __future__ import annotations

import functools
import json
import math
import zlib
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np

from deckland.envelope_stats import LandingResult
from deckland.services.controller.core import Controller, ControllerInputs
from deckland.services.controller.params import ControllerParams
from deckland.services.estimator.core import PlatformEstimator
from deckland.services.estimator.params import EstimatorParams
from deckland.services.fsm.core import FsmInputs, LandingFsm
from deckland.services.fsm.params import FsmParams
from deckland.services.fsm.service import LOOP_HZ as FSM_LOOP_HZ
from deckland.services.gateway.lockstep import LockstepGateway
from deckland.services.gateway.params import GatewayParams
from deckland.services.gateway.service import LOOP_RATE_HZ as GATEWAY_LOOP_HZ
from deckland.services.rtk_relay.core import RelayConfig, RelayCore
from deckland.services.sim.gnss import GnssReceiver, config_from_params
from deckland.services.sim.params import SimParams
from deckland.services.sim.world import World
from deckland.shared.geodesy import NedFrame
from deckland.shared.messages import AutopilotOdometry, OperatorCommand
from deckland.shared.params import Bool, Choice, Float, ParamError, Params, load

#: simulated time 0 as UNIX seconds (2026-01-01T00:00:00Z): fixed, so a seed gives the same GNSS epochs every run
UNIX0_S = 1_767_225_600.0
VEHICLE = "hexa1"
#: the odometry rate the gateway asks the autopilot for (GatewayParams.local_position_rate_hz default)
ODOMETRY_RATE_HZ = 50.0


class LockstepParams(Params, kw_only=True):
    """The ``[lockstep]`` table of a profile: the simulation and the operator's script (not a service's params)."""

    physics_rate_hz: Float("Hz", 50.0, 1000.0, "World step rate (the sim service runs 200 Hz; 100 Hz gives the same "
                           "touchdowns within ~2 cm and ~0.02 m/s, see tests/test_lockstep.py)") = 100.0
    land_after_s: Float("s", 0.0, 600.0, "Land command this long after reaching the hover point "
                        "(deckland sil --land-after)") = 5.0
    hover_height_tolerance_m: Float("m", 0.1, 10.0, "Hover point: |height above deck - hover height| below this") = 1.0
    hover_error_m: Float("m", 0.1, 20.0, "Hover point: horizontal error below this") = 1.5
    ship_speed_mps: Float("m/s", 0.0, 15.0, "Ship speed (deckland sil --ship-speed)") = 3.0
    route: Choice("Ship route (deckland sil --route)", "straight", "turning") = "turning"
    gusts: Bool("Dryden gusts on the mean wind (deckland sil --gusts)") = True
    turbulence: Choice("Dryden intensity (deckland sil --turbulence)", "light", "moderate") = "light"


SECTIONS: dict[str, type[Params]] = {
    "controller": ControllerParams,
    "fsm": FsmParams,
    "estimator": EstimatorParams,
    "gateway": GatewayParams,
    "sim": SimParams,
    "lockstep": LockstepParams,
}
#: SimParams a profile may not set: the weather comes from the sweep's grid, the scenario from [lockstep]
SIM_RESERVED = ("wind_mps", "wind_from_deg", "sea_state", "ship_speed_mps", "route", "gusts", "turbulence",
                "deck_radius_m")
META_KEYS = ("name", "description")


class ProfileError(ValueError):
    """A profile that cannot be flown; the message names the section and every refused value."""


@dataclass
class Built:
    """A profile's parameters, validated."""

    name: str
    controller: ControllerParams
    fsm: FsmParams
    estimator: EstimatorParams
    gateway: GatewayParams
    sim_base: SimParams
    lockstep: LockstepParams


def validate_profile(profile: dict[str, Any]) -> Built:
    """Check a profile (a dict from its TOML); raises :class:`ProfileError` naming the unknown sections, unknown
    parameters and out-of-range values (each through that service's own Params class)."""
    problems: list[str] = []
    unknown = sorted(k for k in profile if k not in SECTIONS and k not in META_KEYS)
    if unknown:
        problems.append(f"unknown section(s) {', '.join(unknown)} (known: {', '.join(SECTIONS)})")
    built: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        values = profile.get(name, {})
        if not isinstance(values, dict):
            problems.append(f"[{name}] must be a table of parameters, got {type(values).__name__}")
            continue
        if name == "sim":
            reserved = sorted(set(values) & set(SIM_RESERVED))
            if reserved:
                problems.append(f"[sim] {', '.join(reserved)}: set by the sweep (--winds, --sea-states, "
                                "--deck-radius) or by [lockstep], not by a profile")
                values = {k: v for k, v in values.items() if k not in reserved}
        try:
            built[name] = load(cls, values)
        except ParamError as exc:
            problems.append(f"[{name}] " + "; ".join(f"{k}: {v}" for k, v in exc.errors.items()))
    if problems:
        raise ProfileError(f"profile {profile.get('name', '?')!r}: " + " | ".join(problems))
    return Built(name=str(profile.get("name", "custom")), sim_base=built["sim"],
                 **{k: v for k, v in built.items() if k != "sim"})


@functools.lru_cache(maxsize=16)
def _validated(text: str) -> Built:
    return validate_profile(json.loads(text))


def wind_direction_deg(seed: int) -> float:
    """The wind direction drawn for a landing (compass deg the wind blows from): a function of the seed only."""
    return float(np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(b"wind-dir")]).uniform(0.0, 360.0))


@dataclass
class _Latest:
    msg: Any = None
    recv_s: float = -math.inf
    count: int = 0

    def put(self, msg: Any, now: float) -> None:
        self.msg, self.recv_s = msg, now
        self.count += 1

    def get(self, now: float, max_age_s: float) -> Any:
        return self.msg if self.msg is not None and now - self.recv_s <= max_age_s else None


@dataclass
class Trace:
    """What a landing did (for tests and diagnostics)."""

    states: list[tuple[float, str, str]] = field(default_factory=list)  # (sim time, state, reason)
    takeoff_s: float | None = None
    hover_s: float | None = None
    land_s: float | None = None
    contacts_before_land: int = 0
    max_retries: int = 0


class Lockstep:
    """One landing's world and cores. ``run()`` flies it; see the module docstring."""

    def __init__(self, built: Built, *, wind_mps: float, wind_from_deg: float, sea_state: int, seed: int,
                 deck_radius_m: float, timeout_s: float) -> None:
        b = built
        ls = b.lockstep
        self.built, self.seed, self.timeout_s = b, seed, timeout_s
        sim_values = dict(wind_mps=float(wind_mps), wind_from_deg=float(wind_from_deg) % 360.0,
                          sea_state=int(sea_state), ship_speed_mps=ls.ship_speed_mps, route=ls.route,
                          gusts=ls.gusts, turbulence=ls.turbulence, deck_radius_m=float(deck_radius_m))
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
        self._pending: dict[str, deque] = {r: deque() for r in self.receivers}
        self.relays = {"vehicle": RelayCore(RelayConfig(rover=VEHICLE, source_format="llh", origin=self.frame)),
                       "platform": RelayCore(RelayConfig(rover="platform", source_format="llh", origin=self.frame))}
        # the cores
        fsm_params = b.fsm
        self.estimator = PlatformEstimator(b.estimator)
        self.fsm = LandingFsm(fsm_params, id_prefix=f"fsm-{VEHICLE}-lockstep")
        self.controller = Controller(b.controller)
        self.gateway = LockstepGateway(b.gateway, self.world.autopilot)
        # "topics"
        self.t_vehicle_rtk = _Latest()
        self.t_deck = _Latest()
        self.t_fsm = _Latest()
        self.t_odo = _Latest()
        self.t_status = _Latest()
        self.t_velocity = _Latest()
        self.q_platform_rtk: list = []
        self.q_ap_commands: list = []
        self.q_ap_results: list = []
        self.q_operator: list = []
        self._op_seq = 0
        self._op_results: dict[str, Any] = {}
        # tick schedules (seconds of simulated time)
        self.periods = {"estimator": 1.0 / b.estimator.rate_hz, "fsm": 1.0 / FSM_LOOP_HZ,
                        "controller": 1.0 / b.controller.rate_hz, "gateway": 1.0 / GATEWAY_LOOP_HZ,
                        "odometry": 1.0 / ODOMETRY_RATE_HZ}
        self._next = dict.fromkeys(self.periods, 0.0)
        self._due = 0.0  # the earliest of self._next
        self._fsm_next_pub = 0.0
        self.trace = Trace()

    # ------------------------------------------------------------------ sim side
    def _gnss(self, sim_t: float) -> None:
        """``SimLoop._gnss`` with the lines going to the relays' cores instead of TCP clients."""
        now_unix = UNIX0_S + sim_t
        w = self.world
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
            while q and q[0].emit_unix_s <= now_unix + 1e-9:
                line = (q.popleft().line()).encode("ascii")
                for sol in self.relays[r].feed(line, now_unix):
                    if r == "vehicle":
                        self.t_vehicle_rtk.put(sol, now_unix)
                    else:
                        self.q_platform_rtk.append(sol)

    def _odometry(self, now: float) -> None:
        w = self.world
        b, o = w.body, w.ekf_origin_ned
        self.t_odo.put(AutopilotOdometry(
            stamp_s=now, sample_time_s=now, time_boot_s=w.t_s, north_m=b.n - o[0], east_m=b.e - o[1],
            down_m=b.d_ - o[2], vn_mps=b.vn, ve_mps=b.ve, vd_mps=b.vd, roll_rad=b.roll, pitch_rad=b.pitch,
            yaw_rad=b.yaw), now)

    # ------------------------------------------------------------------ service ticks
    def _tick_estimator(self, now: float) -> None:
        for sol in self.q_platform_rtk:
            self.estimator.update(sol)
        self.q_platform_rtk = []
        self.t_deck.put(self.estimator.step(now), now)

    def _tick_fsm(self, now: float) -> None:
        cmds, self.q_operator = self.q_operator, []
        results, self.q_ap_results = self.q_ap_results, []
        inp = FsmInputs(deck=self.t_deck.msg, deck_recv_s=self.t_deck.recv_s, vehicle=self.t_vehicle_rtk.msg,
                        vehicle_recv_s=self.t_vehicle_rtk.recv_s, odometry=self.t_odo.msg,
                        odometry_recv_s=self.t_odo.recv_s, status=self.t_status.msg,
                        status_recv_s=self.t_status.recv_s, commands=cmds, autopilot_results=results)
        out = self.fsm.step(inp, now)
        self.q_ap_commands.extend(out.autopilot_commands)
        for res in out.command_results:
            self._op_results[res.id] = res
        t_sim = now - UNIX0_S
        for tr in out.transitions:
            self.trace.states.append((t_sim, tr.to_state.value, tr.reason))
        period = 1.0 / self.fsm.p.publish_rate_hz
        if out.transitions or now >= self._fsm_next_pub:
            self.t_fsm.put(out.state, now)
            if now >= self._fsm_next_pub:
                self._fsm_next_pub = (self._fsm_next_pub + period if now - self._fsm_next_pub < period
                                      else now + period)

    def _tick_controller(self, now: float) -> None:
        p = self.controller.params
        inp = ControllerInputs(fsm=self.t_fsm.get(now, p.fsm_timeout_s), deck=self.t_deck.get(now, p.deck_timeout_s),
                               rtk=self.t_vehicle_rtk.get(now, p.rtk_timeout_s),
                               odometry=self.t_odo.get(now, p.odometry_timeout_s))
        self.t_velocity.put(self.controller.step(inp, now), now)

    def _tick_gateway(self, now: float) -> None:
        cmds, self.q_ap_commands = self.q_ap_commands, []
        odo = self.t_odo.msg
        v = self.t_velocity
        out = self.gateway.step(now, velocity=v.msg, velocity_recv_s=v.recv_s if v.msg is not None else 0.0,
                                velocity_count=v.count, commands=cmds,
                                yaw_rad=odo.yaw_rad if odo is not None else None)
        self.q_ap_results.extend(out.results)
        if out.status is not None:
            self.t_status.put(out.status, now)

    # ------------------------------------------------------------------ operator
    def command(self, name: str, now: float) -> str:
        self._op_seq += 1
        cid = f"lockstep-{name}-{self._op_seq}"
        self.q_operator.append(OperatorCommand(stamp_s=now, sample_time_s=now, id=cid, command=name,
                                               source="deckland-lockstep"))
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
        if te >= nx["odometry"]:
            self._odometry(now)
            nx["odometry"] = max(nx["odometry"] + per["odometry"], t - eps)
        if te >= nx["estimator"]:
            self._tick_estimator(now)
            nx["estimator"] = max(nx["estimator"] + per["estimator"], t - eps)
        if te >= nx["fsm"]:
            self._tick_fsm(now)
            nx["fsm"] = max(nx["fsm"] + per["fsm"], t - eps)
        if te >= nx["controller"]:
            self._tick_controller(now)
            nx["controller"] = max(nx["controller"] + per["controller"], t - eps)
        if te >= nx["gateway"]:
            self._tick_gateway(now)
            nx["gateway"] = max(nx["gateway"] + per["gateway"], t - eps)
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


def fly_landing(profile: dict[str, Any] | Built, *, wind_mps: float, sea_state: int, seed: int,
                deck_radius_m: float = 1.5, timeout_s: float = 240.0, wind_from_deg: float | None = None,
                keep: list[Lockstep] | None = None) -> LandingResult:
    """Fly one landing (takeoff from the deck, hover, land command, until touchdown, give-up or timeout).

    ``wind_from_deg`` None: drawn from the seed (:func:`wind_direction_deg`). ``keep``: a list that receives the
    :class:`Lockstep` (its ``trace``, ``world`` and cores) for tests and diagnostics."""
    built = profile if isinstance(profile, Built) else _validated(json.dumps(profile, sort_keys=True, default=str))
    wdir = wind_direction_deg(seed) if wind_from_deg is None else float(wind_from_deg)
    ls = Lockstep(built, wind_mps=wind_mps, wind_from_deg=wdir, sea_state=sea_state, seed=seed,
                  deck_radius_m=deck_radius_m, timeout_s=timeout_s)
    if keep is not None:
        keep.append(ls)
    return ls.run(wind_mps=wind_mps, wind_from_deg=wdir, sea_state=sea_state, deck_radius_m=deck_radius_m)
