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
  stays below ``max_deck_rise_mps`` from the start of the push to ``contact_margin_s`` after contact, and the
  predicted closing speed at contact is below ``max_closing_speed_mps`` ("the maximum safe upward platform velocity
  at touchdown", the thesis's future work).
"""

from __future__ import annotations

from typing import Protocol

from deckland.shared.messages import DeckState

from .params import FsmParams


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
        #: last evaluation: predicted contact time after now (s), closing speed (m/s), max deck rise (m/s)
        self.contact_in_s: float | None = None
        self.closing_mps: float | None = None
        self.max_rise_mps: float | None = None

    def set_params(self, params: FsmParams) -> None:
        self.p = params

    def reset(self) -> None:
        self.detail = ""
        self.contact_in_s = self.closing_mps = self.max_rise_mps = None

    def step(self, deck: DeckState | None, now: float) -> bool:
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
        # The forecast is linear between samples: the deck's down velocity is constant on each segment, so is the
        # vehicle's, and the gap (height above the deck) is linear: contact is solved exactly per segment.
        gap = self.p.small_cylinder_bottom_m
        k = int(t / dt)
        max_rise = 0.0
        contact_t: float | None = None
        closing = 0.0
        while k < n_seg:
            vd = (fc[k + 1] - fc[k]) / dt
            max_rise = max(max_rise, -vd)
            veh_vd = min(self.p.touchdown_descent_mps + self.p.deck_tracking_fraction * vd,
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
            self.max_rise_mps = max_rise
            self.detail = f"no contact predicted within the {horizon_s:.1f} s forecast"
            return False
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
        if closing > self.p.max_closing_speed_mps:
            self.detail = f"predicted closing speed {closing:.2f} m/s > {self.p.max_closing_speed_mps:.2f}"
            return False
        self.detail = f"contact in {self.contact_in_s:.1f} s at {closing:.2f} m/s, deck rise <= {max_rise:.2f} m/s"
        return True


def make_policy(params: FsmParams) -> ThesisPermission | PredictivePermission:
    if params.permission_policy == "thesis":
        return ThesisPermission(params)
    return PredictivePermission(params)
