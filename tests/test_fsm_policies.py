"""Land-permission policies on synthetic decks: the thesis's algorithm reproduced with its timing (3 s to permit,
1 s late on a rise), and the predictive policy on a sinusoidal heave forecast (permits in the falling/quiet window,
refuses before a surge, where the thesis's permits)."""

from __future__ import annotations

import math

import pytest
from deckland.services.fsm.params import FsmParams
from deckland.services.fsm.policies import PredictivePermission, ThesisPermission, make_policy
from deckland.shared.messages import DECK_FORECAST_LEN, DECK_FORECAST_STEP_S, DeckState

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
    p = FsmParams()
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
    p = FsmParams()
    thesis = run_policy(ThesisPermission(p), heave_down, 2 * PERIOD)
    pred = dict(run_policy(PredictivePermission(p), heave_down, 2 * PERIOD))
    bottom = PERIOD + 0.75 * PERIOD
    late = [t for t, ok in thesis if ok and bottom - 1.0 <= t <= bottom + 0.5]
    assert late, "the thesis policy should permit near the bottom of the wave"
    assert not any(pred[t] for t in late)


def test_predictive_refuses_a_steadily_rising_deck_and_permits_a_still_one():
    p = FsmParams()
    pol = PredictivePermission(p)
    assert not pol.step(deck_at(T0, lambda t: -0.5 * (t - T0)), T0)
    assert "rise" in pol.detail
    assert pol.step(deck_at(T0, lambda t: 0.0), T0)
    assert pol.contact_in_s == pytest.approx(p.decision_latency_s + 2.0 / p.touchdown_descent_mps, abs=0.1)
    assert pol.closing_mps == pytest.approx(p.touchdown_descent_mps, abs=1e-6)


def test_predictive_refuses_a_slow_push_that_outlasts_the_forecast():
    """A 0.1 m/s push from 2 m (thesis State 4, 20 s) cannot be timed with a 6 s forecast: refused."""
    p = FsmParams(touchdown_descent_mps=0.1)
    pol = PredictivePermission(p)
    assert not pol.step(deck_at(T0, lambda t: 0.0), T0)
    assert "no contact" in pol.detail


def test_predictive_closing_speed_limit():
    # with no deck tracking, a deck rising 0.25 m/s (allowed) plus a 0.8 m/s push closes at 1.05 m/s
    p = FsmParams(deck_tracking_fraction=0.0, touchdown_descent_mps=0.8, max_closing_speed_mps=1.0,
                  max_deck_rise_mps=0.3)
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
