"""One clock-synchronisation check for the adapters: a message's sample time against its local receive time.

The airborne computer and the RTK receivers must share UTC (chrony, GNSS PPS). A solution that arrives *before* its
epoch (latency below ``min_latency_s``) or much later than expected says the clocks disagree (or the link is slow).
:class:`ClockSyncCheck` counts every such message and logs one warning per ``warn_interval_s``, so a bad clock
does not flood the log."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field


@dataclass
class ClockSyncCheck:
    """``check(sample_time_s, recv_s, max_latency_s)`` -> True when the latency is out of range (counted, warned)."""

    log: logging.Logger
    what: str  # e.g. "platform RTK epoch"
    min_latency_s: float = -0.1
    warn_interval_s: float = 10.0
    out_of_range: int = 0
    _last_warn_s: float = field(default=-math.inf, repr=False)

    def check(self, sample_time_s: float, recv_s: float, max_latency_s: float) -> bool:
        latency = recv_s - sample_time_s
        if self.min_latency_s <= latency <= max_latency_s:
            return False
        self.out_of_range += 1
        if recv_s - self._last_warn_s > self.warn_interval_s:
            self._last_warn_s = recv_s
            self.log.warning("%s %.3f s %s its arrival: is this computer's clock synchronised to GNSS/UTC "
                             "(chrony, PPS)?", self.what, abs(latency), "before" if latency > 0 else "after")
        return True
