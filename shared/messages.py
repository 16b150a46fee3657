"""One schema per topic. Every field says its unit (in its name) and its frame (in its description).

Frames:
- **NED**: north-east-down, metres, about the RTK origin (the base station). Vehicle and deck positions are in this frame.
- **autopilot local NED**: ArduPilot's LOCAL_POSITION_NED frame, about the EKF origin (home); not the RTK origin.
- **body FRD**: forward-right-down, attached to the vehicle.

Times (all in seconds):
- ``stamp_s``: when the publisher made the message, UNIX time (UTC) on the publisher's clock.
- ``sample_time_s``: when the data itself was sampled by its source (GNSS epoch for RTK solutions,
  autopilot sample for telemetry), UNIX time (UTC). Consumers compensate latency with it.

Topics (key, schema, QoS) are declared in :mod:`deckland.shared.graph`, which maps keys to these classes.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import Annotated, Any, ClassVar, Literal, get_args, get_origin

import msgspec

# ----------------------------------------------------------------------------------------------------------
# Base


def _doc(description: str, rng: tuple[float, float] | None = None, **extra: Any) -> msgspec.Meta:
    lo, hi = rng if rng is not None else (None, None)
    return msgspec.Meta(description=description, ge=lo, le=hi, extra=extra or None)


# Physical bounds (inclusive) of the wire fields. msgspec checks them on decode (in C) and writes them into the
# JSON Schema (minimum/maximum, maxLength, maxItems), so the MCAP's schema carries them too. Building a message
# in Python does not check them: publishers of untrusted data validate with :func:`deckland.shared.codec.validate`.
TIME_MAX_S = 4.1e9  #: 2099-12: stamps, sample times and durations lie in 0 .. TIME_MAX_S
TIME = (0.0, TIME_MAX_S)
POS = (-1.0e6, 1.0e6)  #: NED positions and differences of positions, m (1000 km about the origin)
DIST = (0.0, 1.0e6)  #: distances, m
HEIGHT = (-1.0e3, 1.0e5)  #: WGS84 ellipsoidal / MSL heights, m
LAT = (-90.0, 90.0)
LON = (-180.0, 180.0)
VEL = (-1.0e3, 1.0e3)  #: velocity components, m/s
ACCEL = (-1.0e2, 1.0e2)  #: acceleration components, m/s^2
SPEED = (0.0, 1.0e3)
ANGLE = (-2.0 * math.pi, 2.0 * math.pi)  #: headings and Euler angles, either convention (-pi..pi or 0..2pi)
TILT = (0.0, math.pi)
SD = (0.0, 1.0e5)  #: standard deviations, m or m/s
HEAVE = (-1.0e3, 1.0e3)  #: wave heave, m
COUNT = (0, 2**62)  #: counters, revisions, attempts
NAME_MAX = 128  #: ids, names of services, scopes, rovers, modes
TEXT_MAX = 4096  #: free text (reasons, details)
ITEMS_MAX = 1024  #: entries of lists and dicts

Name = Annotated[str, msgspec.Meta(max_length=NAME_MAX)]
Text = Annotated[str, msgspec.Meta(max_length=TEXT_MAX)]
Stamp = Annotated[float, _doc("Publish time, UNIX seconds (UTC), publisher's clock", TIME, unit="s")]
SampleTime = Annotated[float, _doc("Time the data was sampled at its source, UNIX seconds (UTC)", TIME, unit="s")]


class Message(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Base of every wire message. Floats must be finite unless the field is Optional and None."""

    # subclasses may name float fields that are allowed to be NaN/inf (none do today)
    _allow_nonfinite: ClassVar[frozenset[str]] = frozenset()

    stamp_s: Stamp
    sample_time_s: SampleTime

    def check_consistency(self) -> None:
        """Cross-field checks, run by :func:`deckland.shared.codec.decode` and ``validate`` (not on construction:
        tests build simplified messages). Raises ValueError. Subclasses override; the base has none."""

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
                try:  # as for the scalars: a finite sum proves every item finite (forecasts: 24 floats, 25 Hz)
                    if math.isfinite(sum(value)):
                        continue
                except (TypeError, OverflowError):  # not all numbers: item by item
                    pass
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


