"""Land-permission policies on synthetic decks: the thesis's algorithm reproduced with its timing (3 s to permit,
1 s late on a rise), and the predictive policy on a sinusoidal heave forecast (permits in the falling/quiet window,
refuses before a surge, where the thesis's permits)."""

from __future__ import annotations

import math

import msgspec
import pytest
from deckland.services.fsm.params import FsmParams as _FsmParams
from deckland.services.fsm.policies import (
    PredictivePermission,
    ThesisPermission,
    make_policy,
    touchdown_rate_mps,
)
from deckland.shared.messages import DECK_FORECAST_LEN, DECK_FORECAST_STEP_S, DeckState

#: the push these tests were written for (before issue 13 slowed it to 0.4 m/s and widened the window's tolerance):
#: their pushes and windows are timed on it
PUSH_BEFORE_13 = {"touchdown_descent_mps": 0.6, "touchdown_descent_calm_mps": 0.3, "touchdown_window_tolerance": 1.3,
                  "push_flare_height_m": 0.0, "contact_margin_s": 0.5}  # and no flare (its seventh round)


def FsmParams(**kw: object) -> _FsmParams:  # noqa: N802 - stands in for the class
    return _FsmParams(**{**PUSH_BEFORE_13, **kw})  # type: ignore[arg-type]

T0 = 2_000_000.0


def deck_at(t: float, down_of, vd_of=None, valid: bool = True, forecast: bool = True) -> DeckState:
    fc = [down_of(t + k * DECK_FORECAST_STEP_S) for k in range(DECK_FORECAST_LEN)] if forecast else []
    vd = vd_of(t) if vd_of else 0.0
    return DeckState(stamp_s=t, sample_time_s=t, valid=valid, north_m=0.0, east_m=0.0, down_m=down_of(t),
                     vn_mps=0.0, ve_mps=0.0, vd_mps=vd, down_filtered_m=down_of(t), mean_down_m=0.0,
                     heave_up_m=-down_of(t), heave_sigma_m=0.0, heading_rad=0.0, speed_mps=0.0,
                     forecast_down_m=fc, rtk_fix="fix")


def run_policy(policy, down_of, t_end: float, dt: float = 0.05, t_start: float = 0.0):
    out = []
    t = t_start
    while t <= t_end + 1e-9:
        out.append((t, policy.step(deck_at(T0 + t, lambda x: down_of(x - T0)), T0 + t)))
        t = round(t + dt, 9)
    return out


def first_true(trace, after: float = -1.0):
    return next((t for t, ok in trace if ok and t > after), None)


def first_false(trace, after: float):
    return next((t for t, ok in trace if not ok and t > after), None)


# ---------------------------------------------------------------------------------------------- thesis


def test_thesis_needs_three_seconds_of_falling_deck():
    pol = ThesisPermission(FsmParams())
    trace = run_policy(pol, lambda t: 0.1 * t, 6.0)  # deck sinking 0.1 m/s from t = 0
    assert first_true(trace) == pytest.approx(3.0, abs=1e-6)  # samples at 0, 1, 2, 3 s
    assert all(ok for t, ok in trace if t >= 3.0)


def test_thesis_reacts_one_second_late_to_a_rise_and_restarts():
    # deck falls until 3.2 s, then rises at 0.5 m/s (a surge), then falls again from 6.2 s
    def down(t: float) -> float:
        if t <= 3.2:
            return 0.1 * t
        if t <= 6.2:
            return 0.32 - 0.5 * (t - 3.2)
        return 0.32 - 1.5 + 0.1 * (t - 6.2)

    pol = ThesisPermission(FsmParams())
    trace = run_policy(pol, down, 14.0)
    assert first_true(trace) == pytest.approx(3.0, abs=1e-6)
    # the surge starts at 3.2 s, but the permission is only removed at the next sample (4 s): up to 1 s late
    lost = first_false(trace, 3.0)
    assert lost == pytest.approx(4.0, abs=1e-6)
    assert all(ok for t, ok in trace if 3.0 <= t < 4.0)  # permission *during* the surge: defect (c)
    # restart: the failing samples at 4, 5, 6 s; the sample at 7 s is the first passing one -> permits at 9 s
    # (sample 6 s is the new first sample; 7, 8, 9 pass)
    again = first_true(trace, 4.0)
    assert again == pytest.approx(9.0, abs=1e-6)


