"""Lockstep landings (deckland/lockstep.py): determinism, profiles and their validation, the thesis's defects,
the physics step. Each landing is ~50 simulated seconds (~1 s of CPU)."""

from __future__ import annotations

import math

import pytest
from deckland.services.fsm.core import WIND_LIMIT_REASON
from deckland.services.fsm.params import FsmParams

from deckland.envelope import PROFILE_DIR, load_profile
from deckland.lockstep import ProfileError, fly_landing, validate_profile, wind_direction_deg


def _states(keep) -> list[str]:
    return [s for _, s, _ in keep[0].trace.states]


def test_same_seed_gives_identical_results_and_a_landing():
    prof = load_profile("default")
    a = fly_landing(prof, wind_mps=4.0, sea_state=2, seed=11, timeout_s=150.0)
    b = fly_landing(prof, wind_mps=4.0, sea_state=2, seed=11, timeout_s=150.0)
    assert a == b
    assert a.outcome == "landed", a
    assert a.touchdown_error_m is not None and a.touchdown_error_m < 0.5
    assert 0.0 < a.touchdown_rel_vz_mps < 1.0
    assert a.time_to_land_s is not None and 5.0 < a.time_to_land_s < a.sim_seconds
    assert a.wind_from_deg == pytest.approx(wind_direction_deg(11))
    c = fly_landing(prof, wind_mps=4.0, sea_state=2, seed=12, timeout_s=150.0)
    assert c.touchdown_error_m != a.touchdown_error_m  # another seed, another world


def test_shipped_profiles_validate():
    names = sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))
    assert {"default", "thesis-2019"} <= set(names)
    for n in names:
        built = validate_profile(load_profile(n))
        assert built.name == n


@pytest.mark.parametrize("profile, words", [
    ({"fsm": {"touchdown_speed": 0.1}}, ["[fsm]", "touchdown_speed", "unknown parameter"]),
    ({"controller": {"kp_alt": 99.0}}, ["[controller]", "kp_alt", "99.0", "[0.0, 10.0]"]),
    ({"fms": {"max_retries": 2}}, ["unknown section", "fms"]),
    ({"sim": {"wind_mps": 3.0}}, ["[sim]", "wind_mps", "set by the sweep"]),
    ({"lockstep": {"physics_rate_hz": 5.0}}, ["[lockstep]", "physics_rate_hz"]),
    ({"fsm": {"small_cylinder_top_m": 20.0}}, ["[fsm]", "small_cylinder_top_m", "20.0"]),
    ({"controller": {"heave_lead_s": 0.6}, "fsm": {"vehicle_response_model": True}},
     ["[fsm] push_heave_lead_s (0.3 s)", "[controller] heave_lead_s (0.6 s)"]),
    ({"fsm": {"push_heave_lead_s": 0.0, "vehicle_response_model": True}}, ["push_heave_lead_s (0 s) must equal"]),
    ({"controller": {"vehicle_height_offset_m": 0.0}}, ["[fsm] vehicle_height_offset_m (0.15 m) must equal"]),
])
def test_bad_profiles_are_refused_with_a_message(profile, words):
    with pytest.raises(ProfileError) as exc:
        validate_profile({"name": "bad", **profile})
    for w in words:
        assert w in str(exc.value), str(exc.value)


def test_the_heave_lead_is_one_value_in_the_controller_and_the_fsm():
    """The fsm's push model flies the controller's heave lead: one default (shared.deck.HEAVE_LEAD_S); a profile may
    change both together, or the controller's alone where the fsm does not model the vehicle's response (the
    default's linear push model, the thesis policy)."""
    from deckland.services.controller.params import ControllerParams
    from deckland.services.fsm.params import FsmParams
    from deckland.shared.deck import HEAVE_LEAD_S

    assert ControllerParams().heave_lead_s == FsmParams().push_heave_lead_s == HEAVE_LEAD_S
    validate_profile({"name": "both", "controller": {"heave_lead_s": 0.6}, "fsm": {"push_heave_lead_s": 0.6}})
    validate_profile({"name": "thesis", "controller": {"heave_lead_s": 0.0},
                      "fsm": {"permission_policy": "thesis", "vehicle_response_model": True}})
    validate_profile({"name": "linear", "controller": {"heave_lead_s": 0.6}})


def test_load_profile_refuses_an_unknown_name(tmp_path):
    with pytest.raises(SystemExit, match="unknown profile 'nope'.*default"):
        load_profile("nope")
    p = tmp_path / "mine.toml"
    p.write_text("[fsm]\nmax_retries = 99\n")
    with pytest.raises(ProfileError, match="max_retries"):
        load_profile(str(p))


