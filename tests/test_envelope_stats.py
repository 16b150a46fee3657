"""Envelope statistics on synthetic outcomes: rates, minimal deck radius, percentiles, verdict."""

from __future__ import annotations

import pytest

from deckland.envelope import landing_seed
from deckland.envelope_stats import LandingResult, cell_stats, quantile, verdict


def _r(outcome: str, err: float | None, vz: float | None = 0.3, ttl: float | None = 30.0, **kw) -> LandingResult:
    base = dict(profile="p", wind_mps=4.0, sea_state=2, seed=0, wind_from_deg=0.0)
    base.update(kw)
    return LandingResult(outcome=outcome, touchdown_error_m=err, touchdown_rel_vz_mps=vz, time_to_land_s=ttl, **base)


def test_quantile_matches_numpy_linear():
    import numpy as np

    xs = [0.3, 1.0, 0.1, 2.5, 0.7]
    for q in (0.0, 0.5, 0.95, 0.99, 1.0):
        assert quantile(xs, q) == pytest.approx(float(np.quantile(xs, q)))
    assert quantile([], 0.5) is None


def test_cell_rates_and_radius():
    # 100 landings: errors 0.01..1.00 m, all landed; 1.5 m deck -> 100 %; radius for 99 % = the 99th error
    rs = [_r("landed", (i + 1) / 100) for i in range(100)]
    c = cell_stats(rs, deck_radius_m=1.5)
    assert c.n == 100 and c.success_rate == 1.0
    assert c.min_deck_radius_m == pytest.approx(0.99)
    # a smaller deck: only errors <= 0.5 count as successes
    assert cell_stats(rs, deck_radius_m=0.5).success_rate == pytest.approx(0.5)


def test_failures_count_and_radius_none_when_too_many_never_touch_down():
    rs = [_r("landed", 0.2)] * 7 + [_r("timeout", None, None, None)] * 2 + [_r("missed_deck", 1.8)]
    c = cell_stats(rs, deck_radius_m=1.5)
    assert c.success_rate == pytest.approx(0.7)
    assert c.outcomes["timeout"] == 2 and c.outcomes["missed_deck"] == 1 and c.outcomes["landed"] == 7
    assert c.min_deck_radius_m is None  # 20 % never touched down: no deck holds 99 %
    rs2 = [_r("landed", 0.2)] * 99 + [_r("missed_deck", 1.8)]
    assert cell_stats(rs2, deck_radius_m=1.5).min_deck_radius_m == pytest.approx(0.2)
    rs3 = [_r("landed", 0.2)] * 98 + [_r("missed_deck", 1.8)] * 2
    assert cell_stats(rs3, deck_radius_m=1.5).min_deck_radius_m == pytest.approx(1.8)


def test_closing_speed_and_time_percentiles():
    rs = [_r("landed", 0.1, vz=v / 10, ttl=20 + v) for v in range(11)]
    c = cell_stats(rs, deck_radius_m=1.5)
    assert c.closing_speed_p50_mps == pytest.approx(0.5)
    assert c.closing_speed_p99_mps == pytest.approx(0.99)
    assert c.time_to_land_p50_s == pytest.approx(25.0)


def test_verdict_picks_the_largest_passing_rectangle():
    from deckland.envelope_stats import CellStats

    def cell(w, s, sr):
        return CellStats("default", w, s, 10, sr, 0.5, 0.2, 0.3, 0.4, 30, 40, 0, 0, {})

    cells = [cell(w, s, 1.0 if (w <= 8 and s <= 4) else 0.5) for w in (0, 4, 8, 12) for s in (0, 2, 4, 6)]
    v = verdict(cells, deck_radius_m=1.5)
    assert v == "default: lands >= 99% of the time up to wind 8 m/s and sea state 4 on a 1.5 m deck"
    assert "does not land" in verdict([cell(0, 0, 0.5)], deck_radius_m=1.5)


def test_landing_seeds_are_deterministic_and_distinct():
    assert landing_seed(1, 4.0, 2, 3) == landing_seed(1, 4.0, 2, 3)
    seeds = {landing_seed(1, w, s, k) for w in (0, 4, 8) for s in (0, 2) for k in range(20)}
    assert len(seeds) == 3 * 2 * 20