def test_thesis_tolerates_a_slow_rise_below_the_threshold():
    pol = ThesisPermission(FsmParams())
    trace = run_policy(pol, lambda t: -0.15 * t, 5.0)  # rising 0.15 m/s < 0.2 m per sample
    assert first_true(trace) == pytest.approx(3.0, abs=1e-6)
    pol2 = ThesisPermission(FsmParams())
    assert first_true(run_policy(pol2, lambda t: -0.25 * t, 8.0)) is None  # 0.25 m per sample: never


def test_thesis_resets_on_invalid_deck():
    p = FsmParams()
    pol = ThesisPermission(p)
    for k in range(4):
        pol.step(deck_at(T0 + k, lambda t: 0.0), T0 + k)
    assert pol.step(deck_at(T0 + 3.5, lambda t: 0.0), T0 + 3.5)
    assert not pol.step(None, T0 + 3.6)
    assert not pol.step(deck_at(T0 + 3.7, lambda t: 0.0), T0 + 3.7)  # starts over


# ---------------------------------------------------------------------------------------------- predictive

AMP, PERIOD = 1.0, 8.0
W = 2 * math.pi / PERIOD


def heave_down(t: float) -> float:
    """Deck down for a heave up = AMP sin(W t): the deck rises during (-T/4, T/4) mod T."""
    return -AMP * math.sin(W * t)


def heave_rise_mps(t: float) -> float:
    return AMP * W * math.cos(W * t)  # upward velocity


def test_predictive_permits_only_in_the_quiet_window_of_a_sinusoidal_heave():
    # the kinematic push model: no deck rise during the whole push (the response model's tests are further down);
    # at the thesis's 0.3 m/s, below this heave's 0.79 m/s peak rate
    p = FsmParams(vehicle_response_model=False, max_deck_rise_mps=0.3)
    pol = PredictivePermission(p)
    trace = run_policy(pol, heave_down, 2 * PERIOD)
    permitted = [t for t, ok in trace if ok]
    assert permitted, "never permitted on a 1 m, 8 s heave"
    push_s = p.small_cylinder_bottom_m / p.touchdown_descent_mps
    for t in permitted:
        # the truth over the push window: the deck never rises faster than allowed (small forecast-step slack)
        ts = [t + p.decision_latency_s + k * 0.05 for k in range(int((push_s * 0.7) / 0.05))]
        assert max(heave_rise_mps(x) for x in ts) <= p.max_deck_rise_mps + 0.15, t
        assert pol_detail_ok(pol)
    # it permits when the deck is near its top / falling, not while it is rising fast
    for t in permitted:
        assert heave_rise_mps(t) <= 0.5, t
    # before a surge (deck at the bottom, about to rise) it refuses
    bottom = 0.75 * PERIOD  # sin = -1: lowest point, the surge follows
    for t0 in (bottom - 1.5, bottom - 1.0, bottom - 0.5, bottom):
        assert not dict(trace)[round(t0, 9)], t0


def pol_detail_ok(pol) -> bool:
    return isinstance(pol.detail, str)


def test_thesis_permits_before_the_surge_where_predictive_refuses():
    """Defect (c): after 3 s of falling deck the thesis permits at the bottom, just before the surge."""
    p = FsmParams(vehicle_response_model=False)
    thesis = run_policy(ThesisPermission(p), heave_down, 2 * PERIOD)
    pred = dict(run_policy(PredictivePermission(p), heave_down, 2 * PERIOD))
    bottom = PERIOD + 0.75 * PERIOD
    late = [t for t, ok in thesis if ok and bottom - 1.0 <= t <= bottom + 0.5]
    assert late, "the thesis policy should permit near the bottom of the wave"
    assert not any(pred[t] for t in late)


