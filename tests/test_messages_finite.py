"""Message.__post_init__ (shared/messages.py) rejects every non-finite float, on its fast path (scalar fields summed
in one go) and on its field-by-field path (lists, Optional fields, values of an unexpected type)."""

from __future__ import annotations

import math

import msgspec
import pytest
from deckland.services.estimator.core import PlatformEstimator
from deckland.services.estimator.params import EstimatorParams
from deckland.shared.messages import AutopilotOdometry, DeckState


def _deck() -> DeckState:
    d = PlatformEstimator(EstimatorParams()).step(1.0e9)
    return msgspec.structs.replace(d, forecast_down_m=[0.5, -0.25])


def _odo() -> AutopilotOdometry:
    return AutopilotOdometry(stamp_s=1.0, sample_time_s=1.0, time_boot_s=2.0, north_m=0.0, east_m=0.0, down_m=-1.0,
                             vn_mps=0.0, ve_mps=0.0, vd_mps=0.0, roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0)


@pytest.mark.parametrize("make", [_deck, _odo])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_every_float_field_must_be_finite(make, bad):
    msg = make()
    floats = [f.name for f in msgspec.structs.fields(msg) if isinstance(getattr(msg, f.name), float)]
    assert len(floats) >= 10
    for name in floats:
        with pytest.raises(ValueError, match=f"field `{name}` must be finite"):
            msgspec.structs.replace(msg, **{name: bad})


def test_list_items_huge_sums_and_odd_types():
    d = _deck()
    with pytest.raises(ValueError, match=r"field `forecast_down_m\[1\]` must be finite"):
        msgspec.structs.replace(d, forecast_down_m=[0.0, math.nan])
    # finite values whose sum overflows are accepted (the fast path falls back to the field-by-field check)
    big = msgspec.structs.replace(d, north_m=1e308, east_m=1e308)
    assert big.north_m == 1e308
    # an int where a float is expected is finite; a huge int cannot be summed with floats: still accepted
    assert msgspec.structs.replace(d, north_m=10**400).north_m == 10**400
    with pytest.raises(ValueError, match="field `down_m` must be finite"):
        msgspec.structs.replace(d, north_m="x", down_m=math.nan)  # type: ignore[arg-type]
    # decoding goes through the same check
    raw = msgspec.json.encode(d).replace(b'"down_m":0.0', b'"down_m":NaN')
    with pytest.raises((ValueError, msgspec.DecodeError)):
        msgspec.json.decode(raw, type=DeckState)
