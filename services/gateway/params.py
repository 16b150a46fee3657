"""Live parameters of the mavlink-gateway."""

from __future__ import annotations

from typing import Annotated, Literal

from deckland.shared.params import Bool, Choice, Float, Int, Params, Text


class GatewayParams(Params, kw_only=True):
    """Parameters of the mavlink-gateway (setpoint forwarding, limits, command retries, telemetry stream rates)."""

    # --- setpoint forwarding
    command_timeout_s: Annotated[float, Float("s", 0.05, 5.0,
                                              "A VelocityCommand older than this (local receive time) is stale: stop forwarding, hold")] = 0.5
    setpoint_rate_hz: Annotated[float, Float("Hz", 5.0, 50.0,
                                             "Minimum rate of SET_POSITION_TARGET_LOCAL_NED while forwarding (also sent on every "
                                             "new command)")] = 20.0
    yaw_control: Annotated[Literal["heading", "none"],
                           Choice("heading: type_mask 2503 (velocity + yaw, the gateway holds the commanded heading); "
                                  "none: type_mask 3527 (velocity only, ArduCopter turns the nose to the direction of travel)")] = "heading"
    hold_duration_s: Annotated[float, Float("s", 0.0, 30.0,
                                            "How long the zero-velocity hold setpoint is sent after forwarding stops in GUIDED")] = 3.0
    # --- last-line-of-defence limits (NED)
    max_horizontal_speed_mps: Annotated[float, Float("m/s", 0.0, 20.0,
                                                     "Horizontal speed limit of forwarded setpoints")] = 10.0
    max_ascent_speed_mps: Annotated[float, Float("m/s", 0.0, 10.0,
                                                 "Climb rate limit of forwarded setpoints (up = -vd)")] = 4.0
    max_descent_speed_mps: Annotated[float, Float("m/s", 0.0, 10.0,
                                                  "Descent rate limit of forwarded setpoints (vd)")] = 2.5
    max_accel_feedforward_mps2: Annotated[float, Float("m/s^2", 0.0, 10.0,
                                                       "Limit of the vertical acceleration forwarded with a setpoint "
                                                       "(VelocityCommand.ad_mps2; sent with type_mask 2055 / 3079, "
                                                       "ArduCopter's velocity + acceleration; 0: never forwarded)")] = 2.5
    # --- when the controller's commands stop: climb away from a low position (the controller may be dead)
    failsafe_safe_height_m: Annotated[float, Float("m", 0.0, 100.0,
                                                   "Controller commands stopped below this height above the EKF origin (the deck where "
                                                   "the vehicle armed): climb straight up to it, then hold (0 = never climb)")] = 6.0
    failsafe_climb_speed_mps: Annotated[float, Float("m/s", 0.2, 5.0,
                                                     "Climb rate of that climb-out (up)")] = 1.5
    max_takeoff_altitude_m: Annotated[float, Float("m", 1.0, 500.0,
                                                   "Largest NAV_TAKEOFF altitude accepted from a command")] = 100.0
    fsm_force_disarm_max_alt_m: Annotated[float, Float("m", 0.5, 20.0,
                                                       "In flight, a force_disarm from the FSM (its last resort at "
                                                       "contact) is refused above this height over home")] = 3.0
    # --- autopilot parameters the landing depends on (read after connecting; see ap_params.py)
    require_autopilot_params: Annotated[bool, Bool("Refuse NAV_TAKEOFF until the autopilot's landing parameters are read and "
                                                   "none would break the landing")] = True
    max_guid_timeout_s: Annotated[float, Float("s", 0.1, 30.0, "Largest GUID_TIMEOUT accepted (flight on a stale setpoint after a "
                                                             "companion stall: 1 s is 0.6 m at the touchdown push); the smallest "
                                                             "is 3 setpoint periods")] = 1.0
    min_angle_max_deg: Annotated[float, Float("deg", 5.0, 80.0,
                                              "Smallest ANGLE_MAX accepted (lean to follow the ship in wind)")] = 20.0
    max_land_speed_mps: Annotated[float, Float("m/s", 0.1, 5.0,
                                               "Largest LAND_SPEED accepted (LAND's touchdown rate)")] = 0.7
    min_wpnav_speed_dn_mps: Annotated[float, Float("m/s", 0.1, 10.0,
                                                   "Smallest WPNAV_SPEED_DN accepted (ArduCopter clips GUIDED descents to it)")] = 1.0
    # --- COMMAND_LONG bookkeeping
    ack_timeout_s: Annotated[float, Float("s", 0.1, 10.0,
                                          "Wait this long for a COMMAND_ACK before resending")] = 1.0
    command_tries: Annotated[int, Int("", 1, 10,
                                      "COMMAND_LONG transmissions before the command is reported failed")] = 3
    statustext_wait_s: Annotated[float, Float("s", 0.0, 2.0,
                                              "After a refusing COMMAND_ACK, wait this long for a STATUSTEXT giving the reason")] = 0.3
    # --- autopilot identity and link security (read at start)
    autopilot_system_id: Annotated[int, Int("", 1, 255, "MAVLink system id of the autopilot (SYSID_THISMAV; read at start): frames "
                                                        "from any other system are ignored and counted, never learned")] = 1
    autopilot_component_id: Annotated[int, Int("", 1, 255, "MAVLink component id of the autopilot (read at start): frames from other "
                                                           "components are ignored and counted")] = 1
    signing_key_file: Annotated[str, Text("File holding the MAVLink 2 signing secret shared with the autopilot (32 raw bytes or 64 "
                                          "hex digits; read at start), empty = no signing. With a key, every frame sent is signed "
                                          "and unsigned, badly signed or replayed frames are rejected and counted")] = ""
    signing_link_id: Annotated[int, Int("", 0, 255,
                                        "MAVLink 2 signing link id of our frames (read at start)")] = 0
    # --- link and status
    link_timeout_s: Annotated[float, Float("s", 0.5, 30.0,
                                           "No autopilot HEARTBEAT for this long = not connected")] = 3.0
    status_rate_hz: Annotated[float, Float("Hz", 0.5, 20.0, "AutopilotStatus publish rate")] = 5.0
    heartbeat_rate_hz: Annotated[float, Float("Hz", 0.2, 10.0,
                                              "Rate of the gateway's own HEARTBEAT (companion computer)")] = 1.0
    # --- telemetry stream rates requested with SET_MESSAGE_INTERVAL (0 = leave the autopilot's default)
    local_position_rate_hz: Annotated[float, Float("Hz", 0.0, 100.0,
                                                   "LOCAL_POSITION_NED rate (odometry)")] = 50.0
    attitude_rate_hz: Annotated[float, Float("Hz", 0.0, 100.0, "ATTITUDE rate")] = 50.0
    global_position_rate_hz: Annotated[float, Float("Hz", 0.0, 50.0, "GLOBAL_POSITION_INT rate")] = 5.0
    sys_status_rate_hz: Annotated[float, Float("Hz", 0.0, 20.0, "SYS_STATUS rate (battery)")] = 2.0
    extended_sys_state_rate_hz: Annotated[float, Float("Hz", 0.0, 20.0,
                                                       "EXTENDED_SYS_STATE rate (landed state)")] = 5.0
    autopilot_heartbeat_rate_hz: Annotated[float, Float("Hz", 0.0, 20.0,
                                                        "Autopilot HEARTBEAT rate (mode, armed)")] = 5.0
