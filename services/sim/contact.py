"""Contact of the vehicle with the deck, the ship around it, or the sea; classification of the first contact.

Geometry (NED about the origin): the deck is a plane through the deck centre, tilted by the ship's roll/pitch about the
ship's heading; the landing circle has radius ``deck_radius_m``; the ship's deck structure around it extends to
``ship_deck_radius_m`` (same plane); beyond it is the sea surface. The vehicle's feet are ``gear_height_m`` below its
centre of mass along the body z axis.

Outcomes of the first contact after takeoff (:func:`classify`):
- ``missed_deck``: any contact with the sea (whatever the speed);
- ``crashed``: on the ship, vehicle tilt relative to the deck above ``crash_tilt_deg``, or closing speed above
  ``crash_speed_mps`` (or relative speed above twice it);
- ``missed_deck``: on the ship's deck structure outside the landing circle;
- ``hard_landing``: inside the circle, closing speed at or above ``landed_speed_limit_mps``;
- ``landed``: inside the circle, closing speed below the limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class ContactEvent:
    """First contact after takeoff. Same fields as deckland.shared.messages.ContactEvent (minus the stamps)."""

    sim_time_s: float
    outcome: str  # "landed" | "hard_landing" | "missed_deck" | "crashed"
    touchdown_error_m: float  # horizontal distance from the deck centre
    touchdown_rel_vz_mps: float  # closing speed vehicle - surface, positive = approaching
    deck_tilt_rad: float
    vehicle_tilt_rad: float
    detail: str = ""
    touchdown_north_m: float = 0.0  # vehicle centre minus deck centre at contact, NED
    touchdown_east_m: float = 0.0


@dataclass
class ContactState:
    """What classify() needs, at the instant of contact."""

    horizontal_error_m: float  # vehicle centre to deck centre, horizontal
    closing_speed_mps: float  # along the surface normal, positive = approaching
    relative_speed_mps: float  # |v_vehicle - v_surface|
    deck_tilt_rad: float
    vehicle_tilt_rad: float  # from the vertical
    relative_tilt_rad: float  # between the vehicle z axis and the surface normal
    surface: str  # "deck" (deck plane within the ship's deck) or "sea"
    offset_north_m: float = 0.0  # vehicle centre minus deck centre, NED
    offset_east_m: float = 0.0


def classify(s: ContactState, t_s: float, deck_radius_m: float, landed_speed_limit_mps: float,
             crash_speed_mps: float, crash_tilt_rad: float) -> ContactEvent:
    def ev(outcome: str, detail: str) -> ContactEvent:
        return ContactEvent(t_s, outcome, s.horizontal_error_m, s.closing_speed_mps, s.deck_tilt_rad,
                            s.vehicle_tilt_rad, detail, s.offset_north_m, s.offset_east_m)

    if s.surface == "sea":
        return ev("missed_deck", f"in the sea, {s.horizontal_error_m:.2f} m from the deck centre, closing "
                                 f"{s.closing_speed_mps:.2f} m/s")
    if s.relative_tilt_rad > crash_tilt_rad:
        return ev("crashed", f"tilt {math.degrees(s.relative_tilt_rad):.1f} deg relative to the {s.surface}")
    if s.closing_speed_mps > crash_speed_mps or s.relative_speed_mps > 2.0 * crash_speed_mps:
        return ev("crashed", f"closing {s.closing_speed_mps:.2f} m/s, relative {s.relative_speed_mps:.2f} m/s "
                             f"on the {s.surface}")
    if s.horizontal_error_m > deck_radius_m:
        return ev("missed_deck", f"on the ship outside the landing circle ({s.horizontal_error_m:.2f} m > "
                                 f"{deck_radius_m:.2f} m)")
    if s.closing_speed_mps >= landed_speed_limit_mps:
        return ev("hard_landing", f"closing {s.closing_speed_mps:.2f} m/s >= {landed_speed_limit_mps:.2f} m/s")
    return ev("landed", f"closing {s.closing_speed_mps:.2f} m/s, {s.horizontal_error_m:.2f} m from the centre")


def deck_normal_ned(roll: float, pitch: float, heading: float) -> tuple[float, float, float]:
    """Unit 'down' normal of the deck plane (the ship's body z axis) in NED."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(heading), math.sin(heading)
    return cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct


def surface_down_at(north: float, east: float, centre: tuple[float, float, float],
                    normal: tuple[float, float, float]) -> float:
    """Down coordinate of the deck plane (through ``centre`` with down-normal ``normal``) below (north, east)."""
    nn, ne, nd = normal
    return centre[2] - (nn * (north - centre[0]) + ne * (east - centre[1])) / nd