def M(description: str, unit: str | None = None, rng: tuple[float, float] | None = None) -> msgspec.Meta:  # noqa: N802
    """Field metadata: a description (saying the frame), a unit and the physical bounds ``rng`` (inclusive)."""
    return _doc(description, rng, **({"unit": unit} if unit else {}))


# ----------------------------------------------------------------------------------------------------------
# Health and liveliness

HealthStatus = Literal["starting", "ok", "degraded", "error", "stopping"]


class Health(Message, kw_only=True):
    """Heartbeat of a service, 1 Hz, on ``deckland/<scope>/health/<service>``."""

    service: Name
    scope: Name
    pid: Annotated[int, _doc("Process id", (0, 2**31 - 1))]
    uptime_s: Annotated[float, M("Seconds since the service started", "s", TIME)]
    status: HealthStatus
    detail: Text = ""
    counters: Annotated[dict[Name, int], msgspec.Meta(max_length=ITEMS_MAX)] = {}


# ----------------------------------------------------------------------------------------------------------
# RTK

RtkFix = Literal["fix", "float", "sbas", "dgps", "single", "ppp", "dr", "none"]

#: RTKLIB solution quality Q -> fix name
RTKLIB_Q: dict[int, RtkFix] = {1: "fix", 2: "float", 3: "sbas", 4: "dgps", 5: "single", 6: "ppp", 7: "dr", 0: "none"}


class RtkSolution(Message, kw_only=True):
    """One RTKLIB solution epoch of one rover, on ``deckland/<rover>/rtk/solution``.

    Position/velocity in NED about the configured origin (the RTK base). ``sample_time_s`` is the GNSS epoch
    (GPST converted to UNIX UTC). On the wire ``fix`` is the name of ``quality`` (RTKLIB_Q) and the velocity
    fields are 0 when ``has_velocity`` is false."""

    rover: Name
    fix: RtkFix
    quality: Annotated[int, _doc("RTKLIB Q: 1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp, 7 dr", (1, 7))]
    num_sats: Annotated[int, _doc("Satellites used", (0, 255))]
    lat_deg: Annotated[float, M("WGS84 latitude", "deg", LAT)]
    lon_deg: Annotated[float, M("WGS84 longitude", "deg", LON)]
    height_m: Annotated[float, M("WGS84 ellipsoidal height", "m", HEIGHT)]
    north_m: Annotated[float, M("Position north of the origin, NED", "m", POS)]
    east_m: Annotated[float, M("Position east of the origin, NED", "m", POS)]
    down_m: Annotated[float, M("Position below the origin, NED", "m", POS)]
    has_velocity: bool
    vn_mps: Annotated[float, M("Velocity north, NED (0 if has_velocity is false)", "m/s", VEL)] = 0.0
    ve_mps: Annotated[float, M("Velocity east, NED (0 if has_velocity is false)", "m/s", VEL)] = 0.0
    vd_mps: Annotated[float, M("Velocity down, NED (0 if has_velocity is false)", "m/s", VEL)] = 0.0
    sd_north_m: Annotated[float, M("Standard deviation of north position", "m", SD)]
    sd_east_m: Annotated[float, M("Standard deviation of east position", "m", SD)]
    sd_down_m: Annotated[float, M("Standard deviation of down position", "m", SD)]
    sd_vel_mps: Annotated[float, M("Largest standard deviation of the velocity components (0 if none)", "m/s",
                                   SD)] = 0.0
    age_s: Annotated[float, M("Age of differential corrections (rover time - base time)", "s", (-1.0e3, 1.0e5))]
    ratio: Annotated[float, M("Ambiguity-resolution ratio (0 if not attempted)", None, (0.0, 1.0e3))]
    source_format: Literal["llh", "xyz", "enu", "nmea"]

    def check_consistency(self) -> None:
        if RTKLIB_Q.get(self.quality) != self.fix:
            raise ValueError(f"fix {self.fix!r} disagrees with quality {self.quality}")
        if not self.has_velocity and (self.vn_mps or self.ve_mps or self.vd_mps or self.sd_vel_mps):
            raise ValueError("velocity fields must be 0 when has_velocity is false")


# ----------------------------------------------------------------------------------------------------------
# Platform (deck) estimate

DECK_FORECAST_STEP_S = 0.25
DECK_FORECAST_LEN = 25  # 0 .. 6 s ahead


