"""The shared helpers that replaced copies: RTK fix ranking, angle wrap, clock-sync check, FsmState schedule."""

from __future__ import annotations

import logging
import math
import typing

import pytest
from deckland.services.fsm.core import PublishSchedule
from deckland.shared.angles import wrap_pi
from deckland.shared.clocksync import ClockSyncCheck
from deckland.shared.messages import RTKLIB_Q, RtkFix
from deckland.shared.rtk import FIX_ORDER, fix_at_least, fix_rank


def test_fix_order_covers_every_fix_name_once():
    assert sorted(FIX_ORDER) == sorted(typing.get_args(RtkFix)) == sorted(set(RTKLIB_Q.values()))


def test_fix_ranking_best_first_and_not_by_rtklib_code():
    ranks = [fix_rank(f) for f in FIX_ORDER]
    assert ranks == sorted(ranks, reverse=True) and len(set(ranks)) == len(ranks)
    assert fix_rank("fix") > fix_rank("float") > fix_rank("ppp") > fix_rank("dgps") > fix_rank("sbas") \
        > fix_rank("single") > fix_rank("dr") > fix_rank("none") > fix_rank("bogus")
    # RTKLIB Q 3 (sbas) is worse than Q 4 (dgps); Q 6 (ppp) better than Q 5 (single)
    assert fix_rank(RTKLIB_Q[3]) < fix_rank(RTKLIB_Q[4]) and fix_rank(RTKLIB_Q[6]) > fix_rank(RTKLIB_Q[5])


def test_fix_at_least():
    assert fix_at_least("fix", "fix") and fix_at_least("fix", "float") and not fix_at_least("float", "fix")
    assert fix_at_least("ppp", "dgps") and not fix_at_least("sbas", "dgps")
    assert not fix_at_least("bogus", "none")
    with pytest.raises(ValueError, match="unknown RTK fix"):
        fix_at_least("fix", "great")


def test_every_core_ranks_with_the_shared_order():
    """The fsm's min_fix follows the shared order (it used to rank sbas = dgps = ppp)."""
    from deckland.services.rtk_relay.core import health_status

    def relay(fix: str, min_fix: str) -> str:
        return health_status(connected=True, last_fix=fix, last_epoch_recv_s=0.0, now=0.0, stale_after_s=1.0,
                             min_fix=min_fix)[0]

    assert relay("ppp", "dgps") == "ok" and relay("sbas", "dgps") == "degraded"


def test_fsm_refuses_sbas_when_dgps_is_required():
    from deckland.services.fsm.params import FsmParams
    from test_fsm_core import Run

    r = Run(FsmParams(min_fix="dgps"))
    for fix, ok in (("ppp", True), ("dgps", True), ("sbas", False), ("single", False)):
        r.w.fix = fix
        r.tick()
        assert r.fsm.health.vehicle_ok is ok, fix


@pytest.mark.parametrize(("a", "want"), [(0.0, 0.0), (math.pi / 2, math.pi / 2), (math.pi, -math.pi),
                                         (-math.pi, -math.pi), (3 * math.pi / 2, -math.pi / 2),
                                         (-3 * math.pi / 2, math.pi / 2), (7.0, 7.0 - 2 * math.pi)])
def test_wrap_pi(a, want):
    assert wrap_pi(a) == pytest.approx(want, abs=1e-12)


def test_wrap_pi_range():
    for k in range(-1000, 1000):
        w = wrap_pi(k * 0.0123456)
        assert -math.pi <= w < math.pi
        assert math.cos(w) == pytest.approx(math.cos(k * 0.0123456), abs=1e-9)


def test_clock_sync_check_counts_every_bad_message_and_warns_once_per_interval(caplog):
    c = ClockSyncCheck(logging.getLogger("test.clock"), "vehicle RTK epoch", warn_interval_s=10.0)
    with caplog.at_level(logging.WARNING, logger="test.clock"):
        assert not c.check(sample_time_s=100.0, recv_s=100.05, max_latency_s=1.0)  # normal latency
        assert c.check(sample_time_s=100.0, recv_s=99.5, max_latency_s=1.0)  # before its epoch: clock ahead
        assert c.check(sample_time_s=100.0, recv_s=102.0, max_latency_s=1.0)  # late
        assert c.check(sample_time_s=100.0, recv_s=math.nan, max_latency_s=1.0) is True
        assert c.check(sample_time_s=200.0, recv_s=111.0, max_latency_s=1.0)  # 11 s later: warned again
    assert c.out_of_range == 4
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 2
    assert "0.500 s after its arrival" in warnings[0] and "clock synchronised" in warnings[0]
    assert "89.000 s after" in warnings[1]


def test_publish_schedule_rate_and_transitions():
    s = PublishSchedule()
    t0 = 1000.0
    ticks = [t0 + k / 50.0 for k in range(500)]  # 10 s at the fsm's 50 Hz loop
    n = sum(s.due(t, 20.0, transition=False) for t in ticks)
    assert n == pytest.approx(200, abs=2)  # 20 Hz on average though 50 Hz is not a multiple of 20 Hz
    s2 = PublishSchedule()
    assert s2.due(t0, 20.0, False)
    assert not s2.due(t0 + 0.01, 20.0, False) and s2.due(t0 + 0.02, 20.0, True)  # a transition goes out at once
    assert s2.due(t0 + 5.0, 20.0, False) and not s2.due(t0 + 5.01, 20.0, False)  # after a stall: no burst
