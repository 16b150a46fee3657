"""A short synthetic landing, as the live system would publish it, for tests and the bench.

HOVER -> (land command) DESCENT -> FINAL -> TOUCHDOWN -> LANDED over a heaving deck moving north, with SimTruth,
DeckState, VelocityCommand, FsmState, a vehicle RtkSolution, a Health, a ContactEvent, one schemaless JSON key and
one non-JSON key. All positions NED about the RTK origin. The ContactEvent's touchdown error is the truth
horizontal distance at the contact instant, so a report can be checked against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from deckland.shared import keys
from deckland.shared.codec import encode
from deckland.shared.messages import (
    ContactEvent,
    DeckState,
    FsmState,
    Health,
    OperatorCommand,
    RtkSolution,
    SimTruth,
    VelocityCommand,
)

SCHEMALESS_KEY = "deckland/test/raw"
BINARY_KEY = "deckland/test/binary"


@dataclass(frozen=True)
class Landing:
    """The synthetic landing's timeline (seconds after its start)."""

    land_command_t: float = 1.0
    descent_t: float = 3.0
    final_t: float = 6.0
    touchdown_t: float = 7.5
    contact_t: float = 8.0
    landed_t: float = 8.2
    duration_s: float = 9.5
    rate_hz: float = 20.0
    permission_t: float = 2.0


def _state(t: float, L: Landing) -> str:
    if t >= L.landed_t:
        return "LANDED"
    if t >= L.touchdown_t:
        return "TOUCHDOWN"
    if t >= L.final_t:
        return "FINAL"
    if t >= L.descent_t:
        return "DESCENT"
    return "HOVER"


def _entered(t: float, L: Landing) -> float:
    return {"HOVER": 0.0, "DESCENT": L.descent_t, "FINAL": L.final_t, "TOUCHDOWN": L.touchdown_t,
            "LANDED": L.landed_t}[_state(t, L)]


def truth_at(t: float, L: Landing) -> dict[str, float]:
    """Deck and vehicle truth (NED) at t seconds into the landing."""
    deck_n, deck_e = 2.0 * t, 0.0
    deck_d = -1.0 - 0.3 * math.sin(2 * math.pi * 0.1 * t)
    deck_vd = -0.3 * 2 * math.pi * 0.1 * math.cos(2 * math.pi * 0.1 * t)
    err = 1.5 * math.exp(-t / 3.0) + 0.1  # horizontal distance, shrinking
    ang = 0.3 * t
    veh_n, veh_e = deck_n - err * math.cos(ang), deck_e - err * math.sin(ang)
    tc = min(t, L.contact_t)
    height = 5.0 * (1.0 - (max(0.0, tc - L.descent_t) / (L.contact_t - L.descent_t)) ** 1.2) if tc > L.descent_t \
        else 5.0
    veh_d = deck_d - height - 0.15  # centre of mass 0.15 m above the skids
    vd = 0.6 if L.descent_t < t < L.contact_t else 0.0
    return {"deck_n": deck_n, "deck_e": deck_e, "deck_d": deck_d, "deck_vd": deck_vd, "veh_n": veh_n,
            "veh_e": veh_e, "veh_d": veh_d, "veh_vd": vd + (deck_vd if t >= L.contact_t else 0.0),
            "err": math.hypot(veh_n - deck_n, veh_e - deck_e), "height": height}


