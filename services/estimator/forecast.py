"""Online autoregressive (AR) heave forecast: pure, no I/O, no clock reads.

The deck's measured down (RTK, NED) is resampled on a fixed grid (``rate_hz``) by linear interpolation between
solutions, the window's mean removed, and an AR(p) model ``x_t = sum_i a_i x_{t-i} + e_t`` fitted by forward-backward
least squares (the window read forwards and backwards, which halves the variance of a short window's fit; a small
ridge term keeps it well posed) on the last ``window_s`` of data, refitted every ``refit_s``. The forecast iterates
the model from the newest grid sample; its standard deviation grows with the horizon from the one-step residual
through the model's impulse response (``sigma_k^2 = s2 sum_{j<k} psi_j^2``), inflated by ``sigma_scale``.

An irregular sea is a sum of sinusoids of slowly drifting phase: an AR model of order p sees about p/rate seconds of
it, i.e. the spectrum's shape, and extrapolates the wave groups instead of one oscillator's free response (which
decays or runs out of phase after about a period). Measured per sea state in ``bench/bench_forecast.py``.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class ArHeaveForecaster:
    """``add(t, down)`` per accepted solution; ``forecast(t0, step_s, n)`` -> (downs, sigmas) or None."""

    def __init__(self, rate_hz: float, order: int, window_s: float, min_window_s: float, refit_s: float,
                 ridge: float = 1e-3, sigma_scale: float = 1.0) -> None:
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        self.order = order
        self.window_s = window_s
        self.min_window_s = min_window_s
        self.refit_s = refit_s
        self.ridge = ridge
        self.sigma_scale = sigma_scale
        n = int(round(window_s * rate_hz)) + 2
        self._grid: deque[float] = deque(maxlen=max(n, order + 4))  # values on the grid
        self._t_grid: float | None = None  # time of the newest grid sample
        self._last: tuple[float, float] | None = None  # (t, down) of the newest solution
        self.coef: np.ndarray | None = None
        self.resid_var = 0.0
        self.mean = 0.0
        self._fit_t: float | None = None
        self.fits = 0

    def reset(self) -> None:
        self._grid.clear()
        self._t_grid = None
        self._last = None
        self.coef = None
        self._fit_t = None

    @property
    def span_s(self) -> float:
        return max(len(self._grid) - 1, 0) * self.dt

    def add(self, t: float, down: float) -> None:
        """One measured deck down at time ``t`` (strictly increasing; the caller rejects the others)."""
        last = self._last
        self._last = (t, down)
        if last is None or self._t_grid is None:
            self._grid.clear()
            self._grid.append(down)
            self._t_grid = t
            return
        t0, d0 = last
        tg = self._t_grid + self.dt
        if t - tg > self.window_s:  # a gap longer than the window: start again
            self.reset()
            self.add(t, down)
            return
        while tg <= t + 1e-9:
            f = (tg - t0) / (t - t0) if t > t0 else 1.0
            self._grid.append(d0 + f * (down - d0))
            self._t_grid = tg
            tg += self.dt
        if self._fit_t is None or t - self._fit_t >= self.refit_s:
            self._fit(t)

    def _fit(self, t: float) -> None:
        p = self.order
        x = np.asarray(self._grid, dtype=float)
        if len(x) * self.dt < self.min_window_s or len(x) < 3 * p:
            return
        self._fit_t = t
        self.mean = float(x.mean())
        x = x - self.mean
        n = len(x)
        # forward rows: x[k] from x[k-1..k-p]; backward rows: x[k-p] from x[k-p+1..k]
        idx = np.arange(p, n)[:, None] - np.arange(1, p + 1)[None, :]
        xf, yf = x[idx], x[p:]
        idxb = np.arange(0, n - p)[:, None] + np.arange(1, p + 1)[None, :]
        xb, yb = x[idxb], x[: n - p]
        a_mat = np.vstack([xf, xb])
        y = np.concatenate([yf, yb])
        g = a_mat.T @ a_mat
        lam = self.ridge * float(np.trace(g)) / p
        coef = np.linalg.solve(g + lam * np.eye(p), a_mat.T @ y)
        r = y - a_mat @ coef
        self.coef = coef
        self.resid_var = float(r @ r) / max(len(y) - p, 1)
        self.fits += 1

    def forecast(self, t0: float, step_s: float, n: int) -> tuple[list[float], list[float]] | None:
        """Predicted down and its standard deviation at ``t0 + k step_s``, k = 0..n-1 (None before the first fit).

        The model runs on its grid from the newest sample; values between grid points are interpolated."""
        if self.coef is None or self._t_grid is None or len(self._grid) < self.order:
            return None
        p = self.order
        coef: list[float] = self.coef.tolist()
        hist = [v - self.mean for v in list(self._grid)[-p:]][::-1]  # newest first
        t_end = t0 + (n - 1) * step_s
        m = max(int(math.ceil((t_end - self._t_grid) / self.dt)) + 1, 1)
        vals = [hist[0]]
        psi = [1.0]  # impulse response of the AR filter
        for k in range(1, m + 1):
            # plain loops, summed left to right from 0.0 as sum() does (the same bits), without a generator and zip
            v = 0.0
            for i in range(p):
                v += coef[i] * hist[i]
            hist.insert(0, v)
            hist.pop()
            vals.append(v)
            ps = 0.0
            for i in range(min(p, k)):
                ps += coef[i] * psi[k - 1 - i]
            psi.append(ps)
        var = [0.0]
        acc = 0.0
        for k in range(1, m + 1):
            acc += psi[k - 1] ** 2
            var.append(acc * self.resid_var)
        downs: list[float] = []
        sigmas: list[float] = []
        for j in range(n):
            u = (t0 + j * step_s - self._t_grid) / self.dt
            if u <= 0.0:
                downs.append(vals[0] + self.mean)
                sigmas.append(0.0)
                continue
            i = min(int(u), m - 1)
            f = u - i
            downs.append(self.mean + vals[i] + f * (vals[i + 1] - vals[i]))
            sigmas.append(self.sigma_scale * math.sqrt(var[i] + f * (var[i + 1] - var[i])))
        return downs, sigmas
