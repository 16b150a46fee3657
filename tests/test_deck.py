"""One deck description (shared/deck.py): every service's deck radius has the same default and range, the fsm's
cylinders follow the deck, and the lockstep (``deckland envelope --deck-radius``) gives the fsm the world's deck."""

from __future__ import annotations

import math

import pytest
from deckland.groundstation.params import GroundstationParams
from deckland.groundstation.state import Cylinders, cylinders_from
from deckland.services.fsm.core import LandingFsm, State
from deckland.services.fsm.params import FsmParams
from deckland.services.sim.params import SimParams
from deckland.shared.deck import (
    DEFAULT_DECK,
    DEFAULT_RADIUS_M,
    RADIUS_MAX_M,
    RADIUS_MIN_M,
    Deck,
    within_deck,
)
from deckland.shared.flare import flared_rate_mps, push_time_s
from deckland.shared.params import ParamError, definitions, load
from test_fsm_core import Run


@pytest.mark.parametrize("cls", [SimParams, FsmParams, GroundstationParams])
def test_every_deck_radius_parameter_is_the_shared_one(cls):
    d = {x.name: x for x in definitions(cls)}["deck_radius_m"]
    assert (d.default, d.min, d.max, d.unit) == (DEFAULT_RADIUS_M, RADIUS_MIN_M, RADIUS_MAX_M, "m")
    assert DEFAULT_DECK.radius_m == 1.5  # the thesis's platform
    with pytest.raises(ParamError):
        load(cls, {"deck_radius_m": RADIUS_MIN_M / 2})


def test_deck_apply_and_range():
    assert Deck(radius_m=1.0).apply(FsmParams()).deck_radius_m == 1.0
    p = FsmParams()
    assert DEFAULT_DECK.apply(p) is p  # nothing to change: the very same parameters
    assert Deck.of(SimParams(deck_radius_m=2.0)) == Deck(radius_m=2.0)
    with pytest.raises(ValueError, match="deck radius"):
        Deck(radius_m=0.1)
    assert within_deck(1.5, 1.0) == 1.0 and within_deck(0.8, 1.0) == 0.8


def test_fsm_cylinders_follow_a_one_metre_deck():
    fsm = LandingFsm(FsmParams(deck_radius_m=1.0))
    assert (fsm.large_radius_m, fsm.small_radius_m) == (1.0, 1.0)
    fsm.set_params(FsmParams(deck_radius_m=1.0, small_cylinder_radius_m=0.5))
    assert (fsm.large_radius_m, fsm.small_radius_m) == (1.0, 0.5)  # narrower than the deck: kept
    fsm.set_params(FsmParams())
    assert (fsm.large_radius_m, fsm.small_radius_m) == (1.5, 1.5)  # the defaults, unchanged on the default deck


@pytest.mark.parametrize(("deck_m", "reaches_final"), [(1.5, True), (1.0, False)])
def test_fsm_on_a_one_metre_deck_does_not_descend_with_a_1_2_m_error(deck_m, reaches_final):
    r = Run(FsmParams(deck_radius_m=deck_m))
    r.to_hover()
    r.w.error_m = 1.2  # inside the default 1.5 m cylinders, outside a 1.0 m deck
    r.send("land")
    r.run(12.0)
    assert ("FINAL" in r.path()) is reaches_final
    go_arounds = [t for t in r.fsm.transitions if t.to_state == State.ABORT]
    assert bool(go_arounds) is not reaches_final
    assert all("outside the large cylinder" in t.reason and "> 1 m" in t.reason for t in go_arounds)


def test_groundstation_draws_the_fsm_cylinders_clamped_to_its_deck():
    fb = Cylinders(1.5, 15.0, 1.5, 2.0, 4.0)
    c = cylinders_from({"large_cylinder_radius_m": 1.5, "small_cylinder_radius_m": 1.5, "deck_radius_m": 1.0}, fb)
    assert (c.large_radius_m, c.small_radius_m) == (1.0, 1.0)


def _lockstep(deck_radius_m: float):
    from deckland.envelope import load_profile
    from deckland.lockstep import Lockstep, validate_profile

    return Lockstep(validate_profile(load_profile("default")), wind_mps=0.0, wind_from_deg=0.0, sea_state=0, seed=1,
                    deck_radius_m=deck_radius_m, timeout_s=1.0)


@pytest.mark.parametrize("deck_m", [1.0, 1.5])
def test_lockstep_gives_the_fsm_and_the_world_one_deck(deck_m):
    ls = _lockstep(deck_m)
    assert ls.world.params.deck_radius_m == deck_m and ls.fsm.p.deck_radius_m == deck_m
    assert ls.fsm.large_radius_m == ls.fsm.small_radius_m == deck_m


def test_envelope_deck_radius_reaches_the_fsm(monkeypatch):
    """``deckland envelope --deck-radius 1.0``: the worker's landing flies with a 1.0 m deck in the fsm."""
    from deckland import envelope, lockstep

    seen: list[tuple[float, float]] = []
    run = lockstep.Lockstep.run

    def spy(self, **kw):
        seen.append((self.world.params.deck_radius_m, self.fsm.p.deck_radius_m))
        return run(self, **kw)

    monkeypatch.setattr(lockstep.Lockstep, "run", spy)
    envelope._task((envelope.load_profile("default"), 0.0, 0, 7, 1.0, 1.0))
    assert seen == [(1.0, 1.0)]


def test_the_flare_tapers_the_rate_and_push_time_integrates_it():
    assert flared_rate_mps(0.4, 2.0, 1.0, 0.2) == 0.4
    assert flared_rate_mps(0.4, 0.5, 1.0, 0.2) == pytest.approx(0.3)
    assert flared_rate_mps(0.4, -0.1, 1.0, 0.2) == pytest.approx(0.2)
    assert flared_rate_mps(0.15, 0.5, 1.0, 0.2) == 0.15  # slower than the flare: untouched
    assert flared_rate_mps(0.4, 0.5, 0.0, 0.2) == 0.4  # no flare
    assert push_time_s(2.0, 0.4, 0.0, 0.2) == pytest.approx(5.0)
    # 1 m at 0.4, then dh/dt = -(0.2 + 0.2 h) from 1 m: ln(2) / 0.2
    assert push_time_s(2.0, 0.4, 1.0, 0.2) == pytest.approx(2.5 + 5.0 * math.log(2.0))
    # the integral, checked by stepping the rate law
    h, t, dt = 0.8, 0.0, 1e-4
    while h > 0.0:
        h -= flared_rate_mps(0.5, h, 1.0, 0.2) * dt
        t += dt
    assert push_time_s(0.8, 0.5, 1.0, 0.2) == pytest.approx(t, abs=1e-3)
