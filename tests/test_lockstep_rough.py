"""Lockstep: the rough-sea and wind rules land (or say why not) where the old default failed.

Seeds 1-8 were the tuning seeds of these rules (``fly_landing(seed=k)``); the envelope's evaluation sweep uses base
seed 777 (README). "old" = the default profile with the new rules off (the oscillator forecast, no quiescent window,
no window go-around, no wind check): what main's default flew before the first round; "prev" (PREV) the default
before the second round (the hold over a rough deck, the slower push); "third" (THIRD) the default before the
vehicle was set to follow the deck (WPNAV_ACCEL_Z 1 m/s^2, ArduPilot's default: the hold over the mean deck at sea
state 6, a quiescent window of 1 m/s^2); all three fly ArduPilot's default vertical acceleration. Tuning seeds of the
fourth and fifth rounds: envelope base seeds 31337 and 27182 (the seeds below are landings of those sweeps)."""

from __future__ import annotations

import copy

import pytest
from deckland.services.fsm.core import WIND_LIMIT_REASON

from deckland.envelope import load_profile
from deckland.lockstep import fly_landing

#: the default before the eleventh round: no lean rule below the commit height (committed_max_lean_deg), every
#: earlier base too
TENTH = {"fsm": {"committed_max_lean_deg": 0.0}}
#: the default before the tenth round: the deck's predicted rise during the push limited to 0.3 m/s (the thesis's
#: 0.2 m a second), every earlier base too
NINTH = {"fsm": {"max_deck_rise_mps": 0.3, **TENTH["fsm"]}}
#: the default before the ninth round: DESCENT at 1 m/s unbraked and FINAL at 0.3 m/s (the thesis's), every earlier base too
EIGHTH = {"fsm": {"descent_rate_mps": 1.0, "final_descent_rate_mps": 0.3, "descent_brake_mps2": 0.0, **NINTH["fsm"]}}
#: the default before the eighth round: heights above the deck at the antenna (0.15 m above the feet; the contact
#: rule's 0.2 m, the 1.2 m hold and the 0.6 m commit height counted that in), velocity setpoints without the deck's
#: heave acceleration, the closing feedback at 1.0. Every earlier round's base below pins these too where it does not
#: set them itself (its rules were tuned without them)
SEVENTH = {"fsm": {"vehicle_height_offset_m": 0.0, "landed_height_m": 0.2, "rough_hold_height_m": 1.2,
                   "touchdown_commit_height_m": 0.6, **EIGHTH["fsm"]},
           "controller": {"vehicle_height_offset_m": 0.0, "heave_accel_feedforward": 0.0,
                          "touchdown_closing_gain": 1.0}}


def _and_seventh(base: dict) -> dict:
    for sec, kv in SEVENTH.items():
        table = base.setdefault(sec, {})
        for k, v in kv.items():
            table.setdefault(k, v)
    return base


#: ArduPilot's default WPNAV_ACCEL_Z (1 m/s^2), the quiescent window's 1 m/s^2: the vehicle of rounds one to three
ACCEL_1 = {"sim": {"accel_z_mps2": 1.0}, "fsm": {"quiescent_max_heave_accel_mps2": 1.0, "push_heave_lead_s": 0.6},
           "controller": {"heave_lead_s": 0.6}}  # and the 0.6 s heave lead tuned for that vehicle
ACCEL_1["fsm"].update(rough_hold_height_m=0.0, push_start_max_lean_deg=0.0,  # and rounds one to four's FINAL
                      attempt_timeout_s=120.0, push_flare_height_m=0.0,  # and their patience, no flare
                      contact_margin_s=0.5, max_retries=3)
ACCEL_1["controller"].update(crest_clearance_m=0.0, touchdown_closing_gain=0.0,  # and the sixth round's off
                             touchdown_flare_height_m=0.0)  # and the seventh's
ACCEL_1["estimator"] = {"local_window_s": 0.0}
THIRD = _and_seventh(ACCEL_1)
#: the default before the fifth round: FINAL holds 2 m over the deck whatever its heave (no rough_hold_height_m) and
#: starts the push whatever the lean (no push_start_max_lean_deg); no crest guard, 120 s patience and an open-loop push
#: (the sixth round's). The tests of rounds one to four fly their rules on it; the fifth round's tests fly the default
#: against it.
FOURTH = {"fsm": {"rough_hold_height_m": 0.0, "push_start_max_lean_deg": 0.0, "attempt_timeout_s": 120.0,
                  "push_flare_height_m": 0.0, "contact_margin_s": 0.5, "max_retries": 3},
          "controller": {"crest_clearance_m": 0.0, "touchdown_closing_gain": 0.0, "touchdown_flare_height_m": 0.0},
          "estimator": {"local_window_s": 0.0}}
