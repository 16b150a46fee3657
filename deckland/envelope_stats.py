"""Statistics of a weather-envelope sweep: per-cell rates with exact confidence bounds, the minimal deck radius,
percentiles, the sequential rule and the verdict.

Pure functions over landing results, so they are unit-tested on synthetic outcomes.

Bounds: Clopper-Pearson (exact binomial) through the beta distribution's quantiles (scipy, in the ``ground`` extras):
with k successes in n landings, the one-sided lower bound at confidence c is ``Beta(1 - c; k, n - k + 1)`` (0 for
k = 0), the upper bound ``Beta(c; k + 1, n - k)`` (1 for k = n); the two-sided interval uses (1 - c) / 2 on each side.
A cell *passes* when the lower bound reaches the target, *fails* when the upper bound is below it, and is *undecided*
otherwise. With no failure, the lower bound is ``(1 - c) ** (1 / n)``: 99 % at 95 % confidence needs 299 landings.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

OUTCOMES = ("landed", "hard_landing", "missed_deck", "crashed", "timeout", "aborted")
DECISIONS = ("pass", "fail", "undecided")


def _beta_ppf(q: float, a: float, b: float) -> float:
    from scipy.stats import beta

    return float(beta.ppf(q, a, b))


def lower_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson lower bound of the success probability (k successes in n trials)."""
    _check(k, n, confidence)
    return 0.0 if k == 0 else _beta_ppf(1.0 - confidence, k, n - k + 1)


def upper_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper bound of the success probability."""
    _check(k, n, confidence)
    return 1.0 if k == n else _beta_ppf(confidence, k + 1, n - k)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided exact interval at ``confidence`` ((1 - confidence) / 2 in each tail)."""
    tail = (1.0 - confidence) / 2.0
    return lower_bound(k, n, 1.0 - tail), upper_bound(k, n, 1.0 - tail)


def _check(k: int, n: int, confidence: float) -> None:
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= successes <= landings and landings >= 1, got {k} of {n}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")


def landings_needed(target: float, confidence: float = 0.95, failures: int = 0) -> int:
    """The fewest landings for the lower bound to reach ``target`` when ``failures`` of them fail (and the rest
    succeed): with no failure 299 for 99 % at 95 % (0.99**298 = 0.0500 > 0.05 still)."""
    if not 0.0 < target < 1.0:
        raise ValueError(f"target must be in (0, 1), got {target}")
    lo = failures + max(1, math.floor(math.log(1.0 - confidence) / math.log(target)))  # the zero-failure bound
    if failures == 0:
        n = lo
        while (1.0 - confidence) ** (1.0 / n) < target:  # closed form; loops at most twice (rounding)
            n += 1
        return n
    hi = lo
    while lower_bound(hi - failures, hi, confidence) < target:
        lo, hi = hi, hi * 2
    while lo < hi:  # the bound grows with n at fixed failures: bisect
        mid = (lo + hi) // 2
        if lower_bound(mid - failures, mid, confidence) >= target:
            hi = mid
        else:
            lo = mid + 1
    return hi


def decide(k: int, n: int, *, target: float, confidence: float) -> str:
    """``pass`` (lower bound >= target), ``fail`` (upper bound < target) or ``undecided``."""
    if lower_bound(k, n, confidence) >= target:
        return "pass"
    if upper_bound(k, n, confidence) < target:
        return "fail"
    return "undecided"


def sequential_step(k: int, n: int, *, target: float, confidence: float, max_n: int) -> str | None:
    """The sequential rule at a batch boundary: the decision, or None to fly another batch. At ``max_n`` landings an
    open cell is ``undecided``. Pure function of (k, n): the same seeds give the same decisions."""
    d = decide(k, n, target=target, confidence=confidence)
    if d != "undecided":
        return d
    return "undecided" if n >= max_n else None