def test_predictive_refuses_a_steadily_rising_deck_and_permits_a_still_one():
    # the kinematic push model (vehicle_response_model off: the vehicle descends at the push rate at once)
    p = FsmParams(vehicle_response_model=False, touchdown_descent_calm_mps=0.6)
    pol = PredictivePermission(p)
    rise = p.max_deck_rise_mps + 0.2
    assert not pol.step(deck_at(T0, lambda t: -rise * (t - T0)), T0)
    assert "rise" in pol.detail
    assert pol.step(deck_at(T0, lambda t: 0.0), T0)
    assert pol.contact_in_s == pytest.approx(p.decision_latency_s + 2.0 / p.touchdown_descent_mps, abs=0.1)
    assert pol.closing_mps == pytest.approx(p.touchdown_descent_mps, abs=1e-6)


def test_the_flare_makes_the_predicted_contact_and_the_checked_window_later():
    """The controller's flare (the same push_flare_* values) slows the last metre: on a still deck the contact the
    permission predicts comes push_time_s later than the push's rate says, and the window the push needs runs on
    to it (a deck that rises just after the unflared contact is refused)."""
    p = FsmParams(vehicle_response_model=False, touchdown_descent_calm_mps=0.6, push_flare_height_m=1.0,
                  push_flare_rate_mps=0.2, max_deck_rise_mps=0.3)
    pol = PredictivePermission(p)
    assert pol.step(deck_at(T0, lambda t: 0.0), T0)
    flared = p.decision_latency_s + 1.0 / 0.6 + math.log(0.6 / 0.2) / 0.4  # 1 m at 0.6, then the flare
    assert pol.contact_in_s == pytest.approx(flared, abs=0.1)
    unflared = p.decision_latency_s + 2.0 / 0.6
    # the deck starts to rise 0.3 s after the unflared contact: inside the flared push (+ contact_margin_s)
    rise_at = unflared + 0.3

    def rising_later(t: float) -> float:
        return -0.5 * max(t - T0 - rise_at, 0.0)

    assert not pol.step(deck_at(T0, rising_later), T0) and "rise" in pol.detail
    assert PredictivePermission(FsmParams(vehicle_response_model=False, touchdown_descent_calm_mps=0.6,
                                          contact_margin_s=0.2, max_deck_rise_mps=0.3)).step(
        deck_at(T0, rising_later), T0)


def test_a_deck_rising_slower_than_the_limit_is_pushed_onto_the_vehicle_following_it():
    """The tenth round: during the push the deck may rise at up to max_deck_rise_mps (0.7; the thesis's 0.2 m a
    second was 0.3), the vehicle following it (deck_tracking_fraction, the closing speed checked on its own), but
    over the last contact_rise_window_s (1 s) before the contact at most max_contact_rise_mps (0.3): the contact
    comes while the deck is nearly still. 0.3 over the whole push refused such a push."""
    p = FsmParams(vehicle_response_model=False)
    assert (p.max_deck_rise_mps, p.max_contact_rise_mps, p.contact_rise_window_s) == pytest.approx((0.7, 0.3, 1.0))

    def rise_then_still(rate: float, until_s: float):
        """Down of a deck rising at ``rate`` until ``until_s``, then slowing to still over 1 s (a gentle turn: the
        quiescent window's acceleration limit holds)."""
        def down(t: float) -> float:
            x = t - T0
            if x <= until_s:
                return -rate * max(x, 0.0)
            y = min(x - until_s, 1.0)
            return -rate * (until_s + y - 0.5 * y * y)
        return down

    pol = PredictivePermission(p)
    early = deck_at(T0, rise_then_still(0.5, 0.5))  # rising at 0.5 m/s, still from 1.5 s on
    assert pol.step(early, T0), pol.detail
    assert pol.contact_in_s is not None and pol.contact_in_s - 1.5 >= p.contact_rise_window_s
    assert pol.max_rise_mps == pytest.approx(0.5, abs=1e-6)
    old = PredictivePermission(msgspec.structs.replace(p, max_deck_rise_mps=0.3))
    assert not old.step(early, T0) and "rise" in old.detail
    # still rising 0.5 m/s at the contact: refused by the contact's limit, not the push's
    steady = deck_at(T0, rise_then_still(0.5, 100.0))
    assert not pol.step(steady, T0) and "of the contact" in pol.detail
    assert PredictivePermission(msgspec.structs.replace(p, contact_rise_window_s=0.0)).step(steady, T0)
    # faster than the push's limit: refused however early
    assert not pol.step(deck_at(T0, rise_then_still(0.8, 0.5)), T0) and "rise" in pol.detail
    assert "of the contact" not in pol.detail


