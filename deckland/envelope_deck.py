"""Deck-motion statistics of a sea state and the relative wind of a SHOL sweep (pure; off the airborne path).

Deck motion: a record of the simulator's own ship and wave model (``services/sim/ship.py`` and ``waves.py``, seeded
exactly as :class:`~deckland.services.sim.world.World` seeds them, so the record is the sea a landing with that seed
flies in), sampled at 10 Hz for 10 minutes, against the STANAG 4154 limits (heave velocity 1.0 m/s, roll 2.5 deg and
pitch 1.5 deg RMS) and with the 10-minute peak-to-peak heave (CAP 437's heave measure).

Relative wind: SHOL charts give the wind over the deck (the air's velocity relative to the moving ship: speed and the
direction it blows from, clockwise from the bow). With the ship at ``speed`` on ``heading``, the true wind that gives a
wind over deck W from bow bearing theta is ``v_air = -W u(heading + theta) + speed u(heading)`` (u: the NED unit vector
of a compass direction).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

#: STANAG 4154 deck-motion limits used for the SHOL cells
HEAVE_RATE_RMS_LIMIT_MPS = 1.0
ROLL_RMS_LIMIT_DEG = 2.5
PITCH_RMS_LIMIT_DEG = 1.5


@dataclass
class DeckMotion:
    sea_state: int
    seed: int
    duration_s: float
    heave_rate_rms_mps: float
    heave_rate_max_mps: float
    roll_rms_deg: float
    pitch_rms_deg: float
    heave_peak_to_peak_m: float  # max - min of the heave over the record (10 min: CAP 437)
    within_stanag_4154: bool

    def to_dict(self) -> dict:
        return asdict(self)


def deck_record(sim_params: Any, seed: int, *, duration_s: float = 600.0, rate_hz: float = 10.0) -> np.ndarray:
    """Rows (t, heave up m, heave rate up m/s, roll rad, pitch rad) of the deck of ``sim_params`` (a
    :class:`SimParams`: sea state, ship, route, waves) with the World's seeding for ``seed``."""
    from deckland.services.sim.ship import Ship
    from deckland.services.sim.waves import Sea

    p = sim_params
    r_sea, _r_wind, r_ship, _spare = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))
    ship = Ship(r_ship, p.ship_start_north_m, p.ship_start_east_m, p.ship_heading_deg, p.ship_speed_mps, p.route,
                p.turn_period_s, p.turn_angle_deg, p.turn_rate_deg_s)
    sea = Sea(r_sea, p.sea_state, p.wave_components, p.wave_from_deg, p.ship_heave_period_s, p.ship_heave_damping,
              p.ship_roll_period_s, p.ship_pitch_period_s, p.ship_roll_pitch_damping, p.ship_length_m, p.ship_beam_m)
    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz)) + 1
    rec = np.empty((n, 5))
    for i in range(n):
        t = i * dt
        heave, heave_rate, roll, pitch, _, _ = sea.deck(t, ship.north_m, ship.east_m, ship.heading_rad, ship.vn_mps,
                                                        ship.ve_mps)
        rec[i] = t, heave, heave_rate, roll, pitch
        ship.step(dt)
    return rec


def deck_motion(sim_params: Any, seed: int, *, duration_s: float = 600.0, rate_hz: float = 10.0) -> DeckMotion:
    """Deck-motion statistics of a :func:`deck_record` (10 minutes at 10 Hz by default)."""
    p = sim_params
    _t, heave, hr, roll, pitch = deck_record(p, seed, duration_s=duration_s, rate_hz=rate_hz).T
    hr_rms = float(np.sqrt(np.mean(hr ** 2)))
    roll_rms = math.degrees(float(np.sqrt(np.mean(roll ** 2))))
    pitch_rms = math.degrees(float(np.sqrt(np.mean(pitch ** 2))))
    return DeckMotion(sea_state=int(p.sea_state), seed=int(seed), duration_s=float(duration_s),
                      heave_rate_rms_mps=hr_rms, heave_rate_max_mps=float(np.max(np.abs(hr))),
                      roll_rms_deg=roll_rms, pitch_rms_deg=pitch_rms,
                      heave_peak_to_peak_m=float(np.max(heave) - np.min(heave)),
                      within_stanag_4154=(hr_rms <= HEAVE_RATE_RMS_LIMIT_MPS and roll_rms <= ROLL_RMS_LIMIT_DEG
                                          and pitch_rms <= PITCH_RMS_LIMIT_DEG))


def _unit(compass_deg: float) -> tuple[float, float]:
    a = math.radians(compass_deg)
    return math.cos(a), math.sin(a)


def true_wind(rel_from_deg: float, wind_over_deck_mps: float, heading_deg: float, ship_speed_mps: float
              ) -> tuple[float, float]:
    """(speed m/s, compass direction it blows FROM, deg) of the true wind that gives a wind over the deck of
    ``wind_over_deck_mps`` from ``rel_from_deg`` (clockwise from the bow) on a ship at ``ship_speed_mps`` on
    ``heading_deg``. No true wind (speed < 1e-9) is returned as (0, heading + 180)."""
    un, ue = _unit(heading_deg + rel_from_deg)
    hn, he = _unit(heading_deg)
    vn = -wind_over_deck_mps * un + ship_speed_mps * hn
    ve = -wind_over_deck_mps * ue + ship_speed_mps * he
    speed = math.hypot(vn, ve)
    if speed < 1e-9:
        return 0.0, (heading_deg + 180.0) % 360.0
    return speed, math.degrees(math.atan2(-ve, -vn)) % 360.0


def relative_wind(air_vn: float, air_ve: float, ship_vn: float, ship_ve: float, heading_deg: float
                  ) -> tuple[float, float]:
    """(speed, direction FROM relative to the bow, clockwise, deg) of the wind over the deck: the air's velocity
    (NED) relative to the ship's."""
    rn, re = air_vn - ship_vn, air_ve - ship_ve
    speed = math.hypot(rn, re)
    if speed < 1e-9:
        return 0.0, 0.0
    return speed, (math.degrees(math.atan2(-re, -rn)) - heading_deg) % 360.0
