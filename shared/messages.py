"""One schema per topic. Every field says its unit (in its name) and its frame (in its description).

Frames:
- **NED**: north-east-down, metres, about the RTK origin (the base station). Vehicle and deck positions are in this frame.
- **autopilot local NED**: ArduPilot's LOCAL_POSITION_NED frame, about the EKF origin (home); not the RTK origin.
- **body FRD**: forward-right-down, attached to the vehicle.

Times (all in seconds):
- ``stamp_s``: when the publisher made the message, UNIX time (UTC) on the publisher's clock.
- ``sample_time_s``: when the data itself was sampled by its source (GNSS epoch for RTK solutions,
  autopilot sample for telemetry), UNIX time (UTC). Consumers compensate latency with it.

Topics and keys are in :mod:`deckland.shared.keys`; :data:`TOPIC_SCHEMAS` maps key patterns to classes.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import Annotated, Any, ClassVar, Literal, get_args, get_origin

import msgspec

# ----------------------------------------------------------------------------------------------------------
# Base


def _doc(description: str, **extra: Any) -> msgspec.Meta:
    return msgspec.Meta(description=description, extra=extra or None)


Stamp = Annotated[float, _doc("Publish time, UNIX seconds (UTC), publisher's clock", unit="s")]
SampleTime = Annotated[float, _doc("Time the data was sampled at its source, UNIX seconds (UTC)", unit="s")]


class Message(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Base of every wire message. Floats must be finite unless the field is Optional and None."""

    # subclasses may name float fields that are allowed to be NaN/inf (none do today)
    _allow_nonfinite: ClassVar[frozenset[str]] = frozenset()

    stamp_s: Stamp
    sample_time_s: SampleTime

    def __post_init__(self) -> None:
        # fast path: the class's scalar numeric fields summed at C speed (a NaN or inf among them makes the sum
        # non-finite; a finite sum proves them all finite); then only the fields that may hold lists or None
        plan = _CHECK_PLANS.get(self.__class__) or _check_plan(self.__class__)
        if plan is None:
            self._check_fields(self.__struct_fields__)
            return
        scalars, others = plan
        try:
            ok = math.isfinite(sum(scalars(self)))
        except (TypeError, OverflowError):  # a value of an unexpected type: the full check says what is wrong
            ok = False
        if not ok:
            self._check_fields(self.__struct_fields__)
        elif others:
            self._check_fields(others)

    def _check_fields(self, names: tuple[str, ...]) -> None:
        for name in names:
            value = getattr(self, name)
            if isinstance(value, float):
                if not math.isfinite(value) and name not in self._allow_nonfinite:
                    raise ValueError(f"field `{name}` must be finite, got {value!r}")
            elif isinstance(value, list | tuple):
                for i, item in enumerate(value):
                    if isinstance(item, float) and not math.isfinite(item):
                        raise ValueError(f"field `{name}[{i}]` must be finite, got {item!r}")


#: per Message class: (getter of its float/int/bool fields, names of the fields to check one by one), or None
_CHECK_PLANS: dict[type, tuple[Callable[[Any], tuple[Any, ...]], tuple[str, ...]] | None] = {}


def _check_plan(cls: type[Message]) -> tuple[Callable[[Any], tuple[Any, ...]], tuple[str, ...]] | None:
    """Split ``cls``'s fields by annotation: scalar numbers (float, int, bool: summed in one go), text (str, a
    Literal of strings, dicts: never a float, not inspected, as before), the rest (Optional, lists: one by one)."""
    try:
        fields = msgspec.structs.fields(cls)
    except Exception:  # noqa: BLE001 - unresolvable annotations: keep the field-by-field check for this class
        _CHECK_PLANS[cls] = None
        return None
    scalars: list[str] = []
    others: list[str] = []
    for f in fields:
        t = f.type
        while get_origin(t) is Annotated:
            t = get_args(t)[0]
        if t in (float, int, bool) and f.name not in cls._allow_nonfinite:
            scalars.append(f.name)
        elif t is str or get_origin(t) is dict or (get_origin(t) is Literal
                                                   and all(isinstance(a, str) for a in get_args(t))):
            continue
        else:
            others.append(f.name)
    if len(scalars) == 1:
        name = scalars[0]
        getter: Callable[[Any], tuple[Any, ...]] = lambda m: (getattr(m, name),)  # noqa: E731
    elif scalars:
        getter = operator.attrgetter(*scalars)
    else:
        getter = lambda m: ()  # noqa: E731
    plan = (getter, tuple(others))
    _CHECK_PLANS[cls] = plan
    return plan