def test_predictive_refuses_a_slow_push_that_outlasts_the_forecast():
    """A 0.1 m/s push from 2 m (thesis State 4, 20 s) cannot be timed with a 6 s forecast: refused."""
    p = FsmParams(touchdown_descent_mps=0.1)
    pol = PredictivePermission(p)
    assert not pol.step(deck_at(T0, lambda t: 0.0), T0)
    assert "no contact" in pol.detail


def test_predictive_closing_speed_limit():
    # with no deck tracking, a deck rising 0.25 m/s (allowed) plus a 0.8 m/s push closes at 1.05 m/s
    p = FsmParams(deck_tracking_fraction=0.0, touchdown_descent_mps=0.8, max_closing_speed_mps=1.0,
                  max_deck_rise_mps=0.3, vehicle_response_model=False)
    pol = PredictivePermission(p)
    assert not pol.step(deck_at(T0, lambda t: -0.25 * (t - T0)), T0)
    assert "closing" in pol.detail and pol.closing_mps == pytest.approx(1.05, abs=1e-6)


def test_predictive_refuses_without_forecast_invalid_or_old():
    pol = PredictivePermission(FsmParams())
    assert not pol.step(None, T0)
    assert not pol.step(deck_at(T0, lambda t: 0.0, valid=False), T0)
    assert not pol.step(deck_at(T0, lambda t: 0.0, forecast=False), T0)
    assert "forecast" in pol.detail
    assert not pol.step(deck_at(T0, lambda t: 0.0), T0 + 2.0)
    assert "old" in pol.detail


def test_make_policy_selects_by_param():
    assert make_policy(FsmParams(permission_policy="thesis")).name == "thesis"
    assert make_policy(FsmParams()).name == "predictive"


# ---------------------------------------------------------------------------------------------- vehicle response


def test_response_model_on_a_still_deck_includes_the_vehicles_lag_and_the_gentle_calm_push():
    p = FsmParams(vehicle_response_model=True)
    pol = PredictivePermission(p)
    assert pol.step(deck_at(T0, lambda t: 0.0), T0, height_m=2.0, vehicle_vd_mps=0.0)
    rate = p.touchdown_descent_calm_mps  # a calm deck: the gentle push, longer than the 6 s forecast
    assert pol.closing_mps == pytest.approx(rate, abs=0.02)
    # contact later than the kinematic model's latency + 2 m / rate: the command's delay and the velocity lag
    kinematic = p.decision_latency_s + 2.0 / rate
    assert kinematic + 0.5 * (p.vehicle_delay_s + p.vehicle_lag_s) < pol.contact_in_s < kinematic + 1.5
    # from 1 m the contact comes earlier
    assert pol.step(deck_at(T0, lambda t: 0.0), T0, height_m=1.0, vehicle_vd_mps=0.0)
    assert pol.contact_in_s < kinematic - 2.0


