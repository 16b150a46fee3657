"""ArduCopter's parameters as the emulation serves them over the MAVLink PARAM protocol.

Names, MAVLink types and units are ArduCopter's (V4.6/4.7: ``ArduCopter/Parameters.cpp``, ``AC_WPNav``,
``AC_PosControl``, ``AC_AttitudeControl``). The MAVLink type is the AP_Param type as
``GCS_MAVLINK::mav_param_type`` reports it: AP_Float -> MAV_PARAM_TYPE_REAL32 (9), AP_Int8 -> INT8 (2),
AP_Int16 -> INT16 (4), AP_Int32 -> INT32 (6). Values go over the wire as floats (ArduPilot's PARAM_VALUE is never byte-wise).

Two kinds of entry:

- *modelled*: the value is a field of :class:`~deckland.services.sim.params.SimParams` (the emulation flies with it)
  times ``scale`` (ArduPilot's unit: cm/s, cm/s/s, centidegrees, cm). Its default is therefore the emulation's
  configured value, not necessarily ArduPilot's default (e.g. WPNAV_SPEED_UP 400 cm/s, thesis Table 6.7, where
  ArduPilot's default is 250). PARAM_SET of such a parameter changes the emulation's behaviour; a value outside the
  range the emulation supports is stored and reported as set (ArduPilot does not range-check either) but the
  emulation uses it clipped to its range.
- *reported*: the value a real ArduCopter 4.7.0-dev SITL (hexa, copter.parm + copter-hexa.parm defaults) reported
  (``shared/reference/ardupilot-sitl/sitl_hexa_params.csv``) or ArduCopter's default. PARAM_SET stores it and reports
  it back; the emulation's behaviour does not depend on it (failsafes, EKF, the PID gains it hard-codes).

Pure data and a small store; no I/O.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from deckland.shared.params import definitions

from .params import SimParams

# MAV_PARAM_TYPE
INT8, INT16, INT32, REAL32 = 2, 4, 6, 9
_INT_RANGE = {INT8: (-128, 127), INT16: (-32768, 32767), INT32: (-(2 ** 31), 2 ** 31 - 1)}


@dataclass(frozen=True)
class ParamSpec:
    name: str
    mav_type: int
    default: float = 0.0  # reported parameters
    field: str | None = None  # modelled: the SimParams field
    scale: float = 1.0  # ArduPilot value = field * scale
    #: ArduPilot value -> SimParams value when not field value / scale (e.g. LAND_SPEED_HIGH 0 = WPNAV_SPEED_DN)
    to_model: Callable[[float, SimParams], float] | None = None


def _land_speed_high(v: float, p: SimParams) -> float:
    return v / 100.0 if v > 0.0 else p.wpnav_speed_dn_mps


SPECS: tuple[ParamSpec, ...] = (
    # --- modelled (the emulation flies with these)
    ParamSpec("ANGLE_MAX", INT16, field="lean_angle_max_deg", scale=100.0),
    ParamSpec("DISARM_DELAY", INT8, field="disarm_delay_s"),
    ParamSpec("GUID_TIMEOUT", REAL32, field="guided_timeout_s"),
    ParamSpec("LAND_ALT_LOW", INT16, field="land_alt_low_m", scale=100.0),
    ParamSpec("LAND_SPEED", INT16, field="land_speed_mps", scale=100.0),
    ParamSpec("LAND_SPEED_HIGH", INT16, field="land_speed_high_mps", scale=100.0, to_model=_land_speed_high),
    ParamSpec("PSC_JERK_XY", REAL32, field="jerk_xy_mps3"),
    ParamSpec("PSC_JERK_Z", REAL32, field="jerk_z_mps3"),
    ParamSpec("RTL_ALT", INT32, field="rtl_alt_m", scale=100.0),
    ParamSpec("SCR_ENABLE", INT8, field="scr_enable"),
    ParamSpec("SYSID_MYGCS", INT16, field="sysid_mygcs"),
    ParamSpec("WPNAV_ACCEL", REAL32, field="accel_xy_mps2", scale=100.0),
    ParamSpec("WPNAV_ACCEL_Z", REAL32, field="accel_z_mps2", scale=100.0),
    ParamSpec("WPNAV_SPEED", REAL32, field="wpnav_speed_mps", scale=100.0),
    ParamSpec("WPNAV_SPEED_DN", REAL32, field="wpnav_speed_dn_mps", scale=100.0),
    ParamSpec("WPNAV_SPEED_UP", REAL32, field="wpnav_speed_up_mps", scale=100.0),
    # --- reported (stored; behaviour hard-coded or not emulated)
    ParamSpec("AHRS_EKF_TYPE", INT8, 3.0),
    ParamSpec("ARMING_CHECK", INT32, 1.0),
    ParamSpec("ATC_ACCEL_P_MAX", REAL32, 110000.0),
    ParamSpec("ATC_ACCEL_R_MAX", REAL32, 110000.0),
    ParamSpec("ATC_ACCEL_Y_MAX", REAL32, 27000.0),
    ParamSpec("ATC_ANG_PIT_P", REAL32, 4.5),
    ParamSpec("ATC_ANG_RLL_P", REAL32, 4.5),
    ParamSpec("ATC_INPUT_TC", REAL32, 0.15),
    ParamSpec("ATC_RAT_PIT_P", REAL32, 0.135),
    ParamSpec("ATC_RAT_RLL_P", REAL32, 0.135),
    ParamSpec("EK3_ENABLE", INT8, 1.0),
    ParamSpec("EK3_SRC1_POSXY", INT8, 3.0),
    ParamSpec("EK3_SRC1_POSZ", INT8, 1.0),
    ParamSpec("EK3_SRC1_VELXY", INT8, 3.0),
    ParamSpec("FRAME_CLASS", INT8, 2.0),  # 2 = HEXA
    ParamSpec("FRAME_TYPE", INT8, 0.0),  # 0 = PLUS (vehicle.py's layout; the reference SITL: HEXA/PLUS)
    ParamSpec("FS_EKF_ACTION", INT8, 1.0),  # 1 = LAND
    ParamSpec("FS_EKF_THRESH", REAL32, 0.8),
    ParamSpec("FS_GCS_ENABLE", INT8, 0.0),
    ParamSpec("FS_GCS_TIMEOUT", REAL32, 5.0),
    ParamSpec("FS_THR_ENABLE", INT8, 1.0),
    ParamSpec("GUID_OPTIONS", INT32, 0.0),
    ParamSpec("LAND_REPOSITION", INT8, 1.0),
    ParamSpec("LOIT_ACC_MAX", REAL32, 500.0),
    ParamSpec("LOIT_ANG_MAX", REAL32, 0.0),
    ParamSpec("LOIT_BRK_ACCEL", REAL32, 250.0),
    ParamSpec("LOIT_BRK_DELAY", REAL32, 1.0),
    ParamSpec("LOIT_BRK_JERK", REAL32, 500.0),
    ParamSpec("LOIT_SPEED", REAL32, 1250.0),
    ParamSpec("MOT_THST_EXPO", REAL32, 0.65),
    ParamSpec("MOT_THST_HOVER", REAL32, 0.39),
    ParamSpec("PILOT_ACCEL_Z", INT16, 250.0),
    ParamSpec("PILOT_SPEED_DN", INT16, 0.0),
    ParamSpec("PILOT_SPEED_UP", INT16, 250.0),
    ParamSpec("PILOT_TKOFF_ALT", REAL32, 0.0),
    ParamSpec("PSC_ACCZ_D", REAL32, 0.0),
    ParamSpec("PSC_ACCZ_I", REAL32, 1.0),
    ParamSpec("PSC_ACCZ_P", REAL32, 0.5),
    ParamSpec("PSC_ANGLE_MAX", REAL32, 0.0),
    ParamSpec("PSC_POSXY_P", REAL32, 1.0),
    ParamSpec("PSC_POSZ_P", REAL32, 1.0),
    ParamSpec("PSC_VELXY_D", REAL32, 0.25),
    ParamSpec("PSC_VELXY_FF", REAL32, 0.0),
    ParamSpec("PSC_VELXY_FLTD", REAL32, 5.0),
    ParamSpec("PSC_VELXY_FLTE", REAL32, 5.0),
    ParamSpec("PSC_VELXY_I", REAL32, 1.0),
    ParamSpec("PSC_VELXY_IMAX", REAL32, 1000.0),
    ParamSpec("PSC_VELXY_P", REAL32, 2.0),
    ParamSpec("PSC_VELZ_I", REAL32, 0.0),
    ParamSpec("PSC_VELZ_P", REAL32, 5.0),
    ParamSpec("RTL_SPEED", INT16, 0.0),
    ParamSpec("SCHED_LOOP_RATE", INT16, 400.0),
    ParamSpec("SYSID_THISMAV", INT16, 1.0),
    ParamSpec("TKOFF_SLEW_TIME", REAL32, 2.0),
    ParamSpec("WP_YAW_BEHAVIOR", INT8, 2.0),
    ParamSpec("WPNAV_ACCEL_C", REAL32, 0.0),
    ParamSpec("WPNAV_JERK", REAL32, 1.0),
    ParamSpec("WPNAV_RADIUS", REAL32, 200.0),
)

_RANGES = {d.name: (d.min, d.max) for d in definitions(SimParams)}


def _f32(v: float) -> float:
    f32: float = struct.unpack("<f", struct.pack("<f", v))[0]
    return f32


def cast(value: float, mav_type: int) -> float:
    """What ArduPilot's ``AP_Param::set_float`` stores: float32, or an integer (+-0.01 then truncation, clipped to
    the type's range)."""
    if mav_type == REAL32:
        return _f32(value)
    lo, hi = _INT_RANGE[mav_type]
    v = value + (0.01 if value >= 0 else -0.01)
    return float(int(max(lo, min(hi, v))))


