"""Live parameters of the mavlink-gateway."""

from __future__ import annotations

from deckland.shared.params import Choice, Float, Int, Params


class GatewayParams(Params, kw_only=True):
    """Parameters of the mavlink-gateway (setpoint forwarding, limits, command retries, telemetry stream rates)."""

    # --- setpoint forwarding
    command_timeout_s: Float("s", 0.05, 5.0,
                             "A VelocityCommand older than this (local receive time) is stale: stop forwarding, hold") = 0.5
    setpoint_rate_hz: Float("Hz", 5.0, 50.0,
                            "Minimum rate of SET_POSITION_TARGET_LOCAL_NED while forwarding (also sent on every "
                            "new command)") = 20.0
    yaw_control: Choice("heading: type_mask 2503 (velocity + yaw, the gateway holds the commanded heading); "
                        "none: type_mask 3527 (velocity only, ArduCopter turns the nose to the direction of travel)",
                        "heading", "none") = "heading"
    hold_duration_s: Float("s", 0.0, 30.0,
                           "How long the zero-velocity hold setpoint is sent after forwarding stops in GUIDED") = 3.0
    # --- last-line-of-defence limits (NED)
    max_horizontal_speed_mps: Float("m/s", 0.0, 20.0, "Horizontal speed limit of forwarded setpoints") = 10.0
    max_ascent_speed_mps: Float("m/s", 0.0, 10.0, "Climb rate limit of forwarded setpoints (up = -vd)") = 4.0
    max_descent_speed_mps: Float("m/s", 0.0, 10.0, "Descent rate limit of forwarded setpoints (vd)") = 2.5
    max_takeoff_altitude_m: Float("m", 1.0, 500.0, "Largest NAV_TAKEOFF altitude accepted from a command") = 100.0
    # --- COMMAND_LONG bookkeeping
    ack_timeout_s: Float("s", 0.1, 10.0, "Wait this long for a COMMAND_ACK before resending") = 1.0
    command_tries: Int("", 1, 10, "COMMAND_LONG transmissions before the command is reported failed") = 3
    statustext_wait_s: Float("s", 0.0, 2.0,
                             "After a refusing COMMAND_ACK, wait this long for a STATUSTEXT giving the reason") = 0.3
    # --- link and status
    link_timeout_s: Float("s", 0.5, 30.0, "No autopilot HEARTBEAT for this long = not connected") = 3.0
    status_rate_hz: Float("Hz", 0.5, 20.0, "AutopilotStatus publish rate") = 5.0
    heartbeat_rate_hz: Float("Hz", 0.2, 10.0, "Rate of the gateway's own HEARTBEAT (companion computer)") = 1.0
    # --- telemetry stream rates requested with SET_MESSAGE_INTERVAL (0 = leave the autopilot's default)
    local_position_rate_hz: Float("Hz", 0.0, 100.0, "LOCAL_POSITION_NED rate (odometry)") = 50.0
    attitude_rate_hz: Float("Hz", 0.0, 100.0, "ATTITUDE rate") = 50.0
    global_position_rate_hz: Float("Hz", 0.0, 50.0, "GLOBAL_POSITION_INT rate") = 5.0
    sys_status_rate_hz: Float("Hz", 0.0, 20.0, "SYS_STATUS rate (battery)") = 2.0
    extended_sys_state_rate_hz: Float("Hz", 0.0, 20.0, "EXTENDED_SYS_STATE rate (landed state)") = 5.0
    autopilot_heartbeat_rate_hz: Float("Hz", 0.0, 20.0, "Autopilot HEARTBEAT rate (mode, armed)") = 5.0
