"""SHOL output: relative wind over the deck (0 deg = on the bow), the polar chart's geometry, deck-motion statistics
from the simulator's own ship and wave model."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
from deckland.services.sim.params import SimParams
from deckland.services.sim.world import World

from deckland.envelope_deck import deck_motion, deck_record, relative_wind, true_wind
from deckland.envelope_stats import CellStats


def test_true_wind_for_a_wind_over_the_deck():
    # a still ship: the true wind is the relative one, turned by the heading
    assert true_wind(0.0, 6.0, 90.0, 0.0) == pytest.approx((6.0, 90.0))
    assert true_wind(90.0, 6.0, 90.0, 0.0) == pytest.approx((6.0, 180.0))  # on the starboard beam: from the south
    # 3 m/s ahead: 3 m/s over the deck from the bow is no true wind; 5 m/s is 2 m/s true from ahead
    assert true_wind(0.0, 3.0, 0.0, 3.0)[0] == pytest.approx(0.0, abs=1e-12)
    assert true_wind(0.0, 5.0, 0.0, 3.0) == pytest.approx((2.0, 0.0))
    # no wind over the deck: the air moves with the ship, a true wind from astern
    assert true_wind(123.0, 0.0, 0.0, 3.0) == pytest.approx((3.0, 180.0))
    for rel in range(0, 360, 30):
        speed, frm = true_wind(rel, 7.0, 40.0, 3.0)
        air = -speed * math.cos(math.radians(frm)), -speed * math.sin(math.radians(frm))
        ship = 3.0 * math.cos(math.radians(40.0)), 3.0 * math.sin(math.radians(40.0))
        w, r = relative_wind(*air, *ship, 40.0)
        assert w == pytest.approx(7.0) and (r - rel + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("rel", [0.0, 90.0, 210.0])
def test_the_simulated_wind_over_the_deck_is_the_cell(rel):
    """The World flown for a SHOL cell (straight route, heading 40 deg, 3 m/s) has that wind over its deck."""
    speed, frm = true_wind(rel, 8.0, 40.0, 3.0)
    p = SimParams(wind_mps=speed, wind_from_deg=frm, ship_speed_mps=3.0, route="straight", ship_heading_deg=40.0,
                  gusts=False, sea_state=2)
    w = World(p, 3)
    for _ in range(300):
        w.step(0.01)
    air_n, air_e, _ = w.wind.mean
    got = relative_wind(air_n, air_e, w.ship.vn_mps, w.ship.ve_mps, math.degrees(w.ship.heading_rad))
    assert got[0] == pytest.approx(8.0, abs=1e-6)
    assert (got[1] - rel + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-6)


def _cell(rel: float, wod: float, decision: str, sea: int = 4) -> CellStats:
    return CellStats("default", 5.0, sea, 10, 1.0, 0.5, 0.2, 0.3, 0.4, 30, 40, 0, 0, {}, decision=decision,
                     rel_wind_deg=rel, wind_over_deck_mps=wod)


def test_shol_limits_are_contiguous_from_calm():
    from deckland.envelope_plots import shol_limits

    cells = [_cell(0, 0, "pass"), _cell(0, 4, "pass"), _cell(0, 8, "undecided"), _cell(0, 12, "fail"),
             _cell(90, 0, "undecided"), _cell(90, 4, "fail"), _cell(90, 8, "undecided"),
             _cell(180, 0, "fail"), _cell(180, 4, "pass")]
    lim = shol_limits(cells)
    assert lim["0"] == {"proven_mps": 4, "not_refuted_mps": 8}
    assert lim["90"] == {"proven_mps": None, "not_refuted_mps": 0}  # the 8 m/s beyond a failure does not count
    assert lim["180"] == {"proven_mps": None, "not_refuted_mps": None}


def test_chart_geometry_bow_at_the_top_starboard_to_the_right(tmp_path):
    from deckland.envelope_plots import shol_charts, shol_figure

    cells = [_cell(rel, wod, "pass" if wod <= 4 else "undecided", sea) for sea in (4, 5)
             for rel in range(0, 360, 30) for wod in (0, 4, 8)]
    fig = shol_figure("default", cells, {})
    ax = fig.axes[0]
    assert ax.get_theta_offset() == pytest.approx(math.pi / 2) and ax.get_theta_direction() == -1
    fig.canvas.draw()
    centre = ax.transData.transform((0.0, 0.0))

    def at(rel_deg: float) -> np.ndarray:
        (line,) = [ln for ln in ax.get_lines() if ln.get_gid() == f"cell-{rel_deg:g}-8"]
        th, r = line.get_data()
        return ax.transData.transform((th[0], r[0])) - centre

    bow, stbd, stern, port = at(0), at(90), at(180), at(270)
    assert bow[1] > 0 and abs(bow[0]) < 1e-6 * abs(bow[1]) + 1e-6  # straight up
    assert stbd[0] > 0 and abs(stbd[1]) < 1e-3 * stbd[0]  # starboard to the right (clockwise)
    assert stern[1] < 0 and port[0] < 0
    # the shaded wedge of the bow is centred on it
    (bar,) = [p for p in ax.patches if p.get_gid() == "safe-proven_mps-0"]
    verts = bar.get_path().vertices
    assert bar.get_x() == pytest.approx(-math.radians(15)) and bar.get_width() == pytest.approx(math.radians(30))
    assert len(verts) > 0
    paths = shol_charts(tmp_path, "default", cells, {})
    assert [p.suffix for p in paths] == [".svg", ".png"] and all(p.stat().st_size > 1000 for p in paths)


def test_deck_record_is_the_worlds_deck():
    """The record replays the World's own sea and ship for the seed (the same deck the landing flies on)."""
    p = SimParams(sea_state=5, ship_speed_mps=3.0, route="straight", wave_from_deg=30.0)
    w = World(p, 11)
    rec = deck_record(p, 11, duration_s=2.0, rate_hz=10.0)
    for _ in range(200):
        w.step(0.01)
    _n, _e, _d, _vn, _ve, _vd, roll, pitch, heave = w.deck_state()
    t, h, _hr, r, pt = rec[-1]
    assert t == pytest.approx(2.0)
    assert (h, r, pt) == (pytest.approx(heave, abs=1e-6), pytest.approx(roll, abs=1e-6), pytest.approx(pitch, abs=1e-6))


def test_deck_motion_statistics():
    calm = deck_motion(msgspec.structs.replace(SimParams(), sea_state=0), 1, duration_s=60.0)
    assert calm.heave_rate_rms_mps == 0.0 and calm.heave_peak_to_peak_m == 0.0 and calm.within_stanag_4154
    base = SimParams(ship_speed_mps=3.0, route="straight", wave_from_deg=30.0)
    m4 = deck_motion(msgspec.structs.replace(base, sea_state=4), 1)
    m6 = deck_motion(msgspec.structs.replace(base, sea_state=6), 1)
    assert m4.duration_s == 600.0
    assert 0 < m4.heave_rate_rms_mps < m6.heave_rate_rms_mps and m4.roll_rms_deg < m6.roll_rms_deg
    assert m4.heave_rate_max_mps > 2 * m4.heave_rate_rms_mps
    # the heave's 10-minute peak-to-peak is about (a bit above) Hs times the ship's response: below 2 Hs
    assert 0.5 < m6.heave_peak_to_peak_m < 2 * 5.0
    # head seas in the long-crested model: no roll
    head = deck_motion(msgspec.structs.replace(base, sea_state=4, wave_from_deg=0.0), 1)
    assert head.roll_rms_deg == pytest.approx(0.0, abs=1e-9)
