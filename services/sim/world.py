"""The simulated world: ship + waves + wind + hexacopter rigid body + emulated ArduCopter + contact.

Interface stub: filled in by the next commits.
"""

from __future__ import annotations

from dataclasses import dataclass

from deckland.shared.geodesy import NedFrame

from .autopilot import ArduCopterModel
from .contact import ContactEvent
from .params import SimParams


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


class World:
    def __init__(self, params: SimParams, seed: int):
        self.params = params
        self.seed = seed
        self.t_s = 0.0
        self.frame = NedFrame(params.origin_lat_deg, params.origin_lon_deg, params.origin_height_m)
        self.autopilot = ArduCopterModel()
        self.contact: ContactEvent | None = None

    def set_params(self, params: SimParams) -> None:
        raise NotImplementedError

    def step(self, dt_s: float) -> None:
        raise NotImplementedError

    def snapshot(self) -> Snapshot:
        raise NotImplementedError

    def antenna_truth(self, rover: str) -> tuple[float, float, float, float, float, float]:
        """(n, e, d, vn, ve, vd) of the rover's antenna, NED about the origin; rover "vehicle" or "platform"."""
        raise NotImplementedError
