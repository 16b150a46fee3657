"""Ground station pure parts: NED -> scene conversion, status rows (stale shown as stale), cylinders, history."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("viser")

from deckland.groundstation.frames import (  # noqa: E402
    body_attitude_to_scene,
    heading_to_scene,
    ned_array_to_scene,
    ned_to_scene,
    rotate,
)
from deckland.groundstation.state import (  # noqa: E402
    FSM,
    Cylinders,
    History,
    Store,
    Trail,
    cylinders_from,
    history_row,
    rows_to_html,
    scene_inputs,
    service_rows,
    status_rows,
)
from deckland.shared.messages import FsmState, Health, RtkSolution  # noqa: E402


def fsm(now: float, state: str = "HOVER", **kw) -> FsmState:
    base = dict(stamp_s=now, sample_time_s=now, state=state, time_in_state_s=3.0, land_requested=False,
                land_permission=False, permission_policy="thesis", retries=0, attempt=0, reason="", data_ok=True,
                engaged=True, height_ref_m=15.0, descent_rate_mps=0.0, use_filtered_deck=True,
                horizontal_error_m=0.5, height_above_deck_m=14.8)
    base.update(kw)
    return FsmState(**base)


def test_ned_to_scene_is_enu():
    assert ned_to_scene(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)
    arr = ned_array_to_scene(np.array([[[1.0, 2.0, 3.0], [4.0, 5.0, -6.0]]]))
    assert arr.tolist() == [[[2.0, 1.0, -3.0], [5.0, 4.0, 6.0]]]


@pytest.mark.parametrize("roll,pitch,yaw", [(0.0, 0.0, 0.0), (0.1, -0.2, 1.0), (0.0, 0.0, math.pi / 2),
                                            (0.3, 0.4, -2.5)])
def test_body_axes_land_where_ned_says(roll, pitch, yaw):
    q = body_attitude_to_scene(roll, pitch, yaw)
    # body forward axis in NED from the rotation matrix R_ned_body (first column)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    fwd_ned = (cy * cp, sy * cp, -sp)
    got = rotate(q, (1.0, 0.0, 0.0))
    assert got == pytest.approx(ned_to_scene(*fwd_ned), abs=1e-9)
    # body down (z) in level flight points to scene -z
    if roll == pitch == 0.0:
        assert rotate(q, (0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, -1.0), abs=1e-9)


def test_heading_east_points_scene_x():
    assert rotate(heading_to_scene(math.pi / 2), (1.0, 0.0, 0.0)) == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    assert rotate(heading_to_scene(0.0), (1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0), abs=1e-9)


def test_status_shows_fresh_values_and_stale_as_stale():
    st = Store()
    st.put(FSM, fsm(100.0, "DESCENT", land_requested=True), 100.0)
    rows = {r.label: r for r in status_rows(st.snapshot(), "hexa1", 100.5, 1.5)}
    assert rows["FSM state"].text.startswith("DESCENT")
    assert rows["Land permission"].text == "waiting"
    assert rows["Horizontal error"].text.startswith("0.50 m")
    rows = {r.label: r for r in status_rows(st.snapshot(), "hexa1", 102.0, 1.5)}
    assert rows["FSM state"].level == "stale" and "STALE" in rows["FSM state"].text
    assert "DESCENT" not in rows["FSM state"].text
    assert rows["Horizontal error"].text == "-"
    html_text = rows_to_html(list(rows.values()))
    assert 'data-level="stale"' in html_text


def test_rtk_rows_per_rover():
    st = Store()
    for rover, fix in (("hexa1", "fix"), ("platform", "float")):
        st.put_rtk(RtkSolution(stamp_s=0, sample_time_s=0, rover=rover, fix=fix, quality=1, num_sats=12,
                               lat_deg=0, lon_deg=0, height_m=0, north_m=1, east_m=2, down_m=-3,
                               has_velocity=False, sd_north_m=0, sd_east_m=0, sd_down_m=0, age_s=1.2, ratio=3,
                               source_format="llh"), 10.0)
    rows = {r.label: r for r in status_rows(st.snapshot(), "hexa1", 10.2, 1.0)}
    assert rows["RTK hexa1"].level == "ok" and "fix" in rows["RTK hexa1"].text
    assert rows["RTK platform"].level == "warn" and "1.2 s" in rows["RTK platform"].text
    inp = scene_inputs(st.snapshot(), "hexa1", 10.2, 1.0)
    assert inp.vehicle is not None and (inp.vehicle.north_m, inp.vehicle.source) == (1, "rtk")
    assert scene_inputs(st.snapshot(), "hexa1", 12.0, 1.0).vehicle is None


def test_service_rows_alive_dead_and_health():
    st = Store()
    st.set_alive("hexa1", "controller", True, 5.0)
    st.set_alive("sim", "sim", False, 5.0)
    st.put_health(Health(stamp_s=5, sample_time_s=5, service="controller", scope="hexa1", pid=1, uptime_s=1,
                         status="degraded", detail="no deck data"), 5.0)
    rows = {r.label: r for r in service_rows(st.snapshot(), 7.0)}
    assert rows["controller (hexa1)"].text == "alive, degraded: no deck data"
    assert rows["sim (sim)"].level == "bad" and rows["sim (sim)"].text.startswith("DEAD")


def test_cylinders_from_fsm_params_with_fallback():
    fb = Cylinders(1.5, 15.0, 1.5, 2.0, 4.0)
    assert cylinders_from(None, fb) is fb
    c = cylinders_from({"large_cylinder_radius_m": 2.5, "hover_height_m": 12.0, "small_cylinder_top_m": 5.0,
                        "kp": 1.0}, fb)
    assert (c.large_radius_m, c.large_top_m, c.small_top_m, c.small_bottom_m, c.source) == (2.5, 12.0, 5.0, 2.0, "fsm")
    assert cylinders_from({"kp": 1.0}, fb) is fb


def test_history_ring_and_window():
    h = History(5)
    st = Store()
    for k in range(8):
        st.put(FSM, fsm(float(k), "FINAL"), float(k))
        h.append(history_row(st.snapshot(), float(k), 1.0))
    cols = h.columns()
    assert cols["t"].tolist() == [3.0, 4.0, 5.0, 6.0, 7.0]
    assert set(cols["fsm_state"].tolist()) == {4.0}
    assert h.columns(since_t=6.0)["t"].tolist() == [6.0, 7.0]
    assert np.isnan(cols["vn_cmd_mps"]).all()


def test_trail_drops_old_points_and_decimates():
    tr = Trail(length_s=10.0, min_step_m=0.5)
    for k in range(30):
        tr.add(float(k), 0.1 * k, 0.0, 0.0)
    assert all(p[0] >= 19.0 for p in tr.points)
    assert tr.segments_ned().shape[1:] == (2, 3)


def test_plot_rows_drop_nan_samples():
    from deckland.groundstation.plots import finite_rows

    t = np.array([0.0, 1.0, 2.0, 3.0])
    out = finite_rows(t, np.array([1.0, np.nan, 3.0, 4.0]), np.array([1.0, 2.0, np.nan, 4.0]))
    assert out is not None and out[0].tolist() == [0.0, 3.0]
    assert finite_rows(t, np.full(4, np.nan)) is None


def test_ground_image_config(tmp_path):
    from deckland.groundstation.scene import GroundImage

    png = tmp_path / "map.png"
    import imageio.v3 as iio

    iio.imwrite(png, np.zeros((8, 16, 3), np.uint8))
    gi = GroundImage.from_config({"path": str(png), "south_west_ne_m": [-50, -100], "north_east_ne_m": [50, 100]})
    assert (gi.north_min_m, gi.east_min_m, gi.north_max_m, gi.east_max_m) == (-50, -100, 50, 100)
    gi = GroundImage.from_config({"path": str(png), "origin": "63.44,10.40,40", "south_west": [63.439, 10.398],
                                  "north_east": [63.441, 10.402]})
    assert gi.north_min_m == pytest.approx(-111.6, abs=1.0) and gi.east_max_m == pytest.approx(100.0, abs=1.5)
    with pytest.raises(ValueError, match="north_east must lie"):
        GroundImage.from_config({"path": str(png), "south_west_ne_m": [50, 0], "north_east_ne_m": [-50, 10]})
    with pytest.raises(ValueError, match="not found"):
        GroundImage.from_config({"path": str(tmp_path / "nope.png"), "south_west_ne_m": [0, 0],
                                 "north_east_ne_m": [1, 1]})


def test_ground_image_north_row_goes_to_north():
    """viser's image plane puts the first pixel row at -y (south in the scene): the PNG's top (north) row must end
    up last. Seen in a browser with a PNG whose north-east corner was marked red."""
    from deckland.groundstation.scene import ground_image_pixels

    img = np.zeros((4, 6, 4), np.uint8)
    img[0, -1] = (255, 0, 0, 255)  # north-east corner pixel of a north-up PNG
    out = ground_image_pixels(img)
    assert out.shape == (4, 6, 3)
    assert out[-1, -1].tolist() == [255, 0, 0] and out[0, -1].tolist() == [0, 0, 0]


def test_fsm_plot_axis_names_every_state():
    from deckland.groundstation.plots import fsm_axes
    from deckland.groundstation.state import FSM_STATES

    _, y = fsm_axes()
    assert list(y["values"]) == FSM_STATES and list(y["splits"]) == list(range(len(FSM_STATES)))


def test_plots_x_axis_is_the_window_and_follows_it():
    """A fixed x range [-window, 0] (viser's client mishandles an auto x range across updates; see plots.py)."""
    import viser
    from conftest import free_port
    from deckland.groundstation.plots import PlotsPanel
    from deckland.groundstation.state import History

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        panel = PlotsPanel(server.gui, 60.0)
        for h in panel.handles:
            assert tuple(h.scales["x"]["range"]) == (-60.0, 0.0) and h.scales["x"]["auto"] is False
        hist = History(100)
        for k in range(20):
            hist.append((100.0 + 0.1 * k, 1.0, 2.0, 0.0, 0.1, 0.2, 0.3, 2.0))
        panel.update(hist, 102.0, 30.0)
        assert tuple(panel.fsm.scales["x"]["range"]) == (-30.0, 0.0)
        assert tuple(panel.fsm.scales["y"]["range"]) == (-0.5, 8.5)  # the y scale is kept
        t, state = panel.fsm.data
        assert t[-1] == pytest.approx(-0.1) and set(state.tolist()) == {2.0}
    finally:
        server.stop()


def test_scene_panel_with_ground_image_and_inputs(tmp_path):
    """Build the real scene on a real viser server (no browser) and feed it one update."""
    import imageio.v3 as iio
    import viser
    from conftest import free_port
    from deckland.groundstation.params import GroundstationParams
    from deckland.groundstation.scene import GroundImage, ScenePanel
    from deckland.groundstation.state import Pose, SceneInputs

    png = tmp_path / "map.png"
    iio.imwrite(png, np.full((8, 16, 3), 200, np.uint8))
    gi = GroundImage.from_config({"path": str(png), "south_west_ne_m": [-50, -100], "north_east_ne_m": [50, 100]})
    port = free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        sp = ScenePanel(server, GroundstationParams(), gi)
        assert sp.image is not None
        sp.set_cylinders(Cylinders(2.0, 12.0, 1.0, 2.0, 4.0))
        assert sp.large.height == 12.0 and sp.small.height == pytest.approx(2.0)
        sp.update(SceneInputs(Pose(10.0, 20.0, -15.0, 0.1, 0.0, 0.5), Pose(9.0, 19.0, 0.2, yaw_rad=0.5), 1.5,
                              (1.0, 0.0, 0.5), (0.0, 5.0, 0.0)), "hexa1", 100.0)
        assert tuple(sp.vehicle.position) == (20.0, 10.0, 15.0)
        assert tuple(sp.world.position) == (-19.0, -9.0, 0.0)  # follow-ship: deck at the scene origin
        assert sp.vel_arrow.visible and sp.wind_arrow.visible
        assert sp.wind_label.text == "wind 5.0 m/s"
        assert np.allclose(sp.vel_arrow.points[0, 1] - sp.vel_arrow.points[0, 0], (0.0, 1.0, -0.5))
        sp.set_follow_ship(False)
        assert tuple(sp.world.position) == (0.0, 0.0, 0.0)
    finally:
        server.stop()


def test_banner_states():
    from deckland.groundstation.state import banner_html

    st = Store()
    assert "NO FSM DATA" in banner_html(st.snapshot(), 0.0, 1.0)
    st.put(FSM, fsm(10.0, "FINAL", land_permission=True), 10.0)
    b = banner_html(st.snapshot(), 10.2, 1.0)
    assert "FINAL" in b and "permission YES" in b
    assert "FSM STALE" in banner_html(st.snapshot(), 12.0, 1.0) and "FINAL" not in banner_html(st.snapshot(), 12.0, 1.0)
