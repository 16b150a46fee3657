"""Platform estimator core: exact wave filter, lag-free Kalman estimate, heave forecast, stale/gating/order checks.

The synthetic deck: a ship at 5 m/s turning 90 deg at 3 deg/s every 60 s, heave = three sinusoids (7, 8, 9.5 s),
RTK at 10 Hz with noise, each solution arriving 0.1 s after its epoch. Every number is computed, none hard-coded."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest
from deckland.services.estimator.core import (
    FirstOrderLowPass,
    PlatformEstimator,
    blend_local,
    local_acceleration,
    oscillator_transition,
)
from deckland.services.estimator.params import EstimatorParams
from deckland.shared.messages import DECK_FORECAST_LEN, RtkSolution
from deckland.shared.params import ParamError, load

HEAVE = [(0.6, 2 * math.pi / 7.0, 0.3), (0.8, 2 * math.pi / 8.0, 1.1), (0.4, 2 * math.pi / 9.5, 2.0)]
MEAN_DOWN = -10.0
SHIP_SPEED = 5.0
T0 = 1.7e9  # UNIX-like epoch times


def heave(t: float) -> tuple[float, float]:
    h = sum(a * math.sin(w * t + ph) for a, w, ph in HEAVE)
    hd = sum(a * w * math.cos(w * t + ph) for a, w, ph in HEAVE)
    return h, hd


def heading(t: float) -> float:
    n = int(t // 60)
    return n * math.radians(90) + math.radians(3) * min(max(t - 60 * n - 30, 0.0), 30.0)


def sol(t: float, n: float, e: float, d: float, vn=0.0, ve=0.0, vd=0.0, fix="fix", vel=True,
        sd=(0.015, 0.015, 0.03)) -> RtkSolution:
    return RtkSolution(stamp_s=t + 0.1, sample_time_s=t, rover="platform", fix=fix, quality=1, num_sats=12,
                       lat_deg=0.0, lon_deg=0.0, height_m=0.0, north_m=n, east_m=e, down_m=d, has_velocity=vel,
                       vn_mps=vn, ve_mps=ve, vd_mps=vd, sd_north_m=sd[0], sd_east_m=sd[1], sd_down_m=sd[2],
                       sd_vel_mps=0.05 if vel else 0.0, age_s=1.0, ratio=5.0, source_format="llh")


def simulate(params: EstimatorParams | None = None, duration_s: float = 240.0, rate_hz: float = 10.0,
             latency_s: float = 0.1, seed: int = 1, with_velocity: bool = True):
    """Returns (estimator, rows); rows: (t, true n, e, down, vd, DeckState at t)."""
    rng = np.random.default_rng(seed)
    est = PlatformEstimator(params or EstimatorParams())
    dt = 0.01
    n = e = 0.0
    t = 0.0
    next_meas = next_step = 0.0
    pending: list[RtkSolution] = []
    rows = []
    while t < duration_s:
        h, hd = heave(t)
        psi = heading(t)
        vn, ve = SHIP_SPEED * math.cos(psi), SHIP_SPEED * math.sin(psi)
        if t >= next_meas - 1e-9:
            next_meas += 1.0 / rate_hz
            pending.append(sol(T0 + t, n + rng.normal(0, 0.015), e + rng.normal(0, 0.015),
                               MEAN_DOWN - h + rng.normal(0, 0.03), vn + rng.normal(0, 0.03),
                               ve + rng.normal(0, 0.03), -hd + rng.normal(0, 0.05), vel=with_velocity))
        while pending and pending[0].sample_time_s + latency_s <= T0 + t + 1e-9:
            est.update(pending.pop(0))
        if t >= next_step - 1e-9:
            next_step += 0.04
            rows.append((t, n, e, MEAN_DOWN - h, -hd, est.step(T0 + t)))
        n += vn * dt
        e += ve * dt
        t += dt
    return est, rows


@pytest.fixture(scope="module")
def track():
    est, rows = simulate()
    return est, [r for r in rows if r[0] > 60.0]  # after the period estimate has settled


def best_lag_s(signal: np.ndarray, ref: np.ndarray, step_s: float = 0.04, max_lag_s: float = 3.0) -> float:
    """Delay of ``signal`` behind ``ref`` minimising the squared difference."""
    best = (0, float("inf"))
    for k in range(int(max_lag_s / step_s)):
        err = float(np.mean((signal[k:] - ref[: len(ref) - k]) ** 2))
        if err < best[1]:
            best = (k, err)
    return best[0] * step_s


# ------------------------------------------------------------------ the thesis's wave filter, exact discretisation


@pytest.mark.parametrize("dt", [0.01, 0.1, 0.5, 2.0])
def test_first_order_filter_matches_continuous_step_response_at_any_dt(dt):
    T = 2.63
    lp = FirstOrderLowPass(T)
    lp.reset(0.0)
    t = 0.0
    worst = 0.0
    for _ in range(int(20.0 / dt)):
        y = lp.update(1.0, dt)
        t += dt
        worst = max(worst, abs(y - (1.0 - math.exp(-t / T))))
    assert worst < 1e-12
    # forward Euler (the thesis's Appendix A) misses the continuous response visibly at coarse steps
    euler_first = dt / T
    if dt >= 0.5:
        assert abs(euler_first - (1.0 - math.exp(-dt / T))) > 0.01


def test_default_wave_filter_is_slower_than_the_thesis_and_thesis_2019_keeps_its_own():
    from deckland.envelope import load_profile

    assert EstimatorParams().filter_time_constant_s == pytest.approx(8.0)
    assert load_profile("thesis-2019")["estimator"]["filter_time_constant_s"] == pytest.approx(2.63)


def test_first_order_filter_cutoff_is_038_radps():
    # |H(j w)| = 1/sqrt(2) at w = 1/T: 0.38 rad/s for T = 2.63 s (the thesis's "0.38 Hz" is a unit slip)
    T = 2.63  # the thesis's (thesis-2019 pins it; deckland's default is 8 s since issue 13, see the next test)
    assert abs(1.0 / T - 0.38) < 0.005
    # response to a sinusoid at 1/T, run to steady state with the exact discretisation
    w, dt = 1.0 / T, 0.05
    lp = FirstOrderLowPass(T)
    lp.reset(0.0)
    peak = 0.0
    for k in range(int(200 / dt)):
        y = lp.update(math.sin(w * k * dt), dt)
        if k * dt > 150:
            peak = max(peak, abs(y))
    assert abs(peak - 1 / math.sqrt(2)) < 0.02


def test_oscillator_transition_is_exact():
    w0, zeta, dt = 0.8, 0.1, 0.25
    f = oscillator_transition(w0, zeta, dt)
    # compare against a fine RK4 integration of h'' = -w0^2 h - 2 zeta w0 h'
    x = np.array([1.0, -0.3])
    a = np.array([[0.0, 1.0], [-w0 * w0, -2 * zeta * w0]])
    y = x.copy()
    h = dt / 1000
    for _ in range(1000):
        k1 = a @ y
        k2 = a @ (y + h / 2 * k1)
        k3 = a @ (y + h / 2 * k2)
        k4 = a @ (y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.allclose(f @ x, y, atol=1e-9)


# ------------------------------------------------------------------ the synthetic deck track


def test_kf_has_no_lag_and_the_first_order_filter_lags(track):
    _, rows = track
    truth = np.array([r[3] for r in rows])
    kf = np.array([r[5].down_m for r in rows])
    lp = np.array([r[5].down_filtered_m for r in rows])
    lag_kf, lag_lp = best_lag_s(kf, truth), best_lag_s(lp, truth)
    print(f"lag KF {lag_kf:.2f} s, first-order filter {lag_lp:.2f} s; "
          f"rms KF {np.sqrt(np.mean((kf - truth) ** 2)):.3f} m, filter {np.sqrt(np.mean((lp - truth) ** 2)):.3f} m")
    assert lag_kf <= 0.08
    # 1/(T s + 1) at the ~8 s heave period: phase lag atan(w T)/w ~ 1.4 s (the thesis measured ~1.2 s)
    assert 0.9 <= lag_lp <= 1.8
    assert np.sqrt(np.mean((kf - truth) ** 2)) < 0.05  # with 3 cm measurement noise and 0.1 s latency
    vd_true = np.array([r[4] for r in rows])
    vd = np.array([r[5].vd_mps for r in rows])
    assert np.sqrt(np.mean((vd - vd_true) ** 2)) < 0.1


def test_horizontal_tracks_through_turns_with_latency_compensation(track):
    _, rows = track
    err = np.array([math.hypot(r[1] - r[5].north_m, r[2] - r[5].east_m) for r in rows])
    speed = np.array([r[5].speed_mps for r in rows])
    print(f"horizontal error rms {np.sqrt(np.mean(err ** 2)):.3f} m, max {err.max():.3f} m")
    assert np.sqrt(np.mean(err**2)) < 0.05 and err.max() < 0.15
    assert np.all(np.abs(speed - SHIP_SPEED) < 0.3)
    hd_err = [abs((r[5].heading_rad - heading(r[0]) + math.pi) % (2 * math.pi) - math.pi) for r in rows]
    assert max(hd_err) < math.radians(5)


def test_positions_only_solutions_still_give_lag_free_state():
    """NMEA-like solutions without velocity: the filters derive the velocities themselves."""
    est, rows = simulate(duration_s=150.0, with_velocity=False)
    rows = [r for r in rows if r[0] > 60.0]
    truth = np.array([r[3] for r in rows])
    kf = np.array([r[5].down_m for r in rows])
    vd_err = np.array([r[5].vd_mps - r[4] for r in rows])
    hor = np.array([math.hypot(r[1] - r[5].north_m, r[2] - r[5].east_m) for r in rows])
    assert best_lag_s(kf, truth) <= 0.08 and np.sqrt(np.mean((kf - truth) ** 2)) < 0.06
    assert np.sqrt(np.mean(vd_err**2)) < 0.15
    assert np.sqrt(np.mean(hor**2)) < 0.08 and all(abs(r[5].speed_mps - SHIP_SPEED) < 0.5 for r in rows)


def test_heave_statistics_and_period(track):
    est, rows = track
    true_sigma = math.sqrt(sum(a * a for a, _, _ in HEAVE) / 2)
    assert abs(rows[-1][5].heave_sigma_m - true_sigma) < 0.15 * true_sigma
    # the dominant period of the synthetic heave is ~8 s
    assert 7.0 < est.heave_period_s < 8.8
    mean = np.array([r[5].mean_down_m for r in rows])
    assert np.all(np.abs(mean - MEAN_DOWN) < 0.3)
    hv = np.array([r[5].heave_up_m for r in rows])
    h_true = np.array([heave(r[0])[0] for r in rows])
    assert np.sqrt(np.mean((hv - h_true) ** 2)) < 0.25


def test_heave_forecast_1_to_2_s_ahead(track):
    _, rows = track
    times = np.array([r[0] for r in rows])
    truth = np.array([r[3] for r in rows])
    assert all(len(r[5].forecast_down_m) == DECK_FORECAST_LEN for r in rows)
    sigma = rows[-1][5].heave_sigma_m
    for k in (4, 8):  # 1 s and 2 s ahead
        ahead = k * 0.25
        fc_err, hold_err = [], []
        for r in rows:
            j = int(np.searchsorted(times, r[0] + ahead - 1e-6))
            if j < len(times) and abs(times[j] - r[0] - ahead) < 0.02:
                fc_err.append(truth[j] - r[5].forecast_down_m[k])
                hold_err.append(truth[j] - r[5].down_m)  # "no forecast": assume the deck stays where it is
        rms_fc, rms_hold = float(np.sqrt(np.mean(np.square(fc_err)))), float(np.sqrt(np.mean(np.square(hold_err))))
        print(f"forecast {ahead:.0f} s ahead: rms {rms_fc:.3f} m (hold-last {rms_hold:.3f} m, heave sigma {sigma:.2f} m)")
        assert rms_fc < (0.2 if k == 4 else 0.35) * sigma
        assert rms_fc < 0.4 * rms_hold


# ------------------------------------------------------------------ validity, gating, order


def _steady(est: PlatformEstimator, n_sol: int = 50, t0: float = T0, rate: float = 10.0, **kw) -> float:
    t = t0
    for _ in range(n_sol):
        est.update(sol(t, 1.0, 2.0, -10.0, **kw))
        t += 1.0 / rate
    return t - 1.0 / rate


def test_stale_detection_and_fix_threshold():
    est = PlatformEstimator(EstimatorParams())
    stale = EstimatorParams().stale_after_s
    assert not est.step(T0).valid  # nothing yet
    last = _steady(est)
    assert est.step(last + 0.05).valid
    assert est.step(last + stale - 0.01).valid
    st = est.step(last + stale + 0.1)
    assert not st.valid and abs(st.rtk_age_s - (stale + 0.1)) < 1e-6
    # float is worse than the default min_fix "fix"; accepted when min_fix is "float"
    est = PlatformEstimator(EstimatorParams())
    last = _steady(est, fix="float")
    assert not est.step(last + 0.05).valid and est.step(last + 0.05).rtk_fix == "float"
    est = PlatformEstimator(load(EstimatorParams, {"min_fix": "float"}))
    last = _steady(est, fix="float")
    assert est.step(last + 0.05).valid


def test_latency_compensation_predicts_to_now():
    est = PlatformEstimator(EstimatorParams())
    t = T0
    for _ in range(100):  # deck moving north at 4 m/s
        est.update(sol(t, 4.0 * (t - T0), 0.0, -10.0, vn=4.0))
        t += 0.1
    last = t - 0.1
    st = est.step(last + 0.3)
    assert abs(st.north_m - 4.0 * (last + 0.3 - T0)) < 0.05
    assert abs(st.vn_mps - 4.0) < 0.05 and abs(st.heading_rad) < 0.02


def test_a_jump_is_gated_and_counted_and_a_persistent_one_reinitialises():
    p = EstimatorParams()
    est = PlatformEstimator(p)
    last = _steady(est)
    before = est.step(last + 0.05)
    est.update(sol(last + 0.1, 6.0, 2.0, -10.0))  # 5 m jump north
    assert est.counters["rejected_jump"] == 1
    after = est.step(last + 0.15)
    assert abs(after.north_m - before.north_m) < 0.05
    est.update(sol(last + 0.2, 1.0, 2.0, -13.0))  # 3 m vertical jump
    assert est.counters["rejected_jump"] == 2
    est.update(sol(last + 0.3, 1.0, 2.0, -10.0))  # back to normal: accepted, the gate streak resets
    assert est.counters["rejected_jump"] == 2 and est.step(last + 0.3).valid
    # a real step (e.g. a new fix with another ambiguity set) persists: re-initialised after gate_reset_count
    t = last + 0.4
    reinit0 = est.counters["reinit"]
    for _ in range(p.gate_reset_count):
        est.update(sol(t, 11.0, 2.0, -10.0))
        t += 0.1
    assert est.counters["reinit"] == reinit0 + 1
    assert abs(est.step(t).north_m - 11.0) < 0.05


def test_out_of_order_and_repeated_epochs_are_rejected():
    est = PlatformEstimator(EstimatorParams())
    last = _steady(est)
    before = est.step(last)
    est.update(sol(last - 0.5, 50.0, 50.0, 0.0))  # old epoch, wildly different
    est.update(sol(last, 50.0, 50.0, 0.0))  # same epoch again
    assert est.counters["rejected_out_of_order"] == 2
    after = est.step(last)
    assert after.north_m == before.north_m and after.down_m == before.down_m
    est.update(sol(last + 0.1, 1.0, 2.0, -10.0, fix="none"))
    assert est.counters["rejected_no_fix"] == 1


def test_params_cross_checks():
    with pytest.raises(ParamError):
        load(EstimatorParams, {"heave_period_min_s": 30.0})
    with pytest.raises(ParamError):
        load(EstimatorParams, {"stale_after_s": -1.0})


@pytest.mark.parametrize("sea_state", [4, 5])
def test_on_the_simulators_ship_in_irregular_seas(sea_state):
    """The simulator's Pierson-Moskowitz sea through the ship's heave RAO, a turning route, RTK noise and latency."""
    waves = pytest.importorskip("deckland.services.sim.waves", reason="the simulator's waves module is not there")
    ship_mod = pytest.importorskip("deckland.services.sim.ship", reason="the simulator's ship module is not there")
    rng = np.random.default_rng(2)
    sea = waves.Sea(rng, sea_state)
    ship = ship_mod.Ship(rng, 0.0, 0.0, 30.0, 5.0, route="turning")
    est = PlatformEstimator(EstimatorParams())
    dt, t, next_meas = 0.02, 0.0, 0.0
    pending: list[RtkSolution] = []
    rows = []
    while t < 300.0:
        h, hr, *_ = sea.deck(t, ship.north_m, ship.east_m, ship.heading_rad, ship.vn_mps, ship.ve_mps)
        if t >= next_meas - 1e-9:
            next_meas += 0.1
            pending.append(sol(T0 + t, ship.north_m + rng.normal(0, 0.015), ship.east_m + rng.normal(0, 0.015),
                               -h + rng.normal(0, 0.03), ship.vn_mps, ship.ve_mps, -hr + rng.normal(0, 0.05)))
        while pending and pending[0].sample_time_s + 0.1 <= T0 + t + 1e-9:
            est.update(pending.pop(0))
        if t > 60.0 and abs(t / 0.04 - round(t / 0.04)) < 1e-6:
            rows.append((t, -h, est.step(T0 + t)))
        ship.step(dt)
        t += dt
    times = np.array([r[0] for r in rows])
    truth = np.array([r[1] for r in rows])
    kf = np.array([r[2].down_m for r in rows])
    lp = np.array([r[2].down_filtered_m for r in rows])
    sigma = float(np.std(truth))
    assert best_lag_s(kf, truth) <= 0.08 and best_lag_s(lp, truth) >= 0.8
    assert abs(rows[-1][2].heave_sigma_m - sigma) < 0.25 * sigma
    for k, (max_sigma, max_hold) in {4: (0.45, 0.5), 8: (0.7, 0.6)}.items():
        fc_err, hold_err = [], []
        for r in rows:
            j = int(np.searchsorted(times, r[0] + k * 0.25 - 1e-6))
            if j < len(times) and abs(times[j] - r[0] - k * 0.25) < 0.02:
                fc_err.append(truth[j] - r[2].forecast_down_m[k])
                hold_err.append(truth[j] - r[2].down_m)
        rms_fc, rms_hold = float(np.sqrt(np.mean(np.square(fc_err)))), float(np.sqrt(np.mean(np.square(hold_err))))
        print(f"sea state {sea_state}: heave sigma {sigma:.2f} m, forecast {k * 0.25:.0f} s: rms {rms_fc:.3f} m "
              f"(hold-last {rms_hold:.3f} m)")
        assert rms_fc < max_sigma * sigma and rms_fc < max_hold * rms_hold


# ---------------------------------------------------------------- local heave kinematics (local_window_s)
def test_local_acceleration_is_the_least_squares_line_of_the_window():
    rates = collections.deque((T0 + 0.1 * k, 0.3 + 2.0 * 0.1 * (k - 9)) for k in range(10))
    t_new, vd, acc = local_acceleration(rates, 0.35)  # the last 4 rates
    assert t_new == T0 + 0.9 and vd == pytest.approx(0.3) and acc == pytest.approx(2.0)
    noisy = collections.deque([(T0, 0.0), (T0 + 0.1, 1.0), (T0 + 0.2, 0.0), (T0 + 0.3, 1.0)])
    assert local_acceleration(noisy, 0.3)[1:] == pytest.approx((0.8, 2.0))  # (0.8, 2.0): the least-squares line
    assert local_acceleration(collections.deque([(T0, 0.0), (T0 + 0.1, 1.0), (T0 + 5.0, 0.0)]), 1.0) is None


def test_blend_local_hands_over_from_the_constant_acceleration_motion():
    fc = [1.0] * 25
    out = blend_local(fc, -2.0, 0.5, 1.0, 0.25, 0.5)
    assert out[0] == pytest.approx(-2.0)  # now: the estimate
    t = 0.25
    w = math.exp(-t / 0.5)
    assert out[1] == pytest.approx(w * (-2.0 + 0.5 * t + 0.5 * t * t) + (1 - w) * 1.0)
    assert out[-1] == pytest.approx(1.0, abs=1e-3)  # 6 s on: the models


def _rate_errors(params: EstimatorParams, sea_state: int, lead_s: float = 0.3) -> tuple[float, float]:
    """rms error of vd_mps now and of the forecast's rate ``lead_s`` ahead on the simulator's irregular sea."""
    waves = pytest.importorskip("deckland.services.sim.waves", reason="the simulator's waves module is not there")
    rng = np.random.default_rng(4)
    sea = waves.Sea(rng, sea_state)
    est = PlatformEstimator(params)
    dt, t, next_meas = 0.02, 0.0, 0.0
    pending: list[RtkSolution] = []
    rows = []
    while t < 240.0:
        h, hr, *_ = sea.deck(t, 0.0, 0.0, 0.0, 0.0, 0.0)
        if t >= next_meas - 1e-9:
            next_meas += 0.1
            pending.append(sol(T0 + t, rng.normal(0, 0.006), rng.normal(0, 0.006), -h + rng.normal(0, 0.006),
                               vd=-hr + rng.normal(0, 0.02)))
        while pending and pending[0].sample_time_s + 0.08 <= T0 + t + 1e-9:
            est.update(pending.pop(0))
        rows.append((t, -hr, est.step(T0 + t) if t > 60.0 and round(t / dt) % 5 == 0 else None))
        t += dt
    times, truth = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    now_err, lead_err = [], []
    for t, vd, m in rows:
        if m is None:
            continue
        now_err.append(m.vd_mps - vd)
        fc, st = m.forecast_down_m, m.forecast_step_s
        k = int(round(lead_s / st - 0.5))
        lead_err.append((fc[k + 1] - fc[k]) / st - float(np.interp(t + (k + 0.5) * st, times, truth)))
    return float(np.sqrt(np.mean(np.square(now_err)))), float(np.sqrt(np.mean(np.square(lead_err))))


def test_local_acceleration_predicts_the_heave_rate_better_than_the_oscillator():
    """At a trough above the slow mean (an irregular sea) the oscillator's -w0^2 x heave has the wrong sign; the
    measured rates' slope does not: the heave rate now and 0.25-0.5 s ahead (the controller's lead) err less."""
    osc = _rate_errors(EstimatorParams(local_window_s=0.0), 5)
    loc = _rate_errors(EstimatorParams(local_window_s=0.3), 5)
    print(f"sea state 5, heave rate rms error now / 0.25-0.5 s ahead: oscillator {osc[0]:.3f} / {osc[1]:.3f} m/s, "
          f"local {loc[0]:.3f} / {loc[1]:.3f} m/s")
    assert loc[1] < 0.85 * osc[1]
    assert loc[0] < 1.1 * osc[0]


# ---------------------------------------------------------------- AR heave forecast (forecast_model "ar")
def _two_wave_down(t: float) -> float:
    return -5.0 - 0.8 * math.sin(2 * math.pi * t / 9.0) - 0.5 * math.sin(2 * math.pi * t / 6.3 + 1.0)


def test_ar_forecaster_predicts_a_sum_of_sinusoids_seconds_ahead_with_a_band():
    from deckland.services.estimator.forecast import ArHeaveForecaster

    ar = ArHeaveForecaster(rate_hz=2.0, order=16, window_s=120.0, min_window_s=20.0, refit_s=2.0)
    t = 0.0
    while t < 90.0:
        ar.add(t, _two_wave_down(t))
        t = round(t + 0.1, 6)
    out = ar.forecast(t, 0.25, 33)
    assert out is not None and ar.fits > 0
    downs, sigmas = out
    errs = [abs(d - _two_wave_down(t + 0.25 * k)) for k, d in enumerate(downs)]
    assert max(errs) < 0.1  # 8 s ahead on a noiseless two-component sea
    assert all(b >= a - 1e-12 for a, b in zip(sigmas[1:], sigmas[2:], strict=False))  # the band grows


def test_ar_forecast_beats_the_oscillator_four_seconds_ahead_and_publishes_sigma():
    """Two estimators on the same noisy two-component heave: the AR model's 4 s forecast error is well below the
    oscillator's free response; DeckState.forecast_sigma_m is published with it (empty for the oscillator)."""
    import random

    rnd = random.Random(3)
    ests = {m: PlatformEstimator(EstimatorParams(forecast_model=m)) for m in ("oscillator", "ar")}
    errs: dict[str, list[float]] = {m: [] for m in ests}
    t0 = 1_000_000.0
    for k in range(1500):  # 150 s at 10 Hz
        t = t0 + 0.1 * k
        noisy = _two_wave_down(t - t0) + rnd.gauss(0.0, 0.02)
        sol = RtkSolution(stamp_s=t, sample_time_s=t, rover="platform", fix="fix", quality=1, num_sats=12,
                          lat_deg=63.0, lon_deg=10.0, height_m=5.0, north_m=0.0, east_m=0.0, down_m=noisy,
                          has_velocity=False, sd_north_m=0.02, sd_east_m=0.02, sd_down_m=0.02, age_s=0.5,
                          ratio=10.0, source_format="llh")
        for m, e in ests.items():
            e.update(sol)
            if k >= 600 and k % 10 == 0:
                st = e.step(t)
                errs[m].append(abs(st.forecast_down_m[16] - _two_wave_down(t - t0 + 4.0)))
                assert bool(st.forecast_sigma_m) == (m == "ar")
    rms = {m: math.sqrt(sum(x * x for x in v) / len(v)) for m, v in errs.items()}
    assert rms["ar"] < 0.5 * rms["oscillator"], rms