_and_seventh(FOURTH)
#: the default before the seventh round: the push at the FSM's rate to the contact (no flare, its window checked to
#: 0.5 s after the unflared contact), 3 go-arounds, and the heave rate predicted with the oscillator's acceleration
#: (no fit of the measured rates)
SIXTH = _and_seventh({"controller": {"touchdown_flare_height_m": 0.0}, "estimator": {"local_window_s": 0.0},
                      "fsm": {"push_flare_height_m": 0.0, "contact_margin_s": 0.5, "max_retries": 3}})
OLD = {"estimator": {"forecast_model": "oscillator", "filter_time_constant_s": 2.63},
       "fsm": {"quiescent_window": False, "touchdown_window_go_around": False, "wind_limit_check": False,
               "mean_hold": False, "touchdown_descent_mps": 0.6, "touchdown_descent_calm_mps": 0.3,
               "touchdown_window_tolerance": 1.3}}
#: the default before the hold over a rough deck (mean_hold, the fixed-rate push from it, the 8 s wave filter) and the
#: 0.4 m/s push: the first round's rules on, the second round's off. Tuning seeds of the second round: 1-8 too.
PREV = {"estimator": {"filter_time_constant_s": 2.63},
        "fsm": {"mean_hold": False, "touchdown_descent_mps": 0.6, "touchdown_descent_calm_mps": 0.3,
                "touchdown_window_tolerance": 1.3}}


def _profile(old: bool | dict) -> dict:
    prof = copy.deepcopy(load_profile("default"))
    over = OLD if old is True else (old or {})
    for layer in ((FOURTH,) if over is FOURTH else (ACCEL_1, over) if over else ()):
        for sec, kv in layer.items():
            prof.setdefault(sec, {}).update(kv)
    return prof


def _fly_steered(prof: dict, *, wind: float, sea: int, seed: int):
    """One landing of ``prof`` with the ship steered downwind (as the signed sweeps fly), on a 1.0 m deck."""
    from deckland.envelope import steered_profile

    return fly_landing(steered_profile(prof, 180.0), wind_mps=wind, sea_state=sea, seed=seed, deck_radius_m=1.0)


def _with(section: str, values: dict, base: dict | None = None) -> dict:
    """The default profile with ``base``'s sections (default :data:`SIXTH`: the rounds five and six tests fly
    their rules on the default they were tuned with) and then ``values`` set in ``[section]``."""
    prof = _profile(False)
    for sec, kv in (SIXTH if base is None else base).items():
        prof.setdefault(sec, {}).update(kv)
    prof.setdefault(section, {}).update(values)
    return prof


@pytest.mark.parametrize("seed", [1, 5])
def test_sea_state_6_new_policy_never_lands_hard_where_the_old_did(seed):
    """Seed 5 lands; on seed 1 the windows keep closing and the FSM gives up (attempt_timeout_s or max_retries),
    with the reason (the hold over the rough deck found no push it could fly softly)."""
    old = fly_landing(_profile(True), wind_mps=0.0, sea_state=6, seed=seed, deck_radius_m=1.0)
    new = fly_landing(_profile(FOURTH), wind_mps=0.0, sea_state=6, seed=seed, deck_radius_m=1.0)
    assert old.outcome == "hard_landing", old
    if seed == 1:
        assert new.outcome == "aborted" and new.detail.startswith("gave up"), new
    else:
        assert new.outcome == "landed" and new.touchdown_rel_vz_mps < old.touchdown_rel_vz_mps, new


def test_sea_state_6_the_hold_over_the_mean_deck_lands_where_tracking_the_deck_was_hit():
    """Seed 2: the previous default, holding 2 m over the raw deck, is hit by the rising deck during the FINAL hold
    (2.2 m/s); holding 3.5 sigma + 0.5 m over the filtered deck, the third round's (still the rule for a vehicle
    limited to 1 m/s^2) lands softly."""
    prev = fly_landing(_profile(PREV), wind_mps=0.0, sea_state=6, seed=2, deck_radius_m=1.0)
    new = fly_landing(_profile(THIRD), wind_mps=0.0, sea_state=6, seed=2, deck_radius_m=1.0)
    assert prev.outcome == "hard_landing" and prev.touchdown_rel_vz_mps > 1.5, prev
    assert new.outcome == "landed" and new.touchdown_rel_vz_mps < 0.7, new


