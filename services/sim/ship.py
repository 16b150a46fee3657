"""Ship track: straight, or a turning route that changes heading by ``turn_angle_deg`` every ``turn_period_s``.

NED about the origin. Heading is the course over ground (0 = north, clockwise). On the turning route the turns
alternate port/starboard (the first side is drawn from the seed), each flown at ``turn_rate_deg_s``; the k-th turn
starts at t = k * turn_period_s (k = 1, 2, ...). The deck centre is the ship's reference point.
"""

from __future__ import annotations

import math

import numpy as np


class Ship:
    def __init__(self, rng: np.random.Generator, north_m: float, east_m: float, heading_deg: float, speed_mps: float,
                 route: str = "straight", turn_period_s: float = 50.0, turn_angle_deg: float = 30.0,
                 turn_rate_deg_s: float = 3.0):
        self.north_m = north_m
        self.east_m = east_m
        self.heading_rad = math.radians(heading_deg)
        self.heading_target_rad = self.heading_rad
        self.yaw_rate_radps = 0.0
        self.speed_mps = speed_mps
        self._first_side = 1.0 if rng.uniform() < 0.5 else -1.0
        self._turns_started = 0
        self.route = route
        self.turn_period_s = turn_period_s
        self.turn_angle_deg = turn_angle_deg
        self.turn_rate_deg_s = turn_rate_deg_s
        self._t = 0.0

    def configure(self, speed_mps: float, route: str, turn_period_s: float, turn_angle_deg: float,
                  turn_rate_deg_s: float) -> None:
        self.speed_mps = speed_mps
        if route != self.route:
            self.heading_target_rad = self.heading_rad
            # count turns from now on
            self._turns_started = int(self._t // turn_period_s)
        self.route = route
        self.turn_period_s = turn_period_s
        self.turn_angle_deg = turn_angle_deg
        self.turn_rate_deg_s = turn_rate_deg_s

    @property
    def vn_mps(self) -> float:
        return self.speed_mps * math.cos(self.heading_rad)

    @property
    def ve_mps(self) -> float:
        return self.speed_mps * math.sin(self.heading_rad)

    def turn_side(self, k: int) -> float:
        """+1 starboard (clockwise), -1 port, for the k-th turn (k = 1, 2, ...)."""
        return self._first_side * (1.0 if k % 2 == 1 else -1.0)

    def step(self, dt: float) -> None:
        t = self._t + dt
        if self.route == "turning":
            k = int(t // self.turn_period_s)
            while self._turns_started < k:
                self._turns_started += 1
                self.heading_target_rad += self.turn_side(self._turns_started) * math.radians(self.turn_angle_deg)
        err = self.heading_target_rad - self.heading_rad
        rmax = math.radians(self.turn_rate_deg_s)
        rate = max(-rmax, min(rmax, err / dt)) if dt > 0 else 0.0
        # position: integrate with the mid-step heading (exact for a constant rate to second order)
        hmid = self.heading_rad + 0.5 * rate * dt
        self.north_m += self.speed_mps * math.cos(hmid) * dt
        self.east_m += self.speed_mps * math.sin(hmid) * dt
        self.heading_rad += rate * dt
        self.yaw_rate_radps = rate
        self._t = t