def M(description: str, unit: str | None = None) -> msgspec.Meta:  # noqa: N802
    """Field metadata: a description (saying the frame) and a unit, for schema generation."""
    return _doc(description, **({"unit": unit} if unit else {}))


# ----------------------------------------------------------------------------------------------------------
# Health and liveliness

HealthStatus = Literal["starting", "ok", "degraded", "error", "stopping"]


class Health(Message, kw_only=True):
    """Heartbeat of a service, 1 Hz, on ``deckland/<scope>/health/<service>``."""

    service: str
    scope: str
    pid: int
    uptime_s: Annotated[float, M("Seconds since the service started", "s")]
    status: HealthStatus
    detail: str = ""
    counters: dict[str, int] = {}


# ----------------------------------------------------------------------------------------------------------
# RTK

RtkFix = Literal["fix", "float", "sbas", "dgps", "single", "ppp", "dr", "none"]

#: RTKLIB solution quality Q -> fix name
RTKLIB_Q: dict[int, RtkFix] = {1: "fix", 2: "float", 3: "sbas", 4: "dgps", 5: "single", 6: "ppp", 7: "dr", 0: "none"}


class RtkSolution(Message, kw_only=True):
    """One RTKLIB solution epoch of one rover, on ``deckland/<rover>/rtk/solution``.

    Position/velocity in NED about the configured origin (the RTK base). ``sample_time_s`` is the GNSS epoch
    (GPST converted to UNIX UTC)."""

    rover: str
    fix: RtkFix
    quality: Annotated[int, _doc("RTKLIB Q: 1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp, 7 dr")]
    num_sats: int
    lat_deg: Annotated[float, M("WGS84 latitude", "deg")]
    lon_deg: Annotated[float, M("WGS84 longitude", "deg")]
    height_m: Annotated[float, M("WGS84 ellipsoidal height", "m")]
    north_m: Annotated[float, M("Position north of the origin, NED", "m")]
    east_m: Annotated[float, M("Position east of the origin, NED", "m")]
    down_m: Annotated[float, M("Position below the origin, NED", "m")]
    has_velocity: bool
    vn_mps: Annotated[float, M("Velocity north, NED (0 if has_velocity is false)", "m/s")] = 0.0
    ve_mps: Annotated[float, M("Velocity east, NED (0 if has_velocity is false)", "m/s")] = 0.0
    vd_mps: Annotated[float, M("Velocity down, NED (0 if has_velocity is false)", "m/s")] = 0.0
    sd_north_m: Annotated[float, M("Standard deviation of north position", "m")]
    sd_east_m: Annotated[float, M("Standard deviation of east position", "m")]
    sd_down_m: Annotated[float, M("Standard deviation of down position", "m")]
    sd_vel_mps: Annotated[float, M("Largest standard deviation of the velocity components (0 if none)", "m/s")] = 0.0
    age_s: Annotated[float, M("Age of differential corrections (rover time - base time)", "s")]
    ratio: Annotated[float, M("Ambiguity-resolution ratio (0 if not attempted)")]
    source_format: Literal["llh", "xyz", "enu", "nmea"]


# ----------------------------------------------------------------------------------------------------------
# Platform (deck) estimate

DECK_FORECAST_STEP_S = 0.25
DECK_FORECAST_LEN = 25  # 0 .. 6 s ahead


