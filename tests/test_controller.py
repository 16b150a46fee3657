"""Controller core: PID and anti-windup, accumulating clamped integral, target-velocity feedforward, saturation,
safety holds, autopilot-odometry fallback with the estimated offset, touchdown, yaw modes.

Closed-loop tests fly the core against a plant that behaves like ArduCopter's GUIDED velocity loop (0.39 s delay,
first order 0.47 s, acceleration limits 2.5 m/s^2 horizontal, 1 m/s^2 vertical)."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest
from deckland.services.controller.core import (
    Controller,
    ControllerInputs,
    HorizontalPid,
    forecast_accel,
    forecast_rate,
)
from deckland.services.controller.params import ControllerParams
from deckland.services.sim.params import SimParams
from deckland.shared.deck import VEHICLE_HEIGHT_OFFSET_M
from deckland.shared.messages import AutopilotOdometry, DeckState, FsmState, RtkSolution
from deckland.shared.params import ParamError, load, update

T0 = 1.7e9
THESIS_SIM = dict(kp_alt=1.3, ki_alt=0.3, kd_alt=0.7, kp_horizontal=0.87, ki_horizontal=0.06, kd_horizontal=0.79)


class GuidedPlant:
    """ArduCopter GUIDED velocity loop: transport delay, first-order lag, acceleration limits."""

    def __init__(self, pos=(0.0, 0.0, 0.0), tau=0.47, delay=0.39, a_h=2.5, a_v=1.0, dt=0.01):
        self.tau, self.a_h, self.a_v, self.dt = tau, a_h, a_v, dt
        self.buf = collections.deque([np.zeros(3)] * max(1, round(delay / dt)))
        self.pos = np.array(pos, float)
        self.vel = np.zeros(3)

    def step(self, cmd) -> None:
        self.buf.append(np.asarray(cmd, float))
        c = self.buf.popleft()
        acc = (c - self.vel) / self.tau
        ah = math.hypot(acc[0], acc[1])
        if ah > self.a_h:
            acc[:2] *= self.a_h / ah
        acc[2] = min(max(acc[2], -self.a_v), self.a_v)
        self.vel = self.vel + acc * self.dt
        self.pos = self.pos + self.vel * self.dt


#: the test plants fly a point at the RTK position: no antenna offset above the feet (the default's 0.15 m is the
#: sim's hexa; test_heights_above_the_deck_are_the_feet_s checks it)
AT_FEET = {"vehicle_height_offset_m": 0.0}


def fsm(now, **kw) -> FsmState:
    d = dict(state="HOVER", time_in_state_s=1.0, land_requested=False, land_permission=False,
             permission_policy="thesis", retries=0, attempt=0, reason="", data_ok=True, engaged=True,
             height_ref_m=10.0, descent_rate_mps=0.0, use_filtered_deck=False)
    d.update(kw)
    return FsmState(stamp_s=now, sample_time_s=now, **d)


def deck(now, n=0.0, e=0.0, d=0.0, vn=0.0, ve=0.0, vd=0.0, filt=None, valid=True, fc=(), heading=0.0) -> DeckState:
    return DeckState(stamp_s=now, sample_time_s=now, valid=valid, north_m=n, east_m=e, down_m=d, vn_mps=vn,
                     ve_mps=ve, vd_mps=vd, down_filtered_m=d if filt is None else filt, mean_down_m=d,
                     heave_up_m=0.0, heave_sigma_m=0.0, heading_rad=heading, speed_mps=math.hypot(vn, ve),
                     rtk_fix="fix", forecast_down_m=list(fc))


def rtk(now, pos, vel, fix="fix") -> RtkSolution:
    return RtkSolution(stamp_s=now, sample_time_s=now, rover="hexa1", fix=fix, quality=1, num_sats=12,
                       lat_deg=0.0, lon_deg=0.0, height_m=0.0, north_m=float(pos[0]), east_m=float(pos[1]),
                       down_m=float(pos[2]), has_velocity=True, vn_mps=float(vel[0]), ve_mps=float(vel[1]),
                       vd_mps=float(vel[2]), sd_north_m=0.01, sd_east_m=0.01, sd_down_m=0.02, age_s=1.0, ratio=5.0,
                       source_format="llh")


def odo(now, pos, vel, offset=(0.0, 0.0, 0.0), yaw=0.0) -> AutopilotOdometry:
    """Odometry in the autopilot's local NED: RTK NED minus ``offset``."""
    return AutopilotOdometry(stamp_s=now, sample_time_s=now, time_boot_s=now - T0, north_m=float(pos[0] - offset[0]),
                             east_m=float(pos[1] - offset[1]), down_m=float(pos[2] - offset[2]),
                             vn_mps=float(vel[0]), ve_mps=float(vel[1]), vd_mps=float(vel[2]), roll_rad=0.0,
                             pitch_rad=0.0, yaw_rad=yaw)


def fly(params: ControllerParams, deck_fn, fsm_kw=None, duration_s=40.0, start=(0.0, 0.0, -10.0), rate_hz=25.0,
        plant_kw=None, on_step=None):
    """Closed loop; deck_fn(t) -> (n, e, d, vn, ve, vd). Returns (controller, log rows:
    t, vehicle n e d, deck n e d, cmd vn ve vd)."""
    ctl = Controller(params)
    pl = GuidedPlant(pos=start, **(plant_kw or {}))
    t, next_t, cmd, log = 0.0, 0.0, np.zeros(3), []
    while t < duration_s:
        if t >= next_t - 1e-9:
            next_t += 1.0 / rate_hz
            n, e, d, vn, ve, vd = deck_fn(t)
            fc = [deck_fn(t + 0.25 * k)[2] for k in range(25)]
            now = T0 + t
            inp = ControllerInputs(fsm=fsm(now, **(fsm_kw or {})), deck=deck(now, n, e, d, vn, ve, vd, fc=fc),
                                   rtk=rtk(now, pl.pos, pl.vel), odometry=odo(now, pl.pos, pl.vel))
            c = ctl.step(inp, now)
            if on_step is not None:
                on_step(t, ctl, c)
            cmd = np.array([c.vn_mps, c.ve_mps, c.vd_mps])
            log.append((t, *pl.pos, n, e, d, *cmd))
        pl.step(cmd)
        t += 0.01
    return ctl, np.array(log)


def still_deck(n=0.0, e=0.0, d=0.0):
    return lambda t: (n, e, d, 0.0, 0.0, 0.0)


# ------------------------------------------------------------------ PID on the GUIDED-like plant


