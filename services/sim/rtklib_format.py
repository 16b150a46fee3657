"""RTKLIB solution lines, byte for byte as rtkrcv 2.4.3 b34 writes them on outstr1 (``out-solformat=llh``).

Layout (``src/solution.c``: ``outsoltime`` + ``outpos``), fields separated by one space (``out-fieldsep`` empty),
every line ending in CRLF::

    %4d %10.3f  week, GPST time of week (width 6+n+1 for n = out-timendec decimals)
    %14.9f %14.9f %10.4f  latitude, longitude (deg, WGS84), ellipsoidal height (m)
    %3d %3d  Q (1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp), number of satellites
    %8.4f x6  sdn sde sdu sdne sdeu sdun (m; cross terms are signed square roots of the covariance)
    %6.2f %6.1f  age of differential (s), AR ratio
    with velocity (out-outvel=on):
    %10.5f x3  vn ve vu (m/s, local ENU components, north first)
    %9.5f %8.5f x5  sdvn sdve sdvu sdvne sdveu sdvun (m/s)

rtkrcv's tcpsvr outputs never send the ``%`` header lines (they are written once at server start), so this module
produces data lines only. No I/O here.
"""

# ruff: noqa: UP031  (printf formats on purpose: they mirror RTKLIB's C printf calls)

from __future__ import annotations

import math
from dataclasses import dataclass

from deckland.shared.timebase import SECONDS_PER_WEEK, unix_to_gpst

#: RTKLIB caps the ratio (rtkpos.c: ``MIN(s[1]/s[0], 999.9)``)
RATIO_MAX = 999.9


def signed_sqrt(c: float) -> float:
    """RTKLIB's ``sqvar``: the signed square root of a covariance term."""
    return -math.sqrt(-c) if c < 0.0 else math.sqrt(c)


@dataclass(frozen=True)
class LlhSolution:
    """One solution epoch as rtkrcv prints it (llh). Velocities in local ENU components, listed north first."""

    week: int
    tow_s: float  # GPST time of week
    lat_deg: float
    lon_deg: float
    height_m: float  # WGS84 ellipsoidal
    quality: int  # RTKLIB Q
    num_sats: int
    sdn_m: float
    sde_m: float
    sdu_m: float
    sdne_m: float  # signed sqrt of the covariance
    sdeu_m: float
    sdun_m: float
    age_s: float
    ratio: float
    vn_mps: float | None = None  # None: no velocity columns (out-outvel=off)
    ve_mps: float = 0.0
    vu_mps: float = 0.0
    sdvn_mps: float = 0.0
    sdve_mps: float = 0.0
    sdvu_mps: float = 0.0
    sdvne_mps: float = 0.0
    sdveu_mps: float = 0.0
    sdvun_mps: float = 0.0


def format_time_tow(week: int, tow_s: float, decimals: int = 3, sep: str = " ") -> str:
    """``outsoltime`` for out-timeform=tow: ``%4d<sep>%*.*f`` with width 6+n+1 (6 without decimals)."""
    if SECONDS_PER_WEEK - tow_s < 0.5 / 10.0**decimals:
        week, tow_s = week + 1, 0.0
    width = 6 + (decimals + 1 if decimals > 0 else 0)
    return "%4d%s%*.*f" % (week, sep, width, max(decimals, 0), tow_s)


def format_llh(sol: LlhSolution, decimals: int = 3, sep: str = " ") -> str:
    """One llh solution line including its CRLF."""
    s = sep
    line = format_time_tow(sol.week, sol.tow_s, decimals, sep)
    line += "%s%14.9f%s%14.9f%s%10.4f%s%3d%s%3d" % (s, sol.lat_deg, s, sol.lon_deg, s, sol.height_m,
                                                  s, sol.quality, s, sol.num_sats)
    line += "%s%8.4f%s%8.4f%s%8.4f%s%8.4f%s%8.4f%s%8.4f" % (s, sol.sdn_m, s, sol.sde_m, s, sol.sdu_m,
                                                          s, sol.sdne_m, s, sol.sdeu_m, s, sol.sdun_m)
    line += "%s%6.2f%s%6.1f" % (s, sol.age_s, s, min(sol.ratio, RATIO_MAX))
    if sol.vn_mps is not None:
        line += "%s%10.5f%s%10.5f%s%10.5f" % (s, sol.vn_mps, s, sol.ve_mps, s, sol.vu_mps)
        line += "%s%9.5f%s%8.5f%s%8.5f%s%8.5f%s%8.5f%s%8.5f" % (
            s, sol.sdvn_mps, s, sol.sdve_mps, s, sol.sdvu_mps, s, sol.sdvne_mps, s, sol.sdveu_mps, s, sol.sdvun_mps)
    return line + "\r\n"


def gpst_week_tow(unix_s: float) -> tuple[int, float]:
    """UNIX seconds (UTC) -> (GPS week, GPST time of week), via shared.timebase (18 s leap)."""
    return unix_to_gpst(unix_s)


def parse_llh(line: str) -> LlhSolution:
    """Parse one llh data line (with or without velocity). Raises ValueError on anything else.

    For tests and tools; the rtk-relay service has its own parser."""
    parts = line.split()
    if len(parts) not in (15, 24):
        raise ValueError(f"llh line must have 15 or 24 fields, got {len(parts)}")
    v = [float(p) for p in parts]
    kw = dict(week=int(parts[0]), tow_s=v[1], lat_deg=v[2], lon_deg=v[3], height_m=v[4], quality=int(parts[5]),
              num_sats=int(parts[6]), sdn_m=v[7], sde_m=v[8], sdu_m=v[9], sdne_m=v[10], sdeu_m=v[11],
              sdun_m=v[12], age_s=v[13], ratio=v[14])
    if len(parts) == 24:
        kw.update(vn_mps=v[15], ve_mps=v[16], vu_mps=v[17], sdvn_mps=v[18], sdve_mps=v[19], sdvu_mps=v[20],
                  sdvne_mps=v[21], sdveu_mps=v[22], sdvun_mps=v[23])
    return LlhSolution(**kw)  # type: ignore[arg-type]