class DeckState(Message, kw_only=True):
    """Estimated state of the landing deck, >= 20 Hz, on ``deckland/platform/state``.

    All positions NED about the RTK origin. ``sample_time_s`` is the time the estimate refers to."""

    valid: Annotated[bool, _doc("True when the estimate rests on fresh RTK data")]
    north_m: Annotated[float, M("Deck centre north, NED (Kalman estimate)", "m")]
    east_m: Annotated[float, M("Deck centre east, NED (Kalman estimate)", "m")]
    down_m: Annotated[float, M("Deck centre down, NED (Kalman estimate, no lag)", "m")]
    vn_mps: Annotated[float, M("Deck velocity north, NED", "m/s")]
    ve_mps: Annotated[float, M("Deck velocity east, NED", "m/s")]
    vd_mps: Annotated[float, M("Deck velocity down, NED (heave rate, positive = deck falling)", "m/s")]
    down_filtered_m: Annotated[float, M("Deck down through the thesis's first-order wave filter 1/(T s + 1), NED", "m")]
    mean_down_m: Annotated[float, M("Slowly varying mean deck down (heave removed), NED", "m")]
    heave_up_m: Annotated[float, M("Heave: deck height above its mean, up positive", "m")]
    heave_sigma_m: Annotated[float, M("Running standard deviation of heave", "m")]
    heading_rad: Annotated[float, M("Ship course over ground, NED, 0 = north, clockwise positive", "rad")]
    speed_mps: Annotated[float, M("Ship horizontal speed over ground", "m/s")]
    forecast_step_s: Annotated[float, M("Spacing of forecast_down_m samples", "s")] = DECK_FORECAST_STEP_S
    forecast_down_m: Annotated[
        list[float], _doc("Predicted deck down at sample_time_s + k*forecast_step_s, k = 0.., NED, m", unit="m")
    ] = []
    rtk_fix: RtkFix = "none"
    rtk_age_s: Annotated[float, M("Time since the last platform RTK sample at stamp_s", "s")] = 0.0
    sd_pos_m: Annotated[float, M("Estimated standard deviation of horizontal position", "m")] = 0.0


# ----------------------------------------------------------------------------------------------------------
# Autopilot (from the MAVLink gateway)


class AutopilotOdometry(Message, kw_only=True):
    """Vehicle state from the autopilot, on ``deckland/<v>/autopilot/odometry``.

    Position/velocity in the **autopilot local NED** frame (EKF origin), attitude ZYX Euler NED->body."""

    time_boot_s: Annotated[float, M("Autopilot time since boot of the sample", "s")]
    north_m: Annotated[float, M("LOCAL_POSITION_NED x, autopilot local NED", "m")]
    east_m: Annotated[float, M("LOCAL_POSITION_NED y, autopilot local NED", "m")]
    down_m: Annotated[float, M("LOCAL_POSITION_NED z, autopilot local NED", "m")]
    vn_mps: Annotated[float, M("Velocity north, autopilot local NED", "m/s")]
    ve_mps: Annotated[float, M("Velocity east, autopilot local NED", "m/s")]
    vd_mps: Annotated[float, M("Velocity down, autopilot local NED", "m/s")]
    roll_rad: Annotated[float, M("Roll, ZYX Euler NED->body FRD", "rad")]
    pitch_rad: Annotated[float, M("Pitch, ZYX Euler NED->body FRD", "rad")]
    yaw_rad: Annotated[float, M("Yaw (heading), ZYX Euler NED->body FRD, 0 = north", "rad")]


LandedState = Literal["undefined", "on_ground", "in_air", "takeoff", "landing"]


