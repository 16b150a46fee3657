"""Wind: constant mean wind (NED) + Dryden turbulence per Beard & McLain (2012), exactly discretised.

Transfer functions (white-noise input, Beard & McLain sec 4.4, the digest's corrected form):

    H_u(s) = sigma_u sqrt(2 V / (pi L_u)) / (s + V/L_u)
    H_v(s) = sigma_v sqrt(3 V / (pi L_v)) (s + V/(sqrt(3) L_v)) / (s + V/L_v)^2        (H_w likewise)

With unit one-sided input PSD these give variances sigma_u^2, sigma_v^2, sigma_w^2 exactly. Each filter is realised in
state space (dx = A x dt + B dW, with Wiener intensity pi so that the variance is sigma^2) and discretised *exactly*
in distribution: x[k+1] = Phi x[k] + w[k], Phi = exp(A dt), w ~ N(0, Qd), Qd = P_inf - Phi P_inf Phi^T, where P_inf is
the stationary covariance. The variance is therefore right at any step size (no forward Euler).

Gust axes: u along the mean wind (or north when calm), v to its right (horizontal), w down. For a hovering vehicle the
turbulence is carried past it by the mean wind, so the speed V that sets the bandwidth V/L is the *mean* air-relative
speed of the vehicle (first-order filtered with ``speed_filter_s``), floored at ``min_airspeed_mps``.

Low-altitude parameters: L_u = L_v = 200 m, L_w = 50 m; light sigma_u = sigma_v = 1.06, sigma_w = 0.7 m/s; moderate
2.12 / 1.4 m/s. Mean wind: ``wind_from_deg`` is the direction it blows FROM; the NED vector points where it blows TO.
"""

from __future__ import annotations

import math

import numpy as np

L_U_M, L_V_M, L_W_M = 200.0, 200.0, 50.0
SIGMA = {"light": (1.06, 1.06, 0.7), "moderate": (2.12, 2.12, 1.4)}


def mean_wind_ned(speed_mps: float, from_deg: float) -> tuple[float, float, float]:
    """NED velocity of the air for a wind of ``speed_mps`` blowing FROM ``from_deg`` (compass)."""
    to = math.radians(from_deg) + math.pi
    return speed_mps * math.cos(to), speed_mps * math.sin(to), 0.0


class _FirstOrder:
    """Exact discretisation of sigma sqrt(2a/pi)/(s + a) driven by white noise (an Ornstein-Uhlenbeck process)."""

    def __init__(self, sigma: float):
        self.sigma = sigma
        self.x = 0.0
        self._key: tuple[float, float] | None = None
        self._phi = 0.0
        self._q = 0.0

    def reset(self, rng: np.random.Generator) -> None:
        self.x = self.sigma * float(rng.standard_normal())

    def step(self, a: float, dt: float, n: float) -> float:
        if self._key != (a, dt):
            self._key = (a, dt)
            self._phi = math.exp(-a * dt)
            self._q = self.sigma * math.sqrt(max(0.0, 1.0 - self._phi * self._phi))
        self.x = self._phi * self.x + self._q * n
        return self.x


class _SecondOrder:
    """Exact discretisation of K (s + b)/(s + a)^2, K = sigma sqrt(3a/pi), b = a/sqrt(3), white-noise driven.

    States: x1' = -a x1 + u, x2' = -a x2 + x1; y = K (x1 + (b - a) x2); u white with intensity pi."""

    def __init__(self, sigma: float):
        self.sigma = sigma
        self.x1 = 0.0
        self.x2 = 0.0
        self._a = 0.0
        self._key: tuple[float, float] | None = None
        self._c: tuple[float, ...] = ()

    @staticmethod
    def stationary(a: float) -> tuple[float, float, float]:
        q = math.pi
        return q / (2 * a), q / (4 * a * a), q / (4 * a ** 3)

    def reset(self, a: float, rng: np.random.Generator) -> None:
        p11, p12, p22 = self.stationary(a)
        l11 = math.sqrt(p11)
        l21 = p12 / l11
        l22 = math.sqrt(max(0.0, p22 - l21 * l21))
        n1, n2 = float(rng.standard_normal()), float(rng.standard_normal())
        self.x1, self.x2 = l11 * n1, l21 * n1 + l22 * n2
        self._a = a

    def output(self, a: float) -> float:
        k = self.sigma * math.sqrt(3.0 * a / math.pi)
        b = a / math.sqrt(3.0)
        return k * (self.x1 + (b - a) * self.x2)

    def step(self, a: float, dt: float, n1: float, n2: float) -> float:
        if self._a and a != self._a:
            # keep the output variance when the bandwidth changes: states scale with the stationary std
            s1 = math.sqrt(self._a / a)
            self.x1 *= s1
            self.x2 *= s1 * self._a / a
        self._a = a
        if self._key != (a, dt):
            self._key = (a, dt)
            e = math.exp(-a * dt)
            f11, f21, f22 = e, dt * e, e  # Phi = e^{-a dt} [[1, 0], [dt, 1]]
            p11, p12, p22 = self.stationary(a)
            # Qd = P - Phi P Phi^T
            q11 = p11 - f11 * f11 * p11
            q12 = p12 - f11 * (f21 * p11 + f22 * p12)
            q22 = p22 - (f21 * f21 * p11 + 2 * f21 * f22 * p12 + f22 * f22 * p22)
            l11 = math.sqrt(max(q11, 0.0))
            l21 = q12 / l11 if l11 > 0 else 0.0
            l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
            self._c = (f11, f21, f22, l11, l21, l22)
        f11, f21, f22, l11, l21, l22 = self._c
        x1 = f11 * self.x1 + l11 * n1
        self.x2 = f21 * self.x1 + f22 * self.x2 + l21 * n1 + l22 * n2
        self.x1 = x1
        return self.output(a)


