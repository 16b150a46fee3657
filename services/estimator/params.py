"""Parameters of the platform (deck) estimator. Frames: NED about the RTK origin."""

from __future__ import annotations

from typing import Annotated, Literal

from deckland.shared.params import Bool, Choice, Float, Int, Params


class EstimatorParams(Params, kw_only=True):
    """Kalman filter (horizontal constant velocity; vertical mean + heave oscillator) and the thesis's wave filter."""

    rate_hz: Annotated[float, Float("Hz", 20.0, 100.0, "DeckState publish rate (read at start)")] = 25.0
    stale_after_s: Annotated[float, Float("s", 0.05, 10.0, "DeckState.valid is false when the last solution is older than this "
                                          "(2-10 epochs of a 5-10 Hz rtkrcv stream)")] = 1.0
    min_fix: Annotated[Literal["fix", "float"], Choice("Worst RTK fix for which DeckState.valid may be true")] = "fix"
    filter_time_constant_s: Annotated[float, Float(
                         "s", 0.1, 30.0, "Time constant T of the thesis's wave filter 1/(T s + 1) on the deck height "
                         "(the thesis's 2.63 s: cutoff 0.38 rad/s, passing half of a 9 s heave; 8 s passes a sixth, so "
                         "that the fsm's hold over a rough deck (mean_hold) barely moves with the heave)")] = 8.0
    q_horizontal_m2ps3: Annotated[float, Float(
                         "m^2/s^3", 1e-5, 100.0, "Horizontal white-acceleration noise density of the constant-velocity model "
                         "(covers the ship's turns and surge/sway)")] = 0.2
    q_mean_down_m2ps: Annotated[float, Float("m^2/s", 1e-8, 1.0,
                                             "Random-walk noise density of the mean deck height")] = 1e-4
    heave_damping: Annotated[float, Float("1", 0.01, 0.9,
                                          "Damping ratio of the heave oscillator model")] = 0.05
    heave_period_init_s: Annotated[float, Float("s", 1.0, 60.0,
                                                "Heave period assumed until zero crossings measure it")] = 8.0
    heave_period_min_s: Annotated[float, Float("s", 0.5, 60.0,
                                               "Shortest heave period the online estimate may take")] = 2.0
    heave_period_max_s: Annotated[float, Float("s", 1.0, 120.0,
                                               "Longest heave period the online estimate may take")] = 25.0
    heave_period_gain: Annotated[float, Float("1", 0.01, 1.0,
                                              "Smoothing gain of the zero-crossing period estimate per half period")] = 0.15
    heave_hysteresis_m: Annotated[float, Float("m", 0.0, 2.0,
                                               "Heave must leave +-this band between two zero crossings")] = 0.03
    heave_q_scale: Annotated[float, Float("1", 0.01, 1000.0, "Multiplier of the heave oscillator's process noise (model mismatch: "
                                          "irregular seas are not one sinusoid)")] = 2.0
    heave_hysteresis_sigmas: Annotated[float, Float("1", 0.0, 3.0, "Zero-crossing band in running heave sigmas (the band is the larger "
                                                    "of this and heave_hysteresis_m)")] = 0.25
    heave_sigma_tau_s: Annotated[float, Float("s", 1.0, 1000.0,
                                              "Time constant of the running heave standard deviation")] = 60.0
    heave_sigma_floor_m: Annotated[float, Float("m", 0.001, 5.0,
                                                "Lower bound of the heave sigma used to size the process noise")] = 0.05
    gate_sigma: Annotated[float, Float("1", 2.0, 100.0,
                                       "Innovation gate, in innovation standard deviations")] = 6.0
    gate_min_m: Annotated[float, Float("m", 0.0, 100.0, "Innovations below this are never gated")] = 0.5
    gate_reset_count: Annotated[int, Int("1", 1, 1000,
                                         "After this many consecutive gated solutions, re-initialise on the data")] = 10
    reinit_after_s: Annotated[float, Float("s", 0.5, 600.0,
                                           "Re-initialise (no gating) after a gap in the data this long")] = 5.0
    sd_floor_m: Annotated[float, Float("m", 0.001, 10.0,
                                       "Lower bound of the measurement standard deviation of position")] = 0.01
    sd_vel_floor_mps: Annotated[float, Float("m/s", 0.001, 10.0,
                                             "Lower bound of the measurement standard deviation of velocity")] = 0.03
    use_rtk_velocity: Annotated[bool, Bool("Use the solution's velocity (when it has one) as a measurement")] = True
    max_predict_s: Annotated[float, Float("s", 0.0, 10.0,
                                          "Longest latency compensation (prediction from the last epoch to now)")] = 1.0
    heading_min_speed_mps: Annotated[float, Float("m/s", 0.0, 10.0,
                                                  "Below this speed the heading is held at its last value")] = 0.3
    # ---------------------------------------------------------------- heave forecast (forecast_down_m)
    forecast_model: Annotated[Literal["oscillator", "ar"], Choice(
        "Deck forecast: the heave oscillator's free response, or an autoregressive model fitted online to the "
        "measured heave (forecast.py; the oscillator until its first fit)")] = "ar"
    ar_rate_hz: Annotated[float, Float("Hz", 0.5, 10.0, "ar: rate of the grid the measured down is resampled on")] = 2.0
    ar_order: Annotated[int, Int("1", 2, 60, "ar: model order (samples of the grid it looks back)")] = 16
    ar_window_s: Annotated[float, Float("s", 10.0, 600.0, "ar: the model is fitted on the last this much heave")] = 120.0
    ar_min_window_s: Annotated[float, Float("s", 5.0, 600.0, "ar: no fit before this much heave was measured")] = 20.0
    ar_refit_s: Annotated[float, Float("s", 0.1, 60.0, "ar: time between two fits")] = 2.0
    ar_ridge: Annotated[float, Float("1", 0.0, 1.0, "ar: ridge term of the least squares (fraction of the mean "
                                     "diagonal)")] = 1e-3
    ar_blend_s: Annotated[float, Float("s", 0.01, 30.0, "ar: the forecast hands over from the Kalman filter's "
                                       "oscillator (weight exp(-t/this)) to the AR model (the filter knows the "
                                       "present and its rate better, the model the seconds ahead)")] = 1.5
    ar_sigma_scale: Annotated[float, Float("1", 0.1, 10.0, "ar: multiplier of the forecast's standard deviation "
                                           "(forecast_sigma_m)")] = 1.0

    # ---------------------------------------------------------------- local heave kinematics (the next second)
    local_window_s: Annotated[float, Float("s", 0.0, 3.0, "The deck's heave acceleration fitted (least squares, a "
                                           "straight line) to the measured heave rates of this last span; it "
                                           "predicts vd_mps to now and the forecast's first second. The "
                                           "oscillator's acceleration, -w0^2 x heave about the slow mean, has the "
                                           "wrong sign at a trough above the mean in an irregular sea (the "
                                           "push's hard contacts); 0: off (the oscillator's). 0.3: 3-4 rates "
                                           "of a 10 Hz stream (0.5 and 0.8 closed faster in the lockstep "
                                           "sweeps, README)")] = 0.3
    local_blend_s: Annotated[float, Float("s", 0.01, 10.0, "local_window_s: the forecast hands over from the local "
                                          "constant-acceleration motion to the models (weight exp(-t/this))")] = 0.5

    def __post_init__(self) -> None:
        if self.heave_period_min_s >= self.heave_period_max_s:
            raise ValueError("heave_period_min_s must be below heave_period_max_s")
        if not self.heave_period_min_s <= self.heave_period_init_s <= self.heave_period_max_s:
            raise ValueError("heave_period_init_s must lie in [heave_period_min_s, heave_period_max_s]")
        if self.ar_min_window_s > self.ar_window_s:
            raise ValueError("ar_min_window_s must not exceed ar_window_s")
