"""The autopilot parameters the landing depends on: read them (PARAM_REQUEST_READ by name) and judge them.

Pure: no I/O, no clock, no pymavlink. :class:`ParamReader` asks for every parameter in :data:`REQUIRED` and
:data:`OPTIONAL` by name, re-asks the unanswered ones every ``retry_s``, takes every PARAM_VALUE that arrives (also
unsolicited ones: ArduPilot sends one to every link after any PARAM_SET, e.g. from a GCS on the forward) and starts
over when the autopilot reconnects or reboots. :func:`check` says which values would break a landing on a moving
deck; the gateway refuses NAV_TAKEOFF until the required parameters are read and :func:`check` finds nothing.

Units are ArduPilot's as read (GUID_TIMEOUT s, ANGLE_MAX cdeg, LAND_SPEED cm/s, WPNAV_SPEED_DN cm/s,
FS_GCS_TIMEOUT s); the published AutopilotParams converts the named fields to SI.

Why each rule (ArduCopter 4.6/4.7 behaviour, ``ArduCopter/events.cpp``, ``mode_guided.cpp``):
- GUID_TIMEOUT: after a companion stall the vehicle flies on at the last velocity for GUID_TIMEOUT; above a deck
  that is metres of uncommanded flight. Too short (under a few setpoint periods) and it times out between setpoints.
- ANGLE_MAX: following a ship in wind needs lean (drag ~0.3 m/s^2 per m/s of airspeed plus the manoeuvres).
- FS_GCS_ENABLE: RTL, SmartRTL and DO_LAND_START actions (1, 2, 3, 4, 6, and any unknown value, which ArduCopter
  treats as RTL) fly to a home fixed where the ship *was*. LAND (5) or BRAKE-or-LAND (7) are acceptable, but only if
  the GCS it watches (SYSID_MYGCS) is the gateway itself: the failsafe only counts HEARTBEATs from SYSID_MYGCS, so
  with another id it triggers when *that* GCS (e.g. a laptop on the forward) goes away, whatever deckland does; and
  FS_GCS_TIMEOUT must be several of the gateway's heartbeat periods.
- FS_EKF_THRESH 0 disables the EKF failsafe: a bad position estimate over a moving deck would go unnoticed.
- LAND_SPEED: LAND mode's final descent (touchdown, failsafes); above the deck's closing-speed limit with the
  deck heaving up it is a hard landing.
- WPNAV_SPEED_DN: ArduCopter limits GUIDED descent velocities to it; below the descent the landing needs, the
  vehicle cannot follow the deck down.
- WPNAV_ACCEL_Z (read, not judged): GUIDED's vertical acceleration limit (``mode_guided.cpp`` sets the position
  controller's from it). The FSM sizes its rough-sea landing to it (services/fsm: hold over the raw or the mean deck,
  the quiescent window's acceleration limit); ArduPilot's default 100 cm/s^2 cannot follow a deck heaving at sea
  state 5, deckland's vehicles are set to 250.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

REQUIRED = ("GUID_TIMEOUT", "ANGLE_MAX", "FS_GCS_ENABLE", "FS_EKF_ACTION", "FS_EKF_THRESH", "LAND_SPEED",
            "WPNAV_SPEED_DN")
#: read when the autopilot has them; given up after ``optional_tries`` requests (older firmware lacks some)
OPTIONAL = ("FS_GCS_TIMEOUT", "SYSID_MYGCS", "FRAME_CLASS", "WPNAV_SPEED_UP", "WPNAV_ACCEL_Z")

FS_GCS_ACCEPTABLE = {0: "disabled", 5: "LAND", 7: "BRAKE or LAND"}
FS_GCS_NAMES = {1: "RTL", 2: "RTL (or continue mission)", 3: "SmartRTL or RTL", 4: "SmartRTL or LAND",
                6: "AUTO DO_LAND_START or RTL"}


@dataclass(frozen=True)
class ParamValueIn:
    """A PARAM_VALUE from the autopilot (value as sent: a float, ArduPilot's units)."""

    sysid: int
    compid: int
    name: str
    value: float
    mav_type: int
    count: int
    index: int


@dataclass(frozen=True)
class SendParamRequestRead:
    target_system: int
    target_component: int
    name: str


@dataclass(frozen=True)
class Limits:
    """What the landing needs (SI). From GatewayParams in the service."""

    max_guid_timeout_s: float = 1.0
    min_guid_timeout_s: float = 0.15
    min_angle_max_deg: float = 20.0
    max_land_speed_mps: float = 0.7
    min_wpnav_speed_dn_mps: float = 1.0
    our_sysid: int = 1
    heartbeat_period_s: float = 1.0


def check(values: dict[str, float], lim: Limits) -> list[str]:
    """Reasons why these parameters would break the landing (empty: none). Only parameters present are judged."""
    out: list[str] = []
    g = values.get
    if (v := g("GUID_TIMEOUT")) is not None:
        if v > lim.max_guid_timeout_s:
            out.append(f"GUID_TIMEOUT {v:g} s > {lim.max_guid_timeout_s:g} s: after a companion stall the vehicle "
                       "would fly on at its last velocity that long")
        elif v < lim.min_guid_timeout_s:
            out.append(f"GUID_TIMEOUT {v:g} s < {lim.min_guid_timeout_s:g} s: it would time out between setpoints")
    if (v := g("ANGLE_MAX")) is not None and v / 100.0 < lim.min_angle_max_deg:
        out.append(f"ANGLE_MAX {v:g} cdeg = {v / 100.0:g} deg < {lim.min_angle_max_deg:g} deg: too little lean to "
                   "follow the ship in wind")
    if (v := g("FS_GCS_ENABLE")) is not None:
        action = int(round(v))
        if action not in FS_GCS_ACCEPTABLE:
            name = FS_GCS_NAMES.get(action, "unknown, ArduCopter does RTL")
            out.append(f"FS_GCS_ENABLE {action} ({name}): a GCS failsafe would fly to the fixed home, not to the "
                       "moving ship (use 0, 5 LAND or 7 BRAKE or LAND)")
        elif action != 0:
            gcs = g("SYSID_MYGCS")
            if gcs is not None and int(round(gcs)) != lim.our_sysid:
                out.append(f"FS_GCS_ENABLE {action} watches SYSID_MYGCS {int(round(gcs))}, not the gateway "
                           f"(sysid {lim.our_sysid}): it would trigger when that GCS goes away, e.g. a laptop on "
                           "the forward link")
            tmo = g("FS_GCS_TIMEOUT")
            if tmo is not None and tmo < 3.0 * lim.heartbeat_period_s:
                out.append(f"FS_GCS_TIMEOUT {tmo:g} s < 3 gateway heartbeat periods "
                           f"({3.0 * lim.heartbeat_period_s:g} s): it would trigger on a late heartbeat")
    if (v := g("FS_EKF_THRESH")) is not None and v <= 0.0:
        out.append("FS_EKF_THRESH 0: the EKF failsafe is disabled")
    if (v := g("LAND_SPEED")) is not None and v / 100.0 > lim.max_land_speed_mps:
        out.append(f"LAND_SPEED {v:g} cm/s > {lim.max_land_speed_mps * 100.0:g} cm/s: LAND would touch the deck "
                   "too hard")
    if (v := g("WPNAV_SPEED_DN")) is not None and v / 100.0 < lim.min_wpnav_speed_dn_mps:
        out.append(f"WPNAV_SPEED_DN {v:g} cm/s < {lim.min_wpnav_speed_dn_mps * 100.0:g} cm/s: the autopilot would "
                   "clip the landing's descent")
    return out


@dataclass
class ParamReader:
    """Reads REQUIRED + OPTIONAL by name from one autopilot. ``step`` returns the requests to send now."""

    retry_s: float = 1.0
    batch: int = 4  # requests per step (ArduPilot queues 20 PARAM_REQUEST_READs)
    optional_tries: int = 3
    values: dict[str, float] = field(default_factory=dict)
    _tries: dict[str, int] = field(default_factory=dict)
    _next_s: dict[str, float] = field(default_factory=dict)
    target: tuple[int, int] | None = None
    changed: bool = True  # values or completeness changed since the last publication

    @property
    def complete(self) -> bool:
        return all(n in self.values for n in REQUIRED)

    @property
    def missing(self) -> list[str]:
        return [n for n in REQUIRED if n not in self.values]

    def reset(self, target: tuple[int, int] | None) -> None:
        """Forget everything (new connection, reboot, another autopilot)."""
        self.target = target
        self.values.clear()
        self._tries.clear()
        self._next_s.clear()
        self.changed = True

    def on_value(self, ev: ParamValueIn) -> bool:
        """Take a PARAM_VALUE from the target; True if it is one of ours."""
        if self.target is None or (ev.sysid, ev.compid) != self.target:
            return False
        if ev.name not in REQUIRED and ev.name not in OPTIONAL:
            return False
        if not math.isfinite(ev.value):
            return False
        if self.values.get(ev.name) != ev.value:
            self.values[ev.name] = ev.value
            self.changed = True
        return True

    def step(self, now: float, connected: bool) -> list[SendParamRequestRead]:
        if not connected or self.target is None:
            return []
        out: list[SendParamRequestRead] = []
        for name in REQUIRED + OPTIONAL:
            if len(out) >= self.batch:
                break
            if name in self.values or now < self._next_s.get(name, -math.inf):
                continue
            tries = self._tries.get(name, 0)
            if name in OPTIONAL and tries >= self.optional_tries:
                continue
            self._tries[name] = tries + 1
            self._next_s[name] = now + self.retry_s
            out.append(SendParamRequestRead(self.target[0], self.target[1], name))
        return out
