"""The one RTK fix-quality ranking (used by the relay's health, the estimator, the controller and the fsm).

RTKLIB's quality code Q (1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp, 7 dr, 0 none; see
:data:`deckland.shared.messages.RTKLIB_Q`) is a label, not an accuracy order: SBAS (3) is worse than DGPS (4) and PPP
(6) better than single (5). The ranking, best first, by the typical horizontal accuracy of each solution:

====== ============================================================================================
fix    carrier-phase RTK, integer ambiguities fixed: ~1-2 cm
float  carrier-phase RTK, float ambiguities: ~0.1-0.5 m
ppp    precise point positioning (carrier phase, no base): ~0.1-1 m once converged (broadcast ephemeris: metre
       level); below float because it converges over minutes and is not relative to the deck's base
dgps   code-differential against a base (pseudorange corrections): ~0.5-1 m
sbas   SBAS wide-area corrections: ~1-2 m
single standalone code solution: ~2-5 m
dr     dead reckoning (no GNSS position)
none   no solution
====== ============================================================================================

A name not in the table (a future RTKLIB code) ranks below ``none``: never good enough.
"""

from __future__ import annotations

from typing import Final

from .messages import RtkFix

#: fix names from best to worst
FIX_ORDER: Final[tuple[RtkFix, ...]] = ("fix", "float", "ppp", "dgps", "sbas", "single", "dr", "none")

_RANK: Final[dict[str, int]] = {name: len(FIX_ORDER) - 1 - i for i, name in enumerate(FIX_ORDER)}


def fix_rank(fix: str) -> int:
    """Rank of a fix name, higher is better: ``fix`` 7 ... ``none`` 0; an unknown name -1."""
    return _RANK.get(fix, -1)


def fix_at_least(fix: str, worst_allowed: str) -> bool:
    """True when ``fix`` is as good as ``worst_allowed`` or better (an unknown ``worst_allowed`` is refused)."""
    if worst_allowed not in _RANK:
        raise ValueError(f"unknown RTK fix {worst_allowed!r} (known: {', '.join(FIX_ORDER)})")
    return _RANK.get(fix, -1) >= _RANK[worst_allowed]
