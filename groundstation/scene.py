"""The 3D scene: ship and deck disc, vehicle with attitude, trails, landing cylinders, velocity command and wind
arrows, a metric grid (or a georeferenced image). All positions go through :mod:`.frames` (NED -> scene)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser

from .frames import body_attitude_to_scene, heading_to_scene, ned_array_to_scene, ned_to_scene
from .params import GroundstationParams
from .state import Cylinders, SceneInputs, Trail

log = logging.getLogger("deckland.groundstation.scene")

VEHICLE_COLOUR = (25, 25, 35)
TRAIL_COLOUR = (30, 90, 200)
DECK_COLOUR = (240, 170, 30)
HULL_COLOUR = (120, 125, 135)


@dataclass
class GroundImage:
    """A georeferenced PNG laid on the sea surface: its corners as NED north/east about the RTK origin."""

    path: Path
    north_min_m: float
    east_min_m: float
    north_max_m: float
    east_max_m: float

    @classmethod
    def from_config(cls, cfg: dict) -> GroundImage:
        """``{path, origin = "lat,lon,h", south_west = [lat, lon], north_east = [lat, lon]}`` or
        ``{path, south_west_ne_m = [n, e], north_east_ne_m = [n, e]}`` (NED metres about the RTK origin)."""
        from deckland.shared.geodesy import parse_origin

        if "path" not in cfg:
            raise ValueError("[groundstation.ground_image] needs `path` (a PNG file)")
        path = Path(cfg["path"]).expanduser()
        if not path.is_file():
            raise ValueError(f"ground image not found: {path}")
        if "south_west_ne_m" in cfg and "north_east_ne_m" in cfg:
            (n0, e0), (n1, e1) = cfg["south_west_ne_m"], cfg["north_east_ne_m"]
        elif {"origin", "south_west", "north_east"} <= set(cfg):
            frame = parse_origin(str(cfg["origin"]))
            (lat0, lon0), (lat1, lon1) = cfg["south_west"], cfg["north_east"]
            n0, e0, _ = frame.llh_to_ned(float(lat0), float(lon0), frame.height_m)
            n1, e1, _ = frame.llh_to_ned(float(lat1), float(lon1), frame.height_m)
        else:
            raise ValueError("[groundstation.ground_image] needs origin + south_west + north_east (lat/lon), "
                             "or south_west_ne_m + north_east_ne_m (NED metres)")
        if not (n1 > n0 and e1 > e0):
            raise ValueError("[groundstation.ground_image] north_east must lie north-east of south_west")
        return cls(path, float(n0), float(e0), float(n1), float(e1))


def ground_image_pixels(img: np.ndarray) -> np.ndarray:
    """A north-up PNG (row 0 = north edge, column 0 = west edge) as the pixels viser's image plane needs.

    viser lays an image in its node's x-y plane with the first row at -y (the camera convention, y down); the scene
    has y = north, so the rows are flipped to put the PNG's top edge to the north. Checked in a browser with a test
    PNG whose north-east corner was marked. RGBA is reduced to RGB."""
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    return np.ascontiguousarray(img[::-1])


def _cylinder_edges(radius_m: float, bottom_m: float, top_m: float, n: int = 48, posts: int = 4) -> np.ndarray:
    """Rings at the bottom and top of a cylinder plus a few vertical posts, as (N, 2, 3) segments in the
    cylinders' forward-starboard-down frame (heights above the deck are negative z)."""
    a = np.linspace(0.0, 2 * np.pi, n + 1)
    ring = np.stack([radius_m * np.cos(a), radius_m * np.sin(a)], axis=1)
    segs = []
    for h in (bottom_m, top_m):
        z = np.full((n, 1), -h)
        segs.append(np.stack([np.hstack([ring[:-1], z]), np.hstack([ring[1:], z])], axis=1))
    for k in range(posts):
        c = radius_m * np.cos(2 * np.pi * k / posts), radius_m * np.sin(2 * np.pi * k / posts)
        segs.append(np.array([[[c[0], c[1], -bottom_m], [c[0], c[1], -top_m]]]))
    return np.concatenate(segs).astype(np.float32)