def test_default_gains_step_response_on_guided_plant():
    # 5 m north + 3 m climb (deck at 0, vehicle at 10 m -> hold 13 m)
    _, log = fly(load(ControllerParams, AT_FEET), still_deck(5.0, 0.0, 0.0), fsm_kw=dict(height_ref_m=13.0))
    t, n, z = log[:, 0], log[:, 1], log[:, 3]
    assert (n.max() - 5.0) / 5.0 < 0.08, "horizontal overshoot"
    assert ((-13.0) - z.min()) / 3.0 < 0.10, "altitude overshoot"
    late = t > 12.0
    assert np.all(np.abs(n[late] - 5.0) < 0.25) and np.all(np.abs(z[late] + 13.0) < 0.15)
    assert abs(n[-1] - 5.0) < 0.03 and abs(z[-1] + 13.0) < 0.03


def test_default_gains_stay_damped_with_more_lag_than_nominal():
    # 0.6 s delay + 0.7 s lag (a slower vehicle than nominal) must not oscillate
    _, log = fly(load(ControllerParams, AT_FEET), still_deck(2.0, 0.0, 0.0), fsm_kw=dict(height_ref_m=11.0),
                 plant_kw=dict(delay=0.6, tau=0.7))
    late = log[log[:, 0] > 25.0]
    assert np.ptp(late[:, 1]) < 0.05 and np.ptp(late[:, 3]) < 0.05
    assert log[:, 1].max() - 2.0 < 0.3


def test_anti_windup_bounds_the_integral_while_saturated_and_recovers():
    # a 30 m climb saturates the ascent limit for seconds; thesis altitude gains (Ki 0.3) wind up without help
    integrals = []

    def watch(t, ctl, c):
        integrals.append((t, ctl.alt.integral, c.vd_mps))

    def overshoot(p):
        integrals.clear()
        _, log = fly(p, still_deck(0.0, 0.0, 0.0), fsm_kw=dict(height_ref_m=40.0), duration_s=60.0, on_step=watch)
        return ((-40.0) - log[:, 3].min()), np.array(integrals), log

    # integral zone off: the back-calculation alone must do it
    p = load(ControllerParams, {**AT_FEET, **THESIS_SIM, "max_integral_alt_mps": 5.0, "integral_zone_alt_m": 1000.0})
    ovs_aw, ints, log = overshoot(p)
    sat = ints[:, 2] <= -p.max_ascent_mps + 1e-9
    assert sat.sum() > 50, "the climb should saturate the ascent limit"
    # while saturated the integral does not wind up
    assert np.abs(ints[sat, 1]).max() < 0.2
    ovs_none, ints_none, _ = overshoot(update(p, {"antiwindup": False}))  # clamp only
    ovs_pd, _, _ = overshoot(update(p, {"ki_alt": 0.0}))  # no integrator at all: what the plant alone gives
    print(f"overshoot after a 30 m climb: {ovs_aw:.2f} m with anti-windup, {ovs_none:.2f} m clamp only, "
          f"{ovs_pd:.2f} m without integrator; max |I| {np.abs(ints[:, 1]).max():.2f} vs "
          f"{np.abs(ints_none[:, 1]).max():.2f} m/s")
    assert np.abs(ints_none[:, 1]).max() == pytest.approx(p.max_integral_alt_mps)  # winds up to the clamp
    assert ovs_aw < ovs_pd + 0.2  # the integrator adds (almost) nothing to the overshoot
    assert ovs_none > ovs_aw + 1.0
    assert abs(log[-1, 3] + 40.0) < 0.05  # recovered to the reference
    # the defaults on the same climb
    ovs_def, _, _ = overshoot(load(ControllerParams, AT_FEET))
    assert ovs_def < 0.5


def test_horizontal_integral_accumulates_and_is_clamped():
    p = load(ControllerParams, {**AT_FEET, "ki_horizontal": 0.1, "max_integral_horizontal_mps": 1.5,
                                "integral_zone_horizontal_m": 1000.0})
    pid = HorizontalPid()
    err = np.array([1.0, -2.0])
    for _ in range(100):  # 4 s at 25 Hz
        pid.step(p, err, np.zeros(2), np.zeros(2), 0.04)
    # accumulated: Ki * e * t (Algorithm 1's bug would give one step's worth, Ki * e * dt)
    assert np.allclose(pid.integral, [0.4, -0.8])
    for _ in range(1000):
        pid.step(p, err, np.zeros(2), np.zeros(2), 0.04)
    assert np.allclose(pid.integral, [1.5, -1.5])
    # the integral zone: an axis whose error is outside it does not accumulate
    pid.reset()
    p = update(p, {"integral_zone_horizontal_m": 1.5})
    pid.step(p, err, np.zeros(2), np.zeros(2), 0.04)
    assert np.allclose(pid.integral, [0.004, 0.0])


def test_target_velocity_feedforward_gives_zero_steady_tracking_error():
    vel = (3.0, -1.5)

    def moving(t):
        return (vel[0] * t, vel[1] * t, 0.0, vel[0], vel[1], 0.0)

    p = load(ControllerParams, {**AT_FEET, "ki_horizontal": 0.0})
    _, log = fly(p, moving, duration_s=40.0, start=(0.0, 0.0, -10.0))
    late = log[log[:, 0] > 25.0]
    err = np.hypot(late[:, 4] - late[:, 1], late[:, 5] - late[:, 2])
    assert err.max() < 0.02
    # the same without feedforward: a steady lag of v (1 + Kd) / Kp (the velocity-error term fights the motion)
    _, log = fly(update(p, {"deck_velocity_feedforward": False}), moving, duration_s=40.0)
    late = log[log[:, 0] > 25.0]
    err_noff = np.hypot(late[:, 4] - late[:, 1], late[:, 5] - late[:, 2])
    expect = math.hypot(*vel) / p.kp_horizontal
    assert abs(err_noff.mean() - expect) < 0.1 * expect + 0.05


def test_heave_lead_from_the_forecast_tracks_the_raw_deck():
    def heaving(t):
        w = 2 * math.pi / 8.0
        return (0.0, 0.0, -0.8 * math.sin(w * t), 0.0, 0.0, -0.8 * w * math.cos(w * t))

    errs = {}
    for lead in (0.0, 0.6):
        _, log = fly(load(ControllerParams, {**AT_FEET, "heave_lead_s": lead}), heaving, fsm_kw=dict(height_ref_m=3.0),
                     start=(0.0, 0.0, -3.0), duration_s=50.0)
        late = log[log[:, 0] > 20.0]
        errs[lead] = float(np.sqrt(np.mean((late[:, 3] - (late[:, 6] - 3.0)) ** 2)))
    print(f"raw-deck heave tracking rms: {errs[0.0]:.3f} m without lead, {errs[0.6]:.3f} m with 0.6 s lead")
    assert errs[0.6] < 0.1 and errs[0.6] < 0.3 * errs[0.0]


def test_forecast_rate_interpolation():
    d = deck(T0, fc=[0.0, 0.25, 0.5, 1.0, 1.5])
    assert forecast_rate(d, 0.1) == pytest.approx(1.0)
    assert forecast_rate(d, 0.6) == pytest.approx(2.0)
    assert forecast_rate(d, 10.0) == pytest.approx(2.0)
    assert forecast_rate(deck(T0), 0.5) is None