def test_touchdown_rate_is_gentle_on_a_calm_deck_and_fast_on_a_rough_one():

    p = FsmParams(touchdown_descent_mps=0.6, touchdown_descent_calm_mps=0.3, calm_heave_sigma_m=0.05,
                  rough_heave_sigma_m=0.25)
    still = deck_at(T0, lambda t: 0.0)
    assert touchdown_rate_mps(p, still) == pytest.approx(0.3)
    assert touchdown_rate_mps(p, deck_at(T0, heave_down)) == pytest.approx(0.6)  # 1 m heave: forecast sd > 0.25
    assert touchdown_rate_mps(p, None) == pytest.approx(0.6)
    half = deck_at(T0, lambda t: -0.2 * math.sin(W * t))  # forecast sd about 0.15 m: half way
    assert 0.35 < touchdown_rate_mps(p, half) < 0.55
    # never faster than touchdown_descent_mps (the thesis's 0.1 m/s stays 0.1)
    assert touchdown_rate_mps(FsmParams(touchdown_descent_mps=0.1), still) == pytest.approx(0.1)


def _fly_push(p: FsmParams, down_of, t_perm: float, gap_m: float, rate: float) -> float:
    """Truth: the push flown by a vehicle with the ArduCopter-like lag, delay and 1 m/s^2 limit, which tracked the
    deck's heave before (velocity = deck's), on the true deck; returns the closing speed at contact."""
    h = 0.01

    def vd(t: float) -> float:
        return (down_of(t + 1e-3) - down_of(t - 1e-3)) / 2e-3

    t, v, gap = t_perm, vd(t_perm), gap_m
    t_push = t_perm + p.decision_latency_s
    while gap > 0:
        tc = t - p.vehicle_delay_s
        cmd = vd(tc + p.push_heave_lead_s) + (rate if tc >= t_push else 0.0)
        acc = min(max((cmd - v) / p.vehicle_lag_s, -p.vehicle_max_accel_mps2), p.vehicle_max_accel_mps2)
        v += acc * h
        gap -= (v - vd(t)) * h
        t += h
    return v - vd(t)


def test_response_model_permits_only_pushes_a_lagging_vehicle_flies_softly():
    """On sinusoidal heaves up to 1.6 m/s^2 (more than the vehicle's 1 m/s^2), every push the response model permits
    closes below max_closing_speed_mps when flown by a vehicle with the ArduCopter-like lag, delay and acceleration
    limit; and it finds more quiet windows than the kinematic model, whose deck-rise check spans the whole push."""
    for amp, period in ((1.0, 8.0), (1.5, 6.0), (1.0, 5.0)):
        w = 2 * math.pi / period

        def down(t: float, amp: float = amp, w: float = w) -> float:
            return -amp * math.sin(w * (t - T0))

        # the response model alone (these heaves exceed the quiescent limits: quiescent_window tested below)
        # the 1 m/s^2 vehicle with the 0.6 s heave lead tuned for it (deckland's 2.5 m/s^2 ones fly 0.3 s)
        new = FsmParams(forecast_error_growth_1ps=0.0, vehicle_response_model=True, quiescent_window=False,
                        push_heave_lead_s=0.6)
        old = FsmParams(vehicle_response_model=False, quiescent_window=False)
        n_old = n_new = 0
        for k in range(int(2 * period / 0.1)):  # two periods
            t = T0 + 0.1 * k
            deck = deck_at(t, down)
            n_old += PredictivePermission(old).step(deck, t)
            pol = PredictivePermission(new)
            v_deck = (down(t + 1e-3) - down(t - 1e-3)) / 2e-3
            if pol.step(deck, t, height_m=2.0, vehicle_vd_mps=v_deck):
                n_new += 1
                closing = _fly_push(new, down, t, 2.0, new.touchdown_descent_mps)
                assert closing < new.max_closing_speed_mps, (amp, period, k, pol.detail, closing)
                assert abs(closing - pol.closing_mps) < 0.25, (amp, period, k, pol.detail, closing)
        assert n_new > n_old, (amp, period, n_new, n_old)


