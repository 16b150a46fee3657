"""The landing deck, described once.

Every service that needs the deck declares its ``deck_radius_m`` parameter with :func:`DeckRadius` (one range, one
default: the thesis's 1.5 m platform, one meaning), and whoever starts the services sets the same value in each:

- sim (``SimParams.deck_radius_m``): the landing circle of the contact model (a touchdown outside it: missed deck);
- fsm (``FsmParams.deck_radius_m``): leaving it in TOUCHDOWN before contact aborts; both cylinders' radii are clamped
  to it (never wider than the deck);
- groundstation (``GroundStationParams.deck_radius_m``): the disc drawn when no simulator reports its deck;
- lockstep and ``deckland envelope --deck-radius``: :meth:`Deck.apply` puts it into the sim's and the fsm's
  parameters; the launcher passes ``--param deck_radius_m=R`` to the sim, the fsm and the ground station.

The platform's RTK antenna is at the deck centre, on the deck surface: the sim puts it there
(``World.antenna_truth("platform")``) and the platform estimator takes the antenna's position as the deck centre's.
An antenna elsewhere on the deck needs a lever-arm correction in the estimator (heading, roll and pitch of the deck)
and is not modelled.
"""

from __future__ import annotations

from typing import TypeVar

import msgspec

from .params import Float, Params

#: the thesis's platform: a 1.5 m radius landing circle
DEFAULT_RADIUS_M = 1.5
RADIUS_MIN_M = 0.3
RADIUS_MAX_M = 20.0

#: how far ahead the controller feeds the deck's forecast heave rate forward over the raw deck
#: (``ControllerParams.heave_lead_s``), and so how far ahead the fsm's push model takes it
#: (``FsmParams.push_heave_lead_s``, with its ``vehicle_response_model``): one value, the default of both (a profile
#: that sets them apart with that model on is refused)
HEAVE_LEAD_S = 0.3

#: the touchdown push's flare: below ``FLARE_HEIGHT_M`` above the deck the controller tapers the push's rate relative
#: to the deck (linearly in the height) to ``FLARE_RATE_MPS`` at it (``ControllerParams.touchdown_flare_*``), and the
#: fsm times the push with the same flare (``FsmParams.push_flare_*``; the two as functions: shared/flare.py): one
#: value, the default of both (a profile or config that sets them apart is refused)
FLARE_HEIGHT_M = 1.0
FLARE_RATE_MPS = 0.2

#: the height of the vehicle's RTK antenna above its landing gear's feet: heights above the deck are the feet's
#: (``FsmParams`` and ``ControllerParams.vehicle_height_offset_m``, one value, cross-checked: the controller flies
#: the fsm's heights). The thesis's 3DR Hexa as the sim models it: the antenna at the centre of mass, 0.15 m above
#: the feet (``SimParams.gear_height_m``); a crew sets its own vehicle's
VEHICLE_HEIGHT_OFFSET_M = 0.15

P = TypeVar("P", bound=Params)


def DeckRadius(description: str = "Radius of the landing deck (landing circle)") -> msgspec.Meta:  # noqa: N802
    """The metadata of every ``deck_radius_m`` parameter, declared
    ``deck_radius_m: Annotated[float, DeckRadius("...")] = DEFAULT_RADIUS_M``."""
    return Float("m", RADIUS_MIN_M, RADIUS_MAX_M, description)


def within_deck(radius_m: float, deck_radius_m: float) -> float:
    """A landing cylinder's radius as used: never wider than the deck (the fsm's rule, drawn so by the ground
    station)."""
    return min(radius_m, deck_radius_m)


class Deck(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One deck (see the module docstring)."""

    radius_m: float = DEFAULT_RADIUS_M

    def __post_init__(self) -> None:
        if not RADIUS_MIN_M <= self.radius_m <= RADIUS_MAX_M:
            raise ValueError(f"deck radius {self.radius_m:g} m outside [{RADIUS_MIN_M:g}, {RADIUS_MAX_M:g}] m")

    def apply(self, params: P) -> P:
        """``params`` (a service's parameters with a ``deck_radius_m``) describing this deck, validated again."""
        if params.deck_radius_m == self.radius_m:  # type: ignore[attr-defined]
            return params
        values = {**msgspec.structs.asdict(params), "deck_radius_m": self.radius_m}
        return msgspec.convert(values, type(params))

    @classmethod
    def of(cls, params: Params) -> Deck:
        """The deck a service's parameters describe."""
        return cls(radius_m=float(params.deck_radius_m))  # type: ignore[attr-defined]


DEFAULT_DECK = Deck()