class DeckState(Message, kw_only=True):
    """Estimated state of the landing deck, >= 20 Hz, on ``deckland/platform/state``.

    All positions NED about the RTK origin. ``sample_time_s`` is the time the estimate refers to."""

    valid: Annotated[bool, _doc("True when the estimate rests on fresh RTK data")]
    north_m: Annotated[float, M("Deck centre north, NED (Kalman estimate)", "m", POS)]
    east_m: Annotated[float, M("Deck centre east, NED (Kalman estimate)", "m", POS)]
    down_m: Annotated[float, M("Deck centre down, NED (Kalman estimate, no lag)", "m", POS)]
    vn_mps: Annotated[float, M("Deck velocity north, NED", "m/s", VEL)]
    ve_mps: Annotated[float, M("Deck velocity east, NED", "m/s", VEL)]
    vd_mps: Annotated[float, M("Deck velocity down, NED (heave rate, positive = deck falling)", "m/s", VEL)]
    down_filtered_m: Annotated[float, M("Deck down through the thesis's first-order wave filter 1/(T s + 1), NED",
                                        "m", POS)]
    mean_down_m: Annotated[float, M("Slowly varying mean deck down (heave removed), NED", "m", POS)]
    heave_up_m: Annotated[float, M("Heave: deck height above its mean, up positive", "m", HEAVE)]
    heave_sigma_m: Annotated[float, M("Running standard deviation of heave", "m", SD)]
    heading_rad: Annotated[float, M("Ship course over ground, NED, 0 = north, clockwise positive", "rad", ANGLE)]
    speed_mps: Annotated[float, M("Ship horizontal speed over ground", "m/s", SPEED)]
    forecast_step_s: Annotated[float, M("Spacing of forecast_down_m samples", "s", (0.0, 60.0))] = \
        DECK_FORECAST_STEP_S
    forecast_down_m: Annotated[
        list[Annotated[float, msgspec.Meta(ge=POS[0], le=POS[1])]],
        _doc("Predicted deck down at sample_time_s + k*forecast_step_s, k = 0.., NED, m", unit="m"),
        msgspec.Meta(max_length=ITEMS_MAX),
    ] = []
    rtk_fix: RtkFix = "none"
    rtk_age_s: Annotated[float, M("Time since the last platform RTK sample at stamp_s", "s", TIME)] = 0.0
    sd_pos_m: Annotated[float, M("Estimated standard deviation of horizontal position", "m", SD)] = 0.0
    forecast_sigma_m: Annotated[
        list[Annotated[float, msgspec.Meta(ge=SD[0], le=SD[1])]],
        _doc("Standard deviation of each forecast_down_m sample (the model's uncertainty band); empty: unknown",
             unit="m"),
        msgspec.Meta(max_length=ITEMS_MAX),
    ] = []


# ----------------------------------------------------------------------------------------------------------
# Autopilot (from the MAVLink gateway)


class AutopilotOdometry(Message, kw_only=True):
    """Vehicle state from the autopilot, on ``deckland/<v>/autopilot/odometry``.

    Position/velocity in the **autopilot local NED** frame (EKF origin), attitude ZYX Euler NED->body."""

    time_boot_s: Annotated[float, M("Autopilot time since boot of the sample", "s", TIME)]
    north_m: Annotated[float, M("LOCAL_POSITION_NED x, autopilot local NED", "m", POS)]
    east_m: Annotated[float, M("LOCAL_POSITION_NED y, autopilot local NED", "m", POS)]
    down_m: Annotated[float, M("LOCAL_POSITION_NED z, autopilot local NED", "m", POS)]
    vn_mps: Annotated[float, M("Velocity north, autopilot local NED", "m/s", VEL)]
    ve_mps: Annotated[float, M("Velocity east, autopilot local NED", "m/s", VEL)]
    vd_mps: Annotated[float, M("Velocity down, autopilot local NED", "m/s", VEL)]
    roll_rad: Annotated[float, M("Roll, ZYX Euler NED->body FRD", "rad", ANGLE)]
    pitch_rad: Annotated[float, M("Pitch, ZYX Euler NED->body FRD", "rad", ANGLE)]
    yaw_rad: Annotated[float, M("Yaw (heading), ZYX Euler NED->body FRD, 0 = north", "rad", ANGLE)]


LandedState = Literal["undefined", "on_ground", "in_air", "takeoff", "landing"]