class Wind:
    """Mean wind + optional Dryden gusts. ``step(dt, vehicle_v_ned)`` advances; ``velocity`` is the air's NED velocity."""

    #: noise draws are made in blocks to avoid a numpy call per step
    _BLOCK = 4096

    def __init__(self, rng: np.random.Generator, speed_mps: float = 0.0, from_deg: float = 0.0, gusts: bool = False,
                 turbulence: str = "light", min_airspeed_mps: float = 3.0, speed_filter_s: float = 10.0):
        self._rng = rng
        self.speed_filter_s = speed_filter_s
        self._noise: list[float] = []
        self._ni = 0
        self.mean = (0.0, 0.0, 0.0)
        self.gust_uvw = (0.0, 0.0, 0.0)
        self.velocity = (0.0, 0.0, 0.0)
        self._u = _FirstOrder(1.0)
        self._v = _SecondOrder(1.0)
        self._w = _SecondOrder(1.0)
        self._airspeed = min_airspeed_mps
        self._v_bw = 0.0
        self._since_bw = 0.0
        self.configure(speed_mps, from_deg, gusts, turbulence, min_airspeed_mps)
        self._reset_gusts()

    def configure(self, speed_mps: float, from_deg: float, gusts: bool, turbulence: str,
                  min_airspeed_mps: float = 3.0) -> None:
        self.mean = mean_wind_ned(speed_mps, from_deg)
        self.gusts = gusts
        self.min_airspeed_mps = min_airspeed_mps
        su, sv, sw = SIGMA[turbulence]
        self._u.sigma, self._v.sigma, self._w.sigma = su, sv, sw
        axis = math.radians(from_deg) + math.pi
        self._cu, self._su = math.cos(axis), math.sin(axis)
        self._airspeed = max(self._airspeed, min_airspeed_mps)
        self._v_bw = 0.0
        self.velocity = self._compose()

    def _reset_gusts(self) -> None:
        v = max(self._airspeed, self.min_airspeed_mps)
        self._u.reset(self._rng)
        self._v.reset(v / L_V_M, self._rng)
        self._w.reset(v / L_W_M, self._rng)

    def _randn(self) -> float:
        if self._ni >= len(self._noise):
            self._noise = self._rng.standard_normal(self._BLOCK).tolist()
            self._ni = 0
        x = self._noise[self._ni]
        self._ni += 1
        return x

    @property
    def gust_bandwidth_speed_mps(self) -> float:
        return max(self._airspeed, self.min_airspeed_mps)

    def _compose(self) -> tuple[float, float, float]:
        if not self.gusts:
            self.gust_uvw = (0.0, 0.0, 0.0)
            return self.mean
        gu, gv, gw = self.gust_uvw
        mn, me, md = self.mean
        return (mn + gu * self._cu - gv * self._su, me + gu * self._su + gv * self._cu, md + gw)

    def step(self, dt: float, vehicle_v_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
        if self.gusts:
            rn = vehicle_v_ned[0] - self.mean[0]
            re = vehicle_v_ned[1] - self.mean[1]
            rd = vehicle_v_ned[2] - self.mean[2]
            rel = math.sqrt(rn * rn + re * re + rd * rd)
            k = dt / (self.speed_filter_s + dt)
            self._airspeed += k * (rel - self._airspeed)
            self._since_bw += dt
            if self._v_bw <= 0.0 or self._since_bw >= 0.5:
                # the bandwidth speed, quantised (1 %) and refreshed twice a second: discretisations are recomputed
                # rarely
                self._since_bw = 0.0
                v = max(self._airspeed, self.min_airspeed_mps)
                self._v_bw = math.exp(round(math.log(v) * 100.0) / 100.0)
            v = self._v_bw
            r = self._randn
            gu = self._u.step(v / L_U_M, dt, r())
            gv = self._v.step(v / L_V_M, dt, r(), r())
            gw = self._w.step(v / L_W_M, dt, r(), r())
            self.gust_uvw = (gu, gv, gw)
            mn, me, md = self.mean
            self.velocity = (mn + gu * self._cu - gv * self._su, me + gu * self._su + gv * self._cu, md + gw)
        return self.velocity
