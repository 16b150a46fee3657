"""WGS84 geodesy: geodetic <-> ECEF <-> local NED about an origin. Pure math, no dependencies."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

A = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)
B = A * (1.0 - F)
EP2 = (A * A - B * B) / (B * B)


def llh_to_ecef(lat_deg: float, lon_deg: float, h_m: float) -> tuple[float, float, float]:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    s, c = math.sin(lat), math.cos(lat)
    n = A / math.sqrt(1.0 - E2 * s * s)
    return ((n + h_m) * c * math.cos(lon), (n + h_m) * c * math.sin(lon), (n * (1.0 - E2) + h_m) * s)


def ecef_to_llh(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Bowring's method, iterated twice (sub-mm at the Earth's surface)."""
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - E2))
    for _ in range(4):
        s = math.sin(lat)
        n = A / math.sqrt(1.0 - E2 * s * s)
        h = p / math.cos(lat) - n if abs(lat) < math.radians(89.0) else abs(z) / abs(s) - n * (1.0 - E2)
        lat = math.atan2(z, p * (1.0 - E2 * n / (n + h)))
    s = math.sin(lat)
    n = A / math.sqrt(1.0 - E2 * s * s)
    h = p / math.cos(lat) - n if abs(lat) < math.radians(89.0) else abs(z) / abs(s) - n * (1.0 - E2)
    return math.degrees(lat), math.degrees(lon), h


@dataclass(frozen=True)
class NedFrame:
    """A local NED frame about a geodetic origin (the RTK base)."""

    lat_deg: float
    lon_deg: float
    height_m: float

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat_deg <= 90.0 and -180.0 <= self.lon_deg <= 360.0):
            raise ValueError(f"origin out of range: lat {self.lat_deg}, lon {self.lon_deg}")
        if not all(math.isfinite(v) for v in (self.lat_deg, self.lon_deg, self.height_m)):
            raise ValueError("origin must be finite")

    @classmethod
    def from_ecef(cls, x: float, y: float, z: float) -> NedFrame:
        return cls(*ecef_to_llh(x, y, z))

    # the rotation and the origin's ECEF are computed once per frame (cached_property stores them in the instance
    # __dict__, which the frozen dataclass allows; equality and hashing still use the three fields only)
    @cached_property
    def _rot(self) -> tuple[tuple[float, float, float], ...]:
        lat, lon = math.radians(self.lat_deg), math.radians(self.lon_deg)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        # rows: north, east, down unit vectors in ECEF
        return ((-sl * co, -sl * so, cl), (-so, co, 0.0), (-cl * co, -cl * so, -sl))

    @cached_property
    def origin_ecef(self) -> tuple[float, float, float]:
        return llh_to_ecef(self.lat_deg, self.lon_deg, self.height_m)

    def ecef_vector_to_ned(self, dx: float, dy: float, dz: float) -> tuple[float, float, float]:
        r = self._rot
        return tuple(row[0] * dx + row[1] * dy + row[2] * dz for row in r)  # type: ignore[return-value]

    def ned_vector_to_ecef(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        r = self._rot
        return (
            r[0][0] * n + r[1][0] * e + r[2][0] * d,
            r[0][1] * n + r[1][1] * e + r[2][1] * d,
            r[0][2] * n + r[1][2] * e + r[2][2] * d,
        )

    def ecef_to_ned(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        ox, oy, oz = self.origin_ecef
        return self.ecef_vector_to_ned(x - ox, y - oy, z - oz)

    def llh_to_ned(self, lat_deg: float, lon_deg: float, h_m: float) -> tuple[float, float, float]:
        return self.ecef_to_ned(*llh_to_ecef(lat_deg, lon_deg, h_m))

    def ned_to_llh(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        ox, oy, oz = self.origin_ecef
        dx, dy, dz = self.ned_vector_to_ecef(n, e, d)
        return ecef_to_llh(ox + dx, oy + dy, oz + dz)

    def ned_to_ecef(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        ox, oy, oz = self.origin_ecef
        dx, dy, dz = self.ned_vector_to_ecef(n, e, d)
        return ox + dx, oy + dy, oz + dz


def parse_origin(text: str) -> NedFrame:
    """``"LAT,LON,HEIGHT"`` (degrees, degrees, metres ellipsoidal) -> NedFrame, with a clear error."""
    try:
        lat, lon, h = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise ValueError(f"origin must be LAT,LON,HEIGHT (deg,deg,m), got {text!r}") from exc
    return NedFrame(lat, lon, h)
