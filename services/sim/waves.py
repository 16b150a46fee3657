"""Waves and the ship's response: Pierson-Moskowitz sea as a sum of sinusoids, deck heave/roll/pitch through RAOs.

Sea surface (long-crested, propagating toward ``wave_from_deg + 180``):

    eta(x, t) = sum_i a_i cos(w_i t - k_i (d . x) + phi_i),   k_i = w_i^2 / g (deep water)

with ``a_i = sqrt(2 S(w_i) dw_i)`` from the Pierson-Moskowitz spectrum S(w) = A w^-5 exp(-B w^-4), A = 8.1e-3 g^2,
B = 3.11 / Hs^2 (Hs from the sea state, :data:`params.SEA_STATE_HS_M`). The frequencies are the centres of N bands of
equal energy between the 0.5 % and 99.5 % points of the spectrum, and the amplitudes are normalised so that
sum a_i^2 / 2 = m0 = Hs^2 / 16 exactly: the long-run variance of eta reproduces Hs = 4 sqrt(m0). Phases are random
(numpy Generator), so the same seed gives the same sea.

Ship response (so that the deck moves like a ship, not like the water): per component, heave = |H(w)| a_i with phase
arg H(w), H(w) = wn^2 / (wn^2 - w^2 + 2 j zeta wn w) (second-order RAO, ``ship_heave_period_s``). Roll and pitch come
from the wave slope k_i a_i through the same kind of RAO with the roll/pitch natural periods, projected on the ship's
axes: pitch sees cos(beta), roll sin(beta) of the slope, beta = wave direction relative to the heading. Excitation is
averaged over the hull (length ``ship_length_m``, beam ``ship_beam_m``): waves short against the hull move it less. The wave is
evaluated at the moving ship's position, so the encounter frequency (Doppler) comes out by itself. Velocities are
analytic. The RAOs use the absolute wave frequency (a simplification for slow ships).
"""

from __future__ import annotations

import math

import numpy as np

from .params import SEA_STATE_HS_M

G = 9.81


def pm_spectrum(w: np.ndarray | float, hs_m: float) -> np.ndarray:
    """Pierson-Moskowitz S(w) [m^2 s / rad] for significant wave height hs_m (a 0-d array for a scalar w)."""
    a = 8.1e-3 * G * G
    b = 3.11 / (hs_m * hs_m)
    x = np.asarray(w, dtype=float)
    s: np.ndarray = a * x ** -5 * np.exp(-b * x ** -4)
    return s


def pm_peak_frequency(hs_m: float) -> float:
    """Peak of S(w): w_p = (4B/5)^(1/4)."""
    return float((4.0 * 3.11 / (hs_m * hs_m) / 5.0) ** 0.25)  # float ** float is typed Any (may be complex)


def _rao(w: np.ndarray, period_s: float, zeta: float) -> np.ndarray:
    wn = 2.0 * math.pi / period_s
    h: np.ndarray = wn * wn / (wn * wn - w * w + 2j * zeta * wn * w)
    return h