class AutopilotStatus(Message, kw_only=True):
    """Autopilot status from HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, GLOBAL_POSITION_INT, ~2-10 Hz,
    on ``deckland/<v>/autopilot/status``."""

    connected: Annotated[bool, _doc("A HEARTBEAT arrived within the link timeout")]
    mode: Annotated[str, _doc("ArduCopter mode name (GUIDED, LOITER, ...) or UNKNOWN(n)")]
    custom_mode: int
    armed: bool
    system_status: int
    landed_state: LandedState = "undefined"
    battery_voltage_v: Annotated[float, M("Battery voltage", "V")] = 0.0
    battery_remaining_pct: Annotated[float, M("Battery remaining, -1 unknown", "%")] = -1.0
    lat_deg: Annotated[float, M("GLOBAL_POSITION_INT latitude", "deg")] = 0.0
    lon_deg: Annotated[float, M("GLOBAL_POSITION_INT longitude", "deg")] = 0.0
    alt_amsl_m: Annotated[float, M("GLOBAL_POSITION_INT altitude above mean sea level", "m")] = 0.0
    relative_alt_m: Annotated[float, M("GLOBAL_POSITION_INT altitude above home", "m")] = 0.0
    heartbeat_age_s: Annotated[float, M("Seconds since the last autopilot HEARTBEAT", "s")] = 0.0
    forwarding: Annotated[bool, _doc("The gateway is forwarding controller setpoints now")] = False
    hold_reason: Annotated[str, _doc("Why the gateway is not forwarding (empty when forwarding)")] = ""
    setpoints_sent: int = 0


AutopilotAction = Literal["arm", "disarm", "force_disarm", "takeoff", "set_mode"]


class AutopilotCommand(Message, kw_only=True):
    """A command for the autopilot, on ``deckland/<v>/autopilot/command``; answered by CommandResult."""

    id: str
    action: AutopilotAction
    mode: Annotated[str, _doc("Mode name for set_mode (GUIDED, LOITER, RTL, LAND, BRAKE, STABILIZE)")] = ""
    altitude_m: Annotated[float, M("Takeoff altitude above home (takeoff only)", "m")] = 0.0


class CommandResult(Message, kw_only=True):
    """Outcome of a command, on ``.../command_result`` topics, reported by the service that executed it."""

    id: str
    command: str
    accepted: bool
    service: str
    result: Annotated[int, _doc("MAV_RESULT for autopilot commands; 0 accepted, 4 failed/refused otherwise")] = 0
    reason: str = ""


# ----------------------------------------------------------------------------------------------------------
# Controller


class VelocityCommand(Message, kw_only=True):
    """Velocity setpoint for the autopilot, >= 20 Hz while engaged, on ``deckland/<v>/controller/command``.

    Velocities in NED (the autopilot's local NED has the same axes). ``yaw_rad`` is the heading to hold."""

    engaged: Annotated[bool, _doc("False: the controller is idle and this setpoint must not be flown")]
    vn_mps: Annotated[float, M("Velocity north, NED", "m/s")]
    ve_mps: Annotated[float, M("Velocity east, NED", "m/s")]
    vd_mps: Annotated[float, M("Velocity down, NED (positive = descend)", "m/s")]
    yaw_rad: Annotated[float, M("Heading to hold, NED, 0 = north", "rad")]
    err_north_m: Annotated[float, M("Deck centre minus vehicle, north, NED", "m")] = 0.0
    err_east_m: Annotated[float, M("Deck centre minus vehicle, east, NED", "m")] = 0.0
    horizontal_error_m: Annotated[float, M("Horizontal distance vehicle - deck centre", "m")] = 0.0
    height_above_deck_m: Annotated[float, M("Vehicle height above the deck (deck down - vehicle down)", "m")] = 0.0
    height_ref_m: Annotated[float, M("Height above the deck the controller is tracking", "m")] = 0.0
    vehicle_source: Literal["rtk", "autopilot", "none"] = "none"


# ----------------------------------------------------------------------------------------------------------
# Landing state machine

FsmStateName = Literal[
    "IDLE", "TAKEOFF", "HOVER", "DESCENT", "FINAL", "TOUCHDOWN", "LANDED", "ABORT", "FAILSAFE"
]


