"""Statistics of a weather-envelope sweep: per-cell rates, the minimal deck radius, percentiles, the verdict.

Pure functions over landing results, so they are unit-tested on synthetic outcomes.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field

OUTCOMES = ("landed", "hard_landing", "missed_deck", "crashed", "timeout", "aborted")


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

    def to_dict(self) -> dict:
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

    def to_dict(self) -> dict:
        return asdict(self)


def cell_stats(results: Sequence[LandingResult], *, deck_radius_m: float, quantile_held: float = 0.99) -> CellStats:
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
    )


def verdict(cells: Iterable[CellStats], *, deck_radius_m: float, threshold: float = 0.99) -> str:
    """One line a crew can use: the largest wind and sea state such that every cell at or below both passes."""
    cells = list(cells)
    if not cells:
        return "no cells flown"
    profile = cells[0].profile
    winds = sorted({c.wind_mps for c in cells})
    seas = sorted({c.sea_state for c in cells})
    table = {(c.wind_mps, c.sea_state): c.success_rate for c in cells}
    best: tuple[int, int] | None = None  # indices (wind, sea)
    for si in range(len(seas)):
        for wi in range(len(winds)):
            ok = all(table.get((w, s), 0.0) >= threshold for w in winds[: wi + 1] for s in seas[: si + 1])
            if ok and (best is None or (wi + 1) * (si + 1) > (best[0] + 1) * (best[1] + 1)
                       or ((wi + 1) * (si + 1) == (best[0] + 1) * (best[1] + 1) and si > best[1])):
                best = (wi, si)
    pct = f"{100 * threshold:.0f}%"
    if best is None:
        return (f"{profile}: does not land >= {pct} of the time even at wind {winds[0]:g} m/s and sea state "
                f"{seas[0]} on a {deck_radius_m:g} m deck")
    return (f"{profile}: lands >= {pct} of the time up to wind {winds[best[0]]:g} m/s and sea state {seas[best[1]]} "
            f"on a {deck_radius_m:g} m deck")