class Sea:
    """Wave field + the ship's deck response. ``deck(t, north, east, heading)`` -> heave/roll/pitch and rates."""

    def __init__(self, rng: np.random.Generator, sea_state: int, n_components: int = 32, from_deg: float = 0.0,
                 heave_period_s: float = 7.0, heave_damping: float = 0.5, roll_period_s: float = 8.0,
                 pitch_period_s: float = 5.0, roll_pitch_damping: float = 0.3, ship_length_m: float = 40.0,
                 ship_beam_m: float = 10.0):
        self.n = n_components
        self._phi = rng.uniform(0.0, 2.0 * math.pi, n_components)
        # band positions in energy quantiles, jittered once (same seed -> same sea)
        self._quantiles = (np.arange(n_components) + rng.uniform(0.25, 0.75, n_components)) / n_components
        self._ship = (heave_period_s, heave_damping, roll_period_s, pitch_period_s, roll_pitch_damping, ship_length_m,
                      ship_beam_m)
        self.from_deg = from_deg
        self.set_sea_state(sea_state)

    # ------------------------------------------------------------------------------------------------ setup
    def set_sea_state(self, sea_state: int, from_deg: float | None = None) -> None:
        if from_deg is not None:
            self.from_deg = from_deg
        self.sea_state = sea_state
        self.hs_m = SEA_STATE_HS_M[sea_state]
        n = self.n
        if self.hs_m <= 0.0:
            self.w = np.ones(n)
            self.amp = np.zeros(n)
        else:
            self.w, self.amp = self._components(self.hs_m)
        self.k = self.w * self.w / G
        to = math.radians(self.from_deg) + math.pi
        self._dn, self._de = math.cos(to), math.sin(to)
        self._kn = self.k * self._dn
        self._ke = self.k * self._de
        hp, hz, rp, pp, rz, length, beam = self._ship
        xl = np.maximum(self.k * length / 2.0, 1e-6)
        xb = np.maximum(self.k * beam / 2.0, 1e-6)
        h = _rao(self.w, hp, hz) * self.amp * np.abs(np.sin(xl) / xl)
        # surface slope along the propagation direction: d eta/ds = sum a k sin(theta) = Re(-j a k e^{j theta}),
        # averaged over the hull (first-moment factor 3 (sin x - x cos x) / x^3, x = k L / 2)
        fl = np.abs(3.0 * (np.sin(xl) - xl * np.cos(xl)) / xl ** 3)
        fb = np.abs(3.0 * (np.sin(xb) - xb * np.cos(xb)) / xb ** 3)
        r = _rao(self.w, rp, rz) * self.amp * self.k * fb * -1j
        p = _rao(self.w, pp, rz) * self.amp * self.k * fl * -1j
        # value = sum Re(C e^{j theta}) = sum Cr cos(theta) - Ci sin(theta); d theta/dt = encounter frequency
        self._m_re = np.vstack([h.real, r.real, p.real])
        self._m_im = np.vstack([h.imag, r.imag, p.imag])
        self._mc = self._m_re + 1j * self._m_im
        self.max_elevation_m = float(np.sum(np.abs(self.amp)))
        self._track_key: tuple[float, float, float] | None = None
        self._z: np.ndarray | None = None
        self._rot: np.ndarray  # set with _track_key (deck_step)
        self._jwe: np.ndarray
        self._we_dt: np.ndarray
        self._calls = 0

    def _components(self, hs_m: float) -> tuple[np.ndarray, np.ndarray]:
        wp = pm_peak_frequency(hs_m)
        grid = np.linspace(0.3 * wp, 6.0 * wp, 4000)
        s = pm_spectrum(grid, hs_m)
        cdf = np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * np.diff(grid))])
        cdf /= cdf[-1]
        lo, hi = 0.005, 0.995
        q = lo + (hi - lo) * self._quantiles
        w = np.interp(q, cdf, grid)
        # band edges (equal energy) -> each component carries an equal share of m0
        m0 = hs_m * hs_m / 16.0
        amp = np.full(self.n, math.sqrt(2.0 * m0 / self.n))
        return w, amp

    # ------------------------------------------------------------------------------------------------ evaluation
    def surface(self, t: float, north: float, east: float) -> float:
        """Sea surface elevation above mean sea level (up positive) at a point."""
        th = self.w * t - self._kn * north - self._ke * east + self._phi
        return float(np.dot(self.amp, np.cos(th)))

    def deck_step(self, t: float, north: float, east: float, heading_rad: float, vn: float, ve: float, dt: float
                  ) -> tuple[float, float, float, float, float, float]:
        """Same as :meth:`deck` for a ship advancing by ``dt`` per call (the World's fast path): the component phasors
        are rotated by the encounter frequency times dt, and re-synchronised with the exact phase every 200 calls."""
        if self.hs_m <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        key = (vn, ve, dt)
        self._calls += 1
        if self._z is None or self._calls >= 200:
            self._calls = 0
            self._z = np.exp(1j * (self.w * t - self._kn * north - self._ke * east + self._phi))
            self._track_key = None
        else:
            if key != self._track_key:
                self._we_dt = (self.w - self._kn * vn - self._ke * ve) * dt
            self._z = self._z * self._rot if key == self._track_key else self._z * np.exp(1j * self._we_dt)
        if key != self._track_key:
            self._track_key = key
            we = self.w - self._kn * vn - self._ke * ve
            self._rot = np.exp(1j * we * dt)
            self._jwe = 1j * we
        z = self._z
        heave, rslope, pslope = (self._mc @ z).real.tolist()
        hr, rrate, prate = (self._mc @ (self._jwe * z)).real.tolist()
        beta = math.atan2(self._de, self._dn) - heading_rad
        cb, sb = math.cos(beta), math.sin(beta)
        return heave, hr, -sb * rslope, cb * pslope, -sb * rrate, cb * prate

    def deck(self, t: float, north: float, east: float, heading_rad: float, vn: float = 0.0, ve: float = 0.0
             ) -> tuple[float, float, float, float, float, float]:
        """(heave_up_m, heave_rate_up_mps, roll_rad, pitch_rad, roll_rate, pitch_rate) of a ship at (north, east)
        moving at (vn, ve), NED. Rates include the encounter (Doppler) factor."""
        if self.hs_m <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        th = self.w * t - self._kn * north - self._ke * east + self._phi
        c, s = np.cos(th), np.sin(th)
        we = self.w - self._kn * vn - self._ke * ve  # encounter frequency of each component
        heave, rslope, pslope = (self._m_re @ c - self._m_im @ s).tolist()
        hr, rrate, prate = (-(self._m_re @ (we * s) + self._m_im @ (we * c))).tolist()
        beta = math.atan2(self._de, self._dn) - heading_rad
        cb, sb = math.cos(beta), math.sin(beta)
        # surface rising toward the bow pitches the bow up (pitch > 0); rising toward starboard rolls it up (roll < 0)
        return heave, hr, -sb * rslope, cb * pslope, -sb * rrate, cb * prate
