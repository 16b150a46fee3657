"""Parameters of the landing state machine (``deckland run fsm``), all live-editable.

Heights are above the deck (the deck's NED down minus the vehicle's NED down), horizontal distances are from the deck
centre in the NED horizontal plane. The cylinders are the thesis's Fig 5.3 boundaries, tied to the deck:

- large cylinder: radius ``large_cylinder_radius_m`` from the deck up to ``hover_height_m`` (not strict: DESCENT may leave
  it for less than ``outside_large_timeout_s``);
- small (strict) cylinder: radius ``small_cylinder_radius_m`` from ``small_cylinder_bottom_m`` (the FINAL hold height)
  to ``small_cylinder_top_m``. The thesis compared with the 3 m *diameter*; here every radius is a radius (fix).
"""

from __future__ import annotations

from typing import Annotated, Literal, TypeAlias, get_args

from deckland.shared.deck import (
    DEFAULT_RADIUS_M,
    FLARE_HEIGHT_M,
    FLARE_RATE_MPS,
    HEAVE_LEAD_S,
    VEHICLE_HEIGHT_OFFSET_M,
    DeckRadius,
)
from deckland.shared.params import Bool, Choice, Float, Int, Params

#: RTK fix names that may be required by ``min_fix``, best first
FixChoice: TypeAlias = Literal["fix", "float", "dgps", "single"]
FIX_CHOICES: tuple[str, ...] = get_args(FixChoice)


