"""Parameters of the ground station (scope ``ground``, service ``groundstation``); editable live like any other."""

from __future__ import annotations

from typing import Annotated

from deckland.shared.deck import DEFAULT_RADIUS_M, DeckRadius
from deckland.shared.params import Bool, Float, Int, Params


class GroundstationParams(Params, kw_only=True):
    ui_rate_hz: Annotated[float, Float("Hz", 2.0, 30.0,
                                       "Refresh rate of the scene and the status panel")] = 15.0
    plot_rate_hz: Annotated[float, Float("Hz", 0.5, 10.0, "Refresh rate of the live plots")] = 2.0
    plot_window_s: Annotated[float, Float("s", 10.0, 900.0, "Time span shown by the live plots")] = 180.0
    stale_after_s: Annotated[float, Float("s", 0.1, 30.0,
                                          "A topic older than this (by receive time) is shown as stale")] = 1.5
    trail_length_s: Annotated[float, Float("s", 5.0, 600.0, "Length of the vehicle and deck trails")] = 60.0
    follow_ship: Annotated[bool, Bool("Start with the view following the ship (else a fixed view about the RTK origin)")] = True
    ship_length_m: Annotated[float, Float("m", 2.0, 300.0, "Length of the drawn ship hull")] = 24.0
    ship_beam_m: Annotated[float, Float("m", 1.0, 60.0, "Beam of the drawn ship hull")] = 7.0
    ship_deck_aft_m: Annotated[float, Float("m", 0.0, 300.0,
                                            "Distance of the landing deck centre forward of the stern")] = 4.0
    deck_radius_m: Annotated[float, DeckRadius("Deck disc radius drawn when neither a simulator nor the fsm reports it; the "
                                               "fallback cylinders are clamped to it")] = DEFAULT_RADIUS_M
    large_cylinder_radius_m: Annotated[float, Float("m", 0.1, 20.0,
                                                    "Large cylinder radius (used when the fsm does not report it)")] = 1.5
    large_cylinder_top_m: Annotated[float, Float("m", 1.0, 100.0,
                                                 "Large cylinder top above the deck (fallback)")] = 15.0
    small_cylinder_radius_m: Annotated[float, Float("m", 0.1, 20.0, "Small cylinder radius (fallback)")] = 1.5
    small_cylinder_bottom_m: Annotated[float, Float("m", 0.0, 50.0,
                                                    "Small cylinder bottom above the deck (fallback)")] = 2.0
    small_cylinder_top_m: Annotated[float, Float("m", 0.0, 50.0,
                                                 "Small cylinder top above the deck (fallback)")] = 4.0
    grid_size_m: Annotated[int, Int("m", 20, 5000, "Side of the metric grid")] = 400