@pytest.mark.parametrize(("sea", "seed"), [(5, 7), (4, 8)])
def test_sea_states_4_5_the_slower_push_closes_slower_where_the_old_came_near_the_limit(sea, seed):
    """The previous default's fastest contacts of the tuning seeds (0.91 and 0.92 m/s, the hard-landing limit is
    1.0): the 0.4 m/s push lands them at least 0.2 m/s slower."""
    prev = fly_landing(_profile(PREV), wind_mps=0.0, sea_state=sea, seed=seed, deck_radius_m=1.0)
    new = fly_landing(_profile(FOURTH), wind_mps=0.0, sea_state=sea, seed=seed, deck_radius_m=1.0)
    assert prev.outcome == "landed" and prev.touchdown_rel_vz_mps > 0.85, prev
    assert new.outcome == "landed" and new.touchdown_rel_vz_mps < prev.touchdown_rel_vz_mps - 0.2, new


@pytest.mark.parametrize("seed", [1, 3])
def test_sea_state_3_the_slower_push_still_fits_the_forecast(seed):
    """A 0.4 m/s push from 2 m takes 5 s, inside the 6 s forecast (at 0.4 rough / 0.3 calm it outlasted it at sea
    state 3 and FINAL timed out: these two seeds)."""
    new = fly_landing(_profile(FOURTH), wind_mps=0.0, sea_state=3, seed=seed, deck_radius_m=1.0)
    assert new.outcome == "landed" and new.touchdown_rel_vz_mps < 0.6, new


def test_wind_12_sea_state_3_says_so_early_instead_of_timing_out():
    old = fly_landing(_profile(True), wind_mps=12.0, sea_state=3, seed=2, deck_radius_m=1.0, timeout_s=120.0)
    new = fly_landing(_profile(FOURTH), wind_mps=12.0, sea_state=3, seed=2, deck_radius_m=1.0, timeout_s=120.0)
    assert old.outcome == "timeout", old
    assert new.outcome == "aborted" and new.detail.startswith(WIND_LIMIT_REASON), new
    assert new.sim_seconds < 60.0, new


def test_sea_state_5_new_policy_lands_the_tuning_seeds():
    """At sea state 5 the old default landed all 8 tuning seeds too (no seed where it failed was found in 1-8):
    the new rules must not lose any of them."""
    for seed in (3, 7):  # the two with the highest old closing speed
        new = fly_landing(_profile(FOURTH), wind_mps=0.0, sea_state=5, seed=seed, deck_radius_m=1.0)
        assert new.outcome == "landed", new


@pytest.mark.parametrize(("sea", "wind", "seed", "steered"), [
    (4, 0.0, 339831271, True),  # the one failure in 300 of the third round's steered sea-state-4 cell (seed 60221)
    (5, 0.0, 1381247639, False),
    (5, 8.0, 1403068702, False),
    (6, 8.0, 1403173431, False),
])
def test_a_vehicle_that_follows_the_deck_lands_where_the_third_round_landed_hard(sea, wind, seed, steered):
    """WPNAV_ACCEL_Z 2.5 m/s^2 (deckland's vehicles): the FSM holds over the raw deck (the vehicle follows it) and
    its quiescent window admits the 2 m/s^2 the vehicle can follow; the third round, on ArduPilot's 1 m/s^2, hit the
    rising deck at 1.0-1.5 m/s on these landings."""
    from deckland.envelope import steered_profile

    def fly(prof: dict):
        prof = steered_profile(prof, 180.0) if steered else prof
        return fly_landing(prof, wind_mps=wind, sea_state=sea, seed=seed, deck_radius_m=1.0)

    third, new = fly(_profile(THIRD)), fly(_profile(FOURTH))
    assert third.outcome == "hard_landing" and third.touchdown_rel_vz_mps > 1.0, third
    assert new.outcome == "landed" and new.touchdown_rel_vz_mps < 0.7, new


