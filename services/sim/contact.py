"""Contact of the vehicle with the deck or the sea (stub)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class ContactEvent:
    """First contact after takeoff. Same fields as deckland.shared.messages.ContactEvent (minus stamps)."""

    sim_time_s: float
    outcome: str  # "landed" | "hard_landing" | "missed_deck" | "crashed"
    touchdown_error_m: float
    touchdown_rel_vz_mps: float
    deck_tilt_rad: float
    vehicle_tilt_rad: float
    detail: str = ""
