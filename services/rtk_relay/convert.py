"""Pure conversion of parsed RTKLIB epochs to :class:`RtkSolution` in NED about the configured origin (the base).

* llh (and NMEA): geodetic -> ECEF -> NED about the origin; velocity ``vn ve vu`` (local ENU, north first) ->
  NED (vn, ve, -vu); sd_north/east/down = sdn/sde/sdu.
* xyz: ECEF -> NED; velocity ECEF -> NED; standard deviations from the ECEF covariance rotated into NED.
* enu: the baseline from RTKLIB's base -> NED (n, e, -u). When RTKLIB's base position is known (header
  ``% ref pos``) and differs from the origin, the baseline goes base ENU -> ECEF -> NED about the origin.

Rotations use the NED axes at the origin (one fixed local tangent frame for every rover).
"""

from __future__ import annotations

import math

from deckland.shared.geodesy import NedFrame, ecef_to_llh, llh_to_ecef
from deckland.shared.messages import RTKLIB_Q, RtkSolution

from .parsers import SolutionEpoch

Vec3 = tuple[float, float, float]


def _cov_from_signed_sqrt(sd: tuple[float, ...]) -> list[list[float]]:
    """RTKLIB order (s11 s22 s33 s12 s23 s31), cross terms = sign(c) sqrt|c| -> 3x3 covariance."""
    def sq(v: float) -> float:
        return math.copysign(v * v, v)
    c11, c22, c33 = sd[0] ** 2, sd[1] ** 2, sd[2] ** 2
    c12, c23, c31 = sq(sd[3]), sq(sd[4]), sq(sd[5])
    return [[c11, c12, c31], [c12, c22, c23], [c31, c23, c33]]


class NedConverter:
    """Converts SolutionEpoch -> RtkSolution for one rover. ``origin`` None is allowed for enu only."""

    def __init__(self, rover: str, origin: NedFrame | None, enu_base: NedFrame | None = None) -> None:
        self.rover = rover
        self.origin = origin
        self.enu_base = enu_base
        self._prep()

    def set_origin(self, origin: NedFrame | None) -> None:
        self.origin = origin
        self._prep()

    def set_enu_base(self, base: NedFrame | None) -> None:
        self.enu_base = base
        self._prep()

    def _prep(self) -> None:
        o = self.origin
        if o is not None:
            self._o_ecef = o.origin_ecef
            # rows of the ECEF -> NED rotation
            cols = [o.ecef_vector_to_ned(*e) for e in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]
            self._r = [[cols[j][i] for j in range(3)] for i in range(3)]
        b = self.enu_base
        self._shift_enu = (b is not None and o is not None and (abs(b.lat_deg - o.lat_deg) > 1e-10 or abs(
            b.lon_deg - o.lon_deg) > 1e-10 or abs(b.height_m - o.height_m) > 1e-4))

    def _to_ned(self, v: Vec3) -> Vec3:
        r = self._r
        return (r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
                r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
                r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2])

    def _rotated_sd(self, sd: tuple[float, ...]) -> Vec3:
        c = _cov_from_signed_sqrt(sd)
        r = self._r
        out = []
        for i in range(3):
            ri = r[i]
            v = sum(ri[a] * c[a][b] * ri[b] for a in range(3) for b in range(3))
            out.append(math.sqrt(max(v, 0.0)))
        return out[0], out[1], out[2]

    def convert(self, ep: SolutionEpoch, now: float) -> RtkSolution:
        fmt = ep.source_format
        has_vel = ep.vel is not None
        vn = ve = vd = sd_vel = 0.0
        if fmt in ("llh", "nmea"):
            if self.origin is None:
                raise ValueError("no origin")
            lat, lon, h = ep.pos
            x, y, z = llh_to_ecef(lat, lon, h)
            o = self._o_ecef
            n, e, d = self._to_ned((x - o[0], y - o[1], z - o[2]))
            sdn, sde, sdd = ep.sd[0], ep.sd[1], ep.sd[2]
            if ep.vel is not None:
                vn, ve, vd = ep.vel[0], ep.vel[1], -ep.vel[2]
                sdv = ep.sd_vel or (0.0, 0.0, 0.0)
                sd_vel = max(sdv[0], sdv[1], sdv[2])
        elif fmt == "xyz":
            if self.origin is None:
                raise ValueError("no origin")
            x, y, z = ep.pos
            lat, lon, h = ecef_to_llh(x, y, z)
            o = self._o_ecef
            n, e, d = self._to_ned((x - o[0], y - o[1], z - o[2]))
            sdn, sde, sdd = self._rotated_sd(ep.sd)
            if ep.vel is not None:
                vn, ve, vd = self._to_ned(ep.vel)
                sd_vel = max(self._rotated_sd(ep.sd_vel)) if ep.sd_vel is not None else 0.0
        elif fmt == "enu":
            be, bn, bu = ep.pos
            sdn, sde, sdd = ep.sd[1], ep.sd[0], ep.sd[2]
            if self._shift_enu:
                assert self.enu_base is not None
                x, y, z = self.enu_base.ned_to_ecef(bn, be, -bu)
                lat, lon, h = ecef_to_llh(x, y, z)
                o = self._o_ecef
                n, e, d = self._to_ned((x - o[0], y - o[1], z - o[2]))
            else:
                n, e, d = bn, be, -bu
                if self.origin is not None:
                    r, o = self._r, self._o_ecef  # NED -> ECEF with the transposed rotation
                    lat, lon, h = ecef_to_llh(o[0] + r[0][0] * n + r[1][0] * e + r[2][0] * d,
                                              o[1] + r[0][1] * n + r[1][1] * e + r[2][1] * d,
                                              o[2] + r[0][2] * n + r[1][2] * e + r[2][2] * d)
                elif self.enu_base is not None:
                    lat, lon, h = self.enu_base.ned_to_llh(n, e, d)
                else:  # no geodetic reference at all: NED is still right, lat/lon/height are unknown
                    lat = lon = h = 0.0
        else:
            raise ValueError(f"unknown source format {fmt!r}")
        return RtkSolution(
            stamp_s=now, sample_time_s=ep.sample_time_s, rover=self.rover, fix=RTKLIB_Q.get(ep.quality, "none"),
            quality=ep.quality, num_sats=ep.num_sats, lat_deg=lat, lon_deg=lon, height_m=h,
            north_m=n, east_m=e, down_m=d, has_velocity=has_vel, vn_mps=vn, ve_mps=ve, vd_mps=vd,
            sd_north_m=sdn, sd_east_m=sde, sd_down_m=sdd, sd_vel_mps=sd_vel, age_s=ep.age_s, ratio=ep.ratio,
            source_format=fmt,  # type: ignore[arg-type]
        )


def frame_from_ref_pos(ref: tuple[float, float, float], is_ecef: bool) -> NedFrame:
    """A header ``% ref pos`` (lat lon h, or ECEF x y z) -> NedFrame."""
    return NedFrame.from_ecef(*ref) if is_ecef else NedFrame(*ref)
