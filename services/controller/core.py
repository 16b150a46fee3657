"""Deck-relative velocity controller: pure core, no I/O, no clock reads.

Frames: NED about the RTK origin (vehicle RTK, deck). The autopilot's odometry is in its local NED about the EKF
origin (same axes, other origin): while both are fresh the controller estimates ``offset = rtk - odometry`` and, when
the RTK is stale, flies on ``odometry + offset``. Output velocities are NED (the autopilot's local NED has the same
axes).

Control laws (thesis sec 4.2 with its fixes):

- altitude: ``vd = ff + Kp e + I + Kd (ref_rate - vd_vehicle)``, ``e = down_ref - down_vehicle`` with
  ``down_ref = deck down (filtered when use_filtered_deck) - height_ref``; ``ff = ref_rate`` = the FSM's descent rate
  (+ the deck's heave rate when tracking the raw deck, taken ``heave_lead_s`` ahead from the deck forecast);
  anti-windup by conditional integration + back-calculation ``dI/dt += (vd_sat - vd) / Tt`` (toward zero only)
  against every limit that applies (incl. the safety "no descent" ones); integral only within ``integral_zone``.
- horizontal (north, east): ``v = v_deck + Kp e + I + Kd (v_deck - v_vehicle)``, ``e = deck - vehicle``, the integral
  accumulates (``I += Ki e dt``) and is clamped; the vector is saturated to ``max_horizontal_mps``.
- touchdown: ``vd = deck vd + descent_rate`` (relative descent), horizontal tracking continues.

Safety (checked every step): FSM stale -> hold the current height above the deck (``failsafe_climb_mps``: at least
the FSM's last ``failsafe_height_m``, outside the push), never descend relative to it;
deck stale/invalid -> hold the absolute altitude (``failsafe_climb_mps``: climbing to the FSM's height above the
deck's last known mean), follow the deck's last velocity for ``deck_loss_follow_s``, never descend; no fresh vehicle
position -> zero velocity; FSM not engaged (or never heard) -> ``engaged=False``, zeros.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from deckland.shared.angles import wrap_pi
from deckland.shared.flare import flared_rate_mps
from deckland.shared.messages import AutopilotOdometry, DeckState, FsmState, RtkSolution, VelocityCommand
from deckland.shared.rtk import fix_at_least

from .params import ControllerParams


@dataclass
class ControllerInputs:
    """The latest message of each input (None: never received, or dropped by the adapter as too old)."""

    fsm: FsmState | None = None
    deck: DeckState | None = None
    rtk: RtkSolution | None = None
    odometry: AutopilotOdometry | None = None
    #: the FSM's liveliness token went (its process died): its last state is stale at once, not fsm_timeout_s later
    fsm_gone: bool = False


class AltitudePid:
    """PID with feedforward, output limits and anti-windup (integral term in m/s).

    Anti-windup (``antiwindup`` on): conditional integration (no accumulation while the output is saturated and the
    error pushes further into the limit) plus back-calculation, ``dI/dt += (u_sat - u) / Tt``, which bleeds the
    integral toward the value that de-saturates the output but never past zero (a saturating P term is not the
    integrator's to cancel). Off: plain accumulation, clamped (the thesis's field configuration)."""

    def __init__(self) -> None:
        self.integral = 0.0

    def reset(self) -> None:
        self.integral = 0.0

    def step(self, p: ControllerParams, err: float, err_rate: float, ff: float, dt: float,
             lo: float, hi: float, integrate: bool = True) -> tuple[float, float]:
        """Returns (saturated output, unsaturated output)."""
        if p.ki_alt <= 0.0:
            self.integral = 0.0
        u = ff + p.kp_alt * err + self.integral + p.kd_alt * err_rate
        u_sat = min(max(u, lo), hi)
        if integrate and p.ki_alt > 0.0:
            e_int = err if abs(err) <= p.integral_zone_alt_m else 0.0  # integrate near the reference only
            i_new = self.integral
            if p.antiwindup:
                pushing = (u > hi and e_int > 0.0) or (u < lo and e_int < 0.0)
                if not pushing:
                    i_new += dt * p.ki_alt * e_int
                if u_sat != u:
                    back = min(dt / p.antiwindup_tt_s, 1.0) * (u_sat - u)
                    if back * i_new < 0.0:  # only ever toward zero
                        i_new = max(i_new + back, 0.0) if i_new > 0.0 else min(i_new + back, 0.0)
            else:
                i_new += dt * p.ki_alt * e_int
            self.integral = min(max(i_new, -p.max_integral_alt_mps), p.max_integral_alt_mps)
        return u_sat, u


class HorizontalPid:
    """PI on position error + P on velocity error + feedforward, per axis; accumulating clamped integral.

    Plain floats per axis (north, east): the very operations numpy did elementwise on 2-vectors, without the
    arrays (which cost more than the arithmetic at this size)."""

    def __init__(self) -> None:
        self.integral: tuple[float, float] = (0.0, 0.0)

    def reset(self) -> None:
        self.integral = (0.0, 0.0)

    def step(self, p: ControllerParams, err: Sequence[float], err_rate: Sequence[float], ff: Sequence[float],
             dt: float, integrate: bool = True) -> tuple[float, float]:
        return self.step_ne(p, float(err[0]), float(err[1]), float(err_rate[0]), float(err_rate[1]), float(ff[0]),
                            float(ff[1]), dt, integrate)

    def step_ne(self, p: ControllerParams, err_n: float, err_e: float, rate_n: float, rate_e: float, ff_n: float,
                ff_e: float, dt: float, integrate: bool = True) -> tuple[float, float]:
        """:meth:`step` on the components."""
        if p.kp_east < 0.0 and p.ki_east < 0.0 and p.kd_east < 0.0:  # same gains on north and east
            kp_n = kp_e = p.kp_horizontal
            ki_n = ki_e = p.ki_horizontal
            kd_n = kd_e = p.kd_horizontal
        else:  # per-axis gains (north, east), as the thesis's x/y tables
            kp_n, kp_e = p.kp_horizontal, p.kp_east if p.kp_east >= 0.0 else p.kp_horizontal
            ki_n, ki_e = p.ki_horizontal, p.ki_east if p.ki_east >= 0.0 else p.ki_horizontal
            kd_n, kd_e = p.kd_horizontal, p.kd_east if p.kd_east >= 0.0 else p.kd_horizontal
        i_n, i_e = self.integral
        if integrate:
            zone, lim = p.integral_zone_horizontal_m, p.max_integral_horizontal_mps
            e_n = err_n if abs(err_n) <= zone else 0.0  # near the target only
            e_e = err_e if abs(err_e) <= zone else 0.0
            i_n = min(max(i_n + ki_n * e_n * dt, -lim), lim)
            i_e = min(max(i_e + ki_e * e_e * dt, -lim), lim)
        if ki_n <= 0.0:
            i_n = 0.0
        if ki_e <= 0.0:
            i_e = 0.0
        self.integral = (i_n, i_e)
        return ff_n + kp_n * err_n + i_n + kd_n * rate_n, ff_e + kp_e * err_e + i_e + kd_e * rate_e


def forecast_rate(deck: DeckState, at_s: float) -> float | None:
    """The deck's down rate ``at_s`` after ``deck.sample_time_s`` from its forecast (None without a usable one)."""
    fc, step = deck.forecast_down_m, deck.forecast_step_s
    if len(fc) < 2 or step <= 0.0:
        return None
    k = min(max(round(at_s / step - 0.5), 0), len(fc) - 2)
    rate: float = (fc[k + 1] - fc[k]) / step
    return rate