@dataclass
class LandingResult:
    """One lockstep landing."""

    profile: str
    wind_mps: float
    sea_state: int
    seed: int
    wind_from_deg: float
    outcome: str
    touchdown_error_m: float | None = None
    touchdown_rel_vz_mps: float | None = None
    time_to_land_s: float | None = None
    retries: int = 0
    aborts: int = 0
    sim_seconds: float = 0.0
    detail: str = ""  # why it ended (the contact's classification, the FSM's reason, or what the timeout waited for)
    # SHOL sweeps (deckland envelope --shol): the cell's relative wind over the deck (from the bow, clockwise)
    rel_wind_deg: float | None = None
    wind_over_deck_mps: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def quantile(values: Sequence[float], q: float) -> float | None:
    """Linear-interpolated quantile (numpy's default 'linear' method); None for no values."""
    if not values:
        return None
    xs = sorted(values)
    if len(xs) == 1:
        return float(xs[0])
    pos = q * (len(xs) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return float(xs[lo] + (xs[hi] - xs[lo]) * (pos - lo))


@dataclass
class CellStats:
    profile: str
    wind_mps: float
    sea_state: int
    n: int
    success_rate: float
    min_deck_radius_m: float | None
    closing_speed_p50_mps: float | None
    closing_speed_p95_mps: float | None
    closing_speed_p99_mps: float | None
    time_to_land_p50_s: float | None
    time_to_land_p95_s: float | None
    retries_per_landing: float
    aborts_per_landing: float
    outcomes: dict[str, int] = field(default_factory=dict)
    successes: int = 0
    confidence: float = 0.95
    target: float = 0.99
    success_ci_low: float = 0.0  # two-sided Clopper-Pearson interval at `confidence`
    success_ci_high: float = 1.0
    success_lower_bound: float = 0.0  # one-sided, at `confidence`: the verdict's number
    success_upper_bound: float = 1.0
    decision: str = "undecided"  # pass / fail / undecided (DECISIONS)
    landings_needed: int = 0  # landings for the lower bound to reach `target` with this cell's failures
    rel_wind_deg: float | None = None  # SHOL cells: relative wind direction (from the bow, clockwise) and speed
    wind_over_deck_mps: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def cell_stats(results: Sequence[LandingResult], *, deck_radius_m: float, quantile_held: float = 0.99,
               target: float = 0.99, confidence: float = 0.95) -> CellStats:
    """Statistics of one (profile, wind, sea state) cell.

    - success: outcome ``landed`` (centre on the deck, closing speed under the limit) with the touchdown error within
      ``deck_radius_m``.
    - ``min_deck_radius_m``: the radius that would have held ``quantile_held`` of the touchdowns: the quantile of the
      touchdown error over every landing that touched down (deck or not). If more than 1 - quantile_held of the landings
      never touched down (timeout, aborted), no deck radius can hold them: None.
    """
    if not results:
        raise ValueError("a cell needs at least one result")
    first = results[0]
    n = len(results)
    ok = sum(1 for r in results if r.outcome == "landed" and r.touchdown_error_m is not None
             and r.touchdown_error_m <= deck_radius_m)
    errors = [r.touchdown_error_m for r in results if r.touchdown_error_m is not None]
    no_touch = n - len(errors)
    min_radius = None
    if errors and no_touch <= (1.0 - quantile_held) * n + 1e-9:
        # the errors of landings that never touched down count as infinite
        k = quantile_held * n
        xs = sorted(errors) + [math.inf] * no_touch
        idx = min(len(xs) - 1, max(0, math.ceil(k) - 1))
        min_radius = xs[idx] if math.isfinite(xs[idx]) else None
    closing = [r.touchdown_rel_vz_mps for r in results if r.touchdown_rel_vz_mps is not None]
    ttl = [r.time_to_land_s for r in results if r.time_to_land_s is not None]
    counts = Counter(r.outcome for r in results)
    ci_low, ci_high = clopper_pearson(ok, n, confidence)
    return CellStats(
        profile=first.profile, wind_mps=first.wind_mps, sea_state=first.sea_state, n=n,
        success_rate=ok / n,
        min_deck_radius_m=min_radius,
        closing_speed_p50_mps=quantile(closing, 0.50),
        closing_speed_p95_mps=quantile(closing, 0.95),
        closing_speed_p99_mps=quantile(closing, 0.99),
        time_to_land_p50_s=quantile(ttl, 0.50),
        time_to_land_p95_s=quantile(ttl, 0.95),
        retries_per_landing=sum(r.retries for r in results) / n,
        aborts_per_landing=sum(r.aborts for r in results) / n,
        outcomes={o: counts.get(o, 0) for o in OUTCOMES},
        successes=ok, confidence=confidence, target=target, success_ci_low=ci_low, success_ci_high=ci_high,
        success_lower_bound=lower_bound(ok, n, confidence), success_upper_bound=upper_bound(ok, n, confidence),
        decision=decide(ok, n, target=target, confidence=confidence),
        landings_needed=landings_needed(target, confidence, n - ok),
        rel_wind_deg=first.rel_wind_deg, wind_over_deck_mps=first.wind_over_deck_mps,
    )


def verdict(cells: Iterable[CellStats], *, deck_radius_m: float, threshold: float = 0.99,
            confidence: float = 0.95) -> str:
    """One line a crew can use: the largest wind and sea state such that every cell at or below both passes, a cell
    passing when its one-sided lower bound at ``confidence`` reaches ``threshold`` (not its point estimate)."""
    cells = list(cells)
    if not cells:
        return "no cells flown"
    profile = cells[0].profile
    winds = sorted({c.wind_mps for c in cells})
    seas = sorted({c.sea_state for c in cells})
    table = {(c.wind_mps, c.sea_state): lower_bound(round(c.success_rate * c.n), c.n, confidence) for c in cells}
    best: tuple[int, int] | None = None  # indices (wind, sea)
    for si in range(len(seas)):
        for wi in range(len(winds)):
            ok = all(table.get((w, s), 0.0) >= threshold for w in winds[: wi + 1] for s in seas[: si + 1])
            if ok and (best is None or (wi + 1) * (si + 1) > (best[0] + 1) * (best[1] + 1)
                       or ((wi + 1) * (si + 1) == (best[0] + 1) * (best[1] + 1) and si > best[1])):
                best = (wi, si)
    pct = f"{100 * threshold:g}%"
    conf = f"{100 * confidence:g}% confidence"
    if best is None:
        n_min = min(c.n for c in cells)
        return (f"{profile}: not shown to land >= {pct} of the time ({conf}) even at wind {winds[0]:g} m/s and sea "
                f"state {seas[0]} on a {deck_radius_m:g} m deck (fewest landings in a cell: {n_min}; "
                f"{landings_needed(threshold, confidence)} without a failure are needed)")
    return (f"{profile}: lands >= {pct} of the time ({conf}) up to wind {winds[best[0]]:g} m/s and sea state "
            f"{seas[best[1]]} on a {deck_radius_m:g} m deck")