class FsmParams(Params, kw_only=True):
    # ---------------------------------------------------------------- publishing
    publish_rate_hz: Annotated[float, Float("Hz", 10.0, 50.0,
                                            "Rate of FsmState messages (the core steps at the loop rate)")] = 20.0

    # ---------------------------------------------------------------- geometry (cylinders tied to the deck)
    deck_radius_m: Annotated[float, DeckRadius("Radius of the landing deck (shared.deck); leaving it in TOUCHDOWN before contact "
                                               "aborts; both cylinder radii are clamped to it")] = DEFAULT_RADIUS_M
    large_cylinder_radius_m: Annotated[float, Float("m", 0.3, 50.0, "Radius of the large cylinder (DESCENT boundary); "
                                                    "at most deck_radius_m is used")] = 1.5
    small_cylinder_radius_m: Annotated[float, Float("m", 0.2, 20.0, "Radius of the small strict cylinder (FINAL boundary); "
                                                    "at most deck_radius_m is used")] = 1.5
    hover_height_m: Annotated[float, Float("m", 3.0, 100.0,
                                           "HOVER height above the deck = top of the large cylinder")] = 15.0
    small_cylinder_top_m: Annotated[float, Float("m", 1.0, 50.0,
                                                 "Top of the small cylinder above the deck; never below it on unhealthy data")] = 4.0
    small_cylinder_bottom_m: Annotated[float, Float("m", 0.5, 20.0,
                                                    "Bottom of the small cylinder = FINAL hold height above the deck")] = 2.0
    cylinder_height_tolerance_m: Annotated[float, Float("m", 0.0, 5.0,
                                                        "Vertical slack of the published in-cylinder flags and of FINAL entry")] = 0.3

    # ---------------------------------------------------------------- speeds
    descent_rate_mps: Annotated[float, Float("m/s", 0.1, 2.5,
                                             "DESCENT: rate at which the reference is lowered (filtered deck); 1.5 "
                                             "(thesis 1.0): ArduCopter's default WPNAV_SPEED_DN, to which it clips "
                                             "GUIDED descents (and a lower WPNAV_SPEED_DN, once read, lowers this); "
                                             "3.6 s sooner at the small cylinder's top from 15 m (README, ninth "
                                             "round)")] = 1.5
    descent_brake_mps2: Annotated[float, Float("m/s^2", 0.0, 5.0,
                                               "DESCENT: the reference's rate falls to final_descent_rate_mps by "
                                               "the small cylinder's top at this deceleration (from 1.5 m/s: the "
                                               "last 2 m, 0.7 s longer), so that FINAL starts slow (a fault then: "
                                               "ArduCopter flies its last setpoint for GUID_TIMEOUT and brakes; at "
                                               "sea state 5 over 40 seeds 118 of 240 FINAL fault cases broke the "
                                               "campaign's rules unbraked, 105 braked, 106 at the eighth round's "
                                               "1 m/s, and sank less: README ninth round); 0: off (thesis)")] = 0.5
    final_descent_rate_mps: Annotated[float, Float("m/s", 0.05, 2.0,
                                                   "FINAL: rate down to the hold height (raw deck); 0.45 (thesis "
                                                   "0.3): 2.4 s sooner at the hold over a rough deck, the closing "
                                                   "speeds unchanged at sea states 4-5 (README, ninth round)")] = 0.45
    touchdown_descent_mps: Annotated[float, Float("m/s", 0.05, 2.5,
                                                  "TOUCHDOWN: descent rate relative to the deck (thesis 0.1, fix (d): 0.6-1.0; 0.4 "
                                                  "since issue 13: slower contacts at sea states 3-6 in the lockstep "
                                                  "sweeps, the hold over a rough deck keeping the push short)")] = 0.4
    touchdown_descent_calm_mps: Annotated[float, Float("m/s", 0.05, 2.5, "TOUCHDOWN: descent rate relative to the deck on a calm "
                                                       "deck (heave sigma <= calm_heave_sigma_m); between calm and rough "
                                                       "interpolated, from rough_heave_sigma_m on touchdown_descent_mps; "
                                                       "0.4 as the rough rate: slower, a 2 m push outlasts the 6 s "
                                                       "forecast at sea state 3)")] = 0.4
    calm_heave_sigma_m: Annotated[float, Float("m", 0.0, 10.0, "Deck heave sigma up to which the push uses "
                                               "touchdown_descent_calm_mps")] = 0.05
    rough_heave_sigma_m: Annotated[float, Float("m", 0.0, 10.0,
                                                "Deck heave sigma from which the push uses touchdown_descent_mps")] = 0.25
    climb_rate_mps: Annotated[float, Float("m/s", 0.1, 4.0,
                                           "Rate at which the reference is raised (HOVER, ABORT)")] = 1.0
    failsafe_climb_rate_mps: Annotated[float, Float("m/s", 0.1, 4.0,
                                                    "FAILSAFE: rate at which the reference is raised (faster than a "
                                                    "sea-state-5 crest rises, ~1.5 m/s; thesis-2019: climb_rate_mps)")] = 2.0
    failsafe_heave_sigmas: Annotated[float, Float("1", 0.0, 5.0,
                                                  "FAILSAFE holds this many of the deck's heave sigmas above the small "
                                                  "cylinder's top (over the mean deck, or its last known mean when the "
                                                  "deck data went: the crests still rise toward the vehicle; 0: at the "
                                                  "top, as the thesis)")] = 2.5

    # ---------------------------------------------------------------- timers (thesis sec 5.4.3)
    outside_large_timeout_s: Annotated[float, Float("s", 0.1, 30.0,
                                                    "DESCENT: continuous time outside the large cylinder -> go-around")] = 3.0
    inside_large_required_s: Annotated[float, Float("s", 0.0, 30.0,
                                                    "DESCENT: continuous time inside the large cylinder needed to enter FINAL")] = 3.0
    small_cylinder_exit_s: Annotated[float, Float("s", 0.0, 5.0,
                                                  "FINAL/TOUCHDOWN: continuous time outside the radius that counts as leaving it")] = 0.3
    final_hold_s: Annotated[float, Float("s", 0.0, 30.0, "FINAL: time held at the hold height inside the small cylinder before "
                                                         "TOUCHDOWN may start (fix (b))")] = 2.0
    hold_tolerance_m: Annotated[float, Float("m", 0.05, 2.0,
                                             "FINAL: |height - hold height| that counts as holding")] = 0.4
    max_retries: Annotated[int, Int("", 0, 20,
                                    "Go-arounds (back-transitions) per land command before giving up (fix (a)). 5: "
                                    "in 9 m/s over the deck the lean rules' go-arounds wait for a lull; 3 gave up "
                                    "in 2 of 600 landings at wind 12 m/s / sea state 3 after ~55 s of the 200 s "
                                    "attempt (README, seventh round)")] = 5
    # ---------------------------------------------------------------- the 2019 behaviour (deckland profile thesis-2019)
    unbounded_retries: Annotated[bool, Bool("thesis: go-arounds never end the attempt (max_retries ignored: defect (a), "
                                            "the HOVER<->DESCENT loop)")] = False
    go_around_state: Annotated[Literal["ABORT", "HOVER"],
                               Choice("Where a go-around goes: ABORT (climb to the hover height, then HOVER) or HOVER "
                                      "(thesis: State 1 at once, which descends again while the land flag is set)")] = "ABORT"
    reset_permission_on_final: Annotated[bool, Bool("Restart the permission policy on entering FINAL; off (thesis): a permission "
                                                    "earned during DESCENT counts, so with final_hold_s 0 DESCENT jumps to "
                                                    "TOUCHDOWN (defect (b))")] = True
    touchdown_go_around: Annotated[bool, Bool("TOUCHDOWN may go around (leaving the deck radius, timeout); off (thesis): no way "
                                              "back (only lost data still aborts)")] = True
    touchdown_edge_fraction: Annotated[float, Float("1", 0.3, 1.0, "touchdown_go_around: TOUCHDOWN goes around when the "
                                                    "horizontal error passes this fraction of deck_radius_m before "
                                                    "contact (1.0: only once off the deck; lower: before a gust "
                                                    "carries the vehicle past the edge)")] = 0.8

    # ---------------------------------------------------------------- per-state timeouts (each has a defined exit)
    takeoff_timeout_s: Annotated[float, Float("s", 5.0, 300.0,
                                              "TAKEOFF: -> HOVER if airborne, else IDLE (disarm)")] = 40.0
    descent_timeout_s: Annotated[float, Float("s", 5.0, 600.0, "DESCENT: -> go-around")] = 60.0
    final_timeout_s: Annotated[float, Float("s", 5.0, 600.0,
                                            "FINAL: no permission in time -> go-around")] = 60.0
    touchdown_timeout_s: Annotated[float, Float("s", 2.0, 120.0,
                                                "TOUCHDOWN: no contact in time -> go-around")] = 15.0
    abort_timeout_s: Annotated[float, Float("s", 5.0, 300.0,
                                            "ABORT: climb not finished in time -> HOVER anyway")] = 40.0
    abort_height_tolerance_m: Annotated[float, Float("m", 0.1, 5.0,
                                                     "ABORT ends when this close below the hover height")] = 1.0
    disarm_timeout_s: Annotated[float, Float("s", 1.0, 60.0,
                                             "After contact: disarm not confirmed in time -> LANDED with a reason")] = 8.0
    land_detect_timeout_s: Annotated[float, Float("s", 0.5, 30.0,
                                                  "After contact: wait this long for the autopilot's land detector "
                                                  "(EXTENDED_SYS_STATE on_ground; ArduCopter SITL: 1.4-3.5 s after "
                                                  "touchdown on a heaving deck) before the last resort, a force-disarm, sent only "
                                                  "while RTK still puts the vehicle on the deck")] = 6.0
    contact_push_mps: Annotated[float, Float("m/s", 0.0, 2.5,
                                             "After contact: push down relative to the deck at least this fast, so "
                                             "that ArduPilot's land detector (throttle at its lower limit) fires; "
                                             "with the 0.4 m/s push of issue 13 it did not within 6 s on a real "
                                             "ArduCopter SITL (0.6: 1.4-3.5 s); 0: the push's own rate")] = 0.6
    autopilot_command_timeout_s: Annotated[float, Float("s", 0.5, 30.0,
                                                        "Wait for each autopilot CommandResult")] = 3.0

    # ---------------------------------------------------------------- data health (FAILSAFE)
    deck_timeout_s: Annotated[float, Float("s", 0.05, 10.0,
                                           "DeckState older than this (receive time) is stale")] = 0.75
    vehicle_timeout_s: Annotated[float, Float("s", 0.05, 10.0,
                                              "Vehicle RtkSolution older than this (receive time) is stale")] = 1.0
    status_timeout_s: Annotated[float, Float("s", 0.1, 10.0,
                                             "AutopilotStatus / autopilot heartbeat older than this is stale")] = 2.0
    deck_max_rtk_age_s: Annotated[float, Float("s", 0.1, 10.0,
                                               "DeckState.rtk_age_s above this is stale (lost link to the deck)")] = 1.0
    min_fix: Annotated[FixChoice,
                       Choice("Worst RTK fix (vehicle and deck) allowed to descend below the small cylinder top")] = "fix"
    failsafe_recover_s: Annotated[float, Float("s", 0.0, 60.0,
                                               "FAILSAFE: data healthy this long -> HOVER (a new land command needed)")] = 3.0

    # ---------------------------------------------------------------- takeoff / contact
    takeoff_alt_m: Annotated[float, Float("m", 1.0, 50.0, "Autopilot takeoff altitude above home")] = 5.0
    takeoff_handover_m: Annotated[float, Float("m", 0.5, 50.0,
                                               "TAKEOFF -> HOVER once this high above the deck")] = 3.0
    landed_height_m: Annotated[float, Float("m", 0.0, 2.0, "Contact: measured height above the deck below this (the feet's "
                                                           "height when resting, 0 with vehicle_height_offset_m set, "
                                                           "plus a few cm) ...")] = 0.05
    landed_speed_mps: Annotated[float, Float("m/s", 0.0, 2.0,
                                             "... with |closing speed| below this ...")] = 0.25
    landed_confirm_s: Annotated[float, Float("s", 0.0, 10.0,
                                             "... for this long (or the autopilot reports on_ground)")] = 0.5
    vehicle_height_offset_m: Annotated[float, Float("m", -2.0, 2.0, "Height of the vehicle's RTK position above its landing gear's "
                                                                    "feet, subtracted from the measured height above the deck "
                                                                    "(0.15 m on the sim's hexa; 0: heights at the antenna, as "
                                                                    "the thesis; the controller's must be the same)")] = VEHICLE_HEIGHT_OFFSET_M

    # ---------------------------------------------------------------- land permission
    permission_policy: Annotated[Literal["predictive", "thesis"],
                                 Choice("Land permission policy (see policies.py)")] = "predictive"
    thesis_sample_period_s: Annotated[float, Float("s", 0.1, 5.0,
                                                   "thesis: time between deck-height samples")] = 1.0
    thesis_samples: Annotated[int, Int("", 2, 10, "thesis: samples in a row that must pass (thesis 4)")] = 4
    thesis_max_rise_m: Annotated[float, Float("m", 0.0, 2.0,
                                              "thesis: allowed rise between two samples (thesis 0.2)")] = 0.2
    max_deck_rise_mps: Annotated[float, Float("m/s", 0.0, 3.0,
                                              "predictive: max predicted upward deck velocity during the final push. "
                                              "0.7 (the thesis's 0.2 m a second was 0.3): with the vehicle "
                                              "following the deck (deck_tracking_fraction) and the closing speed and "
                                              "the quiescent window (1.0 m/s) checked on their own, 0.3 refused 94 % "
                                              "of the FINAL hold's ticks at sea state 6 and the median landing waited "
                                              "45 s for a window; 0.7 with max_contact_rise_mps: 37 s, the closing "
                                              "p99 the same (README, tenth round)")] = 0.7
    max_contact_rise_mps: Annotated[float, Float("m/s", 0.0, 3.0,
                                                 "predictive (the kinematic push model): max predicted upward deck "
                                                 "velocity over the last contact_rise_window_s before the predicted "
                                                 "contact (to contact_margin_s after it): the push may start on a "
                                                 "deck rising at up to max_deck_rise_mps, which the vehicle follows, "
                                                 "but the contact comes while it is nearly still (0.3, the whole "
                                                 "push's limit before the tenth round)")] = 0.3
    contact_rise_window_s: Annotated[float, Float("s", 0.0, 10.0,
                                                  "max_contact_rise_mps: how long before the predicted contact the "
                                                  "deck's rise is held to it; 0: off")] = 1.0
    max_closing_speed_mps: Annotated[float, Float("m/s", 0.1, 3.0,
                                                  "predictive: max predicted closing speed at contact")] = 0.9
    deck_tracking_fraction: Annotated[float, Float("", 0.0, 1.0, "predictive: fraction of the deck's vertical velocity the vehicle "
                                                                 "follows during the push (0 = worst case, none)")] = 0.8
    decision_latency_s: Annotated[float, Float("s", 0.0, 2.0,
                                               "predictive: delay between permission and the start of the push")] = 0.2
    contact_margin_s: Annotated[float, Float("s", 0.0, 3.0,
                                             "predictive: time after predicted contact still checked for deck rise "
                                             "(and by the quiescent window). 0 since the push's flare is timed "
                                             "(push_flare_height_m): the unflared timing had checked to ~0.5 s "
                                             "before the real contact; 0.25 and 0.5 to beyond it gave up at sea "
                                             "state 6 (1 and 4 of 120) with no softer contacts (README, seventh "
                                             "round)")] = 0.0
    max_forecast_latency_s: Annotated[float, Float("s", 0.0, 3.0,
                                                   "predictive: forecasts older than this are refused")] = 1.0
    vehicle_max_descent_mps: Annotated[float, Float("m/s", 0.5, 5.0,
                                                    "predictive: vehicle descent speed limit (Table 2.1: 2.5)")] = 2.5
    vehicle_response_model: Annotated[bool, Bool("predictive: simulate the vehicle's vertical response during the push (velocity "
                                                 "loop lag + delay + acceleration limit, from its measured height and vertical "
                                                 "velocity); off: it follows deck_tracking_fraction of the deck at once (in the envelope sweeps the "
                                                 "response model landed more at sea state 5 but less at 6 and closed faster at 4: "
                                                 "off until the forecast is better)")] = False
    vehicle_lag_s: Annotated[float, Float("s", 0.0, 3.0,
                                          "predictive: time constant of the autopilot's vertical velocity loop")] = 0.35
    vehicle_delay_s: Annotated[float, Float("s", 0.0, 3.0,
                                            "predictive: transport delay of a velocity command")] = 0.36
    vehicle_max_accel_mps2: Annotated[float, Float("m/s^2", 0.1, 20.0,
                                                   "predictive: vertical acceleration limit of the vehicle (until "
                                                   "the autopilot's WPNAV_ACCEL_Z is read, with "
                                                   "vehicle_accel_from_autopilot)")] = 1.0
    vehicle_accel_from_autopilot: Annotated[bool, Bool("predictive: take the vehicle's vertical acceleration limit "
                                                       "from the autopilot's WPNAV_ACCEL_Z (GUIDED's limit) once the "
                                                       "gateway has read it (AutopilotParams.wpnav_accel_z_mps2)")] = True
    push_heave_lead_s: Annotated[float, Float("s", 0.0, 3.0, "predictive: how far ahead the controller takes the deck's heave rate "
                                              "during the push (its heave_lead_s: the same value)")] = HEAVE_LEAD_S
    push_flare_height_m: Annotated[float, Float("m", 0.0, 5.0, "predictive: the push's rate tapers below this height above "
                                                "the deck (the controller's touchdown_flare_height_m: the same "
                                                "value); the contact it predicts and the window it checks come "
                                                "that much later (shared/flare.py push_time_s); 0: no flare")] = FLARE_HEIGHT_M
    push_flare_rate_mps: Annotated[float, Float("m/s", 0.05, 2.0, "predictive: the rate the flare ends at (the "
                                                "controller's touchdown_flare_rate_mps: the same)")] = FLARE_RATE_MPS
    max_contact_in_s: Annotated[float, Float("s", 0.5, 30.0, "predictive: contact must be predicted within this time (the forecast "
                                             "is not trusted further; a calm deck is taken as still after its end)")] = 10.0
    forecast_error_growth_1ps: Annotated[float, Float("1/s", 0.0, 5.0, "predictive: the predicted closing speed gets a margin of this "
                                                      "times the horizon (s) times the deck's rms heave rate (the forecast's error "
                                                      "grows with the horizon)")] = 0.1
    # ---------------------------------------------------------------- quiescent-period landing (predictive)
    quiescent_window: Annotated[bool, Bool("predictive: commit to the touchdown only into a predicted quiescent window: "
                                           "from the push's start to contact_margin_s after the predicted contact the "
                                           "deck's heave rate (and acceleration) stay within the limits below, widened "
                                           "by the forecast's uncertainty band (DeckState.forecast_sigma_m)")] = True
    quiescent_max_heave_rate_mps: Annotated[float, Float("m/s", 0.05, 5.0, "predictive, quiescent_window: largest |deck heave "
                                                         "rate| during the push (STANAG 4154 V/STOL limit: 1.0 m/s)")] = 1.0
    quiescent_max_heave_accel_mps2: Annotated[float, Float("m/s^2", 0.05, 10.0, "predictive, quiescent_window: largest "
                                                           "|deck heave acceleration| during the push, and never more "
                                                           "than the vehicle's vertical acceleration limit (what it "
                                                           "can follow; 2.0 since WPNAV_ACCEL_Z 2.5 m/s^2 on "
                                                           "deckland's vehicles: with 1.0 the push waited for "
                                                           "windows the vehicle did not need at sea states 5-6)")] = 2.0
    quiescent_sigma_gain: Annotated[float, Float("1", 0.0, 5.0, "predictive, quiescent_window: the forecast's sigma at each "
                                                 "time, times the deck's heave angular frequency and this gain, is added "
                                                 "to the predicted |heave rate| and to the predicted closing speed")] = 1.0
    touchdown_window_go_around: Annotated[bool, Bool("predictive: in TOUCHDOWN, go around when the forecast no longer shows "
                                                     "the window (the deck's heave rate or acceleration leaving the "
                                                     "quiescent limits before the contact) while still above "
                                                     "touchdown_commit_height_m (needs touchdown_go_around)")] = True
    touchdown_window_tolerance: Annotated[float, Float("1", 1.0, 3.0, "predictive: in TOUCHDOWN the window counts as closed "
                                                       "only when the heave rate or acceleration exceeds its quiescent "
                                                       "limit times this (hysteresis: no go-around on a forecast "
                                                       "that moved by a few cm/s; 2.0: at 1.3 the pushes from the "
                                                       "hold over a rough deck went around on most forecast updates)")] = 2.0
    touchdown_window_back_to: Annotated[Literal["FINAL", "ABORT"], Choice("predictive: where a closed window goes: back up "
                                                                          "to the FINAL hold (wait for the next window) "
                                                                          "or ABORT (climb to the hover height); a retry "
                                                                          "either way")] = "FINAL"
    touchdown_commit_height_m: Annotated[float, Float("m", 0.0, 5.0, "predictive: below this height above the deck the "
                                                      "push is committed (no window go-around); 0.45 at the feet "
                                                      "is the 0.6 at the antenna tuned before vehicle_height_offset_m")] = 0.45
    touchdown_fall_away_mps: Annotated[float, Float("m/s", 0.0, 5.0, "predictive: in TOUCHDOWN at any height, the deck "
                                                    "falling away faster than this (its measured heave rate, "
                                                    "down) for 0.2 s goes back to the FINAL hold (a retry) instead "
                                                    "of chasing it down: the vehicle, ~0.9 s late, catches a falling "
                                                    "deck as it turns at the trough (climbing from a deck that "
                                                    "falls away meets nothing); 0: follow it")] = 0.0
    touchdown_max_lean_deg: Annotated[float, Float("deg", 0.0, 90.0, "predictive: in TOUCHDOWN above "
                                                   "touchdown_commit_height_m a lean beyond this for 0.3 s goes back "
                                                   "to the FINAL hold (a retry): the lean plus the deck's pitch tipped "
                                                   "the vehicle over at 35 deg relative tilt in 9 m/s over the deck "
                                                   "(2 of 2400 steered landings); at 26 both landed after go-arounds, "
                                                   "at 24 more attempts gave up; 0: off")] = 26.0
    committed_max_lean_deg: Annotated[float, Float("deg", 0.0, 90.0, "predictive: in TOUCHDOWN below "
                                                   "touchdown_commit_height_m (the committed push) a lean beyond "
                                                   "this for 0.3 s goes back to the FINAL hold (a retry): a push "
                                                   "that stalled ~0.1 m over the deck, chasing it down from a crest "
                                                   "in a gust, leaned to ANGLE_MAX and tipped over (35 deg relative "
                                                   "tilt; sea state 6, wind 12: 2 of 200); 0: off (the tenth "
                                                   "round)")] = 28.0
    push_start_max_lean_deg: Annotated[float, Float("deg", 0.0, 90.0, "predictive: FINAL starts the push only while "
                                                    "the vehicle leans at most this much (a lull in the wind over the "
                                                    "deck), so that a gust does not spend a retry on a push that "
                                                    "touchdown_max_lean_deg ends (in 9 m/s over the deck: 480 of 480 "
                                                    "landed at 24 deg, 473 of 480 with the rule off, 179 of 180 at 22 "
                                                    "on the tuning seeds); 0: off")] = 24.0
    attempt_timeout_s: Annotated[float, Float("s", 0.0, 3600.0, "predictive: a landing attempt not on the deck this long "
                                              "after its land command gives up with the reason (HOVER, land flag "
                                              "cleared, as after max_retries) instead of waiting on until the "
                                              "operator's patience or the battery ends; 0: off. 200: at sea state 6 "
                                              "a quiescent window can take minutes to come (the lockstep sweeps' "
                                              "give-ups at 120 s landed 127-196 s after the command)")] = 200.0
    # ---------------------------------------------------------------- wind: station keeping at the lean limit
    wind_limit_check: Annotated[bool, Bool("Detect station keeping the vehicle cannot do (its lean near the autopilot's "
                                           "ANGLE_MAX while the horizontal error grows) and refuse/stop the landing with "
                                           "the reason instead of trying until a timeout")] = True
    lean_limit_fraction: Annotated[float, Float("1", 0.5, 1.0, "wind_limit_check: a lean of at least this fraction of "
                                                "ANGLE_MAX counts as at the limit")] = 0.9
    lean_limit_default_deg: Annotated[float, Float("deg", 5.0, 80.0, "wind_limit_check: ANGLE_MAX assumed until the "
                                                   "gateway has read it (ArduCopter's default 30)")] = 30.0
    station_error_m: Annotated[float, Float("m", 0.1, 50.0, "wind_limit_check: horizontal error above which the "
                                            "vehicle is not holding station")] = 1.5
    station_keeping_timeout_s: Annotated[float, Float("s", 0.5, 60.0, "wind_limit_check: at the lean limit, beyond "
                                                      "station_error_m and not closing in for this long -> wind beyond "
                                                      "the lean limit")] = 5.0
    rough_hold_height_m: Annotated[float, Float("m", 0.0, 20.0, "FINAL: hold height over a rough deck (heave sigma >= "
                                                "rough_heave_sigma_m; interpolated from small_cylinder_bottom_m above "
                                                "calm_heave_sigma_m): a shorter push the forecast can time (1.2: "
                                                "3 s from the hold at 0.4 m/s, where the 5 s push from 2 m met "
                                                "surges the forecast missed at sea states 5-6; 1.05 at the feet, "
                                                "the 1.2 at the antenna tuned before vehicle_height_offset_m); 0: "
                                                "always small_cylinder_bottom_m")] = 1.05

    # ---------------------------------------------------------------- rough seas: a hold decoupled from the heave
    mean_hold: Annotated[bool, Bool("predictive: FINAL over a rough deck (heave sigma >= mean_hold_sigma_m) holds a fixed "
                                    "height above the wave-filtered deck (use_filtered_deck) instead of tracking the "
                                    "heaving deck, high enough that the heave does not reach it; the push starts from "
                                    "there. Tracking a deck that heaves at up to 3 m/s with a 1 m/s^2 vertical limit is "
                                    "where the hard landings of sea states 5-6 happened; only on a vehicle whose "
                                    "vertical acceleration limit is below mean_hold_below_accel_mps2")] = True
    mean_hold_below_accel_mps2: Annotated[float, Float("m/s^2", 0.0, 20.0, "mean_hold only for a vehicle with a "
                                                       "vertical acceleration limit below this (ArduPilot's default "
                                                       "WPNAV_ACCEL_Z 1 m/s^2); one that can follow the heave "
                                                       "(deckland's vehicles: 2.5) tracks the raw deck, which "
                                                       "landed more at sea states 5-6 in the lockstep sweeps")] = 2.0
    mean_hold_sigma_m: Annotated[float, Float("m", 0.0, 10.0, "mean_hold: deck heave sigma from which FINAL holds over the "
                                              "filtered deck (sea state 6: 1.0-1.3 m, 5: 0.5-0.7)")] = 0.7
    mean_hold_clearance_sigmas: Annotated[float, Float("1", 0.0, 10.0, "mean_hold: the hold is this many heave sigmas "
                                                       "above the filtered deck ...")] = 3.5
    mean_hold_margin_m: Annotated[float, Float("m", 0.0, 10.0, "... plus this (never below the FINAL hold height, never "
                                               "above mean_hold_max_m)")] = 0.5
    mean_hold_max_m: Annotated[float, Float("m", 1.0, 50.0, "mean_hold: highest hold above the filtered deck (a sea "
                                            "that needs more is left to the hold's own go-arounds)")] = 6.0
    mean_push_rate_mps: Annotated[float, Float("m/s", 0.0, 2.0, "mean_hold: the push from the hold over the filtered "
                                               "deck descends at this fixed rate (earth frame, not following the "
                                               "heave), permitted when the forecast deck meets it slowly enough "
                                               "(near a crest: PredictivePermission.mean_push); 0: the push follows "
                                               "the deck as over a raw-deck hold")] = 0.5
    mean_push_sync_height_m: Annotated[float, Float("m", 0.0, 5.0, "mean_push_rate_mps: below this height above the deck "
                                                    "the push follows the deck at mean_push_closing_mps relative to it "
                                                    "(closing speed as the target: near a crest the deck is slow "
                                                    "enough to follow); 0: the fixed-rate descent to the contact")] = 1.5
    mean_push_closing_mps: Annotated[float, Float("m/s", 0.05, 2.0, "mean_push_sync_height_m: the push's descent rate "
                                                  "relative to the deck below it (the closing speed aimed at)")] = 0.4
    mean_push_max_heave_rate_mps: Annotated[float, Float("m/s", 0.05, 5.0, "mean_push_sync_height_m: the quiescent "
                                                         "window's heave-rate limit for the push from the mean hold "
                                                         "(quiescent_max_heave_rate_mps is the other pushes'; 0.8-0.9 "
                                                         "here: fewer hard landings at sea state 5, fewer landings at "
                                                         "6: README)")] = 1.0

    def __post_init__(self) -> None:
        problems = []
        if not self.small_cylinder_bottom_m < self.small_cylinder_top_m < self.hover_height_m:
            problems.append("need small_cylinder_bottom_m < small_cylinder_top_m < hover_height_m")
        if self.takeoff_handover_m > self.takeoff_alt_m:
            problems.append("takeoff_handover_m must not exceed takeoff_alt_m")
        if self.landed_height_m >= self.small_cylinder_bottom_m:
            problems.append("landed_height_m must be below small_cylinder_bottom_m")
        if self.rough_hold_height_m and not self.landed_height_m < self.rough_hold_height_m < self.small_cylinder_top_m:
            problems.append("rough_hold_height_m (when set) must lie between landed_height_m and small_cylinder_top_m")
        if self.land_detect_timeout_s >= self.disarm_timeout_s:
            problems.append("land_detect_timeout_s must be below disarm_timeout_s")
        if self.rough_heave_sigma_m < self.calm_heave_sigma_m:
            problems.append("rough_heave_sigma_m must not be below calm_heave_sigma_m")
        if problems:
            raise ValueError("; ".join(problems))