def test_forecast_accel_is_the_second_difference_nearest_the_time():
    d = deck(T0, fc=[0.0, 0.25, 0.75, 1.25, 1.5])  # 0.25 s steps: +4, 0, -4 m/s^2 centred at 0.25, 0.5, 0.75 s
    assert forecast_accel(d, 0.3) == pytest.approx(4.0)
    assert forecast_accel(d, 0.5) == pytest.approx(0.0)
    assert forecast_accel(d, 0.8) == pytest.approx(-4.0)
    assert forecast_accel(d, 9.0) == pytest.approx(-4.0) and forecast_accel(d, 0.0) == pytest.approx(4.0)
    assert forecast_accel(deck(T0, fc=[0.0, 1.0]), 0.3) == 0.0  # too short a forecast: none


def test_heave_acceleration_is_fed_forward_over_the_raw_deck_only():
    """``heave_accel_feedforward`` times the forecast's acceleration ``heave_lead_s`` ahead, limited, goes out with
    the velocity where the deck's heave rate is fed forward (raw deck); none over the filtered deck, none when the
    gain is 0 (the thesis), none pushing the command past a velocity limit; downward only up to its own limit
    (default 0: less thrust would lean a vehicle in wind further)."""
    fc = [0.0, 0.25, 0.75, 1.25, 1.5]
    kw = dict(height_ref_m=10.0, use_filtered_deck=False)
    on = load(ControllerParams, {**AT_FEET, "heave_accel_feedforward": 0.5, "max_accel_feedforward_mps2": 1.5,
                                 "max_accel_feedforward_down_mps2": 1.5, "heave_lead_s": 0.3})
    _, c = _one_step(on, veh=(0.0, 0.0, -10.0), dk=deck(T0, fc=fc), **kw)
    assert c.ad_mps2 == pytest.approx(0.5 * 4.0 * 0.75)  # 2.0 limited to 1.5
    _, c = _one_step(on, veh=(0.0, 0.0, -10.0), dk=deck(T0, fc=fc), **dict(kw, use_filtered_deck=True))
    assert c.ad_mps2 == 0.0
    off = load(ControllerParams, {**AT_FEET, "heave_accel_feedforward": 0.0})
    _, c = _one_step(off, veh=(0.0, 0.0, -10.0), dk=deck(T0, fc=fc), **kw)
    assert c.ad_mps2 == 0.0
    _, c = _one_step(load(ControllerParams, AT_FEET), veh=(0.0, 0.0, -10.0), dk=deck(T0, fc=fc), **kw)
    assert c.ad_mps2 == 0.0  # the default: downward not fed forward
    rising = [1.5, 1.25, 0.75, 0.25, 0.0]  # -4 m/s^2 (up) at 0.25 s
    _, c = _one_step(load(ControllerParams, AT_FEET), veh=(0.0, 0.0, -8.5), dk=deck(T0, fc=rising), **kw)
    assert c.ad_mps2 == pytest.approx(-1.0)  # upward: 0.3 x 4 m/s^2, limited to 1 m/s^2
    _, c = _one_step(on, veh=(0.0, 0.0, -60.0), dk=deck(T0, fc=fc), height_ref_m=2.0)  # descending at its limit
    assert c.vd_mps == pytest.approx(on.max_descent_mps) and c.ad_mps2 == 0.0


# ------------------------------------------------------------------ saturation and errors


def _one_step(params, now=T0, veh=(0.0, 0.0, -10.0), vvel=(0.0, 0.0, 0.0), dk=None, f=None, **kw):
    ctl = Controller(params)
    inp = ControllerInputs(fsm=f or fsm(now, **kw), deck=dk or deck(now), rtk=rtk(now, veh, vvel),
                           odometry=odo(now, veh, vvel))
    return ctl, ctl.step(inp, now)


def test_saturation_limits_and_error_fields():
    p = load(ControllerParams, AT_FEET)
    _, c = _one_step(p, veh=(-300.0, 400.0, -10.0), dk=deck(T0, d=0.0), height_ref_m=60.0)  # far and 50 m low
    assert math.hypot(c.vn_mps, c.ve_mps) == pytest.approx(p.max_horizontal_mps)
    assert c.vn_mps / c.ve_mps == pytest.approx(300.0 / -400.0)  # direction kept
    assert c.vd_mps == pytest.approx(-p.max_ascent_mps)
    assert c.err_north_m == pytest.approx(300.0) and c.err_east_m == pytest.approx(-400.0)
    assert c.horizontal_error_m == pytest.approx(500.0)
    assert c.height_above_deck_m == pytest.approx(10.0) and c.height_ref_m == pytest.approx(60.0)
    _, c = _one_step(p, veh=(0.0, 0.0, -60.0), height_ref_m=2.0)  # 58 m too high
    assert c.vd_mps == pytest.approx(p.max_descent_mps)
    assert c.engaged and c.vehicle_source == "rtk"


def test_heights_above_the_deck_are_the_feet_s():
    """``vehicle_height_offset_m`` (default: the sim's hexa, its antenna 0.15 m above its feet): the controller's
    heights above the deck, and so the fsm's height references it flies, are the feet's."""
    p = ControllerParams()
    assert p.vehicle_height_offset_m == VEHICLE_HEIGHT_OFFSET_M == SimParams().gear_height_m == 0.15
    _, c = _one_step(p, veh=(0.0, 0.0, -10.0), dk=deck(T0, d=0.0), height_ref_m=10.0)
    assert c.height_above_deck_m == pytest.approx(10.0 - 0.15)
    _, at_antenna = _one_step(load(ControllerParams, AT_FEET), veh=(0.0, 0.0, -10.0), dk=deck(T0, d=0.0),
                              height_ref_m=10.0)
    assert at_antenna.height_above_deck_m == pytest.approx(10.0)
    assert c.vd_mps < at_antenna.vd_mps  # 0.15 m low for a 10 m reference at the feet: climb


def test_filtered_or_raw_deck_reference():
    p = load(ControllerParams, {**AT_FEET, "kd_alt": 0.0, "ki_alt": 0.0, "heave_lead_s": 0.0})
    dk = deck(T0, d=-1.0, filt=0.0, vd=0.5)
    _, c = _one_step(p, veh=(0.0, 0.0, -10.0), dk=dk, height_ref_m=10.0, use_filtered_deck=True)
    assert c.vd_mps == pytest.approx(0.0)  # filtered deck 0 - 10 = -10: on the reference, no heave feedforward
    _, c = _one_step(p, veh=(0.0, 0.0, -10.0), dk=dk, height_ref_m=10.0, use_filtered_deck=False,
                     descent_rate_mps=0.3)
    assert c.vd_mps == pytest.approx(p.kp_alt * (-1.0) + 0.5 + 0.3)  # raw deck: error -1 m, deck vd + descent ff


# ------------------------------------------------------------------ safety


def _run_inputs(ctl, seq):
    return [ctl.step(inp, now) for now, inp in seq]