def test_a_lean_that_could_tip_the_vehicle_over_goes_around_instead():
    """12 m/s from astern (9 m/s over the deck), sea state 4, ship steered downwind: leaning 28 deg at the push's
    start, the vehicle touched the pitching deck at 35 deg relative tilt (crashed, one of two in 2400 landings of the
    evaluation sweep 80001); with touchdown_max_lean_deg 26 it goes around and lands."""
    from deckland.envelope import steered_profile

    def fly(fsm: dict):
        prof = _profile(FOURTH)
        prof.setdefault("fsm", {}).update(fsm)
        return fly_landing(steered_profile(prof, 180.0), wind_mps=12.0, sea_state=4, seed=208194551,
                           deck_radius_m=1.0)

    off, new = fly({"touchdown_max_lean_deg": 0.0}), fly({})
    assert off.outcome == "crashed" and "tilt" in off.detail, off
    assert new.outcome == "landed" and new.retries >= 1, new


@pytest.mark.parametrize(("sea", "wind", "seed"), [
    (5, 0.0, 1799948002),  # base seed 27182: 1.07 m/s, the deck surged 4 s into a 5.5 s push (forecast: <= 0.66 m/s)
    (5, 8.0, 14974404),  # 27182: 1.10 m/s, the deck fell at 1.6 m/s and rose at 1.7 m/s inside a "quiescent" window
])
def test_the_lower_hold_over_a_rough_deck_lands_where_the_2_m_hold_landed_hard(sea, wind, seed):
    """rough_hold_height_m 1.2 (the fifth round): over a rough deck FINAL holds 1.2 m above it, so the push lasts 3 s
    instead of 5 and needs the forecast 3 s ahead, not 5.5; the 2 m hold's pushes met surges the forecast had missed.
    Ship steered downwind (as in the signed sweeps)."""
    kw = dict(wind=wind, sea=sea, seed=seed)
    fourth, new = _fly_steered(_profile(FOURTH), **kw), _fly_steered(_profile(False), **kw)
    assert fourth.outcome == "hard_landing" and fourth.touchdown_rel_vz_mps > 1.0, fourth
    assert new.outcome == "landed" and new.touchdown_rel_vz_mps < 0.8, new


@pytest.mark.parametrize(("sea", "seed"), [(3, 831859489), (4, 124665830)])
def test_pushes_started_in_the_lulls_land_where_gusts_used_up_the_retries(sea, seed):
    """push_start_max_lean_deg 24 (the fifth round): 12 m/s from astern (9 m/s over the deck), base seed 66666. With
    the rule off, three pushes started in gusts and touchdown_max_lean_deg ended each (a retry): the landing gave up
    with the reason; started in the lulls, it lands."""
    def fly(fsm: dict):
        return _fly_steered(_with("fsm", fsm), wind=12.0, sea=sea, seed=seed)

    off, new = fly({"push_start_max_lean_deg": 0.0}), fly({})
    assert off.outcome == "aborted" and "gave up after 3 go-arounds: leaning" in off.detail, off
    assert new.outcome == "landed", new


@pytest.mark.parametrize(("wind", "seed"), [(0.0, 1427809957), (8.0, 1310258253)])
def test_the_crest_guard_keeps_a_sea_state_6_crest_off_the_descending_vehicle(wind, seed):
    """crest_clearance_m 2 (the sixth round; base seed 31337, ship steered downwind). DESCENT tracks the wave-filtered
    deck down to 4.3 m above it; without the guard a crest rising at 3.2 m/s met the vehicle 12 s after the land
    command, as FINAL began (1.21 and 1.45 m/s). With it the vehicle climbs over the crest and lands later."""
    def fly(controller: dict):
        return _fly_steered(_with("controller", controller), wind=wind, sea=6, seed=seed)

    off, new = fly({"crest_clearance_m": 0.0}), fly({})
    assert off.outcome == "hard_landing" and off.time_to_land_s < 13.0, off
    assert new.outcome == "landed" and new.time_to_land_s > 20.0, new


