"""Emulated ArduCopter (GUIDED interface), calibrated against a real ArduCopter SITL (see the module docs below).

Interface stub: filled in by the next commits.
"""

from __future__ import annotations

STABILIZE, GUIDED, LOITER, RTL, LAND, BRAKE = 0, 4, 5, 6, 9, 17
MODE_NAMES = {STABILIZE: "STABILIZE", GUIDED: "GUIDED", LOITER: "LOITER", RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE"}

MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_FAILED, MAV_RESULT_UNSUPPORTED = 0, 2, 4, 3
MAV_LANDED_STATE_UNDEFINED, MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR = 0, 1, 2
MAV_LANDED_STATE_TAKEOFF, MAV_LANDED_STATE_LANDING = 3, 4
FORCE_DISARM_MAGIC = 21196


class ArduCopterModel:
    custom_mode: int
    armed: bool
    time_boot_ms: int

    def arm(self, arm: bool, force: bool = False) -> tuple[int, str | None]:
        raise NotImplementedError

    def takeoff(self, altitude_m: float) -> tuple[int, str | None]:
        raise NotImplementedError

    def set_mode(self, custom_mode: int) -> tuple[int, str | None]:
        raise NotImplementedError

    def set_position_target_local_ned(self, frame, type_mask, x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate) -> None:
        raise NotImplementedError

    def landed_state(self) -> int:
        raise NotImplementedError

    def base_mode(self) -> int:
        raise NotImplementedError

    def system_status(self) -> int:
        raise NotImplementedError

    def position_target(self) -> dict | None:
        raise NotImplementedError

    def pop_statustexts(self) -> list[tuple[int, str]]:
        raise NotImplementedError