def test_stale_fsm_holds_height_above_deck_and_never_descends():
    p = load(ControllerParams, AT_FEET)
    ctl = Controller(p)
    veh, vvel = (0.0, 0.0, -6.0), (0.0, 0.0, 0.5)
    f = fsm(T0, state="DESCENT", height_ref_m=2.0, descent_rate_mps=1.0)  # would descend fast
    cmds = []
    for k in range(50):
        now = T0 + 0.04 * k
        dk = deck(now, n=3.0 + 2.0 * 0.04 * k, vn=2.0, d=0.0, vd=0.4)  # deck moving north, falling
        cmds.append(ctl.step(ControllerInputs(fsm=f, deck=dk, rtk=rtk(now, veh, vvel), odometry=odo(now, veh, vvel)),
                             now))
    fresh, stale = cmds[:12], cmds[13:]  # the FSM message is older than 0.5 s from step 13 on
    assert fresh[0].vd_mps > 1.0  # fresh FSM: descending toward 2 m above the deck
    assert all(c.engaged for c in stale) and "fsm stale" in ctl.mode
    assert all(c.vd_mps <= 0.4 + 1e-9 for c in stale)  # no descent relative to the deck (deck vd 0.4)
    assert all(c.height_ref_m == pytest.approx(stale[0].height_ref_m) for c in stale)
    assert stale[0].height_ref_m == pytest.approx(6.0, abs=0.1)  # latched current height above deck
    assert all(c.vn_mps > 2.0 for c in stale)  # still tracking the moving deck horizontally
    # the FSM comes back: normal tracking resumes
    now = T0 + 2.1
    c = ctl.step(ControllerInputs(fsm=fsm(now, height_ref_m=2.0, descent_rate_mps=1.0), deck=deck(now, vd=0.4),
                                  rtk=rtk(now, veh, vvel), odometry=odo(now, veh, vvel)), now)
    assert c.vd_mps > 1.0 and ctl.mode == "track"


def test_fsm_going_silent_is_the_same_as_stale():
    ctl = Controller(load(ControllerParams, AT_FEET))
    veh = (0.0, 0.0, -6.0)
    ctl.step(ControllerInputs(fsm=fsm(T0, height_ref_m=2.0, descent_rate_mps=1.0), deck=deck(T0),
                              rtk=rtk(T0, veh, (0, 0, 0)), odometry=odo(T0, veh, (0, 0, 0))), T0)
    now = T0 + 0.04
    c = ctl.step(ControllerInputs(fsm=None, deck=deck(now), rtk=rtk(now, veh, (0, 0, 0)),
                                  odometry=odo(now, veh, (0, 0, 0))), now)
    assert c.engaged and c.vd_mps <= 0.0 and "fsm stale" in ctl.mode


@pytest.mark.parametrize("how", ["stale", "invalid", "missing"])
def test_lost_deck_holds_altitude_follows_last_velocity_never_descends(how):
    p = load(ControllerParams, AT_FEET)
    ctl = Controller(p)
    veh, vvel = [0.0, 0.0, -8.0], [2.0, 0.0, 0.3]
    dk0 = deck(T0, n=1.0, vn=2.0, d=0.0)
    f_kw = dict(state="TOUCHDOWN", height_ref_m=0.0, descent_rate_mps=0.5, touchdown=True)
    ctl.step(ControllerInputs(fsm=fsm(T0, **f_kw), deck=dk0, rtk=rtk(T0, veh, vvel), odometry=odo(T0, veh, vvel)), T0)
    cmds = []
    for k in range(1, 200):
        now = T0 + 0.04 * k
        veh[0] += 2.0 * 0.04
        dk = {"stale": dk0, "invalid": deck(now, n=50.0, vn=-9.0, d=5.0, valid=False), "missing": None}[how]
        c = ctl.step(ControllerInputs(fsm=fsm(now, **f_kw), deck=dk, rtk=rtk(now, veh, vvel),
                                      odometry=odo(now, veh, vvel)), now)
        cmds.append((0.04 * k, c))
    after = [c for t, c in cmds if t > (0.5 if how == "stale" else 0.0)]
    assert all(c.engaged and c.vd_mps <= 0.0 for c in after)
    assert "deck lost" in ctl.mode
    # follows the last deck velocity for deck_loss_follow_s (target predicted), then stops feeding it forward
    early = [c for t, c in cmds if 1.0 < t < p.deck_loss_follow_s - 0.5]
    late = [c for t, c in cmds if t > p.deck_loss_follow_s + 1.0]
    assert all(abs(c.err_north_m) < 1.5 for c in early) and all(c.vn_mps > 1.0 for c in early)
    assert all(c.vn_mps < 1.0 for c in late)


def test_no_vehicle_position_gives_zero_velocity():
    ctl = Controller(load(ControllerParams, AT_FEET))
    now = T0
    old = T0 - 5.0
    c = ctl.step(ControllerInputs(fsm=fsm(now), deck=deck(now), rtk=rtk(old, (0, 0, -5), (0, 0, 0)),
                                  odometry=odo(old, (0, 0, -5), (0, 0, 0))), now)
    assert c.engaged and (c.vn_mps, c.ve_mps, c.vd_mps) == (0.0, 0.0, 0.0) and c.vehicle_source == "none"
    c = ctl.step(ControllerInputs(fsm=fsm(now), deck=deck(now)), now + 0.04)
    assert (c.vn_mps, c.ve_mps, c.vd_mps) == (0.0, 0.0, 0.0)


def test_not_engaged_or_no_fsm_publishes_disengaged_zeros():
    ctl = Controller(load(ControllerParams, AT_FEET))
    inp = dict(deck=deck(T0, n=10.0), rtk=rtk(T0, (0, 0, -5), (0, 0, 0)), odometry=odo(T0, (0, 0, -5), (0, 0, 0)))
    c = ctl.step(ControllerInputs(fsm=None, **inp), T0)
    assert not c.engaged and (c.vn_mps, c.ve_mps, c.vd_mps) == (0.0, 0.0, 0.0)
    c = ctl.step(ControllerInputs(fsm=fsm(T0, engaged=False), **inp), T0 + 0.04)
    assert not c.engaged and (c.vn_mps, c.ve_mps, c.vd_mps) == (0.0, 0.0, 0.0)
    c = ctl.step(ControllerInputs(fsm=fsm(T0 + 0.08, engaged=True), **inp), T0 + 0.08)
    assert c.engaged and c.vn_mps > 0.0


# ------------------------------------------------------------------ fallback on autopilot odometry