class FsmState(Message, kw_only=True):
    """Landing state machine status and the reference the controller tracks, >= 10 Hz,
    on ``deckland/<v>/fsm/state``."""

    state: FsmStateName
    time_in_state_s: Annotated[float, M("Time since entering the state", "s")]
    land_requested: bool
    land_permission: bool
    permission_policy: str
    retries: Annotated[int, _doc("Go-arounds in the current landing attempt")]
    attempt: Annotated[int, _doc("Landing attempts since start (one per land command)")]
    reason: Annotated[str, _doc("Why the last transition happened")]
    data_ok: Annotated[bool, _doc("Deck and vehicle data fresh and RTK fixed")]
    # reference for the controller
    engaged: Annotated[bool, _doc("Controller should fly (velocity control)")]
    height_ref_m: Annotated[float, M("Height above the deck to hold", "m")]
    descent_rate_mps: Annotated[float, M("Rate at which the FSM lowers height_ref_m (feedforward), positive down", "m/s")]
    use_filtered_deck: Annotated[bool, _doc("Track the wave-filtered deck height (high) or the raw one (low)")]
    touchdown: Annotated[bool, _doc("Final push onto the deck: track deck velocity, descend at descent_rate")] = False
    horizontal_error_m: Annotated[float, M("Horizontal distance vehicle - deck centre", "m")] = 0.0
    height_above_deck_m: Annotated[float, M("Vehicle height above the deck", "m")] = 0.0
    in_large_cylinder: bool = False
    in_small_cylinder: bool = False


OperatorCommandName = Literal["takeoff", "land", "abort", "disarm", "hold"]


class OperatorCommand(Message, kw_only=True):
    """An operator's command for the FSM, on ``deckland/<v>/fsm/command``; answered on fsm/command_result."""

    id: str
    command: OperatorCommandName
    source: str = "groundstation"


# ----------------------------------------------------------------------------------------------------------
# Simulation ground truth

ContactOutcome = Literal["landed", "hard_landing", "missed_deck", "crashed"]


class SimTruth(Message, kw_only=True):
    """Ground truth from the simulator, ~20 Hz, on ``deckland/sim/truth``. NED about the RTK origin."""

    sim_time_s: Annotated[float, M("Simulated time since the sim started", "s")]
    vehicle_north_m: Annotated[float, M("Vehicle centre of mass north, NED", "m")]
    vehicle_east_m: Annotated[float, M("Vehicle centre of mass east, NED", "m")]
    vehicle_down_m: Annotated[float, M("Vehicle centre of mass down, NED", "m")]
    vehicle_vn_mps: Annotated[float, M("Vehicle velocity north, NED", "m/s")]
    vehicle_ve_mps: Annotated[float, M("Vehicle velocity east, NED", "m/s")]
    vehicle_vd_mps: Annotated[float, M("Vehicle velocity down, NED", "m/s")]
    vehicle_roll_rad: Annotated[float, M("Vehicle roll, ZYX Euler", "rad")]
    vehicle_pitch_rad: Annotated[float, M("Vehicle pitch, ZYX Euler", "rad")]
    vehicle_yaw_rad: Annotated[float, M("Vehicle yaw, ZYX Euler", "rad")]
    deck_north_m: Annotated[float, M("Deck centre north, NED", "m")]
    deck_east_m: Annotated[float, M("Deck centre east, NED", "m")]
    deck_down_m: Annotated[float, M("Deck centre down, NED", "m")]
    deck_vn_mps: Annotated[float, M("Deck velocity north, NED", "m/s")]
    deck_ve_mps: Annotated[float, M("Deck velocity east, NED", "m/s")]
    deck_vd_mps: Annotated[float, M("Deck velocity down, NED", "m/s")]
    deck_roll_rad: Annotated[float, M("Deck roll", "rad")]
    deck_pitch_rad: Annotated[float, M("Deck pitch", "rad")]
    ship_heading_rad: Annotated[float, M("Ship heading, NED", "rad")]
    wind_n_mps: Annotated[float, M("Wind at the vehicle (mean + gust) toward north, NED", "m/s")]
    wind_e_mps: Annotated[float, M("Wind at the vehicle toward east, NED", "m/s")]
    wind_d_mps: Annotated[float, M("Wind at the vehicle toward down, NED", "m/s")]
    sea_state: int
    armed: bool
    mode: str
    on_deck: Annotated[bool, _doc("The vehicle rests on the deck")]
    deck_radius_m: Annotated[float, M("Radius of the landing deck", "m")]


