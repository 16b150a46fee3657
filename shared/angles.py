"""Angle helpers (radians)."""

from __future__ import annotations

import math

_TWO_PI = 2.0 * math.pi


def wrap_pi(a: float) -> float:
    """``a`` wrapped to [-pi, pi) (pi itself maps to -pi)."""
    return (a + math.pi) % _TWO_PI - math.pi