def test_forecast_margin_grows_with_the_horizon():
    """The same push is refused once the forecast's error margin (growing with the time to contact) is counted."""
    amp, w = 1.0, 2 * math.pi / 8.0

    def down(t: float) -> float:
        return -amp * math.sin(w * (t - T0))

    strict = FsmParams(forecast_error_growth_1ps=1.0, vehicle_response_model=True)
    lax = FsmParams(forecast_error_growth_1ps=0.0, vehicle_response_model=True)
    n_strict = n_lax = 0
    for k in range(160):
        t = T0 + 0.1 * k
        v_deck = (down(t + 1e-3) - down(t - 1e-3)) / 2e-3
        n_lax += PredictivePermission(lax).step(deck_at(t, down), t, height_m=2.0, vehicle_vd_mps=v_deck)
        pol = PredictivePermission(strict)
        ok = pol.step(deck_at(t, down), t, height_m=2.0, vehicle_vd_mps=v_deck)
        n_strict += ok
        if not ok and "margin" in pol.detail:
            assert pol.closing_mps is not None and pol.closing_mps <= strict.max_closing_speed_mps + 1.0
    assert n_lax > 0 and n_strict < n_lax


def test_kinematic_model_permits_a_gentle_push_longer_than_the_forecast_on_a_calm_deck_only():
    p = FsmParams(vehicle_response_model=False)  # calm push 0.3 m/s from 2 m: ~6.9 s, the forecast spans 5.75 s
    pol = PredictivePermission(p)
    assert pol.step(deck_at(T0, lambda t: 0.0), T0)
    assert pol.closing_mps == pytest.approx(p.touchdown_descent_calm_mps)
    assert pol.contact_in_s == pytest.approx(p.decision_latency_s + 2.0 / p.touchdown_descent_calm_mps, abs=0.05)
    # a heaving deck is not extrapolated: the fast push must touch down inside the forecast
    slow = FsmParams(vehicle_response_model=False, touchdown_descent_mps=0.2, touchdown_descent_calm_mps=0.2)
    assert not PredictivePermission(slow).step(deck_at(T0, heave_down), T0)


# ---------------------------------------------------------------- quiescent-period landing (quiescent_window)
def test_quiescent_window_refuses_a_push_into_fast_heave_and_permits_a_quiet_one():
    """The same kinematic push: over a slow heave (0.3 m, 10 s: rate <= 0.19 m/s) it is a quiescent window; over a
    fast one (1.5 m, 6 s: rate up to 1.57 m/s > 1.0, accel 1.6 > 1.0 m/s^2) no moment of the push's span is, so
    the quiescent rule refuses what the plain predictive rule alone permits."""
    from deckland.services.fsm.policies import quiescent_window

    p = FsmParams(vehicle_response_model=True, forecast_error_growth_1ps=0.0)
    off = FsmParams(vehicle_response_model=True, forecast_error_growth_1ps=0.0, quiescent_window=False)
    slow = deck_at(T0, lambda t: -0.3 * math.sin(2 * math.pi * (t - T0) / 10.0))
    assert quiescent_window(p, slow, 0.2, 4.0)[0]
    fast_down = lambda t: -1.5 * math.sin(2 * math.pi * (t - T0) / 6.0)  # noqa: E731
    n_on = n_off = 0
    for k in range(60):
        t = T0 + 0.1 * k
        deck = deck_at(t, fast_down)
        v_deck = (fast_down(t + 1e-3) - fast_down(t - 1e-3)) / 2e-3
        n_off += PredictivePermission(off).step(deck, t, height_m=2.0, vehicle_vd_mps=v_deck)
        pol = PredictivePermission(p)
        ok = pol.step(deck, t, height_m=2.0, vehicle_vd_mps=v_deck)
        n_on += ok
        if not ok and pol.detail.startswith("no quiescent window"):
            assert "heave" in pol.detail
    assert n_off > 0 and n_on == 0, (n_off, n_on)


