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
    # the verdict is on the one-sided lower bound: 10 of 10 shows only 74 % at 95 % confidence
    v = verdict(cells, deck_radius_m=1.5, threshold=0.7)
    assert v == "default: lands >= 70% of the time (95% confidence) up to wind 8 m/s and sea state 4 on a 1.5 m deck"
    v99 = verdict(cells, deck_radius_m=1.5)
    assert "not shown to land >= 99%" in v99 and "299 without a failure" in v99
    assert "not shown" in verdict([cell(0, 0, 0.5)], deck_radius_m=1.5, threshold=0.7)
    # 300 of 300 passes 99 %
    assert "lands >= 99%" in verdict([CellStats("default", 0, 0, 300, 1.0, 0.5, 0.2, 0.3, 0.4, 30, 40, 0, 0, {})],
                                     deck_radius_m=1.5)


def test_landing_seeds_are_deterministic_and_distinct():
    assert landing_seed(1, 4.0, 2, 3) == landing_seed(1, 4.0, 2, 3)
    seeds = {landing_seed(1, w, s, k) for w in (0, 4, 8) for s in (0, 2) for k in range(20)}
    assert len(seeds) == 3 * 2 * 20


# ------------------------------------------------------------------------------------------------ exact bounds
def test_clopper_pearson_known_answers():
    from deckland.envelope_stats import clopper_pearson, lower_bound, upper_bound

    # no failure: lower bound (1 - c)^(1/n); 20 of 20 -> 86 % (the figure)
    assert lower_bound(20, 20, 0.95) == pytest.approx(0.05 ** (1 / 20), abs=1e-12)
    assert lower_bound(20, 20, 0.95) == pytest.approx(0.8609, abs=1e-4)
    assert upper_bound(0, 10, 0.95) == pytest.approx(1 - 0.05 ** (1 / 10), abs=1e-12)
    assert lower_bound(0, 10) == 0.0 and upper_bound(10, 10) == 1.0
    # tabulated two-sided 95 % intervals
    lo, hi = clopper_pearson(5, 10, 0.95)
    assert (lo, hi) == (pytest.approx(0.1871, abs=1e-4), pytest.approx(0.8129, abs=1e-4))
    lo, hi = clopper_pearson(0, 20, 0.95)
    assert lo == 0.0 and hi == pytest.approx(0.1684, abs=1e-4)
    # one-sided bounds from the binomial tail: P(X >= k | p = lower) = 1 - c
    from scipy.stats import binom

    lb = lower_bound(45, 50, 0.95)
    assert binom.sf(44, 50, lb) == pytest.approx(0.05, abs=1e-9)
    ub = upper_bound(45, 50, 0.95)
    assert binom.cdf(45, 50, ub) == pytest.approx(0.05, abs=1e-9)
    with pytest.raises(ValueError):
        lower_bound(3, 2)


def test_landings_needed_known_answers():
    from deckland.envelope_stats import landings_needed, lower_bound

    assert landings_needed(0.99, 0.95) == 299  # 0.99^298 = 0.0500 > 0.05, 0.99^299 < 0.05
    assert landings_needed(0.90, 0.95) == 29
    assert landings_needed(0.99, 0.90) == 230
    # with failures (success-run tables: 99 % / 95 %: 473 with one failure, 628 with two)
    assert landings_needed(0.99, 0.95, 1) == 473
    assert landings_needed(0.99, 0.95, 2) == 628
    for f in (0, 1, 2, 5):
        n = landings_needed(0.95, 0.95, f)
        assert lower_bound(n - f, n) >= 0.95 > lower_bound(n - 1 - f, n - 1)


def test_sequential_rule_on_synthetic_outcomes():
    from deckland.envelope_stats import decide, sequential_step

    rule = dict(target=0.99, confidence=0.95, max_n=400)
    # all successes in batches of 50: open until the first batch boundary past 299
    assert [sequential_step(n, n, **rule) for n in range(50, 301, 50)] == [None] * 5 + ["pass"]
    # 3 failures in the first 10: the upper bound (93 %) is below 99 %: fails at once
    assert sequential_step(7, 10, **rule) == "fail"
    # one failure: can pass only from 473 landings: undecided at the cap
    assert sequential_step(349, 350, **rule) is None
    assert sequential_step(399, 400, **rule) == "undecided"
    assert decide(10, 10, target=0.99, confidence=0.95) == "undecided"


def test_cell_stats_carry_bounds_and_decision():
    rs = [_r("landed", 0.2)] * 18 + [_r("hard_landing", 0.3)] * 2
    c = cell_stats(rs, deck_radius_m=1.5, target=0.99, confidence=0.95)
    assert c.successes == 18 and c.n == 20
    assert c.success_ci_low < c.success_lower_bound < c.success_rate < c.success_upper_bound < c.success_ci_high
    assert c.decision == "fail"  # 18/20: the upper bound is 98.2 %
    assert c.landings_needed == 628