def forecast_accel(deck: DeckState, at_s: float) -> float:
    """The deck's down acceleration ``at_s`` after ``deck.sample_time_s``: the forecast's second difference centred
    nearest that time (0 without a usable forecast)."""
    fc, step = deck.forecast_down_m, deck.forecast_step_s
    if len(fc) < 3 or step <= 0.0:
        return 0.0
    k = min(max(round(at_s / step) - 1, 0), len(fc) - 3)
    acc: float = (fc[k + 2] - 2.0 * fc[k + 1] + fc[k]) / (step * step)
    return acc


def crest_down(deck: DeckState, age_s: float, horizon_s: float, down_now: float) -> float:
    """The highest (least down, NED) the raw deck is predicted to be from ``age_s`` to ``age_s + horizon_s`` after
    ``deck.sample_time_s``: the forecast's samples over that span and ``down_now``, the current estimate."""
    fc, step = deck.forecast_down_m, deck.forecast_step_s
    top = down_now
    if len(fc) == 0 or step <= 0.0:
        return top
    k1 = min(int(math.ceil((age_s + horizon_s) / step)), len(fc) - 1)
    for k in range(max(int(age_s / step), 0), k1 + 1):
        top = min(top, fc[k])
    return top


#: the deck or the FSM lost, the climb is at ``failsafe_climb_mps`` until this close, then the PID's
DECK_LOSS_PID_BAND_M = 0.3


