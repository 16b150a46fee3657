"""Live parameters of the rtk-relay service (one instance per rover)."""

from __future__ import annotations

from typing import Annotated, Literal

from deckland.shared.params import Choice, Float, Params


class RtkRelayParams(Params, kw_only=True):
    """Thresholds of the health status and the reconnect policy. Changeable while running."""

    stale_after_s: Annotated[float, Float("s", 0.1, 600.0, "Health is degraded when no solution arrived for this long "
                                          "(local receive time)")] = 3.0
    min_fix: Annotated[Literal["fix", "float", "ppp", "dgps", "sbas", "single", "dr"],
                       Choice("Health is degraded while the latest fix is worse than this "
                              "(order: fix, float, ppp, dgps, sbas, single, dr)")] = "float"
    reconnect_min_s: Annotated[float, Float("s", 0.05, 60.0,
                                            "First wait before reconnecting / reopening a dropped source")] = 0.5
    reconnect_max_s: Annotated[float, Float("s", 0.1, 300.0, "Longest wait between reconnect attempts (the wait doubles up "
                                            "to this)")] = 5.0