class ParamStore:
    """The autopilot's parameter table: ordered (index = position), values in ArduPilot units."""

    def __init__(self, params: SimParams, specs: tuple[ParamSpec, ...] = SPECS) -> None:
        self.specs = specs
        self.index = {s.name: i for i, s in enumerate(specs)}
        self.values: list[float] = []
        for s in specs:
            v = getattr(params, s.field) * s.scale if s.field else s.default
            self.values.append(cast(v, s.mav_type))
        self.overrides: dict[str, float] = {}  # SimParams field -> value set over MAVLink (model units)

    def __len__(self) -> int:
        return len(self.specs)

    def add(self, name: str, default: float) -> bool:
        """A Lua script's parameter (``param:add_param``: an AP_Float, reported; scripts read it back). False when
        the name is taken or longer than ArduPilot's 16 characters."""
        if name in self.index or not 0 < len(name) <= 16:
            return False
        self.index[name] = len(self.specs)
        self.specs = (*self.specs, ParamSpec(name, REAL32, default))
        self.values.append(cast(default, REAL32))
        return True

    def get(self, key: str | int) -> tuple[int, str, float, int] | None:
        """(index, name, value, MAV_PARAM_TYPE) by name or index; None if there is no such parameter."""
        i = self.index.get(key) if isinstance(key, str) else key
        if i is None or not 0 <= i < len(self.specs):
            return None
        s = self.specs[i]
        return i, s.name, self.values[i], s.mav_type

    def set(self, name: str, value: float, params: SimParams) -> tuple[int, str, float, int] | None:
        """PARAM_SET: store (cast to the type) and, for a modelled parameter, remember the model value.
        None (nothing changes, no reply, as ArduPilot) for an unknown name or a non-finite value."""
        i = self.index.get(name)
        if i is None or not math.isfinite(value):
            return None
        s = self.specs[i]
        v = cast(value, s.mav_type)
        self.values[i] = v
        if s.field:
            m = s.to_model(v, params) if s.to_model else v / s.scale
            lo, hi = _RANGES[s.field]
            if lo is not None:
                m = max(float(lo), m)
            if hi is not None:
                m = min(float(hi), m)
            if isinstance(getattr(params, s.field), int):  # an Int field (SCR_ENABLE, SYSID_MYGCS): whole
                m = float(math.floor(m))
            self.overrides[s.field] = m
        return i, s.name, v, s.mav_type

    def refresh(self, params: SimParams) -> None:
        """After the world's parameters changed (live): modelled values not set over MAVLink follow them."""
        for i, s in enumerate(self.specs):
            if s.field and s.field not in self.overrides:
                self.values[i] = cast(getattr(params, s.field) * s.scale, s.mav_type)