@pytest.mark.parametrize(("wind", "seed"), [(0.0, 1784566868), (8.0, 1728958616)])
def test_at_sea_state_6_the_longer_patience_lands_where_120_s_gave_up(wind, seed):
    """attempt_timeout_s 200 (the sixth round; base seed 27182, ship steered downwind): at sea state 6 the forecast
    can show no quiescent window for a minute or more. With 120 s the attempt gave up with the reason; with 200 s
    the window came (127 and 136 s after the land command) and the landing closed gently."""
    def fly(fsm: dict):
        return _fly_steered(_with("fsm", fsm), wind=wind, sea=6, seed=seed)

    short, new = fly({"attempt_timeout_s": 120.0}), fly({})
    assert short.outcome == "aborted" and "gave up: not landed 120 s after the land command" in short.detail, short
    assert new.outcome == "landed" and 120.0 < new.time_to_land_s < 200.0 and new.touchdown_rel_vz_mps < 0.8, new


@pytest.mark.parametrize(("wind", "seed"), [(8.0, 225057419), (0.0, 172264630)])
def test_the_closing_feedback_lands_where_the_open_loop_push_was_hit_at_a_trough(wind, seed):
    """touchdown_closing_gain 1 (the sixth round; base seed 66666, ship steered downwind). The open-loop push (the
    deck's forecast rate plus 0.4 m/s) followed a falling deck ~0.3 s late; at the trough the deck turned up while
    the vehicle still descended, and closed at 1.00 / 1.03 m/s. With the excess closing speed fed back: gentle."""
    def fly(controller: dict):
        return _fly_steered(_with("controller", controller), wind=wind, sea=6, seed=seed)

    open_loop, new = fly({"touchdown_closing_gain": 0.0}), fly({})
    assert open_loop.outcome == "hard_landing" and open_loop.touchdown_rel_vz_mps >= 1.0, open_loop
    assert new.outcome == "landed" and new.touchdown_rel_vz_mps < 0.85, new


@pytest.mark.parametrize(("wind", "seed"), [(8.0, 1526955606), (12.0, 1530123206), (0.0, 1505134543)])
def test_the_flare_and_the_measured_heave_acceleration_close_gently_where_the_push_closed_fast(wind, seed):
    """The seventh round (base seed 31337, sea state 5, ship steered downwind): the push from the 1.2 m hold met a
    trough as the deck turned up; the autopilot's ~0.9 s lag and a heave rate forecast from the oscillator's
    acceleration (the wrong sign at a trough above the mean) closed at 0.67-0.74 m/s. With the rate tapered from 1 m
    to 0.2 m/s relative to the deck and the acceleration fitted to the measured rates: under 0.5 m/s."""
    sixth = _fly_steered(_with("controller", {}), wind=wind, sea=5, seed=seed)
    new = _fly_steered(_with("controller", {}, base=SEVENTH), wind=wind, sea=5, seed=seed)
    assert sixth.outcome == "landed" and sixth.touchdown_rel_vz_mps > 0.65, sixth
    assert new.outcome == "landed" and new.touchdown_rel_vz_mps < 0.5, new


@pytest.mark.parametrize(("sea", "wind", "seed", "seventh_above", "new_below"), [
    (5, 12.0, 1893587798, 0.65, 0.4), (5, 12.0, 350052808, 0.55, 0.4), (5, 0.0, 588323816, 0.53, 0.4),
    (6, 8.0, 287000871, 0.7, 0.6)])
def test_the_deck_s_acceleration_fed_forward_closes_gently_where_the_lagging_vehicle_closed_fast(
        sea, wind, seed, seventh_above, new_below):
    """The eighth round (tuning seeds 55555 at sea state 5, 66666 at 6; ship steered downwind): the vehicle, fed the
    deck's heave rate alone, followed a turning deck ~0.9 s late (ArduCopter's shaper) and closed at 0.54-0.75 m/s.
    With the deck's heave acceleration fed forward (ArduCopter's velocity + acceleration target), heights at the
    feet (the antenna is 0.15 m above them) and the closing feedback at 1.5, the same landings close gently."""
    seventh = _fly_steered(_with("controller", {}, base=SEVENTH), wind=wind, sea=sea, seed=seed)
    new = _fly_steered(_with("fsm", {}, base=EIGHTH), wind=wind, sea=sea, seed=seed)
    assert seventh.outcome == "landed" and seventh.touchdown_rel_vz_mps > seventh_above, seventh
    assert new.outcome == "landed" and new.touchdown_rel_vz_mps < new_below, new