class ScenePanel:
    """Owns every scene handle; :meth:`update` is called by the UI thread only."""

    def __init__(self, server: viser.ViserServer, params: GroundstationParams,
                 ground_image: GroundImage | None = None) -> None:
        self.server = server
        self.params = params
        sc = server.scene
        sc.set_up_direction("+z")
        server.initial_camera.position = (-20.0, -22.0, 17.0)
        server.initial_camera.look_at = (0.0, 0.0, 5.0)
        sc.add_light_hemisphere("/light_sky")
        # /world is shifted under the ship in follow-ship view; everything geographic lives beneath it
        self.world: viser.FrameHandle = sc.add_frame("/world", show_axes=False)
        g = float(params.grid_size_m)
        self.grid: viser.GridHandle = sc.add_grid(
            "/world/grid", width=g, height=g, plane="xy", cell_size=1.0, section_size=10.0,
            cell_color=(190, 200, 210), section_color=(110, 130, 150), plane_color=(214, 228, 240),
            plane_opacity=0.55, fade_distance=3 * g, position=(0.0, 0.0, -0.02))
        self.image: viser.ImageHandle | None = None
        if ground_image is not None:
            self._add_ground_image(ground_image)
        sc.add_frame("/world/origin", axes_length=2.0, axes_radius=0.05)
        sc.add_label("/world/origin/label", "RTK origin (N up the y axis)", position=(0.0, 0.0, 0.5),
                     font_screen_scale=0.8)
        # ship: node in forward-starboard-down coordinates about the deck centre
        self.ship: viser.FrameHandle = sc.add_frame("/world/ship", show_axes=False, visible=False)
        self.hull: viser.BoxHandle = sc.add_box("/world/ship/hull", HULL_COLOUR, (1.0, 1.0, 1.0))
        self.deck: viser.CylinderHandle = sc.add_cylinder(
            "/world/ship/deck", radius=params.deck_radius_m, height=0.06, color=DECK_COLOUR,
            radial_segments=48, position=(0.0, 0.0, -0.03))
        sc.add_label("/world/ship/deck/label", "deck", position=(0.0, 0.0, -0.3), font_screen_scale=0.8)
        self._shape_ship()
        # landing cylinders: deck position and heading, no tilt
        self.cyl_frame: viser.FrameHandle = sc.add_frame("/world/cylinders", show_axes=False, visible=False)
        self.large: viser.CylinderHandle = sc.add_cylinder(
            "/world/cylinders/large", color=(40, 160, 80), opacity=0.12, radial_segments=48, cast_shadow=False,
            receive_shadow=False, side="double")
        self.large_edge: viser.LineSegmentsHandle = sc.add_line_segments(
            "/world/cylinders/large_edge", np.zeros((1, 2, 3), np.float32), (30, 130, 60), thickness=1.5,
            thickness_units="screen")
        self.small_edge: viser.LineSegmentsHandle = sc.add_line_segments(
            "/world/cylinders/small_edge", np.zeros((1, 2, 3), np.float32), (200, 40, 40), thickness=1.5,
            thickness_units="screen")
        self.small: viser.CylinderHandle = sc.add_cylinder(
            "/world/cylinders/small", color=(220, 60, 60), opacity=0.28, radial_segments=48, cast_shadow=False,
            receive_shadow=False, side="double")
        self._cyl: Cylinders | None = None
        # vehicle: node in body FRD coordinates
        # drawn at twice its size so it stays visible from the ship's distance
        self.vehicle: viser.FrameHandle = sc.add_frame("/world/vehicle", show_axes=False, visible=False, scale=2.0)
        self._build_vehicle()
        self.vehicle_label: viser.LabelHandle = sc.add_label(
            "/world/vehicle_label", "vehicle", position=(0.0, 0.0, 0.0), anchor="bottom-center",
            font_screen_scale=0.9, visible=False)
        # drop line from the vehicle to the deck's height: depth cue for the operator
        self.drop_line: viser.LineSegmentsHandle = sc.add_line_segments(
            "/world/vehicle_drop", np.zeros((1, 2, 3), np.float32), (90, 90, 110), thickness=1.0,
            thickness_units="screen", visible=False)
        self.vel_arrow: viser.ArrowsHandle = sc.add_arrows(
            "/world/velocity_command", np.zeros((1, 2, 3), np.float32), (230, 30, 160), shaft_radius=0.05,
            head_radius=0.14, head_length=0.3, visible=False)
        self.wind_arrow: viser.ArrowsHandle = sc.add_arrows(
            "/world/wind", np.zeros((1, 2, 3), np.float32), (0, 170, 210), shaft_radius=0.06, head_radius=0.18,
            head_length=0.4, visible=False)
        self.wind_label: viser.LabelHandle = sc.add_label("/world/wind_label", "wind", visible=False,
                                                          font_screen_scale=0.7)
        self.vehicle_trail_line: viser.LineSegmentsHandle = sc.add_line_segments(
            "/world/vehicle_trail", np.zeros((1, 2, 3), np.float32), TRAIL_COLOUR, thickness=2.0,
            thickness_units="screen", visible=False)
        self.deck_trail_line: viser.LineSegmentsHandle = sc.add_line_segments(
            "/world/deck_trail", np.zeros((1, 2, 3), np.float32), DECK_COLOUR, thickness=2.0,
            thickness_units="screen", visible=False)
        self.vehicle_trail = Trail(params.trail_length_s)
        self.deck_trail = Trail(params.trail_length_s)
        self.follow_ship = params.follow_ship
        self._trail_dirty = False
        self._last_trail_send = 0.0

    # ------------------------------------------------------------------ construction
    def _add_ground_image(self, gi: GroundImage) -> None:
        import imageio.v3 as iio

        img = ground_image_pixels(np.asarray(iio.imread(gi.path)))
        w, h = gi.east_max_m - gi.east_min_m, gi.north_max_m - gi.north_min_m
        cx, cy, _ = ned_to_scene((gi.north_min_m + gi.north_max_m) / 2, (gi.east_min_m + gi.east_max_m) / 2, 0.0)
        self.image = self.server.scene.add_image("/world/ground_image", img, render_width=w, render_height=h,
                                                 position=(cx, cy, -0.01))
        self.grid.plane_opacity = 0.0
        log.info("ground image %s: %.0f x %.0f m", gi.path, w, h)

    def _shape_ship(self) -> None:
        p = self.params
        # forward-starboard-down: the hull extends forward of the deck by length - deck_aft
        fwd = p.ship_length_m / 2 - p.ship_deck_aft_m
        self.hull.dimensions = (p.ship_length_m, p.ship_beam_m, 2.0)
        self.hull.position = (fwd, 0.0, 1.05)

    def _build_vehicle(self) -> None:
        sc = self.server.scene
        sc.add_box("/world/vehicle/body", VEHICLE_COLOUR, (0.35, 0.35, 0.12))
        sc.add_box("/world/vehicle/nose", (220, 40, 40), (0.18, 0.08, 0.06), position=(0.24, 0.0, 0.0))
        arm = 0.55
        segs = []
        for k in range(6):
            a = math.radians(30 + 60 * k)
            tip = (arm * math.cos(a), arm * math.sin(a), 0.0)
            segs.append(((0.0, 0.0, 0.0), tip))
            sc.add_cylinder(f"/world/vehicle/rotor{k}", radius=0.2, height=0.02,
                            color=(230, 40, 40) if k in (0, 5) else (245, 245, 245), opacity=0.9,
                            position=(tip[0], tip[1], -0.06))
        sc.add_line_segments("/world/vehicle/arms", np.array(segs, np.float32), (40, 40, 40), thickness=0.04)

    # ------------------------------------------------------------------ per tick
    def set_follow_ship(self, follow: bool) -> None:
        self.follow_ship = follow
        if not follow:
            self.world.position = (0.0, 0.0, 0.0)

    def set_params(self, params: GroundstationParams) -> None:
        self.params = params
        self.vehicle_trail.length_s = params.trail_length_s
        self.deck_trail.length_s = params.trail_length_s
        self._shape_ship()

    def set_cylinders(self, cyl: Cylinders) -> None:
        if cyl == self._cyl:
            return
        self._cyl = cyl
        h_large = max(cyl.large_top_m, 0.01)
        self.large.radius, self.large.height = cyl.large_radius_m, h_large
        self.large.position = (0.0, 0.0, -h_large / 2)  # FSD: up is -z
        self.large_edge.points = _cylinder_edges(cyl.large_radius_m, 0.0, cyl.large_top_m)
        h_small = max(cyl.small_top_m - cyl.small_bottom_m, 0.01)
        self.small.radius, self.small.height = cyl.small_radius_m, h_small
        self.small.position = (0.0, 0.0, -(cyl.small_bottom_m + cyl.small_top_m) / 2)
        self.small_edge.points = _cylinder_edges(cyl.small_radius_m, cyl.small_bottom_m, cyl.small_top_m)

    def update(self, inp: SceneInputs, vehicle_name: str, now: float) -> None:
        v, d = inp.vehicle, inp.deck
        if d is not None:
            pos = ned_to_scene(d.north_m, d.east_m, d.down_m)
            self.ship.position = pos
            self.ship.wxyz = body_attitude_to_scene(d.roll_rad, d.pitch_rad, d.yaw_rad)
            self.cyl_frame.position = pos
            self.cyl_frame.wxyz = heading_to_scene(d.yaw_rad)
            if inp.deck_radius_m is not None:
                self.deck.radius = inp.deck_radius_m
            if self.follow_ship:
                self.world.position = (-pos[0], -pos[1], 0.0)
            if self.image is None:  # the grid travels with the ship in whole sections (stays on the origin's lattice)
                self.grid.position = (round(pos[0] / 10.0) * 10.0, round(pos[1] / 10.0) * 10.0, -0.02)
            self._trail_dirty |= self.deck_trail.add(now, d.north_m, d.east_m, d.down_m)
        self.ship.visible = self.cyl_frame.visible = d is not None
        if v is not None:
            vpos = ned_to_scene(v.north_m, v.east_m, v.down_m)
            self.vehicle.position = vpos
            self.vehicle.wxyz = body_attitude_to_scene(v.roll_rad, v.pitch_rad, v.yaw_rad)
            self.vehicle_label.position = (vpos[0], vpos[1], vpos[2] + 1.2)
            self.vehicle_label.text = f"{vehicle_name} ({v.source})"
            self._trail_dirty |= self.vehicle_trail.add(now, v.north_m, v.east_m, v.down_m)
            if d is not None:
                deck_z = -d.down_m
                self.drop_line.points = np.array([[vpos, (vpos[0], vpos[1], deck_z)]], np.float32)
            if inp.vel_cmd_ned_mps is not None:
                tip = np.add(vpos, ned_to_scene(*inp.vel_cmd_ned_mps))
                self.vel_arrow.points = np.array([[vpos, tip]], np.float32)
            if inp.wind_ned_mps is not None:
                base = np.add(vpos, (0.0, 0.0, 4.0))
                tip = base + 0.5 * np.asarray(ned_to_scene(*inp.wind_ned_mps))
                self.wind_arrow.points = np.array([[base, tip]], np.float32)
                speed = math.hypot(inp.wind_ned_mps[0], inp.wind_ned_mps[1])
                self.wind_label.position = tuple(base + np.array([0.0, 0.0, 0.5]))
                self.wind_label.text = f"wind {speed:.1f} m/s"
        self.vehicle.visible = self.vehicle_label.visible = v is not None
        self.drop_line.visible = v is not None and d is not None
        self.vel_arrow.visible = v is not None and inp.vel_cmd_ned_mps is not None
        self.wind_arrow.visible = self.wind_label.visible = v is not None and inp.wind_ned_mps is not None
        # trails are the heaviest messages: at most 2 Hz
        if self._trail_dirty and now - self._last_trail_send >= 0.5:
            self._last_trail_send = now
            self._trail_dirty = False
            for trail, line in ((self.vehicle_trail, self.vehicle_trail_line), (self.deck_trail, self.deck_trail_line)):
                segs = trail.segments_ned()
                if len(segs):
                    line.points = ned_array_to_scene(segs)
                    line.visible = True
                else:
                    line.visible = False