def test_thesis_jumps_from_descent_to_touchdown_default_holds_in_final():
    """Defect (b): with the thesis's rules a permission earned during DESCENT takes it to TOUCHDOWN at 4 m."""
    keep: list = []
    r = fly_landing(load_profile("thesis-2019"), wind_mps=4.0, sea_state=2, seed=1, keep=keep)
    tr = keep[0].trace.states
    i = next(k for k, s in enumerate(tr) if s[1] == "FINAL")
    assert tr[i + 1][1] == "TOUCHDOWN" and tr[i + 1][0] == pytest.approx(tr[i][0]), tr
    assert r.outcome in ("landed", "hard_landing", "missed_deck"), r
    keep = []
    fly_landing(load_profile("default"), wind_mps=4.0, sea_state=2, seed=1, keep=keep)
    tr = keep[0].trace.states
    i = next(k for k, s in enumerate(tr) if s[1] == "FINAL")
    assert tr[i + 1][1] == "TOUCHDOWN" and tr[i + 1][0] - tr[i][0] >= 2.0, tr  # descend to 2 m, hold 2 s


def test_thesis_loops_hover_descent_without_end_default_gives_up():
    """Defect (a), as in the field test (Fig 7.10): in a 12 m/s wind the horizontal error keeps leaving the large
    cylinder; the thesis's go-around goes straight back to HOVER, which descends again: the 1<->2 loop, with no end
    of retries. deckland's default goes around (climbing) at most max_retries times and gives up."""
    seed = 10502803  # landing_seed(1, 12.0, 0, 0): the first 12 m/s, sea state 0 landing of a default sweep
    keep: list = []
    r = fly_landing(load_profile("thesis-2019"), wind_mps=12.0, sea_state=0, seed=seed, timeout_s=120.0, keep=keep)
    states = _states(keep)
    after = states[states.index("DESCENT"):]
    loops = sum(1 for a, b in zip(after, after[1:], strict=False) if (a, b) == ("DESCENT", "HOVER"))
    assert loops > 10 and "ABORT" not in after, states  # straight back to State 1, again and again
    assert not any("gave up" in why for _, _, why in keep[0].trace.states)
    assert r.outcome == "timeout" and r.retries == loops, r  # counted, but never the end of the attempt
    keep = []
    r = fly_landing(load_profile("default"), wind_mps=12.0, sea_state=0, seed=seed, timeout_s=120.0, keep=keep)
    most = FsmParams().max_retries
    assert r.outcome == "aborted" and r.retries <= most, (r, keep[0].trace.states)
    # bounded: it gives up after max_retries go-arounds, or (wind_limit_check) earlier, saying the wind is beyond
    # its lean limit
    assert r.detail.startswith(WIND_LIMIT_REASON) or any("gave up" in why for _, _, why in keep[0].trace.states), r
    keep = []
    prof = load_profile("default")
    prof.setdefault("fsm", {})["wind_limit_check"] = False
    r = fly_landing(prof, wind_mps=12.0, sea_state=0, seed=seed, timeout_s=120.0, keep=keep)
    assert r.outcome == "aborted" and r.retries == most and r.aborts == most, (r, keep[0].trace.states)
    assert any("gave up" in why for _, _, why in keep[0].trace.states)


def test_touchdown_is_the_first_contact_after_the_land_command():
    keep: list = []
    r = fly_landing(load_profile("default"), wind_mps=0.0, sea_state=4, seed=5, keep=keep)
    ls = keep[0]
    assert ls.trace.land_s is not None
    first_after = ls.world.contacts[ls.trace.contacts_before_land]
    assert first_after.sim_time_s >= ls.trace.land_s
    assert r.touchdown_error_m == first_after.touchdown_error_m
    assert r.time_to_land_s == pytest.approx(first_after.sim_time_s - ls.trace.land_s)


def test_coarser_physics_step_gives_the_same_touchdown():
    """The default 100 Hz physics against the sim service's 200 Hz on one windy, wavy landing. The lean rules are
    off: on this landing (beam wind on the turning route) the vehicle leans at ANGLE_MAX as the push starts, right at
    touchdown_max_lean_deg's 0.3 s threshold and push_start_max_lean_deg's, which the physics step moves (200 Hz
    goes around, 100 Hz does not)."""
    prof = load_profile("default")
    prof = {**prof, "fsm": {**prof.get("fsm", {}), "touchdown_max_lean_deg": 0.0, "push_start_max_lean_deg": 0.0}}
    fine = fly_landing({**prof, "lockstep": {**prof.get("lockstep", {}), "physics_rate_hz": 200.0}},
                       wind_mps=8.0, sea_state=4, seed=2)
    coarse = fly_landing({**prof, "lockstep": {**prof.get("lockstep", {}), "physics_rate_hz": 100.0}},
                         wind_mps=8.0, sea_state=4, seed=2)
    assert fine.outcome == coarse.outcome == "landed"
    # where on the deck: within 0.1 m (the flare's slower last metre in 8 m/s wind drifts 0.05-0.06 m apart on
    # seeds 2 and 4; the contacts' own scatter here is 0.01-0.16 m from the centre)
    assert math.dist([fine.touchdown_error_m], [coarse.touchdown_error_m]) < 0.1
    assert abs(fine.touchdown_rel_vz_mps - coarse.touchdown_rel_vz_mps) < 0.05
    assert abs(fine.time_to_land_s - coarse.time_to_land_s) < 0.5
