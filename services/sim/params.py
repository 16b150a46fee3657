"""Parameters of the simulated world (environment, ship, vehicle, emulated ArduCopter, GNSS).

Frames: NED about the RTK base (``origin_*``), metres. Directions are compass degrees (0 = north, clockwise).
Environment fields (wind, gusts, turbulence, sea state, ship speed/route) may be changed live through
``World.set_params``; the others take effect when a World is built.
"""

from __future__ import annotations

from typing import Annotated, Literal

from deckland.shared.deck import DEFAULT_RADIUS_M, VEHICLE_HEIGHT_OFFSET_M, DeckRadius
from deckland.shared.params import Bool, Choice, Float, Int, Params

#: significant wave height (m) used for each sea-state code: the middle of the code's Hs band (WMO sea-state table)
SEA_STATE_HS_M: dict[int, float] = {0: 0.0, 1: 0.05, 2: 0.3, 3: 0.875, 4: 1.875, 5: 3.25, 6: 5.0, 7: 7.5}


class SimParams(Params, kw_only=True):
    # ---------------------------------------------------------------- environment (live)
    wind_mps: Annotated[float, Float("m/s", 0.0, 30.0,
                                     "Mean horizontal wind speed (uniform with height)")] = 0.0
    wind_from_deg: Annotated[float, Float("deg", 0.0, 360.0,
                                          "Direction the mean wind blows FROM, compass (0 = from north)")] = 0.0
    gusts: Annotated[bool, Bool("Add Dryden turbulence (Beard & McLain, low altitude) to the mean wind")] = False
    turbulence: Annotated[Literal["light", "moderate"],
                          Choice("Dryden intensity: light (sigma_uv 1.06, sigma_w 0.7 m/s) or moderate (2.12, 1.4)")] = "light"
    gust_min_airspeed_mps: Annotated[float, Float("m/s", 0.5, 20.0,
                                                  "Floor of the air-relative speed that sets the Dryden gust bandwidth V/L")] = 3.0
    sea_state: Annotated[int, Int("", 0, 7,
                                  "Sea-state code; sets the Pierson-Moskowitz Hs (0: calm .. 7: 6-9 m)")] = 0
    wave_from_deg: Annotated[float, Float("deg", 0.0, 360.0, "Direction the waves come FROM, compass")] = 0.0
    wave_components: Annotated[int, Int("", 4, 200,
                                        "Number of sinusoids in the wave sum (set at start)")] = 32
    ship_speed_mps: Annotated[float, Float("m/s", 0.0, 15.0, "Ship speed over ground")] = 0.0
    route: Annotated[Literal["straight", "turning"],
                     Choice("Ship route: straight, or turning by turn_angle_deg every turn_period_s (alternating sides)")] = "straight"
    turn_period_s: Annotated[float, Float("s", 5.0, 3600.0,
                                          "Time between the starts of two turns on the turning route")] = 50.0
    turn_angle_deg: Annotated[float, Float("deg", 0.0, 180.0, "Heading change of one turn")] = 30.0
    turn_rate_deg_s: Annotated[float, Float("deg/s", 0.1, 30.0, "Ship yaw rate while turning")] = 3.0
    # ---------------------------------------------------------------- ship and deck (at start)
    ship_heading_deg: Annotated[float, Float("deg", 0.0, 360.0, "Initial ship heading, compass")] = 0.0
    ship_start_north_m: Annotated[float, Float("m", -1e5, 1e5,
                                               "Initial deck centre north of the origin, NED")] = 100.0
    ship_start_east_m: Annotated[float, Float("m", -1e5, 1e5,
                                              "Initial deck centre east of the origin, NED")] = 0.0
    deck_radius_m: Annotated[float, DeckRadius("Radius of the landing deck (landing circle; shared.deck)")] = DEFAULT_RADIUS_M
    ship_deck_radius_m: Annotated[float, Float("m", 0.2, 10000.0,
                                               "Radius of the ship's deck structure around the landing circle; contact there "
                                               "(outside deck_radius_m) is a missed_deck; beyond it the vehicle falls to the sea")] = 6.0
    deck_height_m: Annotated[float, Float("m", 0.0, 50.0, "Deck above mean sea level (ship at rest)")] = 3.0
    ship_heave_period_s: Annotated[float, Float("s", 1.0, 30.0,
                                                "Natural period of the ship's heave (second-order RAO)")] = 5.0
    ship_heave_damping: Annotated[float, Float("", 0.05, 2.0, "Damping ratio of the heave RAO")] = 0.5
    ship_length_m: Annotated[float, Float("m", 2.0, 400.0,
                                          "Ship length (averages the wave excitation along the hull)")] = 25.0
    ship_beam_m: Annotated[float, Float("m", 1.0, 80.0, "Ship beam (averages the roll excitation)")] = 7.0
    ship_roll_period_s: Annotated[float, Float("s", 1.0, 30.0, "Natural roll period of the ship")] = 8.0
    ship_pitch_period_s: Annotated[float, Float("s", 1.0, 30.0, "Natural pitch period of the ship")] = 5.0
    ship_roll_pitch_damping: Annotated[float, Float("", 0.05, 2.0,
                                                    "Damping ratio of the roll and pitch RAOs")] = 0.3
    # ---------------------------------------------------------------- contact
    landed_speed_limit_mps: Annotated[float, Float("m/s", 0.1, 10.0,
                                                   "Closing speed at touchdown below which a landing on the deck is 'landed'")] = 1.0
    crash_speed_mps: Annotated[float, Float("m/s", 0.5, 30.0,
                                            "Closing speed (or total relative speed) at contact that is a crash")] = 3.0
    crash_tilt_deg: Annotated[float, Float("deg", 5.0, 90.0,
                                           "Vehicle tilt relative to the deck at contact that is a crash")] = 35.0
    gear_height_m: Annotated[float, Float("m", 0.0, 1.0,
                                          "Height of the vehicle's centre of mass above its landing-gear feet")] = VEHICLE_HEIGHT_OFFSET_M
    # ---------------------------------------------------------------- vehicle (3DR Hexa, Table 2.1)
    mass_kg: Annotated[float, Float("kg", 0.5, 20.0, "Vehicle mass, fully loaded")] = 2.73
    arm_length_m: Annotated[float, Float("m", 0.05, 2.0, "Rotor arm length (centre to rotor axis)")] = 0.30
    inertia_xx_kgm2: Annotated[float, Float("kg m^2", 1e-4, 10.0,
                                            "Moment of inertia about body x (estimate; not in the thesis)")] = 0.035
    inertia_yy_kgm2: Annotated[float, Float("kg m^2", 1e-4, 10.0,
                                            "Moment of inertia about body y (estimate)")] = 0.035
    inertia_zz_kgm2: Annotated[float, Float("kg m^2", 1e-4, 10.0,
                                            "Moment of inertia about body z (estimate)")] = 0.065
    drag_coefficient: Annotated[float, Float("", 0.0, 3.0,
                                             "Quadratic drag coefficient C_d on the projected frame areas (eq 3.11)")] = 1.05
    frame_length_m: Annotated[float, Float("m", 0.05, 3.0,
                                           "Frame length along body x (projected areas for drag)")] = 0.40
    frame_width_m: Annotated[float, Float("m", 0.05, 3.0, "Frame width along body y")] = 0.28
    frame_height_m: Annotated[float, Float("m", 0.02, 2.0, "Frame height along body z")] = 0.18
    rotor_drag_nspm: Annotated[float, Float("N s/m", 0.0, 20.0,
                                            "Rotor induced (momentum) drag: force per unit air-relative speed in the rotor plane; "
                                            "0.82 makes the steady lean match ArduPilot SITL's hexa (0.3 m/s^2 per m/s)")] = 0.82
    air_density_kgm3: Annotated[float, Float("kg/m^3", 0.5, 1.5, "Air density")] = 1.225
    hover_thrust: Annotated[float, Float("", 0.1, 0.9,
                                         "Hover thrust as a fraction of full thrust (MOT_THST_HOVER); sets full thrust")] = 0.39
    rotor_max_radps: Annotated[float, Float("rad/s", 100.0, 5000.0, "Rotor speed at full thrust")] = 1000.0
    motor_time_constant_s: Annotated[float, Float("s", 0.0, 0.5,
                                                  "First-order lag of each rotor's thrust (0 = instant)")] = 0.05
    yaw_torque_ratio_m: Annotated[float, Float("m", 0.001, 0.1,
                                               "Rotor reaction torque per unit thrust, d/b")] = 0.016
    battery_capacity_mah: Annotated[float, Float("mAh", 100.0, 50000.0,
                                                 "Battery capacity (4S LiPo)")] = 5000.0
    # ---------------------------------------------------------------- emulated ArduCopter
    lean_angle_max_deg: Annotated[float, Float("deg", 5.0, 45.0,
                                               "ANGLE_MAX: largest lean angle the autopilot commands")] = 30.0
    wpnav_speed_mps: Annotated[float, Float("m/s", 0.5, 20.0,
                                            "Horizontal speed limit (Table 6.7: 10 m/s)")] = 10.0
    wpnav_speed_up_mps: Annotated[float, Float("m/s", 0.1, 10.0,
                                               "Climb speed limit (Table 6.7: 4 m/s)")] = 4.0
    wpnav_speed_dn_mps: Annotated[float, Float("m/s", 0.1, 10.0,
                                               "Descent speed limit (Table 6.7: 2.5 m/s)")] = 2.5
    accel_xy_mps2: Annotated[float, Float("m/s^2", 0.5, 10.0,
                                          "WPNAV_ACCEL: horizontal acceleration limit of the shaper")] = 2.5
    accel_z_mps2: Annotated[float, Float("m/s^2", 0.2, 5.0,
                                         "WPNAV_ACCEL_Z: vertical acceleration limit of the shaper")] = 1.0
    jerk_xy_mps3: Annotated[float, Float("m/s^3", 0.5, 50.0, "PSC_JERK_XY")] = 5.0
    jerk_z_mps3: Annotated[float, Float("m/s^3", 0.5, 50.0, "PSC_JERK_Z")] = 5.0
    takeoff_speed_mps: Annotated[float, Float("m/s", 0.2, 5.0,
                                              "NAV_TAKEOFF climb speed (WPNAV_SPEED_UP; SITL: 2.5 peak, 2.29 mean)")] = 2.5
    land_speed_high_mps: Annotated[float, Float("m/s", 0.2, 5.0,
                                                "LAND descent rate above land_alt_low_m (SITL measured 1.54)")] = 1.5
    land_speed_mps: Annotated[float, Float("m/s", 0.1, 2.0,
                                           "LAND_SPEED: final descent rate below land_alt_low_m")] = 0.5
    land_alt_low_m: Annotated[float, Float("m", 1.0, 50.0,
                                           "LAND_ALT_LOW: height above home below which LAND slows down")] = 10.0
    guided_timeout_s: Annotated[float, Float("s", 0.1, 30.0, "GUID_TIMEOUT: velocity target set to zero this long after the last "
                                             "setpoint (ArduPilot's default 3 s; deckland's vehicles and SIL set 1 s, README)")] = 3.0
    disarm_delay_s: Annotated[float, Float("s", 0.0, 127.0,
                                           "DISARM_DELAY: auto-disarm after this long landed and armed (0 = off)")] = 10.0
    rtl_alt_m: Annotated[float, Float("m", 1.0, 300.0, "RTL_ALT: return altitude above home")] = 15.0
    sysid_mygcs: Annotated[int, Int("1", 1, 255, "SYSID_MYGCS: the ground station the GCS failsafe and deckland's guard "
                                    "script watch (deckland's vehicles: the gateway, 1; ArduPilot's default 255)")] = 255
    scr_enable: Annotated[int, Int("1", 0, 1, "SCR_ENABLE: 1 runs deckland's Lua scripts at boot (deckland_guard.lua: "
                                   "climbs when the companion's setpoints stop; services/sim/scripting.py)")] = 0
    arming_check_position: Annotated[bool, Bool("Refuse to arm in GUIDED/LOITER/RTL/LAND/BRAKE before a position estimate")] = True
    prearm_ok_after_s: Annotated[float, Float("s", 0.0, 120.0,
                                              "Boot time before which arming fails 'Arm: Gyros inconsistent' (SITL: 24 s)")] = 0.0
    takeoff_spool_s: Annotated[float, Float("s", 0.0, 10.0,
                                            "NAV_TAKEOFF: time from the command to lift-off (SITL measured 3.3 s)")] = 3.3
    ekf_position_ok_after_s: Annotated[float, Float("s", 0.0, 120.0,
                                                    "Boot time after which the emulated EKF has a position estimate (SITL: 41.5 s)")] = 0.0
    # ---------------------------------------------------------------- geodesy: origin = RTK base station
    origin_lat_deg: Annotated[float, Float("deg", -90.0, 90.0,
                                           "RTK base latitude = NED origin (default: Trondheimsfjorden)")] = 63.4500
    origin_lon_deg: Annotated[float, Float("deg", -180.0, 360.0, "RTK base longitude = NED origin")] = 10.3500
    origin_height_m: Annotated[float, Float("m", -500.0, 9000.0,
                                            "RTK base ellipsoidal height = NED origin")] = 45.0
    mean_sea_level_height_m: Annotated[float, Float("m", -500.0, 9000.0,
                                                    "Ellipsoidal height of mean sea level at the site (geoid)")] = 41.0
    # ---------------------------------------------------------------- GNSS (used by gnss.py)
    gnss_rate_hz: Annotated[float, Float("Hz", 1.0, 50.0, "Solution rate of each simulated RTK rover")] = 10.0
    gnss_latency_s: Annotated[float, Float("s", 0.0, 1.0,
                                           "Delay from the GNSS epoch to the solution line being served")] = 0.05
    vehicle_fix: Annotated[Literal["fix", "float", "single", "degrading", "dropout"],
                           Choice("Vehicle RTK fix scenario: fix, float, single, degrading (fix then float then single), "
                                  "dropout (fix with outages)")] = "fix"
    platform_fix: Annotated[Literal["fix", "float", "single", "degrading", "dropout"],
                            Choice("Platform RTK fix scenario (as vehicle_fix)")] = "fix"
    gnss_fix_sd_m: Annotated[float, Float("m", 0.0, 1.0,
                                          "Horizontal position noise (1 sigma) with a fixed solution; vertical x2")] = 0.01
    gnss_float_sd_m: Annotated[float, Float("m", 0.0, 10.0,
                                            "Horizontal position noise (1 sigma) with a float solution")] = 0.3
    gnss_single_sd_m: Annotated[float, Float("m", 0.0, 30.0,
                                             "Horizontal position noise (1 sigma) with a single solution")] = 1.5
    gnss_vel_sd_mps: Annotated[float, Float("m/s", 0.0, 5.0,
                                            "Velocity noise (1 sigma) with a fixed solution")] = 0.02
    gnss_num_sats: Annotated[int, Int("", 0, 60, "Satellites reported in fix")] = 17
    gnss_degrade_after_s: Annotated[float, Float("s", 0.0, 3600.0,
                                                 "degrading: fix -> float after this time; float -> single after twice it")] = 60.0
    gnss_dropout_period_s: Annotated[float, Float("s", 1.0, 3600.0,
                                                  "dropout: time between the starts of two outages")] = 30.0
    gnss_dropout_length_s: Annotated[float, Float("s", 0.0, 600.0, "dropout: length of an outage")] = 3.0