def test_quiescent_window_takes_the_mean_push_limit_in_place_of_its_own():
    """A deck falling at 0.85 m/s passes quiescent_max_heave_rate_mps 1.0; given a limit of 0.8 (the mean push's,
    mean_push_max_heave_rate_mps) it does not, and the reason names that limit."""
    from deckland.services.fsm.policies import quiescent_window

    deck = deck_at(T0, lambda t: 0.85 * (t - T0))
    p = FsmParams(quiescent_max_heave_rate_mps=1.0, mean_push_max_heave_rate_mps=0.8)
    assert quiescent_window(p, deck, 0.0, 3.0)[0]
    ok, why = quiescent_window(p, deck, 0.0, 3.0, max_rate_mps=p.mean_push_max_heave_rate_mps)
    assert not ok and "> 0.80" in why, why


def test_quiescent_window_widens_with_the_forecast_band():
    """A forecast whose heave rate is 0.8 m/s passes the 1.0 m/s limit with no band; a published sigma of 1 m
    (x omega, 0.3 rad/s for a forecast without oscillation) pushes it over; quiescent_sigma_gain 0 ignores the band."""
    import msgspec
    from deckland.services.fsm.policies import quiescent_window

    deck = deck_at(T0, lambda t: 0.8 * (t - T0))  # falling at 0.8 m/s: rate 0.8, no acceleration
    p = FsmParams()
    assert quiescent_window(p, deck, 0.0, 3.0)[0]
    banded = msgspec.structs.replace(deck, forecast_sigma_m=[1.0] * DECK_FORECAST_LEN)
    ok, why = quiescent_window(p, banded, 0.0, 3.0)
    assert not ok and "heave rate" in why
    assert quiescent_window(FsmParams(quiescent_sigma_gain=0.0), banded, 0.0, 3.0)[0]


def test_window_open_uses_the_tolerance_and_the_rest_of_the_push():
    """During the push the window closes only beyond the limit x touchdown_window_tolerance: a rate of 1.1 m/s
    (above the 1.0 limit) keeps it open at tolerance 1.3, closes it at 1.0."""
    deck = deck_at(T0, lambda t: 1.1 * (t - T0))
    assert PredictivePermission(FsmParams()).window_open(deck, T0, 1.5, 0.6)[0]
    ok, why = PredictivePermission(FsmParams(touchdown_window_tolerance=1.0)).window_open(deck, T0, 1.5, 0.6)
    assert not ok and "heave rate" in why


def test_mean_push_is_permitted_only_when_the_deck_comes_within_reach_near_a_crest():
    """mean_push: the vehicle 4.5 m above the mean of a deck heaving 2 m with a 10 s period (heave rate up to
    1.26 m/s) descends at 0.5 m/s (earth frame) until the deck is 1 m below it, then follows it closing at 0.5 m/s.
    Permitted only where the rest of the push (2 s, + contact_margin_s) falls into the quiet stretch around a crest
    (heave rate <= 1 m/s: within 1.45 s of it), never with the deck coming within reach on its fast rise."""
    w = 2 * math.pi / 10.0

    def down(t: float) -> float:
        return -2.0 * math.sin(w * t)  # crest at t = 2.5 s (+10 k), rising fastest at t = 0

    p = FsmParams(mean_push_sync_height_m=1.0, mean_push_closing_mps=0.5)
    permitted = []
    for k in range(100):
        t = k * 0.1
        pol = PredictivePermission(p)
        deck = deck_at(T0 + t, lambda x: down(x - T0))
        ok, why = pol.mean_push(deck, T0 + t, height_m=4.5 + down(t), vehicle_vd_mps=0.0, started=False)
        if ok:
            # the deck comes within reach inside the forecast (the contact may be past its end)
            assert pol.contact_in_s is not None and pol.contact_in_s - 2.0 <= DECK_FORECAST_STEP_S * (DECK_FORECAST_LEN - 1)
            permitted.append((t + pol.contact_in_s - 2.0) % 10.0)  # when the deck comes within reach
        else:
            assert "push at" in why
    assert permitted, "never permitted"
    assert all(abs(ts - 2.5) <= 1.5 for ts in permitted), permitted