class AutopilotStatus(Message, kw_only=True):
    """Autopilot status from HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, GLOBAL_POSITION_INT, ~2-10 Hz,
    on ``deckland/<v>/autopilot/status``."""

    connected: Annotated[bool, _doc("A HEARTBEAT arrived within the link timeout")]
    mode: Annotated[str, _doc("ArduCopter mode name (GUIDED, LOITER, ...) or UNKNOWN(n)"),
                    msgspec.Meta(max_length=NAME_MAX)]
    custom_mode: Annotated[int, _doc("HEARTBEAT custom_mode (uint32), -1 before the first", (-1, 2**32 - 1))]
    armed: bool
    system_status: Annotated[int, _doc("HEARTBEAT system_status (MAV_STATE)", (0, 255))]
    landed_state: LandedState = "undefined"
    battery_voltage_v: Annotated[float, M("Battery voltage", "V", (0.0, 1.0e3))] = 0.0
    battery_remaining_pct: Annotated[float, M("Battery remaining, -1 unknown", "%", (-1.0, 100.0))] = -1.0
    lat_deg: Annotated[float, M("GLOBAL_POSITION_INT latitude", "deg", LAT)] = 0.0
    lon_deg: Annotated[float, M("GLOBAL_POSITION_INT longitude", "deg", LON)] = 0.0
    alt_amsl_m: Annotated[float, M("GLOBAL_POSITION_INT altitude above mean sea level", "m", HEIGHT)] = 0.0
    relative_alt_m: Annotated[float, M("GLOBAL_POSITION_INT altitude above home", "m", (-1.0e5, 1.0e5))] = 0.0
    heartbeat_age_s: Annotated[float, M("Seconds since the last autopilot HEARTBEAT", "s", TIME)] = 0.0
    forwarding: Annotated[bool, _doc("The gateway is forwarding controller setpoints now")] = False
    hold_reason: Annotated[str, _doc("Why the gateway is not forwarding (empty when forwarding)"),
                           msgspec.Meta(max_length=TEXT_MAX)] = ""
    setpoints_sent: Annotated[int, _doc("Setpoints forwarded since start", COUNT)] = 0


AutopilotAction = Literal["arm", "disarm", "force_disarm", "takeoff", "set_mode"]


class AutopilotCommand(Message, kw_only=True):
    """A command for the autopilot, on ``deckland/<v>/autopilot/command``; answered by CommandResult."""

    id: Name
    action: AutopilotAction
    mode: Annotated[str, _doc("Mode name for set_mode (GUIDED, LOITER, RTL, LAND, BRAKE, STABILIZE)"),
                    msgspec.Meta(max_length=NAME_MAX)] = ""
    altitude_m: Annotated[float, M("Takeoff altitude above home (takeoff only)", "m", (0.0, 1.0e4))] = 0.0
    source: Annotated[str, _doc("Who sends it: 'fsm' (the airborne FSM) or 'groundstation' (the operator's UI)"),
                      msgspec.Meta(max_length=NAME_MAX)] = ""
    confirmation: Annotated[str, _doc("force_disarm in flight: the operator's confirmation, "
                                      "force_disarm_confirmation(id), set by the ground station's dialog"),
                            msgspec.Meta(max_length=TEXT_MAX)] = ""


#: the ``source`` of an AutopilotCommand from the ground station (the gateway's force_disarm rule)
GROUNDSTATION_SOURCE = "groundstation"


def force_disarm_confirmation(command_id: str) -> str:
    """What the ground station's confirmation dialog puts in ``AutopilotCommand.confirmation`` of a force_disarm.

    Not a secret and not an authentication: zenoh gives a subscriber no authenticated sender, so who may publish
    autopilot commands at all is the routers' access control (the ground computer, the operators, the airborne
    loopback). This token says that a human confirmed this very command (it names its id), so that nothing sends an
    in-flight kill by accident: a script, a replayed log, a bug that fills in the wrong action."""
    return f"operator confirmed force_disarm {command_id}"


class CommandResult(Message, kw_only=True):
    """Outcome of a command, on ``.../command_result`` topics, reported by the service that executed it."""

    id: Name
    command: Name
    accepted: bool
    service: Name
    result: Annotated[int, _doc("MAV_RESULT for autopilot commands; 0 accepted, 4 failed/refused otherwise",
                                (0, 255))] = 0
    reason: Text = ""