class ContactEvent(Message, kw_only=True):
    """First contact of the vehicle with the deck or the sea after takeoff, on ``deckland/sim/contact``."""

    sim_time_s: Annotated[float, M("Simulated time of contact", "s")]
    outcome: ContactOutcome
    touchdown_error_m: Annotated[float, M("Horizontal distance from the deck centre at contact", "m")]
    touchdown_rel_vz_mps: Annotated[float, M("Closing speed vehicle - deck at contact, positive = approaching", "m/s")]
    deck_tilt_rad: Annotated[float, M("Deck tilt from horizontal at contact", "rad")]
    vehicle_tilt_rad: Annotated[float, M("Vehicle tilt from horizontal at contact", "rad")]
    detail: str = ""
    touchdown_north_m: Annotated[float, M("Vehicle centre minus deck centre at contact, north, NED", "m")] = 0.0
    touchdown_east_m: Annotated[float, M("Vehicle centre minus deck centre at contact, east, NED", "m")] = 0.0


# ----------------------------------------------------------------------------------------------------------
# Parameters


class ParamDefinition(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    name: str
    type: Literal["float", "int", "bool", "str"]
    default: float | int | bool | str
    unit: str = ""
    min: float | None = None
    max: float | None = None
    choices: list[str] = []
    description: str = ""


class ParamState(Message, kw_only=True):
    """A service's current parameter values and their definitions, on ``deckland/<scope>/params/<service>``
    (published at start and after every change; also answered by a queryable on the same key)."""

    service: str
    scope: str
    revision: Annotated[int, _doc("Increments on every accepted change")]
    values: dict[str, float | int | bool | str]
    definitions: list[ParamDefinition] = []


class ParamUpdate(Message, kw_only=True):
    """Request to change parameters, on ``deckland/<scope>/params/<service>/set``."""

    id: str
    values: dict[str, float | int | bool | str]


class ParamUpdateResult(Message, kw_only=True):
    """Answer to a ParamUpdate, on ``deckland/<scope>/params/<service>/result``. All-or-nothing."""

    id: str
    accepted: bool
    errors: dict[str, str] = {}
    values: dict[str, float | int | bool | str] = {}


# ----------------------------------------------------------------------------------------------------------
# Key pattern -> schema (for the recorder, the UI and tests). Patterns use zenoh wildcards.

TOPIC_SCHEMAS: dict[str, type[Message]] = {
    "deckland/*/rtk/solution": RtkSolution,
    "deckland/platform/state": DeckState,
    "deckland/*/autopilot/odometry": AutopilotOdometry,
    "deckland/*/autopilot/status": AutopilotStatus,
    "deckland/*/autopilot/command": AutopilotCommand,
    "deckland/*/autopilot/command_result": CommandResult,
    "deckland/*/controller/command": VelocityCommand,
    "deckland/*/fsm/state": FsmState,
    "deckland/*/fsm/command": OperatorCommand,
    "deckland/*/fsm/command_result": CommandResult,
    "deckland/sim/truth": SimTruth,
    "deckland/sim/contact": ContactEvent,
    "deckland/*/health/*": Health,
    "deckland/*/params/*": ParamState,
    "deckland/*/params/*/set": ParamUpdate,
    "deckland/*/params/*/result": ParamUpdateResult,
}


def schema_for_key(key: str) -> type[Message] | None:
    """The message class carried on a concrete key, or None if the key is not a deckland topic."""
    parts = key.split("/")
    for pattern, cls in TOPIC_SCHEMAS.items():
        pp = pattern.split("/")
        if len(pp) == len(parts) and all(p == "*" or p == k for p, k in zip(pp, parts, strict=True)):
            return cls
    return None