def test_mean_push_without_sync_checks_the_closing_speed_at_contact():
    """mean_push_sync_height_m 0: the fixed-rate descent goes on to the contact; a deck rising 0.5 m/s into a
    vehicle descending 0.5 m/s closes at 1.0 m/s > 0.9: refused; a still deck (0.5 m/s): permitted."""
    p = FsmParams(mean_push_sync_height_m=0.0, max_closing_speed_mps=0.9)
    rising = deck_at(T0, lambda t: -0.5 * (t - T0))
    ok, why = PredictivePermission(p).mean_push(rising, T0, 2.0, 0.5, started=True)
    assert not ok and "contact in" in why
    still = deck_at(T0, lambda t: 0.0)
    pol = PredictivePermission(p)
    assert pol.mean_push(still, T0, 2.0, 0.5, started=True)[0]
    assert pol.closing_mps == pytest.approx(0.5, abs=0.01) and pol.contact_in_s == pytest.approx(4.0, abs=0.1)


def test_quiescent_window_never_asks_more_acceleration_than_the_vehicle_has():
    """A deck accelerating at 1.5 m/s^2 is within quiescent_max_heave_accel_mps2 2.0 for a vehicle that follows
    2.5 m/s^2 (deckland's WPNAV_ACCEL_Z), not for one limited to ArduPilot's default 1.0."""
    from deckland.services.fsm.policies import quiescent_window

    deck = deck_at(T0, lambda t: 0.75 * (t - T0) ** 2)  # down, accelerating at 1.5 m/s^2 from rest
    assert quiescent_window(FsmParams(vehicle_max_accel_mps2=2.5), deck, 0.0, 0.6)[0]
    ok, why = quiescent_window(FsmParams(vehicle_max_accel_mps2=1.0), deck, 0.0, 0.6)
    assert not ok and "acceleration" in why and "> 1.00" in why, why


def test_forecast_statistics_are_those_of_the_deck_asked_about():
    """The statistics are kept for the last deck state (the FSM asks several times a tick): another state, even one
    asked about in turn with the first, gets its own, and the kept value is the one computed afresh."""
    from deckland.services.fsm import policies as pol

    calm = deck_at(T0, lambda t: -5.0 + 0.1 * math.sin(t))
    rough = deck_at(T0, lambda t: -5.0 + 1.5 * math.sin(1.2 * t))
    fresh = {id(d): (math.sqrt(sum((x - sum(d.forecast_down_m) / len(d.forecast_down_m)) ** 2
                                   for x in d.forecast_down_m) / len(d.forecast_down_m)))
             for d in (calm, rough)}
    for d in (calm, rough, calm, calm, rough):
        assert pol.deck_heave_sigma_m(d) == pytest.approx(fresh[id(d)], rel=1e-12)
    w_calm = pol.forecast_omega_radps(calm.forecast_down_m, DECK_FORECAST_STEP_S)
    w_rough = pol.forecast_omega_radps(rough.forecast_down_m, DECK_FORECAST_STEP_S)
    assert w_rough == pytest.approx(1.2, abs=0.1) and w_calm == pytest.approx(1.0, abs=0.1)
    assert pol.forecast_omega_radps(calm.forecast_down_m, DECK_FORECAST_STEP_S) == w_calm
    # the same list with another step is another forecast
    assert pol.forecast_omega_radps(calm.forecast_down_m, 2 * DECK_FORECAST_STEP_S) == pytest.approx(w_calm / 2)