# ----------------------------------------------------------------------------------------------------------
# Controller


class VelocityCommand(Message, kw_only=True):
    """Velocity setpoint for the autopilot, >= 20 Hz while engaged, on ``deckland/<v>/controller/command``.

    Velocities in NED (the autopilot's local NED has the same axes). ``yaw_rad`` is the heading to hold."""

    engaged: Annotated[bool, _doc("False: the controller is idle and this setpoint must not be flown")]
    vn_mps: Annotated[float, M("Velocity north, NED", "m/s", VEL)]
    ve_mps: Annotated[float, M("Velocity east, NED", "m/s", VEL)]
    vd_mps: Annotated[float, M("Velocity down, NED (positive = descend)", "m/s", VEL)]
    yaw_rad: Annotated[float, M("Heading to hold, NED, 0 = north", "rad", ANGLE)]
    ad_mps2: Annotated[float, M("Acceleration down fed forward with the velocity, NED (the deck's heave "
                                "acceleration; 0: none)", "m/s^2", ACCEL)] = 0.0
    err_north_m: Annotated[float, M("Deck centre minus vehicle, north, NED", "m", POS)] = 0.0
    err_east_m: Annotated[float, M("Deck centre minus vehicle, east, NED", "m", POS)] = 0.0
    horizontal_error_m: Annotated[float, M("Horizontal distance vehicle - deck centre", "m", DIST)] = 0.0
    height_above_deck_m: Annotated[float, M("Vehicle height above the deck (deck down - vehicle down)", "m",
                                            POS)] = 0.0
    height_ref_m: Annotated[float, M("Height above the deck the controller is tracking", "m", POS)] = 0.0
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
    time_in_state_s: Annotated[float, M("Time since entering the state", "s", TIME)]
    land_requested: bool
    land_permission: bool
    permission_policy: Name
    retries: Annotated[int, _doc("Go-arounds in the current landing attempt", COUNT)]
    attempt: Annotated[int, _doc("Landing attempts since start (one per land command)", COUNT)]
    reason: Annotated[str, _doc("Why the last transition happened"), msgspec.Meta(max_length=TEXT_MAX)]
    data_ok: Annotated[bool, _doc("Deck and vehicle data fresh and RTK fixed")]
    # reference for the controller
    engaged: Annotated[bool, _doc("Controller should fly (velocity control)")]
    height_ref_m: Annotated[float, M("Height above the deck to hold", "m", POS)]
    descent_rate_mps: Annotated[float, M("Rate at which the FSM lowers height_ref_m (feedforward), positive down",
                                         "m/s", VEL)]
    use_filtered_deck: Annotated[bool, _doc("Track the wave-filtered deck height (high) or the raw one (low)")]
    touchdown: Annotated[bool, _doc("Final push onto the deck: track deck velocity, descend at descent_rate")] = False
    horizontal_error_m: Annotated[float, M("Horizontal distance vehicle - deck centre", "m", DIST)] = 0.0
    height_above_deck_m: Annotated[float, M("Vehicle height above the deck", "m", POS)] = 0.0
    in_large_cylinder: bool = False
    in_small_cylinder: bool = False
    failsafe_height_m: Annotated[float, M("Height above the deck FAILSAFE would hold now (the small cylinder's top "
                                          "plus the deck's heave crests): where the controller climbs when the FSM "
                                          "goes silent", "m", POS)] = 0.0


OperatorCommandName = Literal["takeoff", "land", "abort", "disarm", "hold"]


class OperatorCommand(Message, kw_only=True):
    """An operator's command for the FSM, on ``deckland/<v>/fsm/command``; answered on fsm/command_result."""

    id: Name
    command: OperatorCommandName
    source: Name = "groundstation"


# ----------------------------------------------------------------------------------------------------------
# Simulation ground truth

ContactOutcome = Literal["landed", "hard_landing", "missed_deck", "crashed"]


