"""A synthetic vehicle + ship for exercising the ground station without the SIL (tests, screenshots, bench).

Plays a small, deterministic stand-in for the fsm (service ``fsm`` in the vehicle scope, with real params,
liveliness and command results), the estimator, the controller, the gateway and the sim's truth, publishing at
the SIL's rates. It is *not* a simulator of record: it only moves things plausibly so every panel has data.

    python -m deckland.groundstation.synthetic --connect tcp/127.0.0.1:7447 [--vehicle hexa1] [--rate 20]
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from typing import Annotated, Any

from deckland.shared import graph, keys
from deckland.shared.deck import DEFAULT_RADIUS_M
from deckland.shared.messages import (
    AutopilotOdometry,
    AutopilotStatus,
    CommandResult,
    DeckState,
    FsmState,
    FsmStateName,
    RtkSolution,
    SimTruth,
    VelocityCommand,
)
from deckland.shared.params import Float, Params
from deckland.shared.service import Service, ServiceContext
from deckland.shared.zenoh_config import add_zenoh_arguments, settings_from

log = logging.getLogger("deckland.synthetic")


class SyntheticFsmParams(Params, kw_only=True):
    hover_height_m: Annotated[float, Float("m", 4.0, 50.0, "Hover height above the deck")] = 15.0
    large_cylinder_radius_m: Annotated[float, Float("m", 0.5, 10.0, "Large cylinder radius")] = 1.5
    small_cylinder_radius_m: Annotated[float, Float("m", 0.5, 10.0, "Small cylinder radius")] = 1.5
    small_cylinder_bottom_m: Annotated[float, Float("m", 0.5, 10.0,
                                                    "Small cylinder bottom above the deck")] = 2.0
    small_cylinder_top_m: Annotated[float, Float("m", 1.0, 20.0, "Small cylinder top above the deck")] = 4.0
    descent_rate_mps: Annotated[float, Float("m/s", 0.05, 3.0, "Descent rate in DESCENT")] = 1.0
    kp_xy: Annotated[float, Float("1/s", 0.0, 5.0, "Horizontal proportional gain")] = 0.2


class SyntheticWorld:
    """Pure: ``step(now)`` moves ship and vehicle; ``command(name)`` plays the fsm's answer."""

    def __init__(self, params: SyntheticFsmParams, t0: float) -> None:
        self.p = params
        self.t0 = t0
        self.state: FsmStateName = "HOVER"
        self.state_since = t0
        self.reason = "start"
        self.land_requested = False
        self.attempt = 0
        self.height_m = params.hover_height_m
        self.armed = True
        self.vn = self.ve = self.vd = 0.0

    def command(self, name: str, now: float) -> tuple[bool, str]:
        if name == "land":
            if self.state not in ("HOVER", "ABORT"):
                return False, f"cannot land from {self.state}"
            self.land_requested = True
            self.attempt += 1
            self._go("DESCENT", "operator: land", now)
            return True, ""
        if name == "abort":
            if self.state in ("IDLE", "LANDED"):
                return False, f"nothing to abort in {self.state}"
            self.land_requested = False
            self._go("HOVER", "operator: abort", now)
            return True, ""
        if name == "takeoff":
            if self.state not in ("IDLE", "LANDED"):
                return False, f"already airborne ({self.state})"
            self.armed = True
            self._go("HOVER", "operator: take off", now)
            return True, ""
        if name == "disarm":
            if self.state not in ("IDLE", "LANDED"):
                return False, f"refusing to disarm in flight ({self.state})"
            self.armed = False
            return True, ""
        return False, f"unknown command {name}"

    def _go(self, state: FsmStateName, reason: str, now: float) -> None:
        self.state, self.reason, self.state_since = state, reason, now

    def deck(self, t: float) -> tuple[float, float, float, float, float]:
        """north, east, down, vd, heading of the deck at simulated time t (ship at 3 m/s on a slow turn)."""
        heading = 0.3 * math.sin(t / 60.0)
        north = 3.0 * t
        east = 60.0 * (1 - math.cos(t / 60.0)) * 0.3
        down = -0.4 * math.sin(2 * math.pi * t / 8.0)
        vd = -0.4 * 2 * math.pi / 8.0 * math.cos(2 * math.pi * t / 8.0)
        return north, east, down, vd, heading

    def step(self, now: float, dt: float) -> None:
        if self.state == "DESCENT":
            self.height_m = max(self.p.small_cylinder_top_m - 0.5, self.height_m - self.p.descent_rate_mps * dt)
            if self.height_m <= self.p.small_cylinder_top_m - 0.5:
                self._go("FINAL", "reached the small cylinder", now)
        elif self.state in ("HOVER", "ABORT"):
            self.height_m = min(self.p.hover_height_m, self.height_m + 1.5 * dt) if self.height_m < self.p.hover_height_m \
                else max(self.p.hover_height_m, self.height_m - 1.5 * dt)
        self.vd = {"DESCENT": self.p.descent_rate_mps, "FINAL": 0.0}.get(self.state, 0.0)

    def offset(self, t: float) -> tuple[float, float]:
        return 0.6 * math.sin(t / 7.0), 0.5 * math.cos(t / 5.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deckland.groundstation.synthetic")
    ap.add_argument("--vehicle", default="hexa1")
    ap.add_argument("--rate", type=float, default=20.0, help="publish rate of the fast topics, Hz")
    ap.add_argument("--no-sim", action="store_true", help="do not publish sim truth")
    add_zenoh_arguments(ap)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr)
    v = args.vehicle
    ctx = ServiceContext(name="fsm", scope=v, vehicle=v, zenoh=settings_from(args), args=args)
    svc = Service(ctx, params=SyntheticFsmParams())
    t0 = time.time()
    world = SyntheticWorld(svc.params, t0)
    svc.on_params(lambda p: setattr(world, "p", p))
    cmds = svc.subscribe_queue(graph.FSM_COMMAND, vehicle=v)
    pub: dict[str, Any] = {
        "fsm": svc.publisher(graph.FSM_STATE, vehicle=v), "deck": svc.publisher(graph.DECK_STATE),
        "truth": svc.publisher(graph.SIM_TRUTH), "vcmd": svc.publisher(graph.VELOCITY_COMMAND, vehicle=v),
        "status": svc.publisher(graph.AUTOPILOT_STATUS, vehicle=v),
        "odom": svc.publisher(graph.AUTOPILOT_ODOMETRY, vehicle=v),
        "rtk_v": svc.publisher(graph.RTK_SOLUTION, rover=v),
        "rtk_p": svc.publisher(graph.RTK_SOLUTION, rover=keys.PLATFORM),
        "result": svc.publisher(graph.FSM_COMMAND_RESULT, vehicle=v)}
    last = [t0]
    n = [0]

    def tick(now: float) -> None:
        dt = now - last[0]
        last[0] = now
        n[0] += 1
        for c, _ in cmds.drain():
            ok, why = world.command(c.command, now)
            pub["result"].put(CommandResult(stamp_s=now, sample_time_s=now, id=c.id, command=c.command,
                                            accepted=ok, service="fsm", result=0 if ok else 4, reason=why))
        world.step(now, dt)
        t = now - t0
        dn, de, dd, dvd, hdg = world.deck(t)
        on, oe = world.offset(t)
        vn_, ve_, vd_ = dn + on, de + oe, dd - world.height_m
        err = math.hypot(on, oe)
        s: dict[str, Any] = dict(stamp_s=now, sample_time_s=now)
        pub["deck"].put(DeckState(**s, valid=True, north_m=dn, east_m=de, down_m=dd, vn_mps=3.0, ve_mps=0.0,
                                  vd_mps=dvd, down_filtered_m=0.0, mean_down_m=0.0, heave_up_m=-dd,
                                  heave_sigma_m=0.28, heading_rad=hdg, speed_mps=3.0, rtk_fix="fix"))
        pub["vcmd"].put(VelocityCommand(**s, engaged=True, vn_mps=3.0 - 0.3 * on, ve_mps=-0.3 * oe, vd_mps=world.vd,
                                        yaw_rad=hdg, horizontal_error_m=err, height_above_deck_m=world.height_m,
                                        height_ref_m=world.height_m, vehicle_source="rtk"))
        if not args.no_sim:
            pub["truth"].put(SimTruth(
                **s, sim_time_s=t, vehicle_north_m=vn_, vehicle_east_m=ve_, vehicle_down_m=vd_, vehicle_vn_mps=3.0,
                vehicle_ve_mps=0.0, vehicle_vd_mps=world.vd, vehicle_roll_rad=0.05 * math.sin(t),
                vehicle_pitch_rad=-0.12, vehicle_yaw_rad=hdg, deck_north_m=dn, deck_east_m=de, deck_down_m=dd,
                deck_vn_mps=3.0, deck_ve_mps=0.0, deck_vd_mps=dvd, deck_roll_rad=0.04 * math.sin(t / 3),
                deck_pitch_rad=0.02 * math.sin(t / 4), ship_heading_rad=hdg, wind_n_mps=-4.0, wind_e_mps=4.0,
                wind_d_mps=0.0, sea_state=4, armed=world.armed, mode="GUIDED", on_deck=False, deck_radius_m=DEFAULT_RADIUS_M))
        if n[0] % 2 == 0:
            pub["fsm"].put(FsmState(
                **s, state=world.state, time_in_state_s=now - world.state_since, land_requested=world.land_requested,
                land_permission=world.state == "FINAL" and math.sin(2 * math.pi * t / 8.0) > 0,
                permission_policy="thesis", retries=0, attempt=world.attempt, reason=world.reason, data_ok=True,
                engaged=True, height_ref_m=world.height_m, descent_rate_mps=world.vd, use_filtered_deck=True,
                horizontal_error_m=err, height_above_deck_m=world.height_m, in_large_cylinder=err < 1.5,
                in_small_cylinder=err < 1.5 and 2.0 <= world.height_m <= 4.0))
            for rover, (n_, e_, d_) in (("rtk_v", (vn_, ve_, vd_)), ("rtk_p", (dn, de, dd))):
                pub[rover].put(RtkSolution(
                    **s, rover=v if rover == "rtk_v" else keys.PLATFORM, fix="fix", quality=1, num_sats=17,
                    lat_deg=63.4, lon_deg=10.4, height_m=40.0, north_m=n_, east_m=e_, down_m=d_, has_velocity=False,
                    sd_north_m=0.01, sd_east_m=0.01, sd_down_m=0.02, age_s=0.4, ratio=12.0, source_format="llh"))
            pub["odom"].put(AutopilotOdometry(
                **s, time_boot_s=t, north_m=on, east_m=oe, down_m=-world.height_m, vn_mps=3.0, ve_mps=0.0,
                vd_mps=world.vd, roll_rad=0.05 * math.sin(t), pitch_rad=-0.12, yaw_rad=hdg))
        if n[0] % 4 == 0:
            pub["status"].put(AutopilotStatus(**s, connected=True, mode="GUIDED", custom_mode=4, armed=world.armed,
                                              system_status=4, landed_state="in_air", battery_voltage_v=24.1,
                                              battery_remaining_pct=71.0, forwarding=True))

    return svc.run(tick, rate_hz=args.rate)


if __name__ == "__main__":
    sys.exit(main())