def test_offset_estimated_while_both_fresh_and_used_when_rtk_is_stale():
    p = load(ControllerParams, AT_FEET)
    offset = np.array([12.0, -7.0, 3.0])  # RTK NED - autopilot local NED
    ctl = Controller(p)
    pos, vel = np.array([0.0, 0.0, -10.0]), np.array([1.0, 0.5, -0.2])
    rng = np.random.default_rng(3)
    cmds = []
    for k in range(400):  # 16 s with both fresh, then 4 s without RTK
        now = T0 + 0.04 * k
        pos = pos + vel * 0.04
        rtk_msg = rtk(now - 0.1, pos - vel * 0.1 + rng.normal(0, 0.01, 3), vel) if k < 300 else None
        od = odo(now - 0.02, pos - vel * 0.02, vel, offset=offset)
        c = ctl.step(ControllerInputs(fsm=fsm(now), deck=deck(now, n=5.0, e=5.0, d=0.0), rtk=rtk_msg, odometry=od), now)
        cmds.append((pos.copy(), c))
    assert ctl.offset_ned is not None and np.allclose(ctl.offset_ned, offset, atol=0.03)
    for pos_k, c in cmds[310:]:
        assert c.vehicle_source == "autopilot"
        assert c.err_north_m == pytest.approx(5.0 - pos_k[0], abs=0.05)
        assert c.err_east_m == pytest.approx(5.0 - pos_k[1], abs=0.05)
        assert c.height_above_deck_m == pytest.approx(-pos_k[2], abs=0.05)
    assert all(c.vehicle_source == "rtk" for _, c in cmds[5:300])