def synthetic_landing(t0: float, vehicle: str = "hexa1", L: Landing | None = None) -> list[tuple[float, str, bytes]]:
    """(publish time, key, payload) of the whole landing, in time order, starting at UNIX time t0."""
    L = L or Landing()
    out: list[tuple[float, str, bytes]] = []
    n = int(L.duration_s * L.rate_hz)
    for i in range(n):
        t = i / L.rate_hz
        now = t0 + t
        tr = truth_at(t, L)
        state = _state(t, L)
        attempt = 1 if t >= L.land_command_t else 0
        permitted = t >= L.permission_t
        out.append((now, keys.sim_truth(), encode(SimTruth(
            stamp_s=now, sample_time_s=now, sim_time_s=t, vehicle_north_m=tr["veh_n"], vehicle_east_m=tr["veh_e"],
            vehicle_down_m=tr["veh_d"], vehicle_vn_mps=2.0, vehicle_ve_mps=0.0, vehicle_vd_mps=tr["veh_vd"],
            vehicle_roll_rad=0.01, vehicle_pitch_rad=-0.02, vehicle_yaw_rad=0.0, deck_north_m=tr["deck_n"],
            deck_east_m=tr["deck_e"], deck_down_m=tr["deck_d"], deck_vn_mps=2.0, deck_ve_mps=0.0,
            deck_vd_mps=tr["deck_vd"], deck_roll_rad=0.02, deck_pitch_rad=0.01, ship_heading_rad=0.0,
            wind_n_mps=1.0, wind_e_mps=-0.5, wind_d_mps=0.0, sea_state=3, armed=True, mode="GUIDED",
            on_deck=t >= L.contact_t, deck_radius_m=1.0))))
        out.append((now + 0.001, keys.platform_state(), encode(DeckState(
            stamp_s=now + 0.001, sample_time_s=now, valid=True, north_m=tr["deck_n"], east_m=tr["deck_e"],
            down_m=tr["deck_d"], vn_mps=2.0, ve_mps=0.0, vd_mps=tr["deck_vd"], down_filtered_m=-1.0,
            mean_down_m=-1.0, heave_up_m=-(tr["deck_d"] + 1.0), heave_sigma_m=0.21, heading_rad=0.0,
            speed_mps=2.0, forecast_down_m=[tr["deck_d"]] * 5, rtk_fix="fix", rtk_age_s=0.1, sd_pos_m=0.02))))
        out.append((now + 0.002, keys.fsm_state(vehicle), encode(FsmState(
            stamp_s=now + 0.002, sample_time_s=now, state=state, time_in_state_s=t - _entered(t, L),  # type: ignore[arg-type]
            land_requested=attempt > 0, land_permission=permitted, permission_policy="thesis", retries=0,
            attempt=attempt, reason="synthetic", data_ok=True, engaged=state != "LANDED",
            height_ref_m=tr["height"], descent_rate_mps=0.6 if state in ("DESCENT", "FINAL") else 0.0,
            use_filtered_deck=state in ("HOVER", "DESCENT"), touchdown=state == "TOUCHDOWN",
            horizontal_error_m=tr["err"], height_above_deck_m=tr["height"],
            in_large_cylinder=tr["err"] < 1.0, in_small_cylinder=tr["err"] < 0.3))))
        engaged = state != "LANDED"
        out.append((now + 0.003, keys.controller_command(vehicle), encode(VelocityCommand(
            stamp_s=now + 0.003, sample_time_s=now, engaged=engaged, vn_mps=2.0 + 0.3 * math.cos(t),
            ve_mps=0.2 * math.sin(t), vd_mps=0.6 if L.descent_t < t < L.contact_t else 0.0, yaw_rad=0.0,
            err_north_m=tr["deck_n"] - tr["veh_n"], err_east_m=tr["deck_e"] - tr["veh_e"],
            horizontal_error_m=tr["err"], height_above_deck_m=tr["height"], height_ref_m=tr["height"],
            vehicle_source="rtk"))))
        if i % 4 == 0:
            out.append((now + 0.004, keys.rtk_solution(vehicle), encode(RtkSolution(
                stamp_s=now + 0.004, sample_time_s=now, rover=vehicle, fix="fix", quality=1, num_sats=14,
                lat_deg=63.4, lon_deg=10.4, height_m=40.0, north_m=tr["veh_n"], east_m=tr["veh_e"],
                down_m=tr["veh_d"], has_velocity=False, sd_north_m=0.01, sd_east_m=0.01, sd_down_m=0.02,
                age_s=0.2, ratio=12.0, source_format="llh"))))
        if i % int(L.rate_hz) == 0:
            out.append((now + 0.005, keys.health(vehicle, "fsm"), encode(Health(
                stamp_s=now + 0.005, sample_time_s=now + 0.005, service="fsm", scope=vehicle, pid=1234,
                uptime_s=t, status="ok", counters={"rx": i, "tx": 2 * i}))))
            out.append((now + 0.006, SCHEMALESS_KEY, b'{"stamp_s": %.6f, "value": %d}' % (now + 0.006, i)))
            out.append((now + 0.007, BINARY_KEY, b"\x00\x01binary"))
    out.append((t0 + L.land_command_t + 0.0005, keys.fsm_command(vehicle), encode(OperatorCommand(
        stamp_s=t0 + L.land_command_t + 0.0005, sample_time_s=t0 + L.land_command_t, id="land-1", command="land",
        source="test"))))
    tc = truth_at(L.contact_t, L)
    out.append((t0 + L.contact_t + 0.0005, keys.sim_contact(), encode(ContactEvent(
        stamp_s=t0 + L.contact_t + 0.0005, sample_time_s=t0 + L.contact_t, sim_time_s=L.contact_t,
        outcome="landed", touchdown_error_m=round(tc["err"], 4), touchdown_rel_vz_mps=0.42, deck_tilt_rad=0.03,
        vehicle_tilt_rad=0.05, detail="synthetic"))))
    out.sort(key=lambda e: e[0])
    return out


def publish(session, events: list[tuple[float, str, bytes]], speed: float = 1.0, start: float | None = None,
            sleep=None) -> None:
    """Put the events on zenoh with their relative timing (``speed`` x real time)."""
    import time

    sleep = sleep or time.sleep
    pubs: dict[str, object] = {}
    t_first = events[0][0]
    start = time.monotonic() if start is None else start
    for t, key, payload in events:
        due = start + (t - t_first) / speed
        d = due - time.monotonic()
        if d > 0:
            sleep(d)
        pub = pubs.get(key)
        if pub is None:
            pub = pubs[key] = session.declare_publisher(key)
        pub.put(payload)  # type: ignore[attr-defined]
    for pub in pubs.values():
        pub.undeclare()  # type: ignore[attr-defined]


def write_log(events: list[tuple[float, str, bytes]], output_dir, vehicle: str = "hexa1", params=None,
              latency_s: float = 0.0002):
    """Record ``events`` as the recorder would (receive time = publish time + latency_s); returns the writer."""
    from .params import RecorderParams
    from .writer import LogWriter

    w = LogWriter(output_dir, vehicle, "ground", params or RecorderParams())
    for t, key, payload in events:
        w.write(key, payload, t + latency_s)
        w.tick(t + latency_s)
    w.close(events[-1][0] + 1.0)
    return w
