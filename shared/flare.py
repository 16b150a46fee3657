"""The touchdown push's flare, as the controller flies it and the fsm times it (the values: :mod:`deckland.shared.deck`
``FLARE_HEIGHT_M``, ``FLARE_RATE_MPS``). Apart from that module because these run on every tick and so are compiled
with the cores (``deckland/speedups.py``), which a module holding a msgspec Struct (``Deck``) cannot be."""

from __future__ import annotations

import math


def flared_rate_mps(rate_mps: float, height_m: float, flare_height_m: float, flare_rate_mps: float) -> float:
    """The push's descent rate relative to the deck at ``height_m`` above it: ``rate_mps``, tapered below
    ``flare_height_m`` linearly in the height to ``flare_rate_mps`` at the deck (never faster than ``rate_mps``; no
    flare when ``flare_height_m`` is 0 or the rate is no faster than the flare's)."""
    if flare_height_m <= 0.0 or rate_mps <= flare_rate_mps:
        return rate_mps
    frac = max(height_m, 0.0) / flare_height_m
    if frac >= 1.0:
        return rate_mps
    return flare_rate_mps + (rate_mps - flare_rate_mps) * frac


def push_time_s(height_m: float, rate_mps: float, flare_height_m: float, flare_rate_mps: float) -> float:
    """Time to close ``height_m`` at :func:`flared_rate_mps` (relative to the deck): linear above the flare,
    exponential in it (dh/dt = -(r_f + k h), k = (rate - r_f) / h_f)."""
    h = max(height_m, 0.0)
    if rate_mps <= 0.0:
        return math.inf
    if flare_height_m <= 0.0 or rate_mps <= flare_rate_mps:
        return h / rate_mps
    above = max(h - flare_height_m, 0.0) / rate_mps
    k = (rate_mps - flare_rate_mps) / flare_height_m
    return above + math.log((flare_rate_mps + k * min(h, flare_height_m)) / flare_rate_mps) / k
