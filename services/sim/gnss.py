"""GNSS/RTK receiver model of one rover antenna, producing what rtkrcv would print for it. Pure: no I/O, no clock.

Each epoch (``rate_hz``, aligned to whole multiples of the period in GPST, like a receiver) the model takes the
antenna's true position and velocity (NED about the RTK origin = the base station), adds errors that depend on the
fix state, converts to WGS84 through the frame, and returns an :class:`GnssEpoch` (an RTKLIB llh solution plus the
time it leaves the receiver, ``epoch + latency_s``).

Error model per fix state (per axis; vertical errors are ``vertical_factor`` times the horizontal ones):
- white noise (receiver/multipath, independent per epoch) plus a bias following a first-order Gauss-Markov process
  (random walk pulled back with time constant ``bias_tau_s``, stationary standard deviation ``bias_sigma_m``).
  The three states' biases evolve all the time, so a fix <-> float switch moves the solution by the difference
  of two biases, as a real receiver's solution jumps.
- defaults (:data:`DEFAULT_ERRORS`): fix 1 cm, float 15 cm, single 1.3 m per horizontal axis (white + bias);
  :func:`config_from_params` takes them from SimParams (``gnss_*_sd_m``).
- the sd columns report the model's standard deviation (with slow variation, like a filter's covariance); the
  cross terms are signed square roots of a small correlation; ratio > 3 when fixed, 1-3 when float, 0 in single.
- ``age`` is the age of the base observations: a base at ``base_rate_hz`` whose data arrive ``base_latency_s`` late.

Fix state (``fix_mode``; SimParams ``vehicle_fix`` / ``platform_fix``), times counted from the rover's first epoch
(or from the epoch after the scenario was changed):
- "fix", "float", "single", "none": that state all the time ("none": no solution; rtkrcv writes nothing for Q=0);
- "degrading": fix, float after ``degrade_after_s``, single after twice that;
- "dropout": fix, with outages (no solution at all) of ``dropout_length_s`` starting every ``dropout_period_s``
  (the first one after one period);
- "auto": single for ``single_duration_s``, float until ``time_to_fix_s``, then fix, with Poisson fix losses
  (``fix_loss_per_hour``, float for ``fix_loss_duration_s`` on average).

Everything is deterministic from the seed and the rover name.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from deckland.shared.geodesy import NedFrame
from deckland.shared.timebase import unix_to_gpst

from .params import SimParams
from .rtklib_format import LlhSolution, format_llh, signed_sqrt

FixState = Literal["fix", "float", "single", "none"]
FixMode = Literal["fix", "float", "single", "none", "degrading", "dropout", "auto"]
QUALITY: dict[str, int] = {"fix": 1, "float": 2, "single": 5}
FIX_MODES = ("fix", "float", "single", "none", "degrading", "dropout", "auto")


@dataclass(frozen=True)
class StateErrors:
    """Error magnitudes of one fix state (horizontal, per axis; vertical = vertical_factor times)."""

    white_m: float
    bias_sigma_m: float
    bias_tau_s: float
    vel_white_mps: float
    ratio_lo: float
    ratio_hi: float
    vertical_factor: float = 2.0

    @property
    def sigma_m(self) -> float:
        """Total standard deviation of the horizontal error per axis."""
        return math.hypot(self.white_m, self.bias_sigma_m)


DEFAULT_ERRORS: dict[str, StateErrors] = {
    "fix": StateErrors(white_m=0.006, bias_sigma_m=0.008, bias_tau_s=60.0, vel_white_mps=0.02,
                       ratio_lo=3.5, ratio_hi=60.0),
    "float": StateErrors(white_m=0.04, bias_sigma_m=0.15, bias_tau_s=30.0, vel_white_mps=0.03,
                         ratio_lo=1.0, ratio_hi=2.9),
    "single": StateErrors(white_m=0.4, bias_sigma_m=1.2, bias_tau_s=100.0, vel_white_mps=0.15,
                          ratio_lo=0.0, ratio_hi=0.0),
}


@dataclass(frozen=True)
class GnssConfig:
    rate_hz: float = 10.0
    latency_s: float = 0.05  # from the epoch to the line leaving rtkrcv
    fix_mode: FixMode = "auto"
    single_duration_s: float = 3.0
    time_to_fix_s: float = 15.0
    fix_loss_per_hour: float = 0.0
    fix_loss_duration_s: float = 10.0
    base_rate_hz: float = 1.0
    base_latency_s: float = 0.1
    degrade_after_s: float = 60.0
    dropout_period_s: float = 30.0
    dropout_length_s: float = 3.0
    num_sats_mean: int = 16
    errors: dict[str, StateErrors] = field(default_factory=lambda: dict(DEFAULT_ERRORS))

    def __post_init__(self) -> None:
        if not 0.1 <= self.rate_hz <= 100.0:
            raise ValueError(f"GNSS rate_hz {self.rate_hz} out of range [0.1, 100] Hz")
        if self.fix_mode not in FIX_MODES:
            raise ValueError(f"GNSS fix_mode {self.fix_mode!r} must be one of {', '.join(FIX_MODES)}")
        if self.latency_s < 0.0 or self.base_rate_hz <= 0.0 or self.base_latency_s < 0.0:
            raise ValueError("GNSS latency_s, base_latency_s must be >= 0 and base_rate_hz > 0")


def errors_from_sd(fix_sd_m: float, float_sd_m: float, single_sd_m: float, vel_sd_mps: float) -> dict[str, StateErrors]:
    """Per-state errors whose total horizontal standard deviation per axis is the given one.

    Share of white noise in the total: 60 % fixed (the rest a slow bias), 25 % float and single (mostly bias)."""

    def split(total: float, white_share: float) -> tuple[float, float]:
        return total * white_share, total * math.sqrt(1.0 - white_share**2)

    fw, fb = split(fix_sd_m, 0.6)
    lw, lb = split(float_sd_m, 0.25)
    sw, sb = split(single_sd_m, 0.25)
    return {
        "fix": replace(DEFAULT_ERRORS["fix"], white_m=fw, bias_sigma_m=fb, vel_white_mps=vel_sd_mps),
        "float": replace(DEFAULT_ERRORS["float"], white_m=lw, bias_sigma_m=lb, vel_white_mps=1.5 * vel_sd_mps),
        "single": replace(DEFAULT_ERRORS["single"], white_m=sw, bias_sigma_m=sb, vel_white_mps=7.5 * vel_sd_mps),
    }


def config_from_params(p: SimParams, rover: str) -> GnssConfig:
    """The receiver configuration of ``rover`` ("vehicle" or "platform") from the simulator's parameters."""
    mode = p.vehicle_fix if rover == "vehicle" else p.platform_fix
    return GnssConfig(rate_hz=p.gnss_rate_hz, latency_s=p.gnss_latency_s, fix_mode=mode,
                      degrade_after_s=p.gnss_degrade_after_s, dropout_period_s=p.gnss_dropout_period_s,
                      dropout_length_s=p.gnss_dropout_length_s, num_sats_mean=p.gnss_num_sats,
                      errors=errors_from_sd(p.gnss_fix_sd_m, p.gnss_float_sd_m, p.gnss_single_sd_m, p.gnss_vel_sd_mps))


