"""The simulated world: ship + waves + wind + hexacopter rigid body + emulated ArduCopter + contact. Pure code.

Frames: NED about the RTK base (``World.frame``, the origin). Mean sea level lies ``origin_height_m -
mean_sea_level_height_m`` below the origin; the deck centre sits ``deck_height_m`` above it plus the ship's heave.
The autopilot works in its own local NED (EKF origin = where the vehicle was at boot, same axes): ``ap_* = truth -
ekf_origin``. Time: ``t_s`` simulated seconds since the World was built (= the autopilot's time since boot).

The vehicle starts resting on the deck centre, nose along the ship's heading, and moves with the ship until it lifts
off (thrust above its weight). Every contact after a lift-off is classified (contact.py); the first one is kept in
``World.contact`` (all in ``World.contacts``). A contact with the deck before the feet have been ``CLEAR_OF_DECK_M``
above it since the lift-off is part of the takeoff (counted in ``takeoff_recontacts``), not an event. After a contact with the deck or ship the vehicle rests on it and moves
with it (it can take off again); after a contact with the sea it floats where it fell and cannot take off.

Determinism: all randomness comes from ``numpy.random.SeedSequence(seed)`` spawned into independent streams for the
sea, the wind and the route: the same seed gives the same world whatever the step size or the flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from deckland.shared.geodesy import NedFrame

from .autopilot import MODE_NAMES, ArduCopterModel
from .contact import ContactEvent, ContactState, classify, deck_normal_ned, surface_down_at
from .params import SimParams
from .ship import Ship
from .vehicle import G, RigidBody
from .waves import Sea
from .wind import Wind

ROVERS = ("vehicle", "platform")
#: after a lift-off, contacts with the deck count (are classified) only once the feet have been this high above it;
#: before that the vehicle is simply still taking off (a heaving deck may catch it again)
CLEAR_OF_DECK_M = 0.5


@dataclass
class Snapshot:
    """Truth at one instant. NED about the RTK origin unless the name says ``ap_`` (autopilot local NED,
    origin = where the vehicle was at boot, same axes). Fields named like SimTruth's are SimTruth's."""

    sim_time_s: float
    vehicle_north_m: float
    vehicle_east_m: float
    vehicle_down_m: float
    vehicle_vn_mps: float
    vehicle_ve_mps: float
    vehicle_vd_mps: float
    vehicle_roll_rad: float
    vehicle_pitch_rad: float
    vehicle_yaw_rad: float
    deck_north_m: float
    deck_east_m: float
    deck_down_m: float
    deck_vn_mps: float
    deck_ve_mps: float
    deck_vd_mps: float
    deck_roll_rad: float
    deck_pitch_rad: float
    ship_heading_rad: float
    wind_n_mps: float
    wind_e_mps: float
    wind_d_mps: float
    sea_state: int
    armed: bool
    mode: str
    on_deck: bool
    deck_radius_m: float
    # --- beyond SimTruth: what the MAVLink server needs
    custom_mode: int
    time_boot_ms: int
    landed_state: int  # MAV_LANDED_STATE
    base_mode: int
    system_status: int
    ap_north_m: float  # LOCAL_POSITION_NED x (autopilot local NED, EKF origin)
    ap_east_m: float
    ap_down_m: float
    ap_vn_mps: float
    ap_ve_mps: float
    ap_vd_mps: float
    rollspeed_radps: float  # body rates (ATTITUDE), FRD
    pitchspeed_radps: float
    yawspeed_radps: float
    vehicle_lat_deg: float  # GLOBAL_POSITION_INT (truth position as llh)
    vehicle_lon_deg: float
    vehicle_height_m: float  # ellipsoidal
    vehicle_alt_amsl_m: float  # above mean sea level
    relative_alt_m: float  # above home
    heading_deg: float  # 0..360
    home_lat_deg: float
    home_lon_deg: float
    home_height_m: float  # ellipsoidal
    home_alt_amsl_m: float
    ekf_origin_lat_deg: float
    ekf_origin_lon_deg: float
    ekf_origin_height_m: float
    battery_voltage_v: float
    battery_current_a: float
    battery_remaining_pct: float
    throttle_pct: float
    deck_heave_up_m: float  # deck height above its mean (heave)
    wave_height_sig_m: float  # Hs of the current sea state
    in_sea: bool = False


class World:
    """See the module docstring. ``step(dt_s)`` with dt 0.005-0.02 s."""

    def __init__(self, params: SimParams, seed: int, external_autopilot: bool = False):
        self.params = params
        #: flown by an external autopilot (ArduPilot SITL through json_backend.py): step() takes the rotor forces;
        #: the snapshot's mode is "SITL" and ``armed`` is what the motor outputs say (``external_armed``)
        self.external_autopilot = external_autopilot
        self.external_armed = False
        self.seed = seed
        self.t_s = 0.0
        self.frame = NedFrame(params.origin_lat_deg, params.origin_lon_deg, params.origin_height_m)
        ss = np.random.SeedSequence(seed)
        r_sea, r_wind, r_ship, self._r_spare = (np.random.default_rng(s) for s in ss.spawn(4))
        p = params
        self.msl_down_m = p.origin_height_m - p.mean_sea_level_height_m
        self.ship = Ship(r_ship, p.ship_start_north_m, p.ship_start_east_m, p.ship_heading_deg, p.ship_speed_mps,
                         p.route, p.turn_period_s, p.turn_angle_deg, p.turn_rate_deg_s)
        self.sea = Sea(r_sea, p.sea_state, p.wave_components, p.wave_from_deg, p.ship_heave_period_s,
                       p.ship_heave_damping, p.ship_roll_period_s, p.ship_pitch_period_s, p.ship_roll_pitch_damping,
                       p.ship_length_m, p.ship_beam_m)
        self.wind = Wind(r_wind, p.wind_mps, p.wind_from_deg, p.gusts, p.turbulence, p.gust_min_airspeed_mps)
        self.body = RigidBody(p.mass_kg, p.arm_length_m, (p.inertia_xx_kgm2, p.inertia_yy_kgm2, p.inertia_zz_kgm2),
                              p.drag_coefficient, (p.frame_length_m, p.frame_width_m, p.frame_height_m),
                              p.air_density_kgm3, p.hover_thrust, p.rotor_max_radps, p.yaw_torque_ratio_m,
                              p.rotor_drag_nspm, p.motor_time_constant_s)
        self.autopilot = ArduCopterModel(p, mass_kg=p.mass_kg, thrust_max_n=self.body.thrust_max_n,
                                         inertia=(p.inertia_xx_kgm2, p.inertia_yy_kgm2, p.inertia_zz_kgm2),
                                         prearm_ok_after_s=p.prearm_ok_after_s, takeoff_spool_s=p.takeoff_spool_s)
        if p.scr_enable and not external_autopilot:  # ArduPilot SITL runs its own scripts (deckland sil copies them)
            from .scripting import LuaScripting, package_scripts

            self.autopilot.scripting = LuaScripting(self.autopilot, package_scripts())
        self.contact: ContactEvent | None = None
        self.contacts: list[ContactEvent] = []
        # deck state (updated every step)
        self._deck = (0.0,) * 9
        self._update_deck()
        # the vehicle rests on the deck centre, nose along the ship
        self.on_deck = True
        self.in_sea = False
        self._rest_fwd = 0.0
        self._rest_right = 0.0
        self._rest_dyaw = 0.0
        self._place_on_deck()
        self._flown = False
        self._clear_of_deck = True
        self.takeoff_recontacts = 0
        b = self.body
        self.ekf_origin_ned = (b.n, b.e, b.d_)
        self.autopilot.home_ned = (0.0, 0.0, 0.0)
        # battery
        self._used_mah = 0.0
        self._current_a = 0.0
        self.steps = 0
        self._llh_cache_key: tuple[float, float, float] | None = None
        self._llh_cache: tuple[tuple[float, float, float], ...] = ()  # home, EKF origin

    # ================================================================================================ params
    def set_params(self, params: SimParams) -> None:
        """Live environment changes: wind, gusts, turbulence, sea state / wave direction, ship speed and route,
        contact limits and the autopilot's parameters. Vehicle/ship geometry and the origin need a new World."""
        old = self.params
        self.params = params
        self.wind.configure(params.wind_mps, params.wind_from_deg, params.gusts, params.turbulence,
                            params.gust_min_airspeed_mps)
        if params.sea_state != old.sea_state or params.wave_from_deg != old.wave_from_deg:
            self.sea.set_sea_state(params.sea_state, params.wave_from_deg)
            self._update_deck()
        self.ship.configure(params.ship_speed_mps, params.route, params.turn_period_s, params.turn_angle_deg,
                            params.turn_rate_deg_s)
        self.autopilot.set_params(params)

    # ================================================================================================ deck
    def _update_deck(self, dt: float = 0.0) -> None:
        s = self.ship
        vn, ve = s.vn_mps, s.ve_mps
        if dt > 0.0:
            heave, heave_rate, roll, pitch, _, _ = self.sea.deck_step(self.t_s, s.north_m, s.east_m, s.heading_rad,
                                                                      vn, ve, dt)
        else:
            heave, heave_rate, roll, pitch, _, _ = self.sea.deck(self.t_s, s.north_m, s.east_m, s.heading_rad, vn, ve)
        down = self.msl_down_m - self.params.deck_height_m - heave
        self._deck = (s.north_m, s.east_m, down, vn, ve, -heave_rate, roll, pitch, heave)

    def _place_on_deck(self) -> None:
        """Put the vehicle at its resting place on the deck (feet on the deck plane), moving with the ship."""
        dn, de, dd, dvn, dve, dvd, droll, dpitch, _ = self._deck
        s = self.ship
        h = s.heading_rad
        ch, sh = math.cos(h), math.sin(h)
        off_n = self._rest_fwd * ch - self._rest_right * sh
        off_e = self._rest_fwd * sh + self._rest_right * ch
        nrm = deck_normal_ned(droll, dpitch, h)
        b = self.body
        gh = self.params.gear_height_m
        b.n = dn + off_n - gh * nrm[0]
        b.e = de + off_e - gh * nrm[1]
        b.d_ = surface_down_at(dn + off_n, de + off_e, (dn, de, dd), nrm) - gh * nrm[2]
        w = s.yaw_rate_radps
        b.vn = dvn - w * off_e
        b.ve = dve + w * off_n
        b.vd = dvd
        yaw = h + self._rest_dyaw
        b.yaw = (yaw + math.pi) % (2.0 * math.pi) - math.pi
        cy, sy = math.cos(b.yaw), math.sin(b.yaw)
        hx = cy * nrm[0] + sy * nrm[1]
        hy = -sy * nrm[0] + cy * nrm[1]
        b.roll = -math.asin(max(-1.0, min(1.0, hy)))
        b.pitch = math.atan2(hx, nrm[2])
        b.p = b.q = 0.0
        b.r = w
        b.an = b.ae = b.ad = 0.0

    # ================================================================================================ step
    def step(self, dt_s: float, actuation: tuple[float, float, float, float] | None = None) -> None:
        """Advance by dt_s. ``actuation`` = (thrust N, tau_x, tau_y, tau_z N m, body FRD) from an external autopilot
        (ArduPilot SITL through ``json_backend.py``): then the emulated ArduCopter does not run and the rotor
        forces are taken as given; everything else (ship, waves, wind, deck contact) is the same."""
        if not (0.0 < dt_s <= 0.05):
            raise ValueError(f"dt_s must be in (0, 0.05] s, got {dt_s!r}")
        b = self.body
        ap = self.autopilot
        if actuation is None:
            o = self.ekf_origin_ned
            cmd = ap.update(dt_s, b.n - o[0], b.e - o[1], b.d_ - o[2], b.vn, b.ve, b.vd, b.roll, b.pitch, b.yaw,
                            b.p, b.q, b.r, self.on_deck or self.in_sea, b.ad)
            b.allocate(cmd.thrust_n, cmd.tau_x, cmd.tau_y, cmd.tau_z, dt_s)
            powered = ap.armed
        else:
            b.thrust_n, b.tau = actuation[0], (actuation[1], actuation[2], actuation[3])
            powered = True
        self.ship.step(dt_s)
        self.t_s += dt_s
        self.steps += 1
        self._update_deck(dt_s)
        wind = self.wind.step(dt_s, (b.vn, b.ve, b.vd))
        if self.in_sea:
            b.vn = b.ve = b.vd = 0.0
            b.p = b.q = b.r = 0.0
        elif self.on_deck:
            # lift-off when the thrust's vertical component exceeds the weight
            if powered and b.thrust_n * math.cos(b.roll) * math.cos(b.pitch) > self.params.mass_kg * G:
                self.on_deck = False
                self._flown = True
                self._clear_of_deck = False
                b.step(dt_s, wind)
            else:
                self._place_on_deck()
        else:
            b.step(dt_s, wind)
            if not self._clear_of_deck:
                d = self._deck
                if d[2] - (b.d_ + self.params.gear_height_m) > CLEAR_OF_DECK_M:
                    self._clear_of_deck = True
            self._check_contact()
        # battery: hover current ~ 20 A for this vehicle, scaling with thrust^1.5; 0.3 A avionics
        if powered and b.thrust_n > 0.0:
            frac = b.thrust_n / (self.params.mass_kg * G)
            self._current_a = 0.3 + 20.0 * frac * math.sqrt(max(frac, 0.0))
        else:
            self._current_a = 0.3
        self._used_mah += self._current_a * dt_s / 3.6

    def _check_contact(self) -> None:
        b = self.body
        p = self.params
        dn, de, dd, dvn, dve, dvd, droll, dpitch, _ = self._deck
        h = self.ship.heading_rad
        cf, sf = math.cos(b.roll), math.sin(b.roll)
        ct, st = math.cos(b.pitch), math.sin(b.pitch)
        cp, sp = math.cos(b.yaw), math.sin(b.yaw)
        zn, ze, zd = cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct
        gh = p.gear_height_m
        fn, fe, fd = b.n + gh * zn, b.e + gh * ze, b.d_ + gh * zd
        dist = math.hypot(fn - dn, fe - de)
        if dist <= p.ship_deck_radius_m:
            nrm = deck_normal_ned(droll, dpitch, h)
            surf = surface_down_at(fn, fe, (dn, de, dd), nrm)
            if fd < surf:
                return
            surface = "deck"
            w = self.ship.yaw_rate_radps
            svn, sve, svd = dvn - w * (fe - de), dve + w * (fn - dn), dvd
        else:
            if fd < self.msl_down_m - self.sea.max_elevation_m:
                return  # above the highest possible crest
            surf = self.msl_down_m - self.sea.surface(self.t_s, fn, fe)
            if fd < surf:
                return
            surface = "sea"
            nrm = (0.0, 0.0, 1.0)
            svn = sve = svd = 0.0
        rvn, rve, rvd = b.vn - svn, b.ve - sve, b.vd - svd
        closing = rvn * nrm[0] + rve * nrm[1] + rvd * nrm[2]
        if surface == "deck" and not self._clear_of_deck:
            # still taking off: back onto the deck where it is, no contact event
            self.takeoff_recontacts += 1
            self._rest_on_deck(dn, de, h)
            return
        rel_tilt = math.acos(max(-1.0, min(1.0, zn * nrm[0] + ze * nrm[1] + zd * nrm[2])))
        deck_tilt = math.acos(max(-1.0, min(1.0, nrm[2])))
        state = ContactState(
            horizontal_error_m=math.hypot(b.n - dn, b.e - de), closing_speed_mps=closing,
            relative_speed_mps=math.sqrt(rvn * rvn + rve * rve + rvd * rvd), deck_tilt_rad=deck_tilt,
            vehicle_tilt_rad=b.tilt_rad(), relative_tilt_rad=rel_tilt, surface=surface,
            offset_north_m=b.n - dn, offset_east_m=b.e - de)
        ev = classify(state, self.t_s, p.deck_radius_m, p.landed_speed_limit_mps, p.crash_speed_mps,
                      math.radians(p.crash_tilt_deg))
        self.contacts.append(ev)
        if self.contact is None:
            self.contact = ev
        if surface == "deck":
            self._rest_on_deck(dn, de, h)
        else:
            self.in_sea = True
            b.d_ = surf - gh
            b.vn = b.ve = b.vd = 0.0

    def _rest_on_deck(self, deck_n: float, deck_e: float, heading: float) -> None:
        """Put the vehicle down on the deck where it is (kept in ship axes, so it moves with the ship)."""
        b = self.body
        ch, sh = math.cos(heading), math.sin(heading)
        rn, re = b.n - deck_n, b.e - deck_e
        self._rest_fwd = rn * ch + re * sh
        self._rest_right = -rn * sh + re * ch
        self._rest_dyaw = b.yaw - heading
        self.on_deck = True
        self._place_on_deck()

    # ================================================================================================ outputs
    def deck_state(self) -> tuple[float, ...]:
        """(north, east, down, vn, ve, vd, roll, pitch, heave_up) of the deck centre, NED."""
        return self._deck

    def antenna_truth(self, rover: str) -> tuple[float, float, float, float, float, float]:
        """(n, e, d, vn, ve, vd) of the rover's antenna, NED about the origin; rover "vehicle" or "platform".
        The vehicle antenna is at the centre of mass, the platform antenna at the deck centre."""
        if rover == "vehicle":
            b = self.body
            return b.n, b.e, b.d_, b.vn, b.ve, b.vd
        if rover == "platform":
            d = self._deck
            return d[0], d[1], d[2], d[3], d[4], d[5]
        raise ValueError(f"unknown rover {rover!r} (known: {', '.join(ROVERS)})")

    def battery(self) -> tuple[float, float, float]:
        """(voltage V, current A, remaining %) of a 4S LiPo."""
        cap = self.params.battery_capacity_mah
        frac_left = max(0.0, 1.0 - self._used_mah / cap)
        v = 14.0 + 2.6 * frac_left - 0.01 * self._current_a
        return v, self._current_a, 100.0 * frac_left

    def snapshot(self) -> Snapshot:
        b = self.body
        ap = self.autopilot
        d = self._deck
        o = self.ekf_origin_ned
        wn, we, wd = self.wind.velocity
        fr = self.frame
        lat, lon, hgt = fr.ned_to_llh(b.n, b.e, b.d_)
        hn, he, hd = ap.home_ned
        if self._llh_cache_key != ap.home_ned:
            self._llh_cache_key = ap.home_ned
            self._llh_cache = (fr.ned_to_llh(hn + o[0], he + o[1], hd + o[2]), fr.ned_to_llh(*o))
        (hlat, hlon, hh), (olat, olon, oh) = self._llh_cache
        msl = self.params.mean_sea_level_height_m
        volt, cur, pct = self.battery()
        heading = math.degrees(b.yaw) % 360.0
        return Snapshot(
            sim_time_s=self.t_s,
            vehicle_north_m=b.n, vehicle_east_m=b.e, vehicle_down_m=b.d_,
            vehicle_vn_mps=b.vn, vehicle_ve_mps=b.ve, vehicle_vd_mps=b.vd,
            vehicle_roll_rad=b.roll, vehicle_pitch_rad=b.pitch, vehicle_yaw_rad=b.yaw,
            deck_north_m=d[0], deck_east_m=d[1], deck_down_m=d[2], deck_vn_mps=d[3], deck_ve_mps=d[4],
            deck_vd_mps=d[5], deck_roll_rad=d[6], deck_pitch_rad=d[7],
            ship_heading_rad=(self.ship.heading_rad + math.pi) % (2.0 * math.pi) - math.pi,
            wind_n_mps=wn, wind_e_mps=we, wind_d_mps=wd,
            sea_state=self.sea.sea_state, armed=self.external_armed if self.external_autopilot else ap.armed,
            mode="SITL" if self.external_autopilot else MODE_NAMES.get(ap.custom_mode, str(ap.custom_mode)),
            on_deck=self.on_deck, deck_radius_m=self.params.deck_radius_m,
            custom_mode=ap.custom_mode, time_boot_ms=ap.time_boot_ms, landed_state=ap.landed_state(),
            base_mode=ap.base_mode(), system_status=ap.system_status(),
            ap_north_m=b.n - o[0], ap_east_m=b.e - o[1], ap_down_m=b.d_ - o[2],
            ap_vn_mps=b.vn, ap_ve_mps=b.ve, ap_vd_mps=b.vd,
            rollspeed_radps=b.p, pitchspeed_radps=b.q, yawspeed_radps=b.r,
            vehicle_lat_deg=lat, vehicle_lon_deg=lon, vehicle_height_m=hgt, vehicle_alt_amsl_m=hgt - msl,
            relative_alt_m=hd - (b.d_ - o[2]), heading_deg=heading,
            home_lat_deg=hlat, home_lon_deg=hlon, home_height_m=hh, home_alt_amsl_m=hh - msl,
            ekf_origin_lat_deg=olat, ekf_origin_lon_deg=olon, ekf_origin_height_m=oh,
            battery_voltage_v=volt, battery_current_a=cur, battery_remaining_pct=pct,
            throttle_pct=100.0 * b.thrust_n / b.thrust_max_n,
            deck_heave_up_m=d[8], wave_height_sig_m=self.sea.hs_m, in_sea=self.in_sea,
        )