@pytest.mark.parametrize(("wind", "seed"), [(0.0, 2038838899), (8.0, 1936773058), (12.0, 1939940658)])
def test_the_faster_descents_land_within_30_s_where_the_thesis_rates_took_longer(wind, seed):
    """The ninth round (tuning seed 55555, sea state 4, ship steered downwind): DESCENT at ArduCopter's
    WPNAV_SPEED_DN (1.5 m/s, braked to FINAL's rate over its last 2 m) and FINAL at 0.45 m/s bring the vehicle to the
    hold over the rough deck 5 s sooner; in these landings the sooner hold also met a quiescent window the slower one
    missed (35-41 s from the land command with the eighth round's rates, under the 30 s goal now). As gently."""
    eighth = _fly_steered(_with("fsm", {}, base=EIGHTH), wind=wind, sea=4, seed=seed)
    new = _fly_steered(_profile(False), wind=wind, sea=4, seed=seed)
    assert eighth.outcome == "landed" and eighth.time_to_land_s > 34.0, eighth
    assert new.outcome == "landed" and new.time_to_land_s < 30.0 and new.touchdown_rel_vz_mps < 0.35, new
    assert new.retries == 0, new


@pytest.mark.parametrize(("seed", "ninth_retries"), [(26838124, 2), (1012882046, 2), (2112378319, 1)])
def test_a_rise_limit_the_following_vehicle_needs_lands_without_the_go_arounds(seed, ninth_retries):
    """The tenth round (tuning seed 55555, sea state 6, wind 8 m/s, ship steered downwind): the push's deck-rise
    limit at 0.3 m/s refused 94 % of the FINAL hold's ticks at sea state 6; these landings waited, pushed into
    windows that closed, went around and took 114-137 s. With 0.7 (the vehicle follows the deck; the closing speed
    and the 1.0 m/s quiescent heave rate are checked on their own) and 0.3 over the last second before the contact
    (max_contact_rise_mps, contact_rise_window_s) they land at once, closing under 0.5 m/s."""
    ninth = _fly_steered(_with("fsm", {}, base=NINTH), wind=8.0, sea=6, seed=seed)
    new = _fly_steered(_profile(False), wind=8.0, sea=6, seed=seed)
    assert ninth.outcome == "landed" and ninth.retries == ninth_retries and ninth.time_to_land_s > 100.0, ninth
    assert new.outcome == "landed" and new.retries == 0 and new.time_to_land_s < 30.0, new
    assert new.touchdown_rel_vz_mps < 0.5, new


@pytest.mark.parametrize("seed", [1734430202, 345753842])
def test_a_push_that_stalls_over_the_deck_in_a_gust_goes_around_instead_of_tipping_over(seed):
    """The eleventh round (the two tip-overs of the evaluation sweep 80035 at sea state 6, wind 12 m/s, ship steered
    downwind; 80035 is spent for this rule): the push stalled ~0.1 m over the deck for 1-2 s while a gust leaned the
    vehicle to ArduCopter's 30 deg ANGLE_MAX, below the 0.45 m commit height where the lean rule did not hold, and
    it tipped over on a deck pitching 5-7 deg the other way (35 deg relative tilt). With the lean rule down to the
    contact (touchdown_lean_floor_m 0) the push goes back to the FINAL hold and a later one lands."""
    tenth = _fly_steered(_with("fsm", {}, base=TENTH), wind=12.0, sea=6, seed=seed)
    new = _fly_steered(_profile(False), wind=12.0, sea=6, seed=seed)
    assert tenth.outcome == "crashed" and "relative to the deck" in tenth.detail, tenth
    assert new.outcome == "landed" and new.retries >= 1 and new.touchdown_rel_vz_mps < 0.5, new


def test_no_force_disarm_in_the_air_over_a_rising_deck():
    """The eleventh round's evaluation sweep (80038, sea state 5, wind 12 m/s, ship steered downwind): the FSM guessed
    a contact while the vehicle was ~0.07 m over a deck that then rose at up to 1.5 m/s; the lagging vehicle followed
    it 0.1-0.25 m over it for 6 s, the land detector stayed silent (it was never on the deck), RTK still counted it
    on the deck (within the 0.3 m contact-lost margin) and the force-disarm dropped it onto the deck at 1.16 m/s. The
    force-disarm now needs the contact rule still holding (resting); the guess is dropped, the push goes on, and it
    lands at once."""
    r = _fly_steered(_profile(False), wind=12.0, sea=5, seed=1319207181)
    assert r.outcome == "landed" and r.retries == 0 and r.touchdown_rel_vz_mps < 0.5, r
