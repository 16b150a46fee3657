"""Land-permission policies: pure classes with ``step(deck, now) -> bool``, selected by ``FsmParams.permission_policy``.

Both read only :class:`~deckland.shared.messages.DeckState` (NED, down positive) and the time ``now`` (the same clock
as ``deck.sample_time_s`` on the airborne computer). Neither does I/O or reads a clock.

- :class:`ThesisPermission` ("thesis", sec 5.4.2 / Appendix C of the 2019 thesis, reproduced faithfully): the deck
  height is sampled every ``thesis_sample_period_s`` (1 s); each sample must be lower than the previous one +
  ``thesis_max_rise_m`` (0.2 m). After ``thesis_samples`` (4) samples in a row pass, permission is given and stays
  given while the following samples keep passing; one failing sample removes it and the count restarts with that
  sample as the new first one. Consequences (the thesis's defects (c)): it needs 3 s of non-rising deck to permit,
  and it reacts up to one sample period late to a deck that starts to surge.
- :class:`PredictivePermission` ("predictive", deckland's): simulates the final push over ``DeckState.forecast_down_m``.
  The vehicle starts ``small_cylinder_bottom_m`` above the predicted deck ``decision_latency_s`` from now and descends
  at ``touchdown_descent_mps`` plus ``deck_tracking_fraction`` of the deck's vertical velocity (capped at
  ``vehicle_max_descent_mps``). Permission when contact is predicted inside the forecast, the deck's upward velocity
  stays below ``max_deck_rise_mps`` from the start of the push to ``contact_margin_s`` after contact (below
  ``max_contact_rise_mps`` over its last ``contact_rise_window_s``: the vehicle follows a rising deck, the contact
  comes while it is nearly still), and the
  predicted closing speed at contact is below ``max_closing_speed_mps`` ("the maximum safe upward platform velocity
  at touchdown", the thesis's future work).
  With ``vehicle_response_model`` (default) the push is simulated as the controller and the autopilot fly it: from the
  vehicle's measured height and vertical velocity, the command = the deck's heave rate ``push_heave_lead_s`` ahead +
  the push rate (:func:`touchdown_rate_mps`), followed ``vehicle_delay_s`` late through a first-order lag
  ``vehicle_lag_s`` limited to ``vehicle_max_accel_mps2`` (ArduCopter-like). The vehicle follows the deck during the
  push, so the deck-rise limit applies around the predicted contact (+-``contact_margin_s``); the predicted closing
  speed gets a margin growing with the time to contact (``forecast_error_growth_1ps`` x horizon x the deck's
  heave-rate sigma: the forecast's error grows with its horizon), and the contact must come within
  ``max_contact_in_s`` and inside the forecast (a calm deck is taken as still after the forecast's end).
  With ``quiescent_window`` (:func:`quiescent_window`) the push must also fall into a predicted quiescent period: from
  its start to ``contact_margin_s`` after the contact the deck's heave rate stays within
  ``quiescent_max_heave_rate_mps`` (STANAG 4154: 1.0 m/s) and its acceleration within
  ``quiescent_max_heave_accel_mps2`` (what the vehicle can follow), each widened by the forecast's uncertainty band
  (``forecast_sigma_m`` x the heave's angular frequency x ``quiescent_sigma_gain``). The FSM asks the same question
  again during TOUCHDOWN (:meth:`PredictivePermission.window_open`) and goes around when the window closes.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

from deckland.shared.flare import push_time_s
from deckland.shared.messages import DeckState

from .params import FsmParams

# One-entry memos of the forecast's statistics, by the deck state's (and its forecast list's) identity: the FSM asks
# for them several times a tick at 50 Hz, of a deck state the estimator sends at 25 Hz. Messages are never changed
# after they are built, and the memo holds the object itself, so an identity cannot be reused by another.
_SIGMA_LAST: list[Any] = []  # [deck, sigma]
_OMEGA_LAST: list[Any] = []  # [forecast list, step s, omega]


def deck_heave_sigma_m(deck: DeckState | None) -> float | None:
    """How much the deck heaves: the larger of the estimator's running heave sigma and the standard deviation of its
    forecast (which follows a change of sea at once). None without a deck."""
    if deck is None:
        return None
    last = _SIGMA_LAST
    if last and last[0] is deck:
        return float(last[1])
    fc = deck.forecast_down_m
    sd = 0.0
    if len(fc) >= 2:
        m = sum(fc) / len(fc)
        sd = math.sqrt(sum([(x - m) ** 2 for x in fc]) / len(fc))
    sigma: float = max(deck.heave_sigma_m, sd)
    _SIGMA_LAST[:] = [deck, sigma]
    return sigma


def touchdown_rate_mps(params: FsmParams, deck: DeckState | None) -> float:
    """The TOUCHDOWN push's descent rate relative to the deck for the deck's heave (:func:`deck_heave_sigma_m`):
    gentle on a calm deck (``touchdown_descent_calm_mps``, never above ``touchdown_descent_mps``), fast on a rough
    one (``touchdown_descent_mps``: a short push that the forecast can time), linear in between; no deck: the rough
    rate."""
    rough: float = params.touchdown_descent_mps
    calm: float = min(params.touchdown_descent_calm_mps, rough)
    sigma = deck_heave_sigma_m(deck)
    lo: float = params.calm_heave_sigma_m
    hi: float = params.rough_heave_sigma_m
    if sigma is None or sigma >= hi:
        return rough
    if sigma <= lo:
        return calm
    return calm + (rough - calm) * (sigma - lo) / (hi - lo)


def forecast_omega_radps(fc: list[float], dt: float) -> float:
    """The forecast's angular frequency, rms acceleration / rms rate (0.3..3 rad/s; 0.8 for a flat forecast)."""
    last = _OMEGA_LAST
    if last and last[0] is fc and last[1] == dt:
        return float(last[2])
    n = len(fc) - 1
    if n < 2 or dt <= 0.0:
        return 0.8
    slopes = [(fc[k + 1] - fc[k]) / dt for k in range(n)]
    rms_rate = math.sqrt(sum([v * v for v in slopes]) / n)
    rms_acc = math.sqrt(sum([((slopes[k + 1] - slopes[k]) / dt) ** 2 for k in range(n - 1)]) / (n - 1))
    w = 0.8 if rms_rate < 1e-6 else min(max(rms_acc / rms_rate, 0.3), 3.0)
    _OMEGA_LAST[:] = [fc, dt, w]
    return w


