"""Parameters of the deck-relative velocity controller. Frames: NED about the RTK origin.

Default gains
-------------
Tuned for a vehicle that behaves like ArduCopter in GUIDED velocity control: velocity loop ~ first order with time
constant 0.47 s plus 0.39 s transport delay, acceleration limited to 2.5 m/s^2 horizontally and 1 m/s^2 vertically
(tests/test_controller.py flies the defaults on that plant). With ~0.9 s of lag in the loop the position loop must stay
slow (crossover ~0.6 rad/s) and well damped; the velocity-error gain supplies the damping. The integrals only remove
slow biases (the autopilot's own velocity loop already rejects wind), so they accumulate only within
``integral_zone_*_m`` of the reference (no wind-up during large moves) and are clamped:

- horizontal: Kp 0.8 1/s, Ki 0.02 1/s^2, Kd 0.8 (velocity-error gain) + the deck's velocity as feedforward;
- altitude:  Kp 0.6 1/s, Ki 0.02 1/s^2, Kd 0.4 (relative vertical velocity), anti-windup (conditional
  integration + back-calculation, Tt 1 s),
  and the deck's heave rate 0.6 s ahead (from the estimator's forecast) as feedforward, which makes up for the
  autopilot's lag (raw-deck heave tracking error, 0.8 m heave at 8 s: 0.32 m rms without the lead, 0.01 m with it).

Measured on that plant (5 m horizontal step / 3 m climb): defaults 0.7 % / 1.4 % overshoot, settled (5 %) in ~6 s;
a 30 m climb at the 4 m/s limit overshoots 0.04 m (approach shaped by ``max_accel_alt_mps2``); tracking a 5 m/s ship
through a 3 deg/s turn: 0.17 m rms, 0.27 m max. The thesis's simulation gains: horizontal (0.87/0.06/0.79) behave
like the defaults here once the integral is zoned; its altitude gains (1.3/0.3/0.7) overshoot 0.16 m on a 1 m step,
growing to 0.54 m with 0.8 s delay + 0.9 s lag (the 2019 simulator had no such lag: that is why they were marginal
in the field), and on a 30 m climb 0.6 m with the anti-windup, 3.3 m without. The field gains (x,y 0.2/0.01/0.2,
z 0.4/0.01/0) are stable but slow (15 s to settle horizontally, 0.7 m rms in the turn).
Any set can be loaded live (ParamUpdate on
``deckland/<v>/params/controller/set``).
"""

from __future__ import annotations

from typing import Annotated, Literal

from deckland.shared.deck import FLARE_HEIGHT_M, FLARE_RATE_MPS, HEAVE_LEAD_S, VEHICLE_HEIGHT_OFFSET_M
from deckland.shared.params import Bool, Choice, Float, Params