class SimTruth(Message, kw_only=True):
    """Ground truth from the simulator, ~20 Hz, on ``deckland/sim/truth``. NED about the RTK origin."""

    sim_time_s: Annotated[float, M("Simulated time since the sim started", "s", TIME)]
    vehicle_north_m: Annotated[float, M("Vehicle centre of mass north, NED", "m", POS)]
    vehicle_east_m: Annotated[float, M("Vehicle centre of mass east, NED", "m", POS)]
    vehicle_down_m: Annotated[float, M("Vehicle centre of mass down, NED", "m", POS)]
    vehicle_vn_mps: Annotated[float, M("Vehicle velocity north, NED", "m/s", VEL)]
    vehicle_ve_mps: Annotated[float, M("Vehicle velocity east, NED", "m/s", VEL)]
    vehicle_vd_mps: Annotated[float, M("Vehicle velocity down, NED", "m/s", VEL)]
    vehicle_roll_rad: Annotated[float, M("Vehicle roll, ZYX Euler", "rad", ANGLE)]
    vehicle_pitch_rad: Annotated[float, M("Vehicle pitch, ZYX Euler", "rad", ANGLE)]
    vehicle_yaw_rad: Annotated[float, M("Vehicle yaw, ZYX Euler", "rad", ANGLE)]
    deck_north_m: Annotated[float, M("Deck centre north, NED", "m", POS)]
    deck_east_m: Annotated[float, M("Deck centre east, NED", "m", POS)]
    deck_down_m: Annotated[float, M("Deck centre down, NED", "m", POS)]
    deck_vn_mps: Annotated[float, M("Deck velocity north, NED", "m/s", VEL)]
    deck_ve_mps: Annotated[float, M("Deck velocity east, NED", "m/s", VEL)]
    deck_vd_mps: Annotated[float, M("Deck velocity down, NED", "m/s", VEL)]
    deck_roll_rad: Annotated[float, M("Deck roll", "rad", ANGLE)]
    deck_pitch_rad: Annotated[float, M("Deck pitch", "rad", ANGLE)]
    ship_heading_rad: Annotated[float, M("Ship heading, NED", "rad", ANGLE)]
    wind_n_mps: Annotated[float, M("Wind at the vehicle (mean + gust) toward north, NED", "m/s", VEL)]
    wind_e_mps: Annotated[float, M("Wind at the vehicle toward east, NED", "m/s", VEL)]
    wind_d_mps: Annotated[float, M("Wind at the vehicle toward down, NED", "m/s", VEL)]
    sea_state: Annotated[int, _doc("Douglas sea state", (0, 9))]
    armed: bool
    mode: Name
    on_deck: Annotated[bool, _doc("The vehicle rests on the deck")]
    deck_radius_m: Annotated[float, M("Radius of the landing deck", "m", (0.0, 1.0e3))]


class ContactEvent(Message, kw_only=True):
    """First contact of the vehicle with the deck or the sea after takeoff, on ``deckland/sim/contact``."""

    sim_time_s: Annotated[float, M("Simulated time of contact", "s", TIME)]
    outcome: ContactOutcome
    touchdown_error_m: Annotated[float, M("Horizontal distance from the deck centre at contact", "m", DIST)]
    touchdown_rel_vz_mps: Annotated[float, M("Closing speed vehicle - deck at contact, positive = approaching",
                                             "m/s", VEL)]
    deck_tilt_rad: Annotated[float, M("Deck tilt from horizontal at contact", "rad", TILT)]
    vehicle_tilt_rad: Annotated[float, M("Vehicle tilt from horizontal at contact", "rad", TILT)]
    detail: Text = ""
    touchdown_north_m: Annotated[float, M("Vehicle centre minus deck centre at contact, north, NED", "m", POS)] = 0.0
    touchdown_east_m: Annotated[float, M("Vehicle centre minus deck centre at contact, east, NED", "m", POS)] = 0.0


# ----------------------------------------------------------------------------------------------------------
# Parameters

PARAM_NUM = (-1.0e15, 1.0e15)  #: parameter values, defaults and limits (each parameter has its own range too)
ParamFloat = Annotated[float, msgspec.Meta(ge=PARAM_NUM[0], le=PARAM_NUM[1])]
ParamValue = ParamFloat | Annotated[int, msgspec.Meta(ge=-(10**15), le=10**15)] | bool | Text
ParamValues = Annotated[dict[Name, ParamValue], msgspec.Meta(max_length=ITEMS_MAX)]