def quiescent_window(params: FsmParams, deck: DeckState, t0_s: float, t1_s: float,
                     tolerance: float = 1.0, max_rate_mps: float | None = None) -> tuple[bool, str]:
    """Is ``[t0_s, t1_s]`` (seconds after ``deck.sample_time_s``) a quiescent period of the forecast: the deck's
    |heave rate| + band <= ``quiescent_max_heave_rate_mps`` and |heave acceleration| + band * omega <=
    ``quiescent_max_heave_accel_mps2`` throughout (band = ``forecast_sigma_m`` x omega x ``quiescent_sigma_gain``,
    omega: :func:`forecast_omega_radps`), each limit times ``tolerance``; ``max_rate_mps`` in place of the heave-rate
    limit (the push from the mean hold has its own). Checked up to the forecast's end (a longer push is checked as
    far as it is forecast)."""
    fc, dt, sg = deck.forecast_down_m, deck.forecast_step_s, deck.forecast_sigma_m
    n_seg = len(fc) - 1
    if n_seg < 1 or dt <= 0.0:
        return False, "no deck forecast"
    t1_s = min(t1_s, n_seg * dt)  # what the forecast shows (a gentle push may outlast it)
    w = forecast_omega_radps(fc, dt)
    g = params.quiescent_sigma_gain
    k0 = max(int(t0_s / dt), 0)
    k1 = min(int(math.ceil(t1_s / dt)), n_seg)
    max_rate = max_acc = 0.0
    prev: float | None = None
    for k in range(k0, max(k1, k0 + 1)):
        vd = (fc[k + 1] - fc[k]) / dt
        band = g * w * (sg[k + 1] if k + 1 < len(sg) else 0.0)
        max_rate = max(max_rate, abs(vd) + band)
        if prev is not None:
            max_acc = max(max_acc, abs(vd - prev) / dt + band * w)
        prev = vd
    lim_rate = (params.quiescent_max_heave_rate_mps if max_rate_mps is None else max_rate_mps) * tolerance
    # the deck's acceleration the vehicle cannot follow is not quiet, whatever the limit says
    lim_acc = min(params.quiescent_max_heave_accel_mps2, params.vehicle_max_accel_mps2) * tolerance
    if max_rate > lim_rate:
        return False, f"no quiescent window: heave rate up to {max_rate:.2f} m/s > {lim_rate:.2f}"
    if max_acc > lim_acc:
        return False, f"no quiescent window: heave acceleration up to {max_acc:.2f} m/s^2 > {lim_acc:.2f}"
    return True, f"quiescent: heave rate <= {max_rate:.2f} m/s, acceleration <= {max_acc:.2f} m/s^2"


