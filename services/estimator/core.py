"""Platform (deck) estimator: pure core, no I/O, no clock reads.

Frames: NED about the RTK origin. Times: ``sample_time_s`` of the solutions (GNSS epoch, UNIX seconds) and the
``now`` given to :meth:`PlatformEstimator.step`; the estimate is predicted from the last epoch to ``now``
(latency compensation).

Models
------
- Horizontal: constant velocity per axis, state ``[n, e, vn, ve]``, white acceleration noise of density
  ``q_horizontal_m2ps3`` (the ship's turns and surge/sway are this noise). Measurements: position (and velocity when
  the solution has it), noise from the solution's sd columns.
- Vertical: ``down = mean_down - heave_up``; state ``[mean_down, heave_up, heave_up_rate]``. The mean is a random walk;
  the heave a damped second-order oscillator ``h'' = -w0^2 h - 2 zeta w0 h' + w`` driven by white noise sized so its
  stationary sigma matches the running heave sigma (``q = 4 zeta w0^3 sigma^2``). ``w0`` is estimated online from the
  heave estimate's zero crossings (hysteresis band, interpolated crossing times, smoothed half periods). The filter's
  state is predicted to ``now`` with the same model, so ``down_m``/``vd_mps`` have no lag, and the oscillator's free
  response gives ``forecast_down_m`` (the deck's predicted down every 0.25 s for 6 s) with ``forecast_model``
  "oscillator"; with "ar" (default) an autoregressive model fitted online to the measured down gives it
  (:mod:`forecast`), with its standard deviation in ``forecast_sigma_m``, the oscillator until the first fit.
- The thesis's reference, ``down_filtered_m``: first-order low-pass ``1/(T s + 1)`` on the measured deck down,
  discretised exactly for a zero-order-held input (``alpha = 1 - exp(-dt/T)``).

Rejected solutions (counted in :attr:`PlatformEstimator.counters`): out-of-order or repeated epochs, fix "none",
implausible jumps (innovation gate; after ``gate_reset_count`` consecutive gated solutions the filter re-initialises on
the data, so a real step, e.g. a new RTK fix, is accepted eventually).
"""

from __future__ import annotations

import collections
import functools
import math

import numpy as np
from deckland.shared.messages import DECK_FORECAST_LEN, DECK_FORECAST_STEP_S, DeckState, RtkFix, RtkSolution
from deckland.shared.rtk import fix_at_least

from .forecast import ArHeaveForecaster
from .params import EstimatorParams


class FirstOrderLowPass:
    """``y' = (u - y) / T`` discretised exactly for a zero-order-held input: ``y += (1 - exp(-dt/T)) (u - y)``.

    (The thesis used forward Euler, ``alpha = dt/T``, which is only right for dt << T.)"""

    def __init__(self, time_constant_s: float) -> None:
        if time_constant_s <= 0:
            raise ValueError("time constant must be positive")
        self.time_constant_s = time_constant_s
        self.y: float | None = None

    def alpha(self, dt_s: float) -> float:
        return 1.0 - math.exp(-max(dt_s, 0.0) / self.time_constant_s)

    def reset(self, value: float) -> None:
        self.y = value

    def update(self, u: float, dt_s: float) -> float:
        """Advance by dt_s with the input held at ``u`` over the interval; returns the new output."""
        if self.y is None:
            self.y = u
        else:
            self.y += self.alpha(dt_s) * (u - self.y)
        return self.y


def oscillator_transition(w0: float, zeta: float, dt: float) -> np.ndarray:
    """Exact 2x2 transition of ``h'' + 2 zeta w0 h' + w0^2 h = 0`` over dt (underdamped, 0 < zeta < 1)."""
    return np.array(_oscillator_transition(w0, zeta, dt))


def _oscillator_transition(w0: float, zeta: float, dt: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """:func:`oscillator_transition` as plain floats (the very same values)."""
    sig = zeta * w0
    wd = w0 * math.sqrt(max(1.0 - zeta * zeta, 1e-9))
    e = math.exp(-sig * dt)
    c, s = math.cos(wd * dt), math.sin(wd * dt)
    return ((e * (c + sig / wd * s), e * (s / wd)), (e * (-(w0 * w0) / wd * s), e * (c - sig / wd * s)))


def _cv_q(q: float, dt: float) -> np.ndarray:
    return q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])