@dataclass(frozen=True)
class GnssEpoch:
    """One solution: the GNSS epoch (UNIX UTC), when it leaves the receiver, its state, and the RTKLIB line."""

    rover: str
    epoch_unix_s: float
    emit_unix_s: float
    state: FixState
    solution: LlhSolution
    error_ned_m: tuple[float, float, float]  # solution minus truth, NED (for tests and diagnostics)

    def line(self) -> str:
        return format_llh(self.solution)


class GnssReceiver:
    """The receiver of one rover. Call :meth:`epoch` once per GNSS epoch, in time order."""

    def __init__(self, rover: str, config: GnssConfig | None = None, seed: int = 0) -> None:
        self.rover = rover
        self.config = config or GnssConfig()
        self._rng = np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(rover.encode())])
        # per-axis state in plain floats (tiny numpy arrays cost more than their arithmetic; same values)
        self._bias: dict[str, tuple[float, float, float]] = {s: (0.0, 0.0, 0.0) for s in QUALITY}
        for s, err in self.config.errors.items():  # start the biases in their stationary distribution
            z0, z1, z2 = self._rng.normal(0.0, 1.0, 3).tolist()
            h = err.bias_sigma_m
            self._bias[s] = (z0 * h, z1 * h, z2 * (h * err.vertical_factor))
        self._last_t: float | None = None
        self._t0: float | None = None
        self._loss_until = -math.inf
        self._num_sats = float(self.config.num_sats_mean)
        self._sd_scale = 1.0
        self._rho = (0.0, 0.0, 0.0)
        self.epochs = 0
        self.state: FixState = "none"

    def set_config(self, config: GnssConfig) -> None:
        """New configuration from the next epoch; a new fix_mode (scenario) starts its timeline then."""
        if config.fix_mode != self.config.fix_mode:
            self._t0 = None
            self._loss_until = -math.inf
        self.config = config

    def set_fix_mode(self, mode: FixMode) -> None:
        self.set_config(replace(self.config, fix_mode=mode))

    def period_s(self) -> float:
        return 1.0 / self.config.rate_hz

    def next_epoch_after(self, unix_s: float) -> float:
        """The first epoch time (UNIX) strictly after ``unix_s``, aligned to the period in GPST."""
        week, tow = unix_to_gpst(unix_s)
        p = self.period_s()
        k = math.floor(tow / p + 1e-3) + 1  # tolerance: UNIX floats near 1.7e9 s carry ~0.2 us of rounding
        return unix_s + (k * p - tow)

    # ------------------------------------------------------------------ fix state
    def _state_at(self, t: float, dt: float) -> FixState:
        cfg = self.config
        if cfg.fix_mode in ("fix", "float", "single", "none"):
            return cfg.fix_mode
        assert self._t0 is not None
        since = t - self._t0
        if cfg.fix_mode == "degrading":
            return "fix" if since < cfg.degrade_after_s else "float" if since < 2 * cfg.degrade_after_s else "single"
        if cfg.fix_mode == "dropout":
            k = math.floor(since / cfg.dropout_period_s)
            in_outage = k >= 1 and since - k * cfg.dropout_period_s < cfg.dropout_length_s
            return "none" if in_outage else "fix"
        if since < cfg.single_duration_s:
            return "single"
        if since < cfg.time_to_fix_s:
            return "float"
        if t < self._loss_until:
            return "float"
        if cfg.fix_loss_per_hour > 0.0 and self._rng.random() < cfg.fix_loss_per_hour / 3600.0 * dt:
            self._loss_until = t + self._rng.exponential(cfg.fix_loss_duration_s)
            return "float"
        return "fix"

    # ------------------------------------------------------------------ one epoch
    def epoch(self, epoch_unix_s: float, truth_ned: tuple[float, float, float, float, float, float],
              frame: NedFrame) -> GnssEpoch | None:
        """The solution at ``epoch_unix_s`` for the antenna at ``truth_ned`` = (n, e, d, vn, ve, vd), NED about
        the frame's origin. None when there is no solution (state "none")."""
        cfg = self.config
        if self._t0 is None:
            self._t0 = epoch_unix_s
        dt = self.period_s() if self._last_t is None else max(epoch_unix_s - self._last_t, 0.0)
        self._last_t = epoch_unix_s
        rng = self._rng
        # the epoch's normal draws up to the fix state in one call: the very values (and stream position) of one
        # call per use (3 per bias state, the covariance scale, 3 correlations, the satellite count)
        errors = cfg.errors
        zs = rng.normal(0.0, 1.0, 3 * len(errors) + 5).tolist()
        # bias processes (exact discretisation of the Gauss-Markov process)
        bias = self._bias
        i = 0
        for s, err in errors.items():
            a = math.exp(-dt / err.bias_tau_s)
            q = math.sqrt(max(1.0 - a * a, 0.0))
            z0, z1, z2 = zs[i], zs[i + 1], zs[i + 2]
            i += 3
            h = err.bias_sigma_m
            b0, b1, b2 = bias[s]
            bias[s] = (a * b0 + q * z0 * h, a * b1 + q * z1 * h, a * b2 + q * z2 * (h * err.vertical_factor))
        # slow variations of the reported covariance and satellite count
        self._sd_scale = min(max(self._sd_scale + 0.02 * zs[i] - 0.01 * (self._sd_scale - 1.0), 0.8), 1.25)
        r0, r1, r2 = self._rho
        z0, z1, z2 = zs[i + 1], zs[i + 2], zs[i + 3]
        self._rho = (min(max(r0 * 0.99 + 0.01 * z0, -0.4), 0.4), min(max(r1 * 0.99 + 0.01 * z1, -0.4), 0.4),
                     min(max(r2 * 0.99 + 0.01 * z2, -0.4), 0.4))
        self._num_sats += -0.002 * (self._num_sats - cfg.num_sats_mean) + 0.05 * zs[i + 4]
        state = self._state_at(epoch_unix_s, dt)
        self.state = state
        if state == "none":
            return None
        err = cfg.errors[state]
        vf = err.vertical_factor
        w = err.white_m
        b0, b1, b2 = bias[state]
        z0, z1, z2, z3, z4, z5 = rng.normal(0.0, 1.0, 6).tolist()  # position, then velocity (as two calls)
        perr = (b0 + z0 * w, b1 + z1 * w, b2 + z2 * (w * vf))
        wv = err.vel_white_mps
        verr = (z3 * wv, z4 * wv, z5 * (wv * vf))
        n, e, d, vn, ve, vd = truth_ned
        lat, lon, h = frame.ned_to_llh(n + perr[0], e + perr[1], d + perr[2])
        k = self._sd_scale
        sg = err.sigma_m
        sd = (sg * k, sg * k, (sg * vf) * k)  # north, east, down (= up)
        sdv = (wv * k * 1.3, wv * k * 1.3, (wv * vf) * k * 1.3)
        r = self._rho
        ns = int(round(self._num_sats)) - (4 if state == "single" else 0)
        ns = max(ns, 5 if state != "single" else 4)
        # Generator.uniform(lo, hi) is lo + (hi - lo) * random(), the same draw, without its argument handling
        ratio = 0.0 if err.ratio_hi <= 0.0 else err.ratio_lo + (err.ratio_hi - err.ratio_lo) * rng.random()
        week, tow = unix_to_gpst(epoch_unix_s)
        base_period = 1.0 / cfg.base_rate_hz
        # age: time since the last base epoch that had arrived by this rover epoch
        base_t = math.floor((epoch_unix_s - cfg.base_latency_s) / base_period + 1e-9) * base_period
        age = epoch_unix_s - base_t if state != "single" else 0.0
        sol = LlhSolution(
            week=week, tow_s=round(tow, 6), lat_deg=lat, lon_deg=lon, height_m=h,
            quality=QUALITY[state], num_sats=ns,
            sdn_m=sd[0], sde_m=sd[1], sdu_m=sd[2],
            sdne_m=signed_sqrt(r[0] * sd[0] * sd[1]), sdeu_m=signed_sqrt(r[1] * sd[1] * sd[2]),
            sdun_m=signed_sqrt(r[2] * sd[2] * sd[0]),
            age_s=age, ratio=ratio,
            vn_mps=vn + verr[0], ve_mps=ve + verr[1], vu_mps=-(vd + verr[2]),
            sdvn_mps=sdv[0], sdve_mps=sdv[1], sdvu_mps=sdv[2],
            sdvne_mps=signed_sqrt(r[0] * sdv[0] * sdv[1]), sdveu_mps=signed_sqrt(r[1] * sdv[1] * sdv[2]),
            sdvun_mps=signed_sqrt(r[2] * sdv[2] * sdv[0]),
        )
        self.epochs += 1
        return GnssEpoch(rover=self.rover, epoch_unix_s=epoch_unix_s, emit_unix_s=epoch_unix_s + cfg.latency_s,
                         state=state, solution=sol, error_ned_m=perr)