class PermissionPolicy(Protocol):
    name: str
    detail: str

    def reset(self) -> None: ...

    def step(self, deck: DeckState | None, now: float) -> bool: ...

    def set_params(self, params: FsmParams) -> None: ...


class ThesisPermission:
    """The thesis's four-sample permission algorithm (see module docstring)."""

    name = "thesis"

    def __init__(self, params: FsmParams) -> None:
        self.p = params
        self.detail = ""
        self.reset()

    def set_params(self, params: FsmParams) -> None:
        self.p = params

    def reset(self) -> None:
        self._last_sample_s: float | None = None
        self._last_height_m = 0.0
        self._passes = 0  # consecutive passing comparisons since the current first sample
        self._permission = False
        self.detail = "no sample yet"

    def step(self, deck: DeckState | None, now: float) -> bool:
        if deck is None or not deck.valid:
            if self._last_sample_s is not None:
                self.reset()
            self.detail = "no valid deck estimate"
            return False
        height_m = -deck.down_m  # deck height, up positive (raw Kalman estimate, as the thesis used)
        if self._last_sample_s is None:
            self._last_sample_s, self._last_height_m, self._passes = now, height_m, 0
            self._permission = False
            self.detail = "first sample taken"
            return False
        if now - self._last_sample_s < self.p.thesis_sample_period_s - 1e-9:
            return self._permission  # between samples: hold the last decision (the 1 s reaction lag)
        rise_m = height_m - self._last_height_m
        self._last_sample_s, self._last_height_m = now, height_m
        if rise_m < self.p.thesis_max_rise_m:
            self._passes += 1
            if self._passes >= self.p.thesis_samples - 1:
                self._permission = True
            self.detail = f"sample passed ({self._passes}/{self.p.thesis_samples - 1}), rise {rise_m:+.2f} m"
        else:
            # restart: this sample becomes the new first sample
            self._passes = 0
            self._permission = False
            self.detail = f"deck rose {rise_m:.2f} m >= {self.p.thesis_max_rise_m:.2f} m: restart"
        return self._permission


