"""The fault campaign in lockstep (deckland/lockstep_faults.py): kill -9 of each service in HOVER, DESCENT, FINAL
and TOUCHDOWN (restarted fresh 3 s later, as the supervisor does), stalls of 2/5/10 s, the vehicle's RTK fix
degrading mid-descent. Each case must: never touch down off the deck or hard, never be below the small cylinder's top
on unhealthy data (or, already below it, sink at most LOW_SINK_ALLOWANCE_M), be back at a safe height within
BACK_SAFE_WITHIN_S, and resume the landing only on a new land command. ``bench/fault_campaign.py`` prints the table."""

from __future__ import annotations

import pytest

from deckland.envelope import load_profile
from deckland.lockstep_faults import CAMPAIGN, Fault, fly_fault, violations


def _id(f: Fault) -> str:
    return f"{f.kind}-{f.service}-{f.in_state}-{f.down_s:g}s"


@pytest.mark.parametrize("fault", CAMPAIGN, ids=_id)
def test_fault_leaves_the_vehicle_safe(fault):
    report, _ = fly_fault(load_profile("default"), fault)
    assert violations(report) == [], (report.states, report.to_dict())


def test_the_checks_can_fail():
    """A vehicle left to sink on unhealthy data is caught (the rule is not vacuous)."""
    from deckland.lockstep_faults import FaultReport

    r = FaultReport(fault={}, fired=True, fault_s=10.0, height_at_fault_m=1.9, min_height_unhealthy_m=0.5,
                    safe_height_m=4.0, back_safe_s=None)
    assert any("sank" in v for v in violations(r)) and any("not back" in v for v in violations(r))
    r2 = FaultReport(fault={}, fired=True, fault_s=10.0, height_at_fault_m=15.0, min_height_unhealthy_m=2.0,
                     safe_height_m=4.0, back_safe_s=0.0, contact_outcome="missed_deck",
                     landed_without_new_command=True)
    assert len(violations(r2)) == 3