class ControllerParams(Params, kw_only=True):
    rate_hz: Annotated[float, Float("Hz", 20.0, 100.0, "VelocityCommand publish rate (read at start)")] = 25.0
    # altitude PID (error = reference down - vehicle down, output = vd)
    kp_alt: Annotated[float, Float("1/s", 0.0, 10.0, "Altitude PID proportional gain")] = 0.6
    ki_alt: Annotated[float, Float("1/s^2", 0.0, 5.0, "Altitude PID integral gain")] = 0.02
    kd_alt: Annotated[float, Float("1", 0.0, 5.0,
                                   "Altitude PID derivative gain (on the reference-minus-vehicle vertical velocity)")] = 0.4
    antiwindup: Annotated[bool, Bool("Altitude anti-windup (conditional integration + back-calculation); off: clamp only")] = True
    antiwindup_tt_s: Annotated[float, Float("s", 0.01, 100.0,
                                            "Back-calculation tracking time of the altitude integrator")] = 1.0
    max_integral_alt_mps: Annotated[float, Float("m/s", 0.0, 5.0,
                                                 "Clamp of the altitude integral term")] = 1.0
    integral_zone_alt_m: Annotated[float, Float("m", 0.0, 1000.0, "The altitude integral accumulates only while |error| is below this "
                                                "(removes slow biases without winding up in large transients)")] = 1.0
    # horizontal PI + P on velocity error + target velocity feedforward (same gains on north and east)
    kp_horizontal: Annotated[float, Float("1/s", 0.0, 10.0,
                                          "Horizontal proportional gain on position error")] = 0.8
    ki_horizontal: Annotated[float, Float("1/s^2", 0.0, 5.0,
                                          "Horizontal integral gain on position error")] = 0.02
    kd_horizontal: Annotated[float, Float("1", 0.0, 5.0,
                                          "Horizontal gain on velocity error (deck minus vehicle)")] = 0.8
    kp_east: Annotated[float, Float("1/s", -1.0, 10.0,
                                    "East proportional gain if >= 0 (thesis y axis); -1: kp_horizontal")] = -1.0
    ki_east: Annotated[float, Float("1/s^2", -1.0, 5.0,
                                    "East integral gain if >= 0; -1: ki_horizontal")] = -1.0
    kd_east: Annotated[float, Float("1", -1.0, 5.0,
                                    "East velocity-error gain if >= 0; -1: kd_horizontal")] = -1.0
    max_integral_horizontal_mps: Annotated[float, Float("m/s", 0.0, 10.0,
                                                        "Clamp of each horizontal integral term")] = 2.0
    integral_zone_horizontal_m: Annotated[float, Float("m", 0.0, 1000.0, "Each horizontal integral accumulates only while that axis's "
                                                       "|error| is below this")] = 1.0
    deck_velocity_feedforward: Annotated[bool, Bool("Feed the deck's horizontal velocity forward")] = True
    deck_vd_feedforward: Annotated[bool, Bool("Feed the deck's heave rate forward when tracking the raw (unfiltered) deck")] = True
    heave_lead_s: Annotated[float, Float("s", 0.0, 3.0, "Feed forward the deck's heave rate this far ahead (from DeckState's "
                                         "forecast) to make up for the autopilot's velocity-loop lag; 0: the current rate. 0.3 "
                                         "for a vehicle at WPNAV_ACCEL_Z 2.5 m/s^2 (deckland's): it follows sooner "
                                         "than at ArduPilot's 1 m/s^2, for which 0.6 was tuned; at 0.6 (and 0.9, 0.15, "
                                         "0) its touchdowns closed faster at sea states 4-5 in the lockstep sweeps; the fsm's "
                                         "push_heave_lead_s must be the same")] = HEAVE_LEAD_S
    vehicle_height_offset_m: Annotated[float, Float("m", -2.0, 2.0, "Height of the vehicle's RTK position above its "
                                                    "landing gear's feet: heights above the deck are the feet's "
                                                    "(0.15 m on the sim's hexa; 0: the antenna's, as the thesis). "
                                                    "The fsm's vehicle_height_offset_m must be the same")] = VEHICLE_HEIGHT_OFFSET_M
    heave_accel_feedforward: Annotated[float, Float("1", 0.0, 2.0, "Where the deck's heave rate is fed forward, also "
                                                    "send this times the deck's heave acceleration (the forecast's "
                                                    "curvature heave_lead_s ahead) with the velocity "
                                                    "(VelocityCommand.ad_mps2, ArduCopter's velocity + acceleration "
                                                    "target): the autopilot then follows a changing heave rate "
                                                    "without its shaper's lag; 0: velocity only, as the thesis. "
                                                    "0.3: the forecast's curvature is half noise (rms error 0.5 of "
                                                    "1.0 m/s^2 at sea state 5); 0.7 and 1.0 closed faster at sea "
                                                    "state 5 (README, eighth round)")] = 0.3
    max_accel_feedforward_mps2: Annotated[float, Float("m/s^2", 0.0, 10.0, "Limit of that acceleration upward (at 2.5 a "
                                                       "saturated forecast acceleration drove a descent to a 1.2 m/s "
                                                       "contact)")] = 1.0
    max_accel_feedforward_down_mps2: Annotated[float, Float("m/s^2", 0.0, 10.0, "Limit of that acceleration downward: "
                                                            "less thrust leans a vehicle holding station in wind "
                                                            "further (tan = horizontal / (g - down)): at wind 12 m/s "
                                                            "1.0 tipped 3 of 600 touchdowns past 35 deg on the "
                                                            "rolling deck; 0: only upward (a deck turning up into "
                                                            "the vehicle, the fast contacts)")] = 0.0
    touchdown_flare_height_m: Annotated[float, Float("m", 0.0, 5.0, "In the touchdown push, below this height of the "
                                                     "vehicle above the deck the descent rate relative to it tapers "
                                                     "(linearly in the height) to touchdown_flare_rate_mps at the deck; "
                                                     "0: the FSM's rate to the contact. 1.0 to 0.2 m/s: contacts at "
                                                     "sea states 4-5 at p99 0.36-0.57 m/s against 0.51-0.72 without, "
                                                     "+0.5 s (the autopilot lags ~0.9 s: from 0.6 m the taper came "
                                                     "too late; README, seventh round). The fsm's "
                                                     "push_flare_height_m must be the same")] = FLARE_HEIGHT_M
    touchdown_flare_rate_mps: Annotated[float, Float("m/s", 0.05, 2.0, "touchdown_flare_height_m: the descent rate "
                                                     "relative to the deck the flare ends at (the fsm's "
                                                     "push_flare_rate_mps: the same)")] = FLARE_RATE_MPS
    touchdown_closing_gain: Annotated[float, Float("1", 0.0, 3.0, "In the touchdown push, when the vehicle closes on the deck faster "
                                                   "than the FSM's descent rate (measured: vehicle vd - deck vd), this "
                                                   "gain times the excess comes off the command: the autopilot's "
                                                   "velocity loop lags the heave, and at a trough the deck's turn "
                                                   "closed at 1.0-1.2 m/s. Closing slower is left alone: chasing a "
                                                   "falling deck in 9 m/s over it leaned the vehicle to 35 deg at "
                                                   "contact. 0: open loop, the deck's rate plus the descent rate, as "
                                                   "the thesis; 1: p99 closing at sea states 5-6 0.68-0.96 m/s against "
                                                   "0.86-1.13 open loop (lockstep sweeps, tuning seed 66666); 1.5 "
                                                   "with heave_accel_feedforward: sea state 5 p99 0.42 against "
                                                   "0.48 at 1.0 (tuning seed 55555, README eighth round)")] = 1.5
    crest_clearance_m: Annotated[float, Float("m", 0.0, 10.0, "While tracking the wave-filtered deck (DESCENT, a mean hold, "
                                              "the stale-FSM hold over it), keep at least this far above the raw deck's "
                                              "highest point predicted within crest_horizon_s: at sea state 6 a crest "
                                              "rises at 3 m/s, faster than the vehicle stops a 1 m/s descent and climbs "
                                              "(0: off, as the thesis)")] = 2.0
    crest_horizon_s: Annotated[float, Float("s", 0.0, 10.0, "How far ahead crest_clearance_m looks along the deck forecast "
                                            "(0: the current raw deck only)")] = 2.0
    # output limits (thesis Table 6.7)
    max_ascent_mps: Annotated[float, Float("m/s", 0.1, 10.0, "Largest climb rate commanded")] = 4.0
    max_descent_mps: Annotated[float, Float("m/s", 0.1, 10.0, "Largest descent rate commanded")] = 2.5
    max_horizontal_mps: Annotated[float, Float("m/s", 0.1, 30.0,
                                               "Largest horizontal speed commanded (vector norm)")] = 10.0
    max_accel_alt_mps2: Annotated[float, Float("m/s^2", 0.0, 20.0, "Vertical deceleration the approach is shaped for: the speed "
                                               "toward the reference is limited to sqrt(2 a |error|) (0: off)")] = 0.6
    max_accel_horizontal_mps2: Annotated[float, Float("m/s^2", 0.0, 20.0, "Horizontal deceleration the approach is shaped for "
                                                      "(speed relative to the deck <= sqrt(2 a |error|); 0: off)")] = 1.5
    min_shaping_speed_mps: Annotated[float, Float("m/s", 0.0, 5.0,
                                                  "The approach-shaping limit never goes below this")] = 0.3
    # heading
    yaw_mode: Annotated[Literal["fixed", "ship", "hold"],
                        Choice("Heading to hold: fixed (yaw_fixed_deg), ship (deck heading), hold (heading at engagement)")] = "fixed"
    yaw_fixed_deg: Annotated[float, Float("deg", -360.0, 360.0,
                                          "Heading held in yaw_mode fixed, NED, 0 = north")] = 0.0
    # freshness and safety
    fsm_timeout_s: Annotated[float, Float("s", 0.05, 10.0,
                                          "FsmState older than this: hold the height above the deck, no descent")] = 0.5
    deck_timeout_s: Annotated[float, Float("s", 0.05, 10.0,
                                           "DeckState older than this (or invalid): hold altitude, no descent")] = 0.5
    rtk_timeout_s: Annotated[float, Float("s", 0.05, 10.0,
                                          "Vehicle RTK older than this: fall back to autopilot odometry")] = 0.5
    odometry_timeout_s: Annotated[float, Float("s", 0.05, 10.0,
                                               "Autopilot odometry older than this is not used")] = 0.5
    min_vehicle_fix: Annotated[Literal["fix", "float"],
                               Choice("Worst vehicle RTK fix used as the primary position")] = "fix"
    deck_loss_follow_s: Annotated[float, Float("s", 0.0, 60.0,
                                               "After losing the deck, follow its last velocity this long")] = 5.0
    failsafe_climb_mps: Annotated[float, Float("m/s", 0.0, 5.0, "Climb rate (never a descent) when the deck data go: to the "
                                               "FSM's height above the deck's last known mean (its FAILSAFE clears "
                                               "the crests; the mean moves slowly); when the FSM goes silent (not "
                                               "in the push): to its last failsafe_height_m. The last 0.3 m on the "
                                               "PID (0: only hold, as the thesis)")] = 2.0
    offset_time_constant_s: Annotated[float, Float("s", 0.0, 600.0, "Smoothing of the RTK - autopilot local NED offset "
                                                   "(0: take each new estimate)")] = 5.0
    max_dt_s: Annotated[float, Float("s", 0.01, 2.0,
                                     "Longest step integrated by the PID (longer gaps are clamped)")] = 0.2