class PredictivePermission:
    """Permission from the deck forecast (see module docstring)."""

    name = "predictive"

    def __init__(self, params: FsmParams) -> None:
        self.p = params
        self.detail = ""
        self._deck: DeckState | None = None
        #: last evaluation: predicted contact time after now (s), closing speed (m/s), max deck rise (m/s)
        self.contact_in_s: float | None = None
        self.closing_mps: float | None = None
        self.max_rise_mps: float | None = None

    def set_params(self, params: FsmParams) -> None:
        self.p = params

    def reset(self) -> None:
        self.detail = ""
        self.contact_in_s = self.closing_mps = self.max_rise_mps = None

    def window_open(self, deck: DeckState | None, now: float, height_m: float, rate_mps: float) -> tuple[bool, str]:
        """During the push: is the rest of it (``height_m`` above the deck at ``rate_mps`` relative to it, plus
        ``contact_margin_s``) still a quiescent window of the newest forecast (:func:`quiescent_window`)?"""
        if deck is None or not deck.valid:
            return False, "no valid deck estimate"
        t0 = max(0.0, now - deck.sample_time_s)
        p = self.p
        t1 = t0 + push_time_s(height_m, max(rate_mps, 1e-3), p.push_flare_height_m, p.push_flare_rate_mps) \
            + p.contact_margin_s
        return quiescent_window(self.p, deck, t0, t1, self.p.touchdown_window_tolerance)

    def mean_push(self, deck: DeckState | None, now: float, height_m: float, vehicle_vd_mps: float,
                  started: bool, tolerance: float = 1.0) -> tuple[bool, str]:
        """The push from a hold over the filtered deck (``mean_push_rate_mps``): the vehicle descends at that fixed
        earth-frame rate (reached at ``vehicle_max_accel_mps2`` from ``vehicle_vd_mps``, after ``decision_latency_s``
        unless ``started``), not following the heave, until the forecast deck comes within
        ``mean_push_sync_height_m``; from there it follows the deck, closing at ``mean_push_closing_mps``. Permitted
        when that moment is inside the forecast and within ``max_contact_in_s`` and the rest of the push, to
        ``contact_margin_s`` after the contact, is a quiescent window (:func:`quiescent_window`, limits times
        ``tolerance``): in a heaving sea, a contact near a crest. With ``mean_push_sync_height_m`` 0 the fixed-rate
        descent goes on to the contact, whose closing speed (rate plus the deck's rise, plus the forecast band
        ``forecast_sigma_m`` x omega x ``quiescent_sigma_gain``) must stay within ``max_closing_speed_mps`` x
        ``tolerance``. Sets ``contact_in_s`` and ``closing_mps``."""
        p = self.p
        self.contact_in_s = self.closing_mps = None
        if deck is None or not deck.valid:
            return False, "no valid deck estimate"
        fc, dt, sg = deck.forecast_down_m, deck.forecast_step_s, deck.forecast_sigma_m
        n_seg = len(fc) - 1
        if n_seg < 2 or dt <= 0.0:
            return False, "no deck forecast"
        t0 = max(0.0, now - deck.sample_time_s)
        if t0 > p.max_forecast_latency_s:
            return False, f"forecast {t0:.2f} s old"
        rate, sync = p.mean_push_rate_mps, p.mean_push_sync_height_m
        t_push = t0 if started else t0 + p.decision_latency_s
        veh = deck.down_m - height_m  # the vehicle's down now (the forecast starts at deck.down_m)
        v = vehicle_vd_mps
        h = 0.05
        t = t0
        t_end = min(n_seg * dt, t0 + p.max_contact_in_s)
        while t < t_end:
            k = min(int(t / dt), n_seg - 1)
            deck_vd = (fc[k + 1] - fc[k]) / dt
            deck_down = fc[k] + deck_vd * (t - k * dt)
            if veh >= deck_down - sync:
                if sync > 0.0:
                    close = max(p.mean_push_closing_mps, 0.05)
                    t_c = t + push_time_s(sync, close, p.push_flare_height_m, p.push_flare_rate_mps)
                    self.contact_in_s, self.closing_mps = t_c - t0, close
                    ok, why = quiescent_window(p, deck, t, t_c + p.contact_margin_s, tolerance,
                                               p.mean_push_max_heave_rate_mps)
                    return ok, f"push at {rate:.2f} m/s, within {sync:.1f} m in {t - t0:.1f} s: {why}"
                band = p.quiescent_sigma_gain * forecast_omega_radps(fc, dt) * (sg[k + 1] if k + 1 < len(sg) else 0.0)
                closing = v - deck_vd
                self.contact_in_s, self.closing_mps = t - t0, closing
                lim = p.max_closing_speed_mps * tolerance
                if closing + band > lim:
                    return False, (f"push at {rate:.2f} m/s: contact in {t - t0:.1f} s at {closing:.2f} "
                                   f"(+{band:.2f} band) m/s > {lim:.2f}")
                return True, f"push at {rate:.2f} m/s: contact in {t - t0:.1f} s at {closing:.2f} (+{band:.2f}) m/s"
            target = rate if t >= t_push else vehicle_vd_mps
            dv = max(-p.vehicle_max_accel_mps2 * h, min(p.vehicle_max_accel_mps2 * h, target - v))
            veh += (v + 0.5 * dv) * h
            v += dv
            t += h
        return False, f"push at {rate:.2f} m/s: the deck not within reach in the {t_end - t0:.1f} s forecast"

    def step(self, deck: DeckState | None, now: float, height_m: float | None = None,
             vehicle_vd_mps: float | None = None, hold_m: float | None = None) -> bool:
        """``height_m``/``vehicle_vd_mps``: the vehicle's measured height above the deck and down velocity (NED),
        used by the vehicle response model (``vehicle_response_model``); None: the hold height and the deck's
        velocity times ``deck_tracking_fraction``. ``hold_m``: the FINAL hold height the push starts from (None:
        ``small_cylinder_bottom_m``)."""
        ok = self._step(deck, now, height_m, vehicle_vd_mps, hold_m)
        if ok and self.p.quiescent_window and deck is not None and self.contact_in_s is not None:
            t0 = max(0.0, now - deck.sample_time_s)
            t_push = t0 + self.p.decision_latency_s
            quiet, why = quiescent_window(self.p, deck, t_push, t0 + self.contact_in_s + self.p.contact_margin_s)
            if not quiet:
                self.detail = why
                return False
            self.detail += f"; {why}"
        return ok

    def _step(self, deck: DeckState | None, now: float, height_m: float | None, vehicle_vd_mps: float | None,
              hold_m: float | None) -> bool:
        self.contact_in_s = self.closing_mps = self.max_rise_mps = None
        if deck is None or not deck.valid:
            self.detail = "no valid deck estimate"
            return False
        fc = deck.forecast_down_m
        dt = deck.forecast_step_s
        if len(fc) < 2 or dt <= 0.0:
            self.detail = "no deck forecast"
            return False
        age_s = now - deck.sample_time_s
        if age_s > self.p.max_forecast_latency_s:
            self.detail = f"forecast {age_s:.2f} s old"
            return False
        n_seg = len(fc) - 1
        horizon_s = n_seg * dt
        t = max(0.0, age_s) + self.p.decision_latency_s  # start of the push, seconds after sample_time_s
        if t >= horizon_s:
            self.detail = "forecast too short"
            return False
        rate = touchdown_rate_mps(self.p, deck)
        self._deck = deck
        if self.p.vehicle_response_model:
            return self._step_response(fc, dt, max(0.0, age_s), t, height_m if height_m is not None else hold_m,
                                       vehicle_vd_mps, rate)
        # The forecast is linear between samples: the deck's down velocity is constant on each segment, so is the
        # vehicle's, and the gap (height above the deck) is linear: contact is solved exactly per segment.
        gap = gap0 = self.p.small_cylinder_bottom_m if hold_m is None else hold_m
        k = int(t / dt)
        t_start = t
        max_rise = 0.0
        contact_t: float | None = None
        closing = 0.0
        while k < n_seg:
            vd = (fc[k + 1] - fc[k]) / dt
            max_rise = max(max_rise, -vd)
            veh_vd = min(rate + self.p.deck_tracking_fraction * vd,
                         self.p.vehicle_max_descent_mps)
            seg_end = (k + 1) * dt
            closing = veh_vd - vd  # rate at which the gap shrinks
            if closing > 0 and gap <= closing * (seg_end - t):
                contact_t = t + gap / closing
                break
            gap -= closing * (seg_end - t)
            t = seg_end
            k += 1
        if contact_t is None:
            sigma = deck_heave_sigma_m(deck)
            if sigma is not None and sigma <= self.p.calm_heave_sigma_m and rate > 0.0:
                # a calm deck is taken as still after the forecast's end: a gentle push may outlast the forecast
                # (up to max_contact_in_s)
                if t + gap / rate - max(0.0, age_s) <= self.p.max_contact_in_s:
                    closing = rate
                    contact_t = t + gap / closing
        if contact_t is None:
            self.max_rise_mps = max_rise
            self.detail = f"no contact predicted within the {horizon_s:.1f} s forecast"
            return False
        # the flare's last metre is slower than the push's rate: the contact comes that much later
        contact_t += (push_time_s(gap0, rate, self.p.push_flare_height_m, self.p.push_flare_rate_mps)
                      - gap0 / rate) if rate > 0.0 else 0.0
        # keep checking the deck's rise a little after the predicted contact (timing error)
        k_end = min(n_seg, int((contact_t + self.p.contact_margin_s) / dt) + 1)
        for j in range(k + 1, k_end):
            max_rise = max(max_rise, -(fc[j + 1] - fc[j]) / dt)
        self.contact_in_s = contact_t - max(0.0, age_s)
        self.closing_mps = closing
        self.max_rise_mps = max_rise
        if max_rise > self.p.max_deck_rise_mps:
            self.detail = f"deck predicted to rise at {max_rise:.2f} m/s > {self.p.max_deck_rise_mps:.2f}"
            return False
        # the vehicle follows a rising deck during the push, but not quite at the contact: the contact itself must
        # come while the deck is (nearly) still
        win = self.p.contact_rise_window_s
        if win > 0.0:
            rise_end = 0.0
            for j in range(max(int((contact_t - win) / dt), int(t_start / dt)), max(k_end, k + 1)):
                if j < n_seg:
                    rise_end = max(rise_end, -(fc[j + 1] - fc[j]) / dt)
            if rise_end > self.p.max_contact_rise_mps:
                self.detail = (f"deck predicted to rise at {rise_end:.2f} m/s within {win:g} s of the contact > "
                               f"{self.p.max_contact_rise_mps:.2f}")
                return False
        if closing > self.p.max_closing_speed_mps:
            self.detail = f"predicted closing speed {closing:.2f} m/s > {self.p.max_closing_speed_mps:.2f}"
            return False
        self.detail = f"contact in {self.contact_in_s:.1f} s at {closing:.2f} m/s, deck rise <= {max_rise:.2f} m/s"
        return True

    def _step_response(self, fc: list[float], dt: float, t0: float, t_push: float, height_m: float | None,
                       vehicle_vd_mps: float | None, rate_mps: float) -> bool:
        """The push simulated with the vehicle's vertical response: the controller commands the deck's heave rate
        ``push_heave_lead_s`` ahead plus ``touchdown_descent_mps`` (from ``t_push``; before it, the heave rate only),
        the vehicle follows ``vehicle_delay_s`` late through a first-order lag ``vehicle_lag_s`` limited to
        ``vehicle_max_accel_mps2``. Times are seconds after the forecast's ``sample_time_s``; ``t0`` = now."""
        p = self.p
        n_seg = len(fc) - 1
        horizon_s = n_seg * dt
        slopes = [(fc[k + 1] - fc[k]) / dt for k in range(n_seg)]

        # a calm deck (heave sigma within calm_heave_sigma_m) is taken as still after the forecast's end, so that a
        # gentle push longer than the forecast can be permitted; a heaving one must touch down inside the forecast
        sigma = deck_heave_sigma_m(self._deck)
        calm = sigma is not None and sigma <= p.calm_heave_sigma_m

        def deck_vd(t: float) -> float:
            k = max(int(t / dt), 0)
            if k >= n_seg:
                return 0.0 if calm else slopes[-1]
            return slopes[k]

        # the deck's heave-rate sigma: the forecast's rms rate, or the heave sigma times the forecast's angular
        # frequency (rms acceleration / rms rate), whichever is larger (a forecast from a quiet moment is small)
        rms_rate = math.sqrt(sum([v * v for v in slopes]) / n_seg)
        rms_acc = math.sqrt(sum([((slopes[k + 1] - slopes[k]) / dt) ** 2 for k in range(n_seg - 1)])
                            / max(n_seg - 1, 1))
        sigma = sigma or 0.0  # deck_heave_sigma_m(self._deck) above
        if rms_rate > 1e-6:
            rms_rate = max(rms_rate, sigma * rms_acc / rms_rate)
        gap = p.small_cylinder_bottom_m if height_m is None else height_m
        v = deck_vd(t0) * p.deck_tracking_fraction if vehicle_vd_mps is None else vehicle_vd_mps
        h = 0.05  # integration step, s
        t = t0
        max_rise = 0.0
        contact_t: float | None = None
        closing = 0.0
        t_end = t0 + p.max_contact_in_s if calm else min(horizon_s, t0 + p.max_contact_in_s)
        # the loop runs ~100 times per FSM tick: parameters in locals, deck_vd inlined (the very same arithmetic)
        delay, lead, vmax = p.vehicle_delay_s, p.push_heave_lead_s, p.vehicle_max_descent_mps
        lag = p.vehicle_lag_s if p.vehicle_lag_s > 0.0 else h
        amax = p.vehicle_max_accel_mps2
        beyond = 0.0 if calm else slopes[-1]  # deck_vd after the forecast's end
        while t < t_end:
            k = int(t / dt)
            vd = beyond if k >= n_seg else slopes[k if k > 0 else 0]
            tc = t - delay  # the command the vehicle is answering now
            k = int((tc + lead) / dt)
            cmd = (beyond if k >= n_seg else slopes[k if k > 0 else 0]) + (rate_mps if tc >= t_push else 0.0)
            if vmax < cmd:
                cmd = vmax
            acc = (cmd - v) / lag
            if acc < -amax:
                acc = -amax
            elif acc > amax:
                acc = amax
            v_next = v + acc * h
            closing = 0.5 * (v + v_next) - vd
            if gap <= closing * h:
                contact_t = t + (gap / closing if closing > 0 else 0.0)
                closing = v + acc * (contact_t - t) - vd
                break
            gap -= closing * h
            v = v_next
            t += h
        if contact_t is None:
            self.max_rise_mps = max_rise
            self.detail = f"no contact predicted within {t_end - t0:.1f} s"
            return False
        # the vehicle follows the deck's heave during the push (the model says how well): what must stay below
        # max_deck_rise_mps is the deck's rise around the contact (timing error), not during the whole push
        t = max(t_push, contact_t - p.contact_margin_s)
        while t < min(horizon_s, contact_t + p.contact_margin_s):
            max_rise = max(max_rise, -deck_vd(t))
            t += h
        self.contact_in_s = contact_t - t0
        margin = p.forecast_error_growth_1ps * self.contact_in_s * rms_rate
        self.closing_mps = closing
        self.max_rise_mps = max_rise
        if max_rise > p.max_deck_rise_mps:
            self.detail = f"deck predicted to rise at {max_rise:.2f} m/s > {p.max_deck_rise_mps:.2f}"
            return False
        if closing + margin > p.max_closing_speed_mps:
            self.detail = (f"predicted closing speed {closing:.2f} (+{margin:.2f} forecast margin) m/s > "
                           f"{p.max_closing_speed_mps:.2f}")
            return False
        self.detail = (f"contact in {self.contact_in_s:.1f} s at {closing:.2f} (+{margin:.2f}) m/s, deck rise <= "
                       f"{max_rise:.2f} m/s")
        return True


def make_policy(params: FsmParams) -> ThesisPermission | PredictivePermission:
    if params.permission_policy == "thesis":
        return ThesisPermission(params)
    return PredictivePermission(params)
