"""ArduPilot / MAVLink constants the gateway relies on (ArduCopter's documented GUIDED-mode interface).

Pure data, no pymavlink import, so the core can use it. Mode numbers are ArduCopter's ``custom_mode`` values
(confirmed on SITL: STABILIZE 0, GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17).
"""

from __future__ import annotations

#: ArduCopter custom_mode -> name (ArduCopter's Mode::Number)
COPTER_MODES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 7: "CIRCLE",
    9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
    19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG",
    25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
}
COPTER_MODE_NUMBERS: dict[str, int] = {name: num for num, name in COPTER_MODES.items()}
GUIDED = 4

# MAV_CMD
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
#: param2 of COMPONENT_ARM_DISARM that forces a disarm (ArduPilot: also in flight)
FORCE_DISARM_MAGIC = 21196.0

# MAV_RESULT
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_CANCELLED = 6
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                    5: "IN_PROGRESS", 6: "CANCELLED"}

# HEARTBEAT
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4

# MAV_SEVERITY: 0 EMERGENCY .. 4 WARNING .. 7 DEBUG
MAV_SEVERITY_WARNING = 4

# SET_POSITION_TARGET_LOCAL_NED
MSG_ID_SET_POSITION_TARGET_LOCAL_NED = 84
MAV_FRAME_LOCAL_NED = 1
#: velocity only: position, acceleration, yaw and yaw rate ignored
TYPE_MASK_VELOCITY = 3527
#: velocity + yaw (heading): position, acceleration and yaw rate ignored
TYPE_MASK_VELOCITY_YAW = 2503
#: velocity + yaw rate: position, acceleration and yaw ignored
TYPE_MASK_VELOCITY_YAW_RATE = 1479
#: the acceleration ignore bits: clear them to fly an acceleration with the velocity (ArduCopter's velaccel)
TYPE_MASK_ACCEL_IGNORE = 64 | 128 | 256

# MAV_LANDED_STATE -> deckland LandedState
LANDED_STATES = {0: "undefined", 1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}

# MAVLink message ids whose rate the gateway requests
MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_EXTENDED_SYS_STATE = 245


def mode_name(custom_mode: int) -> str:
    return COPTER_MODES.get(custom_mode, f"UNKNOWN({custom_mode})")