def _cv_q_terms(q: float, dt: float) -> tuple[float, float, float]:
    """The entries (pos-pos, pos-vel, vel-vel) of :func:`_cv_q`, the very same values."""
    return q * (dt**3 / 3.0), q * (dt**2 / 2.0), q * dt


#: constant matrices of the filters (never modified in place)
_EYE = {n: np.eye(n) for n in (2, 3, 4)}
_H_POS_VEL = np.eye(4)
_H_POS = np.eye(4)[:2]
_H_DOWN_VD = np.array([[1.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
_H_DOWN = np.array([[1.0, -1.0, 0.0]])


class _Kalman:
    """Minimal linear Kalman filter with per-component innovation gating."""

    def __init__(self, x: np.ndarray, p: np.ndarray, share: bool = False) -> None:
        # share: take the arrays as they are (the operations below never modify arrays in place); a plain
        # constructor rather than ``__new__`` so that the class compiles (deckland/speedups.py)
        self.x = x if share else x.astype(float)
        self.p = p if share else p.astype(float)

    def copy(self) -> _Kalman:
        """A filter with the same state (no array copied: see ``share``)."""
        return _Kalman(self.x, self.p, True)

    def predict(self, f: np.ndarray, q: np.ndarray) -> None:
        self.x = f @ self.x
        self.p = f @ self.p @ f.T + q
        self.p = 0.5 * (self.p + self.p.T)

    def innovation(self, h: np.ndarray, z: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nu = z - h @ self.x
        s = h @ self.p @ h.T + r
        return nu, s

    def correct(self, h: np.ndarray, nu: np.ndarray, s: np.ndarray, r: np.ndarray) -> None:
        k = self.p @ h.T @ np.linalg.inv(s)
        self.x = self.x + k @ nu
        i_kh = _EYE[len(self.x)] - k @ h
        self.p = i_kh @ self.p @ i_kh.T + k @ r @ k.T  # Joseph form
        self.p = 0.5 * (self.p + self.p.T)


class HeaveFrequencyEstimator:
    """Heave period from zero crossings of the heave estimate (with hysteresis), smoothed per half period."""

    def __init__(self, period_init_s: float, period_min_s: float, period_max_s: float, gain: float,
                 hysteresis_m: float) -> None:
        self.period_s = period_init_s
        self.period_min_s, self.period_max_s = period_min_s, period_max_s
        self.gain, self.hysteresis_m = gain, hysteresis_m
        self.band_sigmas = 0.0
        self._armed_sign = 0  # sign of the last excursion outside the hysteresis band
        self._prev: tuple[float, float] | None = None  # (t, h)
        self._last_crossing_s: float | None = None
        self.crossings = 0

    @property
    def w0_radps(self) -> float:
        return 2.0 * math.pi / self.period_s

    def update(self, t: float, h: float, sigma_m: float = 0.0) -> None:
        """One heave sample; the band is max(hysteresis_m, band_sigmas * sigma_m)."""
        prev = self._prev
        self._prev = (t, h)
        if abs(h) > max(self.hysteresis_m, self.band_sigmas * sigma_m):
            sign = 1 if h > 0 else -1
            if self._armed_sign == 0:
                self._armed_sign = sign
                return
            if sign != self._armed_sign:
                # crossed from one side of the band to the other: interpolate the zero crossing
                tc = t
                if prev is not None and (prev[1] > 0) != (h > 0) and prev[1] != h:
                    tc = prev[0] + (t - prev[0]) * (0.0 - prev[1]) / (h - prev[1])
                self._armed_sign = sign
                if self._last_crossing_s is not None:
                    half = tc - self._last_crossing_s
                    if self.period_min_s / 2 <= half <= self.period_max_s / 2:
                        self.period_s += self.gain * (2.0 * half - self.period_s)
                        self.period_s = min(max(self.period_s, self.period_min_s), self.period_max_s)
                        self.crossings += 1
                self._last_crossing_s = tc

    def reset(self) -> None:
        self._armed_sign = 0
        self._prev = None
        self._last_crossing_s = None


def local_acceleration(rates: collections.deque[tuple[float, float]], window_s: float
                       ) -> tuple[float, float, float] | None:
    """The straight line through the measured (epoch, vd) of the last ``window_s``: (newest epoch, its fitted vd,
    the slope, i.e. the heave acceleration, NED down); None with fewer than 3 rates in the span. Rates older than
    the span are dropped from ``rates`` (it holds only the window)."""
    t_new = rates[-1][0]
    while t_new - rates[0][0] > window_s + 1e-9:
        rates.popleft()
    pts = [(t - t_new, v) for t, v in rates]
    n = len(pts)
    if n < 3:
        return None
    mt = sum(t for t, _ in pts) / n
    mv = sum(v for _, v in pts) / n
    stt = sum((t - mt) * (t - mt) for t, _ in pts)
    if stt <= 0.0:
        return None
    acc = sum((t - mt) * (v - mv) for t, v in pts) / stt
    return t_new, mv - acc * mt, acc


def blend_local(forecast: list[float], down_now: float, vd_now: float, acc: float, step_s: float,
                blend_s: float) -> list[float]:
    """``forecast`` (from now) handed over from the constant-acceleration motion from ``down_now``, ``vd_now``
    (weight exp(-t/blend_s)) to the models."""
    out = []
    for k, d in enumerate(forecast):
        t = k * step_s
        w = math.exp(-t / blend_s)
        out.append(w * (down_now + vd_now * t + 0.5 * acc * t * t) + (1.0 - w) * d)
    return out


class PlatformEstimator:
    """Deck state from the platform rover's RTK solutions. ``update(solution)`` on every solution,
    ``step(now) -> DeckState`` at the publish rate."""

    def __init__(self, params: EstimatorParams) -> None:
        self.params = params
        self.counters: collections.Counter[str] = collections.Counter()
        self._lp = FirstOrderLowPass(params.filter_time_constant_s)
        self._freq = HeaveFrequencyEstimator(params.heave_period_init_s, params.heave_period_min_s,
                                             params.heave_period_max_s, params.heave_period_gain,
                                             params.heave_hysteresis_m)
        self._freq.band_sigmas = params.heave_hysteresis_sigmas
        self._h: _Kalman | None = None  # horizontal [n, e, vn, ve]
        self._v: _Kalman | None = None  # vertical [mean_down, heave_up, heave_up_rate]
        self._t: float | None = None  # epoch of the filter state (last accepted solution)
        self._last_meas_down = 0.0
        self._last_fix: RtkFix = "none"
        self._heave_var = params.heave_sigma_floor_m**2
        self._heading = 0.0
        self._gated_in_row = 0
        self._since_init_s = 0.0
        self._ar = self._make_ar(params)
        self._rates: collections.deque[tuple[float, float]] = collections.deque()  # (epoch, measured vd), the window
        self._local: tuple[float, float, float] | None = None  # (epoch, vd, heave acceleration down) fitted

    @staticmethod
    def _make_ar(p: EstimatorParams) -> ArHeaveForecaster:
        return ArHeaveForecaster(p.ar_rate_hz, p.ar_order, p.ar_window_s, p.ar_min_window_s, p.ar_refit_s,
                                 p.ar_ridge, p.ar_sigma_scale)

    # ------------------------------------------------------------------ parameters
    def set_params(self, params: EstimatorParams) -> None:
        self.params = params
        self._lp.time_constant_s = params.filter_time_constant_s
        f = self._freq
        f.period_min_s, f.period_max_s = params.heave_period_min_s, params.heave_period_max_s
        f.gain, f.hysteresis_m = params.heave_period_gain, params.heave_hysteresis_m
        f.band_sigmas = params.heave_hysteresis_sigmas
        f.period_s = min(max(f.period_s, f.period_min_s), f.period_max_s)
        ar = self._ar
        if (ar.rate_hz, ar.order, ar.window_s) != (params.ar_rate_hz, params.ar_order, params.ar_window_s):
            self._ar = self._make_ar(params)  # a new grid or order: start the model again
        else:
            ar.min_window_s, ar.refit_s = params.ar_min_window_s, params.ar_refit_s
            ar.ridge, ar.sigma_scale = params.ar_ridge, params.ar_sigma_scale

    # ------------------------------------------------------------------ model
    @property
    def heave_period_s(self) -> float:
        return self._freq.period_s

    @property
    def heave_sigma_m(self) -> float:
        return math.sqrt(self._heave_var)

    def _vertical_model(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        w0, zeta = self._freq.w0_radps, p.heave_damping
        (a, b), (c, d) = _oscillator_transition(w0, zeta, dt)
        f = np.array([[1.0, 0.0, 0.0], [0.0, a, b], [0.0, c, d]])
        sigma = max(self.heave_sigma_m, p.heave_sigma_floor_m)
        q_heave = p.heave_q_scale * 4.0 * zeta * w0**3 * sigma**2
        qpp, qpv, qvv = _cv_q_terms(q_heave, dt)
        q = np.array([[p.q_mean_down_m2ps * dt, 0.0, 0.0], [0.0, qpp, qpv], [0.0, qpv, qvv]])
        return f, q

    def _horizontal_model(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        f = np.array([[1.0, 0.0, dt, 0.0], [0.0, 1.0, 0.0, dt], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        a, b, c = _cv_q_terms(self.params.q_horizontal_m2ps3, dt)
        q = np.array([[a, 0.0, b, 0.0], [0.0, a, 0.0, b], [b, 0.0, c, 0.0], [0.0, b, 0.0, c]])
        return f, q

    # ------------------------------------------------------------------ measurements
    def _init(self, s: RtkSolution) -> None:
        p = self.params
        sd_h = max(s.sd_north_m, s.sd_east_m, p.sd_floor_m)
        vel = s.has_velocity and p.use_rtk_velocity
        sd_v = max(s.sd_vel_mps, p.sd_vel_floor_mps) if vel else 3.0
        self._h = _Kalman(np.array([s.north_m, s.east_m, s.vn_mps if vel else 0.0, s.ve_mps if vel else 0.0]),
                          np.diag([sd_h**2, sd_h**2, sd_v**2, sd_v**2]))
        sig = max(self.heave_sigma_m, p.heave_sigma_floor_m, 0.5)
        self._v = _Kalman(np.array([s.down_m, 0.0, -s.vd_mps if vel else 0.0]),
                          np.diag([sig**2, sig**2, (sig * self._freq.w0_radps) ** 2 + 0.1]))
        self._lp.reset(s.down_m)
        self._freq.reset()
        self._ar.reset()
        self._rates.clear()
        self._local = None
        self._gated_in_row = 0
        self._since_init_s = 0.0
        self.counters["reinit"] += 1

    def update(self, s: RtkSolution) -> None:
        """Take one platform RTK solution (any order; stale or implausible ones are rejected and counted)."""
        p = self.params
        if s.fix == "none":
            self.counters["rejected_no_fix"] += 1
            return
        if self._t is not None and s.sample_time_s <= self._t:
            self.counters["rejected_out_of_order"] += 1
            return
        if self._h is None or self._v is None or self._t is None or s.sample_time_s - self._t > p.reinit_after_s:
            self._init(s)
            self._accept(s, 0.0)
            return
        dt = s.sample_time_s - self._t
        fh, qh = self._horizontal_model(dt)
        fv, qv = self._vertical_model(dt)
        hk = self._h.copy()
        vk = self._v.copy()
        hk.predict(fh, qh)
        vk.predict(fv, qv)

        sd_n, sd_e = max(s.sd_north_m, p.sd_floor_m), max(s.sd_east_m, p.sd_floor_m)
        sd_d = max(s.sd_down_m, p.sd_floor_m)
        vel = s.has_velocity and p.use_rtk_velocity
        sd_vel = max(s.sd_vel_mps, p.sd_vel_floor_mps)
        # horizontal measurement (the noise matrices written out: np.diag's Python wrapper costs more than they do)
        if vel:
            h_h = _H_POS_VEL
            z_h = np.array([s.north_m, s.east_m, s.vn_mps, s.ve_mps])
            vv = sd_vel**2
            r_h = np.array([[sd_n**2, 0.0, 0.0, 0.0], [0.0, sd_e**2, 0.0, 0.0], [0.0, 0.0, vv, 0.0], [0.0, 0.0, 0.0, vv]])
        else:
            h_h = _H_POS
            z_h = np.array([s.north_m, s.east_m])
            r_h = np.array([[sd_n**2, 0.0], [0.0, sd_e**2]])
        # vertical measurement: down = mean - heave ; vd = -heave_rate
        if vel:
            h_v = _H_DOWN_VD
            z_v = np.array([s.down_m, s.vd_mps])
            r_v = np.array([[sd_d**2, 0.0], [0.0, sd_vel**2]])
        else:
            h_v = _H_DOWN
            z_v = np.array([s.down_m])
            r_v = np.array([[sd_d**2]])
        nu_h, s_h = hk.innovation(h_h, z_h, r_h)
        nu_v, s_v = vk.innovation(h_v, z_v, r_v)
        # gate on the positions (the first 2 horizontal components and the first vertical one)
        pos_nu = [nu_h[0], nu_h[1], nu_v[0]]
        pos_sd = [math.sqrt(s_h[0, 0]), math.sqrt(s_h[1, 1]), math.sqrt(s_v[0, 0])]
        if any(abs(n) > max(p.gate_sigma * sd, p.gate_min_m) for n, sd in zip(pos_nu, pos_sd, strict=True)):
            self.counters["rejected_jump"] += 1
            self._gated_in_row += 1
            if self._gated_in_row >= p.gate_reset_count:
                self._init(s)
                self._accept(s, 0.0)
            return
        self._gated_in_row = 0
        hk.correct(h_h, nu_h, s_h, r_h)
        vk.correct(h_v, nu_v, s_v, r_v)
        self._h, self._v = hk, vk
        self._accept(s, dt)

    def _accept(self, s: RtkSolution, dt: float) -> None:
        assert self._v is not None
        p = self.params
        if dt > 0:
            # thesis filter: the previous measurement was held over [t_prev, t]
            self._lp.update(self._last_meas_down, dt)
            heave = float(self._v.x[1])
            self._since_init_s += dt
            tau = max(min(p.heave_sigma_tau_s, self._since_init_s), dt)  # running mean at first, then EMA
            a = 1.0 - math.exp(-dt / tau)
            self._heave_var = max(self._heave_var + a * (heave * heave - self._heave_var), 1e-12)
            self._freq.update(s.sample_time_s, heave, self.heave_sigma_m)
        self._last_meas_down = s.down_m
        if p.forecast_model == "ar":
            self._ar.add(s.sample_time_s, s.down_m)
        if p.local_window_s > 0.0 and s.has_velocity and p.use_rtk_velocity:
            self._rates.append((s.sample_time_s, s.vd_mps))
            self._local = local_acceleration(self._rates, p.local_window_s)
        self._t = s.sample_time_s
        self._last_fix = s.fix
        self.counters["accepted"] += 1

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def _forecast_step(w0: float, zeta: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """The oscillator's transition over one forecast step (w0 changes only at heave zero crossings)."""
        return _oscillator_transition(w0, zeta, DECK_FORECAST_STEP_S)

    # ------------------------------------------------------------------ output
    def step(self, now: float) -> DeckState:
        """The deck state predicted to ``now`` (no state change; ``valid`` false when stale or fix too poor)."""
        p = self.params
        if self._h is None or self._v is None or self._t is None:
            return DeckState(stamp_s=now, sample_time_s=now, valid=False, north_m=0.0, east_m=0.0, down_m=0.0,
                             vn_mps=0.0, ve_mps=0.0, vd_mps=0.0, down_filtered_m=0.0, mean_down_m=0.0,
                             heave_up_m=0.0, heave_sigma_m=0.0, heading_rad=0.0, speed_mps=0.0,
                             forecast_down_m=[], rtk_fix="none", rtk_age_s=0.0, sd_pos_m=0.0)
        age = now - self._t
        horizon = min(max(age, 0.0), p.max_predict_s)
        # the models' products written out in plain floats (F = [[I, h I], [0, I]] horizontally, [1] + the
        # oscillator vertically; only the position variances of F P F' + Q are needed)
        x0, x1, x2, x3 = self._h.x.tolist()
        n, e, vn, ve = x0 + horizon * x2, x1 + horizon * x3, x2, x3
        pm = self._h.p.tolist()
        qpp = _cv_q_terms(p.q_horizontal_m2ps3, horizon)[0]
        var_n = pm[0][0] + horizon * (pm[0][2] + pm[2][0]) + horizon * horizon * pm[2][2] + qpp
        var_e = pm[1][1] + horizon * (pm[1][3] + pm[3][1]) + horizon * horizon * pm[3][3] + qpp
        (a, b), (c, d) = _oscillator_transition(self._freq.w0_radps, p.heave_damping, horizon)
        mean, v1, v2 = self._v.x.tolist()
        heave, heave_rate = a * v1 + b * v2, c * v1 + d * v2
        speed = math.hypot(vn, ve)
        if speed >= p.heading_min_speed_mps:
            self._heading = math.atan2(ve, vn) % (2 * math.pi)
        # thesis filter predicted to now with the last measurement held
        lp_y = self._lp.y if self._lp.y is not None else self._last_meas_down
        down_filtered = lp_y + self._lp.alpha(max(age, 0.0)) * (self._last_meas_down - lp_y)
        forecast, forecast_sigma = self._forecast(now, mean, heave, heave_rate, DECK_FORECAST_STEP_S,
                                                  DECK_FORECAST_LEN)
        vd = -heave_rate
        loc = self._local
        if loc is not None and loc[0] == self._t:  # the filter's rate at the epoch, the measured slope from there
            vd = -v2 + loc[2] * horizon
            forecast = blend_local(forecast, mean - heave, vd, loc[2], DECK_FORECAST_STEP_S, p.local_blend_s)
        valid = age <= p.stale_after_s and fix_at_least(self._last_fix, p.min_fix)
        return DeckState(
            stamp_s=now, sample_time_s=now, valid=valid, north_m=n, east_m=e, down_m=mean - heave,
            vn_mps=vn, ve_mps=ve, vd_mps=vd, down_filtered_m=down_filtered, mean_down_m=mean,
            heave_up_m=heave, heave_sigma_m=self.heave_sigma_m, heading_rad=self._heading, speed_mps=speed,
            forecast_step_s=DECK_FORECAST_STEP_S, forecast_down_m=forecast, rtk_fix=self._last_fix,
            rtk_age_s=max(age, 0.0), sd_pos_m=math.sqrt(max(0.5 * (var_n + var_e), 0.0)),
            forecast_sigma_m=forecast_sigma)

    def _forecast(self, now: float, mean: float, heave: float, heave_rate: float, step_s: float,
                  n: int) -> tuple[list[float], list[float]]:
        """The deck's predicted down at ``now + k step_s`` (k < n) and its standard deviation (empty: unknown),
        from the heave (and rate) predicted to ``now``: the AR model blended into the Kalman estimate, or the
        oscillator's free response (the mean held)."""
        p = self.params
        osc = self._oscillator_forecast(mean, heave, heave_rate, step_s, n)
        if p.forecast_model == "ar":
            ar = self._ar.forecast(now, step_s, n)
            if ar is not None:
                downs, sigmas = ar
                blend = p.ar_blend_s
                out = []
                for k, (d, o) in enumerate(zip(downs, osc, strict=True)):
                    w = math.exp(-k * step_s / blend)
                    out.append(w * o + (1.0 - w) * d)
                return out, [min(sg, 1.0e5) for sg in sigmas]
        return osc, []

    def _oscillator_forecast(self, mean: float, heave: float, heave_rate: float, step_s: float,
                             n: int) -> list[float]:
        p = self.params
        if step_s == DECK_FORECAST_STEP_S:
            (a, b), (c, d) = self._forecast_step(self._freq.w0_radps, p.heave_damping)
        else:
            (a, b), (c, d) = _oscillator_transition(self._freq.w0_radps, p.heave_damping, step_s)
        h, hr = heave, heave_rate
        forecast = []
        for _ in range(n):
            forecast.append(mean - h)
            h, hr = a * h + b * hr, c * h + d * hr
        return forecast

    def forecast(self, now: float, step_s: float, n: int) -> tuple[list[float], list[float]]:
        """The forecast of :meth:`step` at any spacing and length (benches; no state change)."""
        if self._v is None or self._t is None:
            return [], []
        horizon = min(max(now - self._t, 0.0), self.params.max_predict_s)
        (a, b), (c, d) = _oscillator_transition(self._freq.w0_radps, self.params.heave_damping, horizon)
        mean, v1, v2 = self._v.x.tolist()
        return self._forecast(now, mean, a * v1 + b * v2, c * v1 + d * v2, step_s, n)
