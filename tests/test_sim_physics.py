"""Physics of the simulated world: Dryden gusts, Pierson-Moskowitz waves, ship route, contact, drag, determinism,
hover in wind, and the cost of a step."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from deckland.services.sim import autopilot as A
from deckland.services.sim.contact import ContactState, classify
from deckland.services.sim.params import SEA_STATE_HS_M, SimParams
from deckland.services.sim.ship import Ship
from deckland.services.sim.vehicle import RigidBody
from deckland.services.sim.waves import Sea, pm_peak_frequency, pm_spectrum
from deckland.services.sim.wind import L_U_M, L_V_M, L_W_M, SIGMA, Wind


# ------------------------------------------------------------------------------------------------------ wind
def _gust_series(dt: float, n: int, mean_mps: float, turbulence: str = "light", seed: int = 1) -> np.ndarray:
    w = Wind(np.random.default_rng(seed), mean_mps, 270.0, True, turbulence, speed_filter_s=1e-3)
    out = np.empty((n, 3))
    for i in range(n):
        w.step(dt)
        out[i] = w.gust_uvw
    return out


def _autocorr(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x) * len(x) / (len(x) - lag))


@pytest.mark.parametrize("dt", [0.005, 0.1])
def test_dryden_variance_matches_theory_at_any_step(dt):
    """Exact discretisation: the gust variance is sigma^2 at a fine and at a coarse step (light and moderate)."""
    v = 20.0  # bandwidth speed: correlation times L/V = 10 s (u, v) and 2.5 s (w)
    for turb, seed in (("light", 1), ("moderate", 2)):
        g = _gust_series(dt, int(round(8000.0 / dt)) if dt > 0.05 else int(round(1200.0 / dt)), v, turb, seed)
        su, sv, sw = SIGMA[turb]
        std = g.std(axis=0)
        # w decorrelates fast: tight; u, v: fewer independent samples in the shorter (fine-step) run
        tol_uv = 0.12 if dt > 0.05 else 0.30
        assert abs(std[2] / sw - 1.0) < (0.06 if dt > 0.05 else 0.12), (turb, std)
        assert abs(std[0] / su - 1.0) < tol_uv and abs(std[1] / sv - 1.0) < tol_uv, (turb, std)


def test_dryden_bandwidth_and_spectrum_shape():
    """Autocorrelation at the lag L/V: u (first order) e^-1 = 0.37, v and w (Dryden lateral)
    (1 - 1/2) e^-1 = 0.18; and the correlation time scales with 1/V (gusts carried past by the mean wind)."""
    dt = 0.1
    v = 20.0
    g = _gust_series(dt, 80000, v, seed=5)
    ru = _autocorr(g[:, 0], int(round(L_U_M / v / dt)))
    rv = _autocorr(g[:, 1], int(round(L_V_M / v / dt)))
    rw = _autocorr(g[:, 2], int(round(L_W_M / v / dt)))
    assert abs(ru - math.exp(-1)) < 0.08, ru
    assert abs(rv - 0.5 * math.exp(-1)) < 0.08, rv
    assert abs(rw - 0.5 * math.exp(-1)) < 0.05, rw
    # twice the speed -> the w correlation at a fixed lag drops as for a process twice as fast
    g2 = _gust_series(dt, 20000, 2 * v, seed=6)
    lag = int(round(L_W_M / v / dt))
    r2 = _autocorr(g2[:, 2], lag)
    expect = (1 - 2.0 / 2) * math.exp(-2.0)  # a tau = 2: (1 - a tau / 2) e^{-a tau}
    assert abs(r2 - expect) < 0.05 and r2 < rw - 0.1
    # PSD of w against |H_w|^2 at low and high frequency (one-sided, Welch-like averaging)
    x = g[:, 2]
    nseg = 256
    segs = x[: len(x) // nseg * nseg].reshape(-1, nseg)
    ps = np.mean(np.abs(np.fft.rfft((segs - segs.mean(axis=1, keepdims=True)) * np.hanning(nseg), axis=1)) ** 2,
                 axis=0)
    f = np.fft.rfftfreq(nseg, dt)
    ps *= 2.0 * dt / np.sum(np.hanning(nseg) ** 2)  # one-sided PSD per Hz
    om = 2 * math.pi * f
    a = v / L_W_M
    b = a / math.sqrt(3.0)
    sw = SIGMA["light"][2]
    theory = sw ** 2 * (3 * a / math.pi) * (om ** 2 + b ** 2) / (om ** 2 + a ** 2) ** 2 * 2 * math.pi  # per Hz
    for fq in (0.05, 0.3, 1.0):
        k = int(np.argmin(np.abs(f - fq)))
        assert 0.6 < ps[k] / theory[k] < 1.6, (fq, ps[k], theory[k])


def test_mean_wind_direction_is_from():
    w = Wind(np.random.default_rng(0), 10.0, 90.0)  # from the east -> blows toward the west
    vn, ve, vd = w.velocity
    assert abs(vn) < 1e-9 and abs(ve + 10.0) < 1e-9 and vd == 0.0


# ------------------------------------------------------------------------------------------------------ waves
@pytest.mark.parametrize("sea_state", [2, 4, 6])
def test_pierson_moskowitz_reproduces_hs(sea_state):
    hs = SEA_STATE_HS_M[sea_state]
    # the spectrum itself: m0 = Hs^2 / 16
    wgrid = np.linspace(0.05, 20.0, 200000)
    m0 = float(np.trapezoid(pm_spectrum(wgrid, hs), wgrid))
    assert abs(4 * math.sqrt(m0) / hs - 1.0) < 0.01
    sea = Sea(np.random.default_rng(sea_state), sea_state, n_components=48)
    t = np.arange(0.0, 4000.0, 0.25)
    eta = np.array([sea.surface(x, 0.0, 0.0) for x in t])
    assert abs(4 * eta.std() / hs - 1.0) < 0.05
    # spectral peak where PM puts it
    nseg = 1024
    segs = eta[: len(eta) // nseg * nseg].reshape(-1, nseg)
    ps = np.mean(np.abs(np.fft.rfft(segs * np.hanning(nseg), axis=1)) ** 2, axis=0)
    om = 2 * math.pi * np.fft.rfftfreq(nseg, 0.25)
    wp = pm_peak_frequency(hs)
    k = int(np.argmax(ps[1:])) + 1
    assert abs(om[k] / wp - 1.0) < 0.2, (om[k], wp)


def test_ship_heave_smaller_and_slower_than_waves():
    sea = Sea(np.random.default_rng(3), 4)
    t = np.arange(0.0, 3000.0, 0.1)
    eta = np.array([sea.surface(x, 0.0, 0.0) for x in t])
    deck = np.array([sea.deck(x, 0.0, 0.0, 0.0) for x in t])
    heave, heave_rate = deck[:, 0], deck[:, 1]
    assert heave.std() < 0.8 * eta.std()

    def zero_up_period(x: np.ndarray) -> float:
        c = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
        return 0.1 * float(np.mean(np.diff(c)))

    assert zero_up_period(heave) > zero_up_period(eta)
    # analytic heave rate = numerical derivative
    assert np.max(np.abs(np.gradient(heave, 0.1)[5:-5] - heave_rate[5:-5])) < 0.02 * heave_rate.std() + 0.01
    # calm sea: no motion at all
    calm = Sea(np.random.default_rng(3), 0)
    assert calm.deck(12.3, 5.0, 5.0, 1.0) == (0.0,) * 6 and calm.surface(1.0, 0.0, 0.0) == 0.0


# ------------------------------------------------------------------------------------------------------ ship
def test_ship_turns_every_period():
    s = Ship(np.random.default_rng(0), 0.0, 0.0, 0.0, 5.0, "turning", turn_period_s=50.0, turn_angle_deg=30.0,
             turn_rate_deg_s=3.0)
    dt = 0.02
    turning, heading = [], []
    for _ in range(int(260 / dt)):
        s.step(dt)
        turning.append(abs(s.yaw_rate_radps) > 1e-6)
        heading.append(math.degrees(s.heading_rad))
    t = (np.arange(len(turning)) + 1) * dt
    turning = np.array(turning)
    starts = t[1:][turning[1:] & ~turning[:-1]]
    assert np.allclose(starts, [50.0, 100.0, 150.0, 200.0, 250.0], atol=0.05), starts
    ends = t[:-1][turning[:-1] & ~turning[1:]]
    assert np.allclose(ends[:4] - starts[:4], 10.0, atol=0.1)  # 30 deg at 3 deg/s
    h = np.array(heading)
    side = s.turn_side(1)
    assert abs(h[int(75 / dt)] - 30.0 * side) < 0.1 and abs(h[int(125 / dt)]) < 0.1  # alternating sides
    # speed over ground is the configured speed
    s2 = Ship(np.random.default_rng(0), 0.0, 0.0, 90.0, 4.0)
    for _ in range(500):
        s2.step(0.02)
    assert abs(s2.east_m - 40.0) < 1e-6 and abs(s2.north_m) < 1e-6


# ------------------------------------------------------------------------------------------------------ contact
def _state(err=0.2, closing=0.5, rel=0.5, tilt=0.05, surface="deck") -> ContactState:
    return ContactState(err, closing, rel, 0.02, tilt, tilt, surface)


def test_classify_outcomes():
    lim = dict(deck_radius_m=1.5, landed_speed_limit_mps=1.0, crash_speed_mps=3.0, crash_tilt_rad=math.radians(35))
    assert classify(_state(), 1.0, **lim).outcome == "landed"
    assert classify(_state(closing=1.5, rel=1.5), 1.0, **lim).outcome == "hard_landing"
    assert classify(_state(err=1.6), 1.0, **lim).outcome == "missed_deck"
    assert classify(_state(err=9.0, surface="sea"), 1.0, **lim).outcome == "missed_deck"
    assert classify(_state(closing=3.5, rel=3.5), 1.0, **lim).outcome == "crashed"
    assert classify(_state(tilt=math.radians(50)), 1.0, **lim).outcome == "crashed"
    ev = classify(_state(err=0.4, closing=0.3), 7.5, **lim)
    assert (ev.sim_time_s, ev.touchdown_error_m, ev.touchdown_rel_vz_mps) == (7.5, 0.4, 0.3)


def _drop(height_m: float, north_off: float = 0.0, roll_deg: float = 0.0, ship_speed: float = 0.0, **kw):
    """Release the (disarmed) vehicle above the deck and let it fall onto whatever is below."""
    from deckland.services.sim.world import World

    w = World(SimParams(ship_speed_mps=ship_speed, **kw), seed=1)
    b = w.body
    d = w.deck_state()
    w.on_deck = False
    w._flown = True
    b.n, b.e = d[0] + north_off, d[1]
    b.d_ = d[2] - w.params.gear_height_m - height_m
    b.vn, b.ve, b.vd = d[3], d[4], d[5]
    b.roll = math.radians(roll_deg)
    for _ in range(400):
        if w.contact:
            break
        w.step(0.005)
    return w


def test_contact_outcomes_from_constructed_states():
    w = _drop(0.02)
    assert w.contact.outcome == "landed" and w.on_deck
    assert abs(w.contact.touchdown_rel_vz_mps - math.sqrt(2 * 9.81 * 0.02)) < 0.1
    assert _drop(0.15).contact.outcome == "hard_landing"  # 1.7 m/s
    assert _drop(0.8).contact.outcome == "crashed"  # 4 m/s
    assert _drop(0.02, roll_deg=50.0).contact.outcome == "crashed"
    w = _drop(0.02, north_off=3.0)
    assert w.contact.outcome == "missed_deck" and "outside the landing circle" in w.contact.detail
    w = _drop(0.02, north_off=12.0)  # beyond the ship's deck (6 m): down to the sea, 3 m below
    assert w.contact.outcome == "missed_deck" and "sea" in w.contact.detail and w.in_sea


def test_vehicle_rests_on_the_moving_deck():
    from deckland.services.sim.world import World

    w = World(SimParams(ship_speed_mps=5.0, ship_heading_deg=45.0, sea_state=4, route="turning"), seed=2)
    for _ in range(int(60 / 0.02)):
        w.step(0.02)
    s = w.snapshot()
    assert s.on_deck and w.contact is None  # before takeoff: riding on the deck, not a contact
    assert math.hypot(s.vehicle_north_m - s.deck_north_m, s.vehicle_east_m - s.deck_east_m) < 0.05
    assert abs(s.vehicle_vn_mps - s.deck_vn_mps) < 0.05 and abs(s.vehicle_vd_mps - s.deck_vd_mps) < 0.05
    assert abs(s.vehicle_down_m + w.params.gear_height_m - s.deck_down_m) < 0.05
    # after a drop-landing it moves with the ship as well
    w = _drop(0.02, ship_speed=5.0)
    for _ in range(500):
        w.step(0.01)
    s = w.snapshot()
    assert s.on_deck and abs(s.vehicle_vn_mps - 5.0) < 1e-6 and abs(s.vehicle_north_m - s.deck_north_m) < 0.05


# ------------------------------------------------------------------------------------------------------ drag
def test_drag_opposes_air_relative_velocity():
    b = RigidBody(rotor_drag_nspm=0.8)
    rng = np.random.default_rng(4)
    for _ in range(200):
        b.roll, b.pitch, b.yaw = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-3, 3)
        b.vn, b.ve, b.vd = rng.normal(0, 5, 3)
        wind = tuple(rng.normal(0, 5, 3))
        f = b.drag_force(wind)
        rel = (b.vn - wind[0], b.ve - wind[1], b.vd - wind[2])
        assert np.dot(f, rel) < 0.0
    # still air, vehicle flying north: drag south; hovering in a wind toward the east: pushed east
    b.roll = b.pitch = b.yaw = 0.0
    b.vn, b.ve, b.vd = 5.0, 0.0, 0.0
    fn, fe, _ = b.drag_force((0.0, 0.0, 0.0))
    assert fn < 0 and abs(fe) < 1e-12
    b.vn = 0.0
    fn, fe, _ = b.drag_force((0.0, 5.0, 0.0))
    assert fe > 0 and abs(fn) < 1e-12
    # quadratic frame drag: eq 3.11 with C_d 1.05 on the 0.28 x 0.18 m front area
    b0 = RigidBody(rotor_drag_nspm=0.0)
    b0.vn = 10.0
    assert abs(-b0.drag_force((0.0, 0.0, 0.0))[0] - 0.5 * 1.225 * 1.05 * 0.28 * 0.18 * 100.0) < 1e-9


def test_mixer_is_consistent():
    b = RigidBody()
    b.allocate(b.mass * 9.81, 0.1, -0.2, 0.01)
    assert abs(b.thrust_n - b.mass * 9.81) < 1e-9
    assert np.allclose(b.tau, (0.1, -0.2, 0.01), atol=1e-9)
    b.allocate(10 * b.thrust_max_n, 0.0, 0.0, 0.0)  # saturates at full thrust
    assert abs(b.thrust_n - b.thrust_max_n) < 1e-6


# ------------------------------------------------------------------------------------------------------ world
def _fly_sequence(w, seconds: float, sp=(0.0, 0.0, 0.0), dt=0.01):
    for k in range(int(round(seconds / dt))):
        if k % max(1, int(round(0.1 / dt))) == 0:
            w.autopilot.set_position_target_local_ned(1, 3527, 0, 0, 0, *sp, 0, 0, 0, 0, 0)
        w.step(dt)


def _airborne(params: SimParams, seed: int, alt: float = 10.0, dt: float = 0.01):
    from deckland.services.sim.world import World

    w = World(params, seed)
    ap = w.autopilot
    ap.set_mode(A.GUIDED)
    ap.arm(True)
    ap.takeoff(alt)
    for _ in range(int(round((6.0 + alt / 2.0) / dt))):
        w.step(dt)
    return w


def test_determinism_same_seed_same_trajectory():
    p = SimParams(wind_mps=6.0, wind_from_deg=200.0, gusts=True, sea_state=4, ship_speed_mps=4.0, route="turning")
    runs = []
    for seed in (7, 7, 8):
        w = _airborne(p, seed)
        _fly_sequence(w, 10.0, (1.0, -0.5, 0.0))
        s = w.snapshot()
        runs.append((s.vehicle_north_m, s.vehicle_east_m, s.vehicle_down_m, s.wind_n_mps, s.deck_down_m,
                     s.ship_heading_rad))
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


@pytest.mark.parametrize("dt", [0.005, 0.02])
def test_hover_holds_position_in_wind(dt):
    """8 m/s wind from the east with light gusts: zero-velocity setpoints hold position (SITL: 0.02-0.04 m RMS)."""
    p = SimParams(wind_mps=8.0, wind_from_deg=90.0, gusts=True, ship_deck_radius_m=50.0)
    w = _airborne(p, 3, dt=dt)
    _fly_sequence(w, 10.0, dt=dt)
    pos, rolls = [], []
    for _ in range(30):
        _fly_sequence(w, 1.0, dt=dt)
        pos.append((w.body.n, w.body.e, w.body.d_))
        rolls.append(w.body.roll)
    pos = np.array(pos)
    err = np.hypot(pos[:, 0] - pos[:, 0].mean(), pos[:, 1] - pos[:, 1].mean())
    assert np.sqrt(np.mean(err ** 2)) < 0.3 and err.max() < 0.6
    assert pos[:, 2].std() < 0.2
    assert math.degrees(np.mean(rolls)) > 8.0  # leaning into the wind (from the east: right side down)
    assert w.contact is None


def test_stable_and_consistent_across_step_sizes():
    p = SimParams(wind_mps=5.0, gusts=False, sea_state=3, ship_speed_mps=3.0)
    finals = []
    for dt in (0.005, 0.01, 0.02):
        w = _airborne(p, 1, dt=dt)
        _fly_sequence(w, 10.0, (3.0, 1.0, -0.5), dt=dt)
        finals.append((w.body.n, w.body.e, w.body.d_, w.body.vn, w.body.ve))
        assert max(abs(w.body.p), abs(w.body.q), abs(w.body.r)) < 0.5
    f = np.array(finals)
    assert np.ptp(f[:, :3], axis=0).max() < 0.5 and np.ptp(f[:, 3:], axis=0).max() < 0.1


def test_steps_per_second_report():
    """Not a timing assertion: prints the cost of a step for the lockstep tool's budget."""
    p = SimParams(wind_mps=6.0, gusts=True, sea_state=4, ship_speed_mps=5.0, route="turning")
    w = _airborne(p, 1, dt=0.02)
    n = 5000
    t0 = time.perf_counter()
    for k in range(n):
        if k % 5 == 0:
            w.autopilot.set_position_target_local_ned(1, 3527, 0, 0, 0, 1.0, 0.0, 0.0, 0, 0, 0, 0, 0)
        w.step(0.02)
    el = time.perf_counter() - t0
    print(f"World.step: {n / el:.0f} steps/s = {n * 0.02 / el:.0f}x real time at dt 0.02 s (one core)")
    assert w.t_s > 0


def test_takeoff_bounce_is_not_a_contact_event():
    """A deck that catches the vehicle again just after lift-off is part of the takeoff, not a landing."""
    from deckland.services.sim.world import World

    w = World(SimParams(), seed=1)
    b = w.body
    d = w.deck_state()
    w.on_deck, w._flown, w._clear_of_deck = False, True, False  # just lifted off, 0.1 m up, falling back
    b.d_ = d[2] - w.params.gear_height_m - 0.1
    for _ in range(200):
        w.step(0.005)
    assert w.on_deck and w.contact is None and w.takeoff_recontacts == 1
    w.on_deck, w._flown, w._clear_of_deck = False, True, False
    b.d_ = d[2] - w.params.gear_height_m - 0.6  # once clear of the deck, a contact is an event
    for _ in range(200):
        w.step(0.005)
    assert w.contact is not None and w.contact.outcome == "crashed" and w.takeoff_recontacts == 1  # 3.4 m/s
