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

The deck (:class:`~deckland.shared.deck.Deck`, ``deck_radius_m``) is the world's and the fsm's: a profile's
``[fsm] deck_radius_m`` is replaced by it (the fsm's cylinders are clamped to it).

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
import zlib
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np

from deckland.crosschecks import cross_checks
from deckland.envelope_stats import LandingResult
from deckland.lockstep_core import ODOMETRY_RATE_HZ as ODOMETRY_RATE_HZ  # the run loop lives there (compiled)
from deckland.lockstep_core import PEER_HEARTBEAT_TIMEOUT_S as PEER_HEARTBEAT_TIMEOUT_S
from deckland.lockstep_core import UNIX0_S as UNIX0_S
from deckland.lockstep_core import VEHICLE as VEHICLE
from deckland.lockstep_core import Lockstep as Lockstep
from deckland.lockstep_core import Trace as Trace
from deckland.services.controller.params import ControllerParams
from deckland.services.estimator.params import EstimatorParams
from deckland.services.fsm.params import FsmParams
from deckland.services.gateway.params import GatewayParams
from deckland.services.sim.params import SimParams
from deckland.shared.deck import DEFAULT_RADIUS_M
from deckland.shared.params import Bool, Choice, Float, ParamError, Params, load


class LockstepParams(Params, kw_only=True):
    """The ``[lockstep]`` table of a profile: the simulation and the operator's script (not a service's params)."""

    physics_rate_hz: Annotated[float, Float("Hz", 50.0, 1000.0, "World step rate (the sim service runs 200 Hz; 100 Hz gives the same "
                                            "touchdowns within ~2 cm and ~0.02 m/s, see tests/test_lockstep.py)")] = 100.0
    land_after_s: Annotated[float, Float("s", 0.0, 600.0, "Land command this long after reaching the hover point "
                                         "(deckland sil --land-after)")] = 5.0
    hover_height_tolerance_m: Annotated[float, Float("m", 0.1, 10.0,
                                                     "Hover point: |height above deck - hover height| below this")] = 1.0
    hover_error_m: Annotated[float, Float("m", 0.1, 20.0, "Hover point: horizontal error below this")] = 1.5
    ship_speed_mps: Annotated[float, Float("m/s", 0.0, 15.0, "Ship speed (deckland sil --ship-speed)")] = 3.0
    route: Annotated[Literal["straight", "turning"], Choice("Ship route (deckland sil --route)")] = "turning"
    gusts: Annotated[bool, Bool("Dryden gusts on the mean wind (deckland sil --gusts)")] = True
    turbulence: Annotated[Literal["light", "moderate"], Choice("Dryden intensity (deckland sil --turbulence)")] = "light"
    wind_off_bow_deg: Annotated[float, Float("deg", -1.0, 360.0, "The ship steered to a relative wind: the wind blows from "
                                             "this many degrees clockwise off the bow of the ship's initial heading "
                                             "([sim] ship_heading_deg; 0 = on the bow); -1: the wind direction is drawn "
                                             "from the seed (or given by the sweep)")] = -1.0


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
    problems += cross_checks(built.get("fsm"), built.get("controller"))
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


def fly_landing(profile: dict[str, Any] | Built, *, wind_mps: float, sea_state: int, seed: int,
                deck_radius_m: float = DEFAULT_RADIUS_M, timeout_s: float = 240.0, wind_from_deg: float | None = None,
                keep: list[Lockstep] | None = None) -> LandingResult:
    """Fly one landing (takeoff from the deck, hover, land command, until touchdown, give-up or timeout).

    ``wind_from_deg`` None: drawn from the seed (:func:`wind_direction_deg`). ``keep``: a list that receives the
    :class:`Lockstep` (its ``trace``, ``world`` and cores) for tests and diagnostics."""
    built = profile if isinstance(profile, Built) else _validated(json.dumps(profile, sort_keys=True, default=str))
    if wind_from_deg is not None:
        wdir = float(wind_from_deg)
    elif built.lockstep.wind_off_bow_deg >= 0.0:
        wdir = (built.sim_base.ship_heading_deg + built.lockstep.wind_off_bow_deg) % 360.0
    else:
        wdir = wind_direction_deg(seed)
    ls = Lockstep(built, wind_mps=wind_mps, wind_from_deg=wdir, sea_state=sea_state, seed=seed,
                  deck_radius_m=deck_radius_m, timeout_s=timeout_s)
    if keep is not None:
        keep.append(ls)
    return ls.run(wind_mps=wind_mps, wind_from_deg=wdir, sea_state=sea_state, deck_radius_m=deck_radius_m)