def _hypot(x: float, y: float) -> float:
    # the C library's hypot, which numpy's is and CPython's complex abs calls (math.hypot is CPython's own: other
    # last bits for some inputs); a complex abs costs a tenth of a numpy scalar call
    return abs(complex(x, y))


def saturate_horizontal(vn: float, ve: float, limit: float) -> tuple[float, float]:
    # clearly inside the limit (the squares' sum has a relative error of a few 1e-16; the margin is 1e-9): no hypot
    # needed, the answer is the same
    if limit > 0.0 and vn * vn + ve * ve < limit * limit * (1.0 - 1e-9):
        return vn, ve
    n = _hypot(vn, ve)
    if n > limit:
        f = limit / n
        return vn * f, ve * f
    return vn, ve


#: where the vehicle's position came from (``VelocityCommand.vehicle_source``)
VehicleSource = Literal["rtk", "autopilot", "none"]


class _Vehicle:
    def __init__(self, n: float, e: float, d: float, vn: float, ve: float, vd: float, source: VehicleSource) -> None:
        self.n, self.e, self.d, self.vn, self.ve, self.vd, self.source = n, e, d, vn, ve, vd, source


class Controller:
    """``step(inputs, now) -> VelocityCommand``; holds the PID states, the odometry offset and the safety latches."""

    def __init__(self, params: ControllerParams) -> None:
        self.params = params
        self.alt = AltitudePid()
        self.hor = HorizontalPid()
        self.offset_ned: tuple[float, float, float] | None = None  # RTK NED - autopilot local NED
        self._offset_t: float | None = None
        self._last_now: float | None = None
        self._engaged = False
        self._fsm_seen: FsmState | None = None
        self._yaw_hold: float | None = None
        self._last_deck: DeckState | None = None
        self._fsm_hold_height: float | None = None  # latched height above the deck while the FSM is stale
        self._deck_hold_down: float | None = None  # latched absolute down while the deck is lost
        self._hold_ne: tuple[float, float] | None = None  # latched position when there never was a deck
        self.mode = "idle"

    def set_params(self, params: ControllerParams) -> None:
        self.params = params

    # ------------------------------------------------------------------ vehicle state
    def _update_offset(self, rtk: RtkSolution, odo: AutopilotOdometry) -> None:
        if self._offset_t is not None and rtk.sample_time_s <= self._offset_t:
            return
        gap = rtk.sample_time_s - odo.sample_time_s
        if abs(gap) > self.params.odometry_timeout_s:
            return
        raw_n = rtk.north_m - (odo.north_m + gap * odo.vn_mps)
        raw_e = rtk.east_m - (odo.east_m + gap * odo.ve_mps)
        raw_d = rtk.down_m - (odo.down_m + gap * odo.vd_mps)
        tau = self.params.offset_time_constant_s
        off = self.offset_ned
        if off is None or self._offset_t is None or tau <= 0.0:
            self.offset_ned = (raw_n, raw_e, raw_d)
        else:
            a = 1.0 - math.exp(-(rtk.sample_time_s - self._offset_t) / tau)
            o_n, o_e, o_d = off
            self.offset_ned = (o_n + a * (raw_n - o_n), o_e + a * (raw_e - o_e), o_d + a * (raw_d - o_d))
        self._offset_t = rtk.sample_time_s

    def _vehicle(self, inp: ControllerInputs, now: float) -> _Vehicle | None:
        p = self.params
        rtk, odo = inp.rtk, inp.odometry
        rtk_ok = (rtk is not None and now - rtk.sample_time_s <= p.rtk_timeout_s
                  and fix_at_least(rtk.fix, p.min_vehicle_fix))
        odo_ok = odo is not None and now - odo.sample_time_s <= p.odometry_timeout_s
        if rtk_ok and odo_ok and rtk is not None and odo is not None:
            self._update_offset(rtk, odo)
        if rtk_ok and rtk is not None:
            if odo_ok and odo is not None:
                vn, ve, vd = odo.vn_mps, odo.ve_mps, odo.vd_mps
            elif rtk.has_velocity:
                vn, ve, vd = rtk.vn_mps, rtk.ve_mps, rtk.vd_mps
            else:
                vn = ve = vd = 0.0
            lag = min(max(now - rtk.sample_time_s, 0.0), p.rtk_timeout_s)
            return _Vehicle(rtk.north_m + vn * lag, rtk.east_m + ve * lag,
                            rtk.down_m + vd * lag + p.vehicle_height_offset_m, vn, ve, vd, "rtk")
        off = self.offset_ned
        if odo_ok and odo is not None and off is not None:
            lag = min(max(now - odo.sample_time_s, 0.0), p.odometry_timeout_s)
            vn, ve, vd = odo.vn_mps, odo.ve_mps, odo.vd_mps
            return _Vehicle(odo.north_m + off[0] + vn * lag, odo.east_m + off[1] + ve * lag,
                            odo.down_m + off[2] + vd * lag + p.vehicle_height_offset_m, vn, ve, vd, "autopilot")
        return None

    # ------------------------------------------------------------------ helpers
    def _yaw(self, inp: ControllerInputs) -> float:
        p = self.params
        yaw: float
        if p.yaw_mode == "ship" and self._last_deck is not None:
            yaw = wrap_pi(self._last_deck.heading_rad)
        elif p.yaw_mode == "hold" and self._yaw_hold is not None:
            yaw = self._yaw_hold
        else:
            yaw = wrap_pi(math.radians(p.yaw_fixed_deg))
        return yaw

    def _deck_rate(self, deck: DeckState, now: float) -> float:
        """Deck heave rate to feed forward: from the forecast ``heave_lead_s`` ahead (the autopilot's velocity loop
        lags), else the current estimate."""
        if self.params.heave_lead_s > 0.0:
            r = forecast_rate(deck, max(now - deck.sample_time_s, 0.0) + self.params.heave_lead_s)
            if r is not None:
                return r
        vd: float = deck.vd_mps
        return vd

    def _deck_accel(self, deck: DeckState, now: float) -> float:
        """Deck heave acceleration to feed forward with the heave rate (``heave_accel_feedforward`` times the
        forecast's, ``heave_lead_s`` ahead, limited)."""
        p = self.params
        if p.heave_accel_feedforward <= 0.0:
            return 0.0
        a = p.heave_accel_feedforward * forecast_accel(deck, max(now - deck.sample_time_s, 0.0) + p.heave_lead_s)
        return min(max(a, -p.max_accel_feedforward_mps2), p.max_accel_feedforward_down_mps2)

    def _idle(self, now: float, inp: ControllerInputs, mode: str, engaged: bool, source: VehicleSource = "none") -> VelocityCommand:
        self.mode = mode
        self.alt.reset()
        self.hor.reset()
        return VelocityCommand(stamp_s=now, sample_time_s=now, engaged=engaged, vn_mps=0.0, ve_mps=0.0, vd_mps=0.0,
                               yaw_rad=self._yaw(inp), vehicle_source=source)

    # ------------------------------------------------------------------ step
    def step(self, inp: ControllerInputs, now: float) -> VelocityCommand:
        p = self.params
        dt = 0.0 if self._last_now is None else min(max(now - self._last_now, 0.0), p.max_dt_s)
        self._last_now = now

        fsm = inp.fsm
        fsm_fresh = fsm is not None and not inp.fsm_gone and now - fsm.stamp_s <= p.fsm_timeout_s
        if fsm_fresh and fsm is not None:
            self._fsm_seen = fsm
        deck = inp.deck
        deck_fresh = deck is not None and deck.valid and now - deck.sample_time_s <= p.deck_timeout_s
        if deck_fresh:
            self._last_deck = deck
        veh = self._vehicle(inp, now)

        # engagement: a fresh FSM decides; a stale one keeps the last decision (hold, never descend)
        last = self._fsm_seen
        engaged = last is not None and last.engaged
        if engaged and not self._engaged:
            self.alt.reset()
            self.hor.reset()
            odo = inp.odometry
            self._yaw_hold = wrap_pi(odo.yaw_rad) if odo is not None else None
        self._engaged = engaged
        if last is None:
            self._fsm_hold_height = self._deck_hold_down = self._hold_ne = None
            return self._idle(now, inp, "idle (no fsm state)", False)
        if not engaged:
            self._fsm_hold_height = self._deck_hold_down = self._hold_ne = None
            return self._idle(now, inp, "idle", False)
        if veh is None:
            return self._idle(now, inp, "no vehicle position: zero velocity", True)

        vd_lo, vd_hi = -p.max_ascent_mps, p.max_descent_mps
        flags: list[str] = []

        # ---------------- target (deck) horizontal and the deck's down
        ref_deck = self._last_deck if deck_fresh else None
        if ref_deck is not None:
            self._deck_hold_down = self._hold_ne = None
            lead = min(max(now - ref_deck.sample_time_s, 0.0), p.deck_timeout_s)
            t_n, t_e = ref_deck.north_m + ref_deck.vn_mps * lead, ref_deck.east_m + ref_deck.ve_mps * lead
            vt_n, vt_e = ref_deck.vn_mps, ref_deck.ve_mps
            deck_down_raw: float | None = ref_deck.down_m + ref_deck.vd_mps * lead
        else:
            flags.append("deck lost")
            lost = self._last_deck
            if lost is not None:
                since = max(now - lost.sample_time_s, 0.0)
                follow = min(since, p.deck_loss_follow_s)
                t_n, t_e = lost.north_m + lost.vn_mps * follow, lost.east_m + lost.ve_mps * follow
                if since < p.deck_loss_follow_s:
                    vt_n, vt_e = lost.vn_mps, lost.ve_mps
                else:
                    vt_n = vt_e = 0.0
                deck_down_raw = lost.down_m
            else:  # never had a deck: hold the position where it went missing
                if self._hold_ne is None:
                    self._hold_ne = (veh.n, veh.e)
                t_n, t_e = self._hold_ne
                vt_n = vt_e = 0.0
                deck_down_raw = None
            if self._deck_hold_down is None:
                self._deck_hold_down = veh.d
            if p.failsafe_climb_mps > 0.0 and lost is not None and fsm_fresh:
                # the crests keep rising toward a vehicle that only holds: climb to the FSM's height (FAILSAFE: clear
                # of them) above the last known mean deck, never lower than it is
                self._deck_hold_down = min(self._deck_hold_down, lost.mean_down_m - last.height_ref_m)

        # ---------------- vertical reference
        touchdown = False
        deck_accel = 0.0
        if self._deck_hold_down is not None:
            z_ref, ff_z = self._deck_hold_down, 0.0
            vd_hi = min(vd_hi, 0.0)  # never descend without the deck
            height_ref = (deck_down_raw - z_ref) if deck_down_raw is not None else 0.0
            if not fsm_fresh:
                flags.append("fsm stale")
        else:
            assert ref_deck is not None and deck_down_raw is not None
            use_filtered = last.use_filtered_deck
            deck_ref = ref_deck.down_filtered_m if use_filtered else deck_down_raw
            raw_ff = not use_filtered and p.deck_vd_feedforward
            deck_rate = self._deck_rate(ref_deck, now) if raw_ff else 0.0
            deck_accel = self._deck_accel(ref_deck, now) if raw_ff and fsm_fresh else 0.0
            if fsm_fresh:
                self._fsm_hold_height = None
                height_ref, rate = last.height_ref_m, last.descent_rate_mps
                touchdown = last.touchdown
            else:
                flags.append("fsm stale")
                if self._fsm_hold_height is None:
                    self._fsm_hold_height = deck_ref - veh.d
                    if p.failsafe_climb_mps > 0.0 and not last.touchdown:  # climb away from a low position
                        self._fsm_hold_height = max(self._fsm_hold_height, last.failsafe_height_m)
                height_ref, rate = self._fsm_hold_height, 0.0
                vd_hi = min(vd_hi, deck_rate)  # no descent relative to the tracked deck
            z_ref = deck_ref - height_ref
            ff_z = rate + deck_rate
            if use_filtered and p.crest_clearance_m > 0.0:  # the mean does not see the crests: keep clear of them
                z_crest = crest_down(ref_deck, lead, p.crest_horizon_s, deck_down_raw) - p.crest_clearance_m
                if z_ref > z_crest:
                    z_ref, ff_z = z_crest, min(ff_z, 0.0)
                    flags.append("crest guard")

        # ---------------- horizontal law
        err_n, err_e = t_n - veh.n, t_e - veh.e
        if p.deck_velocity_feedforward:
            ff_n, ff_e = vt_n, vt_e
        else:
            ff_n = ff_e = 0.0
        v_n, v_e = self.hor.step_ne(p, err_n, err_e, vt_n - veh.vn, vt_e - veh.ve, ff_n, ff_e, dt)
        err_h = _hypot(err_n, err_e)
        if p.max_accel_horizontal_mps2 > 0.0:  # approach no faster than the vehicle can stop
            lim = math.sqrt(2.0 * p.max_accel_horizontal_mps2 * err_h)
            s_n, s_e = saturate_horizontal(v_n - ff_n, v_e - ff_e, max(lim, p.min_shaping_speed_mps))
            v_n, v_e = ff_n + s_n, ff_e + s_e
        v_n, v_e = saturate_horizontal(v_n, v_e, p.max_horizontal_mps)

        # ---------------- vertical law
        safe_lo, safe_hi = vd_lo, vd_hi  # the limits (and the never-descend holds), before the approach shaping
        if touchdown:
            assert ref_deck is not None and deck_down_raw is not None
            rate = flared_rate_mps(last.descent_rate_mps, deck_down_raw - veh.d, p.touchdown_flare_height_m,
                                   p.touchdown_flare_rate_mps)
            vd = self._deck_rate(ref_deck, now) + rate
            excess = (veh.vd - ref_deck.vd_mps) - rate  # closing faster than asked
            if p.touchdown_closing_gain > 0.0 and excess > 0.0:  # (slower only delays the contact: no chase)
                vd -= p.touchdown_closing_gain * excess
            vd = min(max(vd, vd_lo), vd_hi)
            err_z = z_ref - veh.d
            self.mode = "touchdown"
        else:
            err_z = z_ref - veh.d
            if p.max_accel_alt_mps2 > 0.0:  # approach no faster than the vehicle can stop
                lim = max(math.sqrt(2.0 * p.max_accel_alt_mps2 * abs(err_z)), p.min_shaping_speed_mps)
                lo, hi = max(vd_lo, ff_z - lim), min(vd_hi, ff_z + lim)
                if lo <= hi:
                    vd_lo, vd_hi = lo, hi
            vd, _ = self.alt.step(p, err_z, ff_z - veh.vd, ff_z, dt, vd_lo, vd_hi)
            holding = self._deck_hold_down is not None or not fsm_fresh
            if holding and p.failsafe_climb_mps > 0.0 and err_z < -DECK_LOSS_PID_BAND_M:
                vd = min(vd, max(-p.failsafe_climb_mps, safe_lo))  # the crests rise faster than the shaped PID climbs
            self.mode = "track" if not flags else "hold: " + ", ".join(flags)

        if (deck_accel > 0.0 and vd >= safe_hi) or (deck_accel < 0.0 and vd <= safe_lo):
            deck_accel = 0.0  # the autopilot moves its target on with the acceleration: not past a limit
        hab = (deck_down_raw - veh.d) if deck_down_raw is not None else 0.0
        return VelocityCommand(
            stamp_s=now, sample_time_s=now, engaged=True, vn_mps=v_n, ve_mps=v_e,
            vd_mps=float(vd), yaw_rad=self._yaw(inp), ad_mps2=deck_accel, err_north_m=err_n, err_east_m=err_e,
            horizontal_error_m=err_h, height_above_deck_m=hab,
            height_ref_m=float(height_ref), vehicle_source=veh.source)