def test_float_vehicle_fix_falls_back_to_odometry():
    ctl = Controller(load(ControllerParams, AT_FEET))
    pos, vel, off = (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (1.0, 1.0, 0.0)
    ctl.step(ControllerInputs(fsm=fsm(T0), deck=deck(T0), rtk=rtk(T0, pos, vel), odometry=odo(T0, pos, vel, off)), T0)
    now = T0 + 0.1
    c = ctl.step(ControllerInputs(fsm=fsm(now), deck=deck(now), rtk=rtk(now, (9.0, 9.0, -5.0), vel, fix="float"),
                                  odometry=odo(now, pos, vel, off)), now)
    assert c.vehicle_source == "autopilot" and c.err_north_m == pytest.approx(0.0, abs=1e-6)


# ------------------------------------------------------------------ touchdown and yaw


def test_touchdown_descends_relative_to_the_deck_and_tracks():
    p = load(ControllerParams, {**AT_FEET, "heave_lead_s": 0.0, "touchdown_closing_gain": 0.0})
    _, c = _one_step(p, veh=(0.0, 0.0, -1.0), dk=deck(T0, n=0.5, vn=3.0, d=0.0, vd=-0.6), touchdown=True,
                     descent_rate_mps=0.5, height_ref_m=0.0, state="TOUCHDOWN")
    assert c.vd_mps == pytest.approx(-0.6 + 0.5)  # deck rising at 0.6 m/s: vehicle still closes at 0.5 m/s
    assert c.vn_mps > 3.0  # deck velocity fed forward + error 0.5 m north


def test_touchdown_feeds_the_measured_closing_speed_back():
    """Commanded 0.5 m/s relative; the vehicle descends at 0.2 while the deck rises at 0.6 (closing 0.8 m/s, too
    fast): the gain times the 0.3 m/s excess comes off the command. Closing too slowly changes nothing: chasing a
    falling deck in strong wind leans the vehicle over (less thrust, the same drag), 35 deg at contact at wind 12."""
    p = load(ControllerParams, {**AT_FEET, "heave_lead_s": 0.0, "touchdown_closing_gain": 1.0})
    kw = dict(touchdown=True, descent_rate_mps=0.5, height_ref_m=0.0, state="TOUCHDOWN")
    _, c = _one_step(p, veh=(0.0, 0.0, -1.0), vvel=(0.0, 0.0, 0.2), dk=deck(T0, d=0.0, vd=-0.6), **kw)
    assert c.vd_mps == pytest.approx(-0.6 + 0.5 + 1.0 * (0.5 - 0.8))
    _, c = _one_step(p, veh=(0.0, 0.0, -1.0), vvel=(0.0, 0.0, -0.6), dk=deck(T0, d=0.0, vd=-0.6), **kw)
    assert c.vd_mps == pytest.approx(-0.6 + 0.5)  # following the deck, not closing: the open-loop command


def test_touchdown_flare_tapers_the_rate_near_the_deck():
    """Above the flare height the FSM's rate; below it the rate relative to the deck tapers linearly in the height to
    the flare rate at the deck (the autopilot lags ~0.9 s: the taper must begin before the last half metre)."""
    p = load(ControllerParams, {**AT_FEET, "heave_lead_s": 0.0, "touchdown_closing_gain": 0.0, "touchdown_flare_height_m": 1.0,
                                "touchdown_flare_rate_mps": 0.2})
    kw = dict(touchdown=True, descent_rate_mps=0.4, height_ref_m=0.0, state="TOUCHDOWN")
    dk = deck(T0, d=0.0, vd=0.1)
    for height, rate in ((2.0, 0.4), (1.0, 0.4), (0.5, 0.3), (0.0, 0.2)):
        _, c = _one_step(p, veh=(0.0, 0.0, -height), dk=dk, **kw)
        assert c.vd_mps == pytest.approx(0.1 + rate), height
    off = load(ControllerParams, {**AT_FEET, "heave_lead_s": 0.0, "touchdown_closing_gain": 0.0, "touchdown_flare_height_m": 0.0})
    _, c = _one_step(off, veh=(0.0, 0.0, -0.2), dk=dk, **kw)
    assert c.vd_mps == pytest.approx(0.1 + 0.4)  # no flare: the FSM's rate to the contact
    slow = dict(kw, descent_rate_mps=0.15)
    _, c = _one_step(p, veh=(0.0, 0.0, -0.2), dk=dk, **slow)
    assert c.vd_mps == pytest.approx(0.1 + 0.15)  # never faster than the FSM asks


def test_touchdown_flare_feedback_aims_at_the_flared_rate():
    """The closing feedback compares the measured closing speed with the flared rate, not the FSM's."""
    p = load(ControllerParams, {**AT_FEET, "heave_lead_s": 0.0, "touchdown_closing_gain": 1.0, "touchdown_flare_height_m": 1.0,
                                "touchdown_flare_rate_mps": 0.2})
    kw = dict(touchdown=True, descent_rate_mps=0.4, height_ref_m=0.0, state="TOUCHDOWN")
    _, c = _one_step(p, veh=(0.0, 0.0, -0.5), vvel=(0.0, 0.0, 0.5), dk=deck(T0, d=0.0, vd=0.0), **kw)
    assert c.vd_mps == pytest.approx(0.3 - 1.0 * (0.5 - 0.3))


def test_yaw_modes():
    veh = (0.0, 0.0, -5.0)

    def step(ctl, now, yaw, engaged=True):
        return ctl.step(ControllerInputs(fsm=fsm(now, engaged=engaged), deck=deck(now, heading=1.0),
                                         rtk=rtk(now, veh, (0, 0, 0)), odometry=odo(now, veh, (0, 0, 0), yaw=yaw)),
                        now).yaw_rad

    assert step(Controller(load(ControllerParams, {**AT_FEET, "yaw_fixed_deg": 90.0})), T0, 0.3) == pytest.approx(math.pi / 2)
    assert step(Controller(load(ControllerParams, {**AT_FEET, "yaw_mode": "ship"})), T0, 0.3) == pytest.approx(1.0)
    ctl = Controller(load(ControllerParams, {**AT_FEET, "yaw_mode": "hold"}))
    step(ctl, T0, 0.1, engaged=False)
    assert step(ctl, T0 + 0.04, 0.7) == pytest.approx(0.7)  # heading at engagement
    assert step(ctl, T0 + 0.08, -2.0) == pytest.approx(0.7)  # held


def test_params_refuse_bad_values():
    with pytest.raises(ParamError) as ei:
        load(ControllerParams, {**AT_FEET, "kp_alt": -1.0, "yaw_mode": "spin"})
    assert set(ei.value.errors) == {"kp_alt", "yaw_mode"}


# ------------------------------------------------------------------ estimator + controller + GUIDED-like plant


def _deck_loop(sea_state: int, heave_lead_s: float, touchdown_at_s: float | None, duration_s: float, seed: int = 5,
               closing_gain: float = 0.0, accel_z_mps2: float = 1.0):
    """The simulator's ship in an irregular sea -> platform RTK at 10 Hz -> PlatformEstimator -> Controller (raw deck,
    2 m above it, then touchdown at 0.5 m/s) -> plant. Returns (height errors while holding, closing speed at contact)."""
    waves = pytest.importorskip("deckland.services.sim.waves", reason="the simulator's waves module is not there")
    ship_mod = pytest.importorskip("deckland.services.sim.ship", reason="the simulator's ship module is not there")
    from deckland.services.estimator.core import PlatformEstimator
    from deckland.services.estimator.params import EstimatorParams

    rng = np.random.default_rng(seed)
    sea = waves.Sea(rng, sea_state)
    ship = ship_mod.Ship(rng, 0.0, 0.0, 0.0, 4.0, route="turning", turn_period_s=40.0)
    est = PlatformEstimator(EstimatorParams())
    ctl = Controller(load(ControllerParams, {**AT_FEET, "heave_lead_s": heave_lead_s, "touchdown_closing_gain": closing_gain}))
    pl = GuidedPlant(pos=(0.0, 0.0, -2.0), a_v=accel_z_mps2)
    t, next_meas, next_ctl, cmd = 0.0, 0.0, 0.0, np.zeros(3)
    hold_err, closing = [], None
    while t < duration_s:
        h, hr, *_ = sea.deck(t, ship.north_m, ship.east_m, ship.heading_rad, ship.vn_mps, ship.ve_mps)
        deck_down, deck_vd = -h, -hr
        if t >= next_meas - 1e-9:
            next_meas += 0.1
            est.update(RtkSolution(
                stamp_s=T0 + t, sample_time_s=T0 + t, rover="platform", fix="fix", quality=1, num_sats=12,
                lat_deg=0.0, lon_deg=0.0, height_m=0.0, north_m=ship.north_m + rng.normal(0, 0.015),
                east_m=ship.east_m + rng.normal(0, 0.015), down_m=deck_down + rng.normal(0, 0.03), has_velocity=True,
                vn_mps=ship.vn_mps, ve_mps=ship.ve_mps, vd_mps=deck_vd + rng.normal(0, 0.05), sd_north_m=0.015,
                sd_east_m=0.015, sd_down_m=0.03, sd_vel_mps=0.05, age_s=1.0, ratio=5.0, source_format="llh"))
        if t >= next_ctl - 1e-9:
            next_ctl += 0.04
            now = T0 + t
            td = touchdown_at_s is not None and t >= touchdown_at_s
            f = fsm(now, height_ref_m=2.0, use_filtered_deck=False, touchdown=td, descent_rate_mps=0.5 if td else 0.0)
            c = ctl.step(ControllerInputs(fsm=f, deck=est.step(now), rtk=rtk(now, pl.pos, pl.vel),
                                          odometry=odo(now, pl.pos, pl.vel)), now)
            cmd = np.array([c.vn_mps, c.ve_mps, c.vd_mps])
            if t > 60.0 and not td:
                hold_err.append((deck_down - pl.pos[2]) - 2.0)
        if touchdown_at_s is not None and t >= touchdown_at_s and pl.pos[2] >= deck_down:
            closing = float(pl.vel[2] - deck_vd)
            break
        pl.step(cmd)
        ship.step(0.01)
        t += 0.01
    return np.array(hold_err), closing


def test_estimator_and_controller_hold_height_above_a_heaving_deck():
    errs = {lead: _deck_loop(5, lead, None, 120.0)[0] for lead in (0.0, 0.6)}
    rms = {lead: float(np.sqrt(np.mean(e**2))) for lead, e in errs.items()}
    print(f"sea state 5, 2 m above the raw deck: height error rms {rms[0.0]:.3f} m without lead, "
          f"{rms[0.6]:.3f} m with the 0.6 s forecast lead")
    assert rms[0.6] < 0.5 * rms[0.0]
    assert rms[0.6] < 0.35


def test_touchdown_closing_speed_is_the_commanded_rate():
    speeds = []
    for k in range(6):
        start = 70.0 + 2.3 * k  # different wave phases
        _, closing = _deck_loop(5, 0.6, start, start + 20.0, seed=10 + k)
        assert closing is not None, "no contact"
        speeds.append(closing)
    print("closing speeds at contact (commanded 0.5 m/s relative):", ", ".join(f"{s:.2f}" for s in speeds))
    assert all(0.05 < s < 1.1 for s in speeds)
    assert abs(float(np.mean(speeds)) - 0.5) < 0.2


def test_closing_feedback_takes_the_fastest_contacts_down():
    """Sea state 5, a vehicle at deckland's 2.5 m/s^2: the autopilot's lag lets the heave's turns close the gap
    faster than commanded (0.5 m/s); with the excess fed back the fastest contacts are slower."""
    def speeds(gain: float) -> np.ndarray:
        out = []
        for k in range(16):
            start = 70.0 + 1.7 * k
            _, closing = _deck_loop(5, 0.3, start, start + 20.0, seed=20 + k, closing_gain=gain, accel_z_mps2=2.5)
            assert closing is not None, "no contact"
            out.append(closing)
        return np.array(out)

    open_loop, closed = speeds(0.0), speeds(1.0)
    print(f"closing speeds, open loop: {np.round(open_loop, 2)}; gain 1: {np.round(closed, 2)}")
    assert np.sum(closed > 0.8) <= np.sum(open_loop > 0.8) / 2
    assert closed.max() < open_loop.max()


def test_engaged_without_any_deck_holds_position_and_altitude():
    ctl = Controller(load(ControllerParams, AT_FEET))
    pos, vel = [0.0, 0.0, -7.0], [0.0, 0.0, 0.0]
    c = None
    for k in range(50):  # the vehicle drifts east at 0.5 m/s (wind): the controller pushes back, never descends
        now = T0 + 0.04 * k
        pos[1] += 0.5 * 0.04
        vel[1] = 0.5
        c = ctl.step(ControllerInputs(fsm=fsm(now), deck=None, rtk=rtk(now, pos, vel), odometry=odo(now, pos, vel)), now)
        assert c.engaged and c.vd_mps <= 0.0
    assert c is not None and c.ve_mps < -0.5 and c.err_east_m == pytest.approx(-pos[1] + 0.02, abs=0.03)


def test_east_gains_default_to_the_horizontal_ones_and_can_differ():
    p = load(ControllerParams, {**AT_FEET, "ki_horizontal": 0.0, "max_accel_horizontal_mps2": 0.0})
    _, c = _one_step(p, veh=(-1.0, -1.0, -10.0))
    assert c.vn_mps == pytest.approx(p.kp_horizontal) and c.ve_mps == pytest.approx(p.kp_horizontal)
    _, c = _one_step(update(p, {"kp_east": 0.3}), veh=(-1.0, -1.0, -10.0))
    assert c.vn_mps == pytest.approx(p.kp_horizontal) and c.ve_mps == pytest.approx(0.3)
    ctl, c = _one_step(update(p, {"ki_east": 0.2, "ki_horizontal": 0.0}), veh=(-1.0, -1.0, -10.0))
    assert ctl.hor.integral[0] == 0.0


def test_thesis_profile_loads_if_present():
    from conftest import REPO

    prof = REPO / "deckland" / "profiles" / "thesis-2019.toml"
    if not prof.exists():
        pytest.skip("no thesis-2019 profile in this checkout")
    import tomllib

    table = tomllib.loads(prof.read_text()).get("controller", {})
    p = load(ControllerParams, table)
    _, c = _one_step(update(p, {"max_accel_horizontal_mps2": 0.0}), veh=(-1.0, -1.0, -10.0))
    # first step: integral = Ki e dt = 0 (dt = 0), so the command is Kp e per axis (x = north, y = east)
    assert c.vn_mps == pytest.approx(p.kp_horizontal) and c.ve_mps == pytest.approx(p.kp_east)


# ------------------------------------------------------------------ crest guard
def test_crest_down_is_the_highest_raw_deck_over_the_horizon():
    from deckland.services.controller.core import crest_down

    dk = deck(T0, d=0.0, fc=[0.0, -0.5, -1.0, -3.0, -1.0, -4.0])  # forecast every 0.25 s
    assert crest_down(dk, 0.0, 0.5, 0.0) == pytest.approx(-1.0)  # samples 0..2
    assert crest_down(dk, 0.0, 0.75, 0.0) == pytest.approx(-3.0)
    assert crest_down(dk, 0.5, 0.25, 0.0) == pytest.approx(-3.0)  # 0.5 s old: samples 2..3
    assert crest_down(dk, 0.0, 0.0, -0.2) == pytest.approx(-0.2)  # the current estimate counts
    assert crest_down(dk, 0.0, 60.0, 0.0) == pytest.approx(-4.0)  # past the forecast's end: its last sample
    assert crest_down(deck(T0, d=0.0), 0.0, 2.0, -0.7) == pytest.approx(-0.7)  # no forecast: the estimate


def test_crest_guard_lifts_the_filtered_reference_over_a_predicted_crest():
    """4 m over the filtered deck, a crest 3 m above the mean predicted 1 s ahead: the reference rises to 2 m over
    the crest (climb, no descent feedforward); off (0), or tracking the raw deck, the reference stays."""
    p = load(ControllerParams, {**AT_FEET, "kd_alt": 0.0, "ki_alt": 0.0, "max_accel_alt_mps2": 0.0})
    dk = deck(T0, d=-1.0, filt=0.0, fc=[-1.0, -1.5, -2.0, -2.5, -3.0, -2.5])
    ctl, c = _one_step(p, veh=(0.0, 0.0, -4.0), dk=dk, height_ref_m=4.0, use_filtered_deck=True,
                       descent_rate_mps=1.0)
    assert c.vd_mps == pytest.approx(p.kp_alt * (-5.0 - -4.0))  # reference -3 - 2 = -5: climb, ff 1 m/s dropped
    assert ctl.mode == "hold: crest guard"
    off = load(ControllerParams, {**AT_FEET, "kd_alt": 0.0, "ki_alt": 0.0, "max_accel_alt_mps2": 0.0, "crest_clearance_m": 0.0})
    _, c = _one_step(off, veh=(0.0, 0.0, -4.0), dk=dk, height_ref_m=4.0, use_filtered_deck=True,
                     descent_rate_mps=1.0)
    assert c.vd_mps == pytest.approx(1.0)  # on the reference, descending as the fsm asks
    ctl, c = _one_step(p, veh=(0.0, 0.0, -4.0), dk=dk, height_ref_m=3.0, use_filtered_deck=False)
    assert ctl.mode == "track"  # over the raw deck the reference follows the heave already
    far = deck(T0, d=-1.0, filt=0.0, fc=[-1.0, -1.2])
    ctl, c = _one_step(p, veh=(0.0, 0.0, -4.0), dk=far, height_ref_m=4.0, use_filtered_deck=True)
    assert ctl.mode == "track" and c.vd_mps == pytest.approx(0.0)  # 2.8 m over the crest: nothing to do


def _descend_over_heave(params: ControllerParams, amplitude_m: float, period_s: float, duration_s: float = 30.0):
    """Hold 4.3 m over the filtered (mean) deck, as DESCENT ends, while the raw deck heaves; the smallest clearance
    between the vehicle and the raw deck (a plant with deckland's 2.5 m/s^2 vertical limit, 4 m/s climb)."""
    ctl, pl = Controller(params), GuidedPlant(pos=(0.0, 0.0, -6.0), a_v=2.5)
    w = 2.0 * math.pi / period_s
    t, next_t, cmd, lowest = 0.0, 0.0, np.zeros(3), math.inf
    while t < duration_s:
        d = -amplitude_m * math.sin(w * t)
        if t >= next_t - 1e-9:
            next_t += 0.04
            now = T0 + t
            fc = [-amplitude_m * math.sin(w * (t + 0.25 * k)) for k in range(33)]
            dk = deck(now, d=d, vd=-amplitude_m * w * math.cos(w * t), filt=0.0, fc=fc)
            f = fsm(now, state="DESCENT", height_ref_m=4.3, use_filtered_deck=True, descent_rate_mps=0.0)
            c = ctl.step(ControllerInputs(fsm=f, deck=dk, rtk=rtk(now, pl.pos, pl.vel), odometry=odo(now, pl.pos, pl.vel)),
                         now)
            cmd = np.array([c.vn_mps, c.ve_mps, c.vd_mps])
        pl.step(cmd)
        if t > 5.0:
            lowest = min(lowest, d - pl.pos[2])
        t += 0.01
    return lowest


def test_crest_guard_keeps_a_sea_state_6_crest_off_the_vehicle():
    """A 4.5 m heave at 9 s (up to 3.1 m/s, sea state 6's largest): over the mean at 4.3 m the crests reach the
    vehicle; with the guard (2 m, 2 s ahead) it climbs over each crest in time and keeps clear."""
    off = load(ControllerParams, {**AT_FEET, "crest_clearance_m": 0.0})
    assert _descend_over_heave(off, 4.5, 9.0) < 0.0  # the deck passes through the vehicle's height
    assert _descend_over_heave(load(ControllerParams, AT_FEET), 4.5, 9.0) > 1.0  # 1.39 m measured


def test_lost_deck_climbs_to_the_fsms_height_above_the_last_mean_deck_and_never_descends():
    """The deck data goes with the FSM in FAILSAFE asking for 6 m: the controller climbs at failsafe_climb_mps to
    6 m above the deck's last known mean (not only holding, while the crests rise toward it), the last 0.3 m on
    its PID; a FAILSAFE height below the vehicle changes nothing (never descends); 0 (thesis-2019) only holds."""
    for rate in (2.0, 0.0):
        ctl = Controller(load(ControllerParams, {**AT_FEET, "failsafe_climb_mps": rate}))
        veh, vvel = [0.0, 0.0, -4.0], [0.0, 0.0, 0.0]
        dk0 = DeckState(**{**msgspec_dict(deck(T0)), "mean_down_m": 0.5})  # the last deck: 0.5 m below its mean
        f_kw = dict(state="FAILSAFE", height_ref_m=6.0, descent_rate_mps=0.0)
        ctl.step(ControllerInputs(fsm=fsm(T0, **f_kw), deck=dk0, rtk=rtk(T0, veh, vvel),
                                  odometry=odo(T0, veh, vvel)), T0)
        cmds = []
        for k in range(1, 100):
            now = T0 + 0.04 * k
            c = ctl.step(ControllerInputs(fsm=fsm(now, **f_kw), deck=None, rtk=rtk(now, veh, vvel),
                                          odometry=odo(now, veh, vvel)), now)
            cmds.append(c)
            veh[2] += c.vd_mps * 0.04
        assert all(c.vd_mps <= 0.0 for c in cmds) and "deck lost" in ctl.mode
        if rate:
            assert min(c.vd_mps for c in cmds) == pytest.approx(-rate)
            assert veh[2] == pytest.approx(0.5 - 6.0, abs=0.1)  # 6 m above the last mean deck
        else:
            assert veh[2] == pytest.approx(-4.0, abs=0.01)
    ctl = Controller(load(ControllerParams, AT_FEET))
    veh = [0.0, 0.0, -9.0]
    ctl.step(ControllerInputs(fsm=fsm(T0, height_ref_m=6.0), deck=deck(T0), rtk=rtk(T0, veh, (0, 0, 0)),
                              odometry=odo(T0, veh, (0, 0, 0))), T0)
    for k in range(1, 50):
        now = T0 + 0.04 * k
        c = ctl.step(ControllerInputs(fsm=fsm(now, height_ref_m=6.0), deck=None, rtk=rtk(now, veh, (0, 0, 0)),
                                      odometry=odo(now, veh, (0, 0, 0))), now)
        assert c.vd_mps == pytest.approx(0.0, abs=0.05)  # 9 m up, above 6 m over the mean: holds


def msgspec_dict(m):
    import msgspec

    return msgspec.structs.asdict(m)


def test_a_silent_fsm_low_over_the_deck_is_a_climb_to_its_last_failsafe_height_but_not_in_the_push():
    """FINAL at 3 m, the FSM's failsafe_height_m 5.6 m (top + its heave margin): once its state is stale the controller
    climbs at failsafe_climb_mps to 5.6 m above the deck and holds there; in the push (touchdown) it only holds."""
    for touchdown in (False, True):
        ctl = Controller(load(ControllerParams, AT_FEET))
        veh = [0.0, 0.0, -3.0]
        f = fsm(T0, state="TOUCHDOWN" if touchdown else "FINAL", height_ref_m=3.0, descent_rate_mps=0.0,
                touchdown=touchdown, failsafe_height_m=5.6)
        cmds = []
        for k in range(150):
            now = T0 + 0.04 * k
            c = ctl.step(ControllerInputs(fsm=f, deck=deck(now), rtk=rtk(now, veh, (0, 0, 0)),
                                          odometry=odo(now, veh, (0, 0, 0))), now)
            cmds.append(c)
            veh[2] += c.vd_mps * 0.04
        stale = cmds[13:]
        assert all(c.vd_mps <= 1e-9 for c in stale) and "fsm stale" in ctl.mode
        if touchdown:
            assert veh[2] == pytest.approx(-3.0, abs=0.05)
        else:
            assert min(c.vd_mps for c in stale) == pytest.approx(-2.0)
            assert veh[2] == pytest.approx(-5.6, abs=0.1)


def test_a_dead_fsm_is_stale_at_once():
    """Its liveliness token gone (the process died): the hold (and the climb to its failsafe height) starts on the
    next step, not fsm_timeout_s later."""
    ctl = Controller(load(ControllerParams, AT_FEET))
    veh = [0.0, 0.0, -3.0]
    f = fsm(T0, state="FINAL", height_ref_m=2.0, descent_rate_mps=0.3, failsafe_height_m=5.6)
    inp = dict(deck=deck(T0), rtk=rtk(T0, veh, (0, 0, 0)), odometry=odo(T0, veh, (0, 0, 0)))
    c = ctl.step(ControllerInputs(fsm=f, **inp), T0)
    assert c.vd_mps > 0.0 and ctl.mode == "track"
    c = ctl.step(ControllerInputs(fsm=f, fsm_gone=True, **inp), T0 + 0.04)
    assert "fsm stale" in ctl.mode and c.vd_mps == pytest.approx(-2.0)


def test_the_controllers_hypot_is_the_c_librarys_bit_for_bit():
    """The controller's norms are numpy's hypot (the C library's) to the last bit, which math.hypot is not for
    some inputs: the lockstep's results depend on it."""
    import random

    import numpy as np
    from deckland.services.controller.core import _hypot

    rng = random.Random(3)
    pairs = [(rng.uniform(-1, 1) * 10.0 ** rng.randint(-8, 3), rng.uniform(-1, 1) * 10.0 ** rng.randint(-8, 3))
             for _ in range(50_000)]
    assert all(_hypot(x, y) == float(np.hypot(x, y)) for x, y in pairs)
    assert any(math.hypot(x, y) != float(np.hypot(x, y)) for x, y in pairs)  # the test tells the two apart
    assert _hypot(math.inf, 1.0) == math.inf and math.isnan(_hypot(math.nan, 1.0))