class ParamDefinition(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    name: Name
    type: Literal["float", "int", "bool", "str"]
    default: ParamValue
    unit: Name = ""
    min: ParamFloat | None = None
    max: ParamFloat | None = None
    choices: Annotated[list[Name], msgspec.Meta(max_length=ITEMS_MAX)] = []
    description: Text = ""


class ParamState(Message, kw_only=True):
    """A service's current parameter values and their definitions, on ``deckland/<scope>/params/<service>``
    (published at start and after every change; also answered by a queryable on the same key)."""

    service: Name
    scope: Name
    revision: Annotated[int, _doc("Increments on every accepted change", COUNT)]
    values: ParamValues
    definitions: Annotated[list[ParamDefinition], msgspec.Meta(max_length=ITEMS_MAX)] = []


class ParamUpdate(Message, kw_only=True):
    """Request to change parameters, on ``deckland/<scope>/params/<service>/set``."""

    id: Name
    values: ParamValues


class ParamUpdateResult(Message, kw_only=True):
    """Answer to a ParamUpdate, on ``deckland/<scope>/params/<service>/result``. All-or-nothing."""

    id: Name
    accepted: bool
    errors: Annotated[dict[Name, Text], msgspec.Meta(max_length=ITEMS_MAX)] = {}
    values: ParamValues = {}


#: any value an ArduPilot parameter (float32 / int32) can hold: the gateway judges them (a bad one is a problem
#: in AutopilotParams, which must still reach the ground station)
AP_FLOAT = (-3.5e38, 3.5e38)
AP_INT = (-(2**31), 2**31 - 1)
ApFloat = Annotated[float, msgspec.Meta(ge=AP_FLOAT[0], le=AP_FLOAT[1])]
ApInt = Annotated[int, msgspec.Meta(ge=AP_INT[0], le=AP_INT[1])]


class AutopilotParams(Message, kw_only=True):
    """The autopilot parameters the landing depends on, read by the mavlink-gateway (PARAM_REQUEST_READ) after it
    connects, on ``deckland/<v>/autopilot/params`` (1 Hz and on every change). The gateway refuses NAV_TAKEOFF
    until ``takeoff_allowed``. SI fields are None until read."""

    complete: Annotated[bool, _doc("Every required parameter was read")] = False
    takeoff_allowed: Annotated[bool, _doc("Complete and no problem found: the gateway lets a takeoff through")] = False
    problems: Annotated[list[Text], _doc("Why a takeoff is refused (empty when allowed)"),
                        msgspec.Meta(max_length=ITEMS_MAX)] = []
    missing: Annotated[list[Name], _doc("Required parameters not read yet"), msgspec.Meta(max_length=ITEMS_MAX)] = []
    values: Annotated[dict[Name, ApFloat],
                      _doc("Every parameter read: ArduPilot name -> value in ArduPilot's units"),
                      msgspec.Meta(max_length=8 * ITEMS_MAX)] = {}
    guid_timeout_s: Annotated[ApFloat | None, M("GUID_TIMEOUT: velocity setpoint lifetime in GUIDED", "s")] = None
    angle_max_deg: Annotated[ApFloat | None, M("ANGLE_MAX: largest lean angle", "deg")] = None
    land_speed_mps: Annotated[ApFloat | None, M("LAND_SPEED: final descent rate of LAND", "m/s")] = None
    wpnav_speed_dn_mps: Annotated[ApFloat | None, M("WPNAV_SPEED_DN: descent speed limit (GUIDED too)", "m/s")] = None
    wpnav_accel_z_mps2: Annotated[ApFloat | None, M("WPNAV_ACCEL_Z: vertical acceleration limit (GUIDED too): how "
                                                    "fast the vehicle can follow a heaving deck", "m/s^2")] = None
    fs_gcs_enable: Annotated[ApInt | None, _doc("FS_GCS_ENABLE: GCS failsafe action (0 disabled, 5 LAND, ...)")] = None
    fs_gcs_timeout_s: Annotated[ApFloat | None, M("FS_GCS_TIMEOUT: GCS failsafe delay", "s")] = None
    fs_ekf_action: Annotated[ApInt | None, _doc("FS_EKF_ACTION: EKF failsafe action (1 LAND, 2 ALT_HOLD, 3 LAND)")] = None
    fs_ekf_thresh: Annotated[ApFloat | None, _doc("FS_EKF_THRESH: EKF failsafe variance threshold (0 disabled)")] = None
