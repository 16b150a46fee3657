"""Pure parsers of RTKLIB 2.4.3 solution output: llh / xyz / enu solution lines, ``%`` header lines, NMEA GGA/RMC.

No I/O, no clock. Every function works on one already-split text line (without its line ending) and either returns
a parsed value or raises :class:`LineError` with a short machine-readable ``reason`` (used as a counter name).

Line formats (RTKLIB ``src/solution.c``, see the shared rtklib README):

* time: ``WWWW TOW`` (any number of decimals) or ``YYYY/MM/DD HH:MM:SS.sss``, in GPST, UTC or JST;
* llh: ``time lat lon h Q ns sdn sde sdu sdne sdeu sdun age ratio [vn ve vu sdvn sdve sdvu sdvne sdveu sdvun]``,
  lat/lon in degrees or as ``%4.0f %02.0f %08.5f`` d m s triplets (sign on the degrees);
* xyz: ``time x y z Q ns sdx sdy sdz sdxy sdyz sdzx age ratio [vx vy vz sdvx sdvy sdvz sdvxy sdvyz sdvzx]`` (ECEF);
* enu: ``time e n u Q ns sde sdn sdu sden sdnu sdue age ratio`` (baseline from the base, local ENU; never velocity);
* NMEA: ``$..GGA`` and ``$..RMC`` with a verified checksum; GSA/GSV/GLL/VTG/ZDA are valid but unused.

Cross terms (sdne, sdxy, ...) are signed square roots of the covariance: ``sign(c)*sqrt(|c|)``.

Every column is range-checked (:data:`BOUNDS`) as it is read, before any arithmetic, so a finite but absurd value
(1e308) is an ``out_of_range`` rejection, never an overflow.
"""

from __future__ import annotations

import calendar
import math
from dataclasses import dataclass, field
from typing import Literal

from deckland.shared.timebase import GPS_EPOCH_UNIX_S, SECONDS_PER_WEEK, gpst_to_unix, leap_seconds_gpst

SolutionFormat = Literal["llh", "xyz", "enu", "nmea"]
TimeSystem = Literal["gpst", "utc", "jst"]
FORMATS: tuple[str, ...] = ("llh", "xyz", "enu", "nmea")
TIME_SYSTEMS: tuple[str, ...] = ("gpst", "utc", "jst")

JST_OFFSET_S = 9 * 3600.0
KNOT_MPS = 1852.0 / 3600.0

#: physical bounds (inclusive) of the columns; the message schema (shared/messages.py) is as wide or wider
BOUNDS: dict[str, tuple[float, float]] = {
    "lat": (-90.0, 90.0),
    "lon": (-180.0, 360.0),  # RTKLIB writes -180..180; 180..360 is accepted and wrapped
    "height": (-1.0e3, 1.0e5),  # m, ellipsoidal (and NMEA MSL altitude)
    "geoid": (-200.0, 200.0),  # m, NMEA geoid separation
    "ecef": (-6.5e6, 6.5e6),  # m, each ECEF coordinate
    "ecef_radius": (6.35e6, 6.48e6),  # m: the heights above on the WGS84 ellipsoid
    "baseline": (-1.0e6, 1.0e6),  # m, each enu component
    "sd": (0.0, 1.0e4),  # m or m/s, standard deviations
    "sd_cross": (-1.0e4, 1.0e4),  # signed sqrt of the covariances
    "vel": (-1.0e3, 1.0e3),  # m/s, each velocity component
    "speed": (0.0, 1.0e3),  # m/s, NMEA RMC speed
    "course": (0.0, 360.0),  # deg
    "age": (-1.0e3, 1.0e5),  # s, age of differential
    "ratio": (0.0, 1.0e3),
}
#: GPS weeks and calendar years whose times fit the message schema's stamps (UNIX 0 .. 4.1e9 s, 2099-12)
GPS_WEEK_MAX = 6250
YEAR_MIN, YEAR_MAX = 1980, 2098

def scale_to_unix(calendar_s: float, time_system: str) -> float:
    """Calendar seconds since 1970-01-01 counted in ``time_system`` (gpst/utc/jst) -> UNIX seconds (UTC)."""
    if time_system == "gpst":
        return calendar_s - leap_seconds_gpst(calendar_s)
    if time_system == "utc":
        return calendar_s
    if time_system == "jst":
        return calendar_s - JST_OFFSET_S
    raise ValueError(f"unknown time system {time_system!r}")


class LineError(ValueError):
    """A rejected line. ``reason`` is a short counter name (column_count, bad_number, nmea_checksum, ...)."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


@dataclass(slots=True)
class SolutionEpoch:
    """One parsed epoch, still in the source's own frame (conversion to NED is in :mod:`.convert`).

    ``pos``: llh (lat deg, lon deg, h m ellipsoidal) | xyz (ECEF m) | enu (e, n, u m about RTKLIB's base).
    ``sd``: 6 signed-sqrt covariance terms in the source's order (llh: sdn sde sdu sdne sdeu sdun;
    xyz: sdx sdy sdz sdxy sdyz sdzx; enu: sde sdn sdu sden sdnu sdue).
    ``vel``/``sd_vel``: llh (vn, ve, vu) local ENU north-first + 6 sd terms; xyz ECEF (vx, vy, vz) + 6 terms.
    NMEA epochs use the llh layout (``source_format`` stays "nmea")."""

    source_format: str
    sample_time_s: float  # UNIX UTC
    quality: int
    num_sats: int
    pos: tuple[float, float, float]
    sd: tuple[float, float, float, float, float, float]
    age_s: float
    ratio: float
    vel: tuple[float, float, float] | None = None
    sd_vel: tuple[float, float, float, float, float, float] | None = None


# ------------------------------------------------------------------------------------------------ numbers


def _num(tok: str, bound: str | None = None) -> float:
    """A float column; with ``bound`` (a :data:`BOUNDS` key) it must lie in that range (else out_of_range)."""
    try:
        v = float(tok)
    except ValueError:
        raise LineError("bad_number", repr(tok[:20])) from None
    if not math.isfinite(v):
        raise LineError("non_finite", repr(tok[:20]))
    if bound is not None:
        lo, hi = BOUNDS[bound]
        if not lo <= v <= hi:
            raise LineError("out_of_range", f"{bound} {tok[:20]}")
    return v


def _int(tok: str) -> int:
    try:
        return int(tok)
    except ValueError:
        raise LineError("bad_number", repr(tok[:20])) from None


# ------------------------------------------------------------------------------------------------ time

_day_cache: dict[str, float] = {}


def _calendar_day_s(date: str) -> float:
    v = _day_cache.get(date)
    if v is None:
        parts = date.split("/")
        if len(parts) != 3:
            raise LineError("bad_time", repr(date[:20]))
        try:
            y, m, d = int(parts[0]), int(parts[1]), int(parts[2])
        except ValueError:
            raise LineError("bad_time", repr(date[:20])) from None
        if not (YEAR_MIN <= y <= YEAR_MAX and 1 <= m <= 12 and 1 <= d <= 31):
            raise LineError("bad_time", repr(date[:20]))
        v = float(calendar.timegm((y, m, d, 0, 0, 0)))
        if len(_day_cache) > 1000:
            _day_cache.clear()
        _day_cache[date] = v
    return v


def _clock_s(hms: str) -> float:
    parts = hms.split(":")
    if len(parts) != 3:
        raise LineError("bad_time", repr(hms[:20]))
    try:
        h, m, s = int(parts[0]), int(parts[1]), float(parts[2])
    except ValueError:
        raise LineError("bad_time", repr(hms[:20])) from None
    if not (0 <= h <= 23 and 0 <= m <= 59 and 0.0 <= s < 61.0):
        raise LineError("bad_time", repr(hms[:20]))
    return h * 3600.0 + m * 60.0 + s


def parse_time_tokens(t0: str, t1: str, time_system: str) -> float:
    """The two time tokens of a solution line (``week tow`` or ``YYYY/MM/DD HH:MM:SS.s``) -> UNIX seconds (UTC)."""
    if "/" in t0:
        cal = _calendar_day_s(t0) + _clock_s(t1)
        return scale_to_unix(cal, time_system)
    week = _int(t0)
    tow = _num(t1)
    if not (0 <= week <= GPS_WEEK_MAX and 0.0 <= tow < SECONDS_PER_WEEK + 1.0):
        raise LineError("bad_time", f"week {week} tow {tow}")
    if time_system == "gpst":
        cal = GPS_EPOCH_UNIX_S + week * SECONDS_PER_WEEK + tow
        return gpst_to_unix(week, tow, leap_seconds_gpst(cal))
    return scale_to_unix(GPS_EPOCH_UNIX_S + week * SECONDS_PER_WEEK + tow, time_system)


# ------------------------------------------------------------------------------------------------ header


@dataclass
class HeaderInfo:
    """What the ``%`` header lines told us (all optional; rtkrcv's tcpsvr clients never get a header)."""

    time_system: str | None = None  # from the column-name line's label GPST/UTC/JST
    source_format: str | None = None  # llh/xyz/enu from the legend line
    degrees_dms: bool | None = None
    has_velocity: bool | None = None
    ref_pos: tuple[float, float, float] | None = None  # as written
    ref_pos_is_ecef: bool = False
    lines: int = 0
    extra: dict[str, str] = field(default_factory=dict)


def _dms_to_deg(d: str, m: str, s: str) -> float:
    deg, mins, secs = _num(d), _num(m), _num(s)
    if not (0.0 <= mins < 60.0 and 0.0 <= secs < 60.0 + 1e-6):
        raise LineError("out_of_range", f"dms {d} {m} {s}")
    v = abs(deg) + mins / 60.0 + secs / 3600.0
    return -v if d.lstrip().startswith("-") else v


def parse_header_line(line: str, info: HeaderInfo) -> None:
    """Update ``info`` from one line that starts with ``%``. Unknown header lines are kept in ``extra``."""
    info.lines += 1
    body = line[1:].strip()
    if not body:
        return
    if body.startswith("("):
        if body.startswith("(lat/lon/height"):
            info.source_format = "llh"
        elif body.startswith("(x/y/z-ecef"):
            info.source_format = "xyz"
        elif body.startswith("(e/n/u-baseline"):
            info.source_format = "enu"
        return
    toks = body.split()
    label = toks[0].lower()
    if label in TIME_SYSTEMS and "Q" in toks:
        info.time_system = label
        info.degrees_dms = "latitude(d'\")" in body
        info.has_velocity = "vn(m/s)" in body or "vx(m/s)" in body
        if "x-ecef(m)" in body:
            info.source_format = info.source_format or "xyz"
        elif "e-baseline(m)" in body:
            info.source_format = info.source_format or "enu"
        elif "latitude(" in body:
            info.source_format = info.source_format or "llh"
        return
    key, sep, value = body.partition(":")
    if not sep:
        return
    key = key.strip()
    if key == "ref pos":
        vt = value.split()
        try:
            if len(vt) == 3:
                vals = (_num(vt[0]), _num(vt[1]), _num(vt[2]))
            elif len(vt) == 7:
                vals = (_dms_to_deg(*vt[0:3]), _dms_to_deg(*vt[3:6]), _num(vt[6]))
            else:
                return
            is_ecef = max(abs(v) for v in vals) > 1.0e5
            if is_ecef:
                _check_ecef(vals)
            else:
                _check_llh(vals)
        except LineError:
            return
        info.ref_pos = vals
        info.ref_pos_is_ecef = is_ecef
    else:
        info.extra[key] = value.strip()


# ------------------------------------------------------------------------------------------------ solution lines


def split_fields(line: str, separator: str | None = None) -> list[str]:
    """Fields of a solution line. RTKLIB pads with blanks and puts ``out-fieldsep`` between fields."""
    if separator:
        line = line.replace(separator, " ")
    return line.split()


def _check_llh(pos: tuple[float, float, float]) -> tuple[float, float, float]:
    """Latitude, longitude, height in range; longitude wrapped to -180..180."""
    for v, b in zip(pos, ("lat", "lon", "height"), strict=True):
        lo, hi = BOUNDS[b]
        if not lo <= v <= hi:
            raise LineError("out_of_range", f"{b} {v}")
    if pos[1] > 180.0:
        return pos[0], pos[1] - 360.0, pos[2]
    return pos


def _check_ecef(pos: tuple[float, float, float]) -> None:
    lo, hi = BOUNDS["ecef"]
    if not (lo <= pos[0] <= hi and lo <= pos[1] <= hi and lo <= pos[2] <= hi):  # before squaring them
        raise LineError("out_of_range", f"ECEF {pos}")
    r = math.sqrt(pos[0] * pos[0] + pos[1] * pos[1] + pos[2] * pos[2])
    lo, hi = BOUNDS["ecef_radius"]
    if not lo <= r <= hi:
        raise LineError("out_of_range", f"ECEF radius {r:.0f} m")


def _check_q_ns(q_tok: str, ns_tok: str) -> tuple[int, int]:
    q = _int(q_tok)
    ns = _int(ns_tok)
    if not 1 <= q <= 7:
        raise LineError("bad_quality", f"Q={q}")
    if not 0 <= ns <= 255:
        raise LineError("out_of_range", f"ns={ns}")
    return q, ns


def _six(toks: list[str]) -> tuple[float, float, float, float, float, float]:
    return (_num(toks[0], "sd"), _num(toks[1], "sd"), _num(toks[2], "sd"),
            _num(toks[3], "sd_cross"), _num(toks[4], "sd_cross"), _num(toks[5], "sd_cross"))


def parse_solution_fields(toks: list[str], fmt: str, time_system: str) -> SolutionEpoch:
    """Fields of one llh/xyz/enu line -> SolutionEpoch. Deg vs dms and velocity are told by the field count."""
    n = len(toks)
    if fmt == "llh":
        if n in (15, 24):
            dms = False
        elif n in (19, 28):
            dms = True
        else:
            raise LineError("column_count", f"{n} fields for llh (expected 15/24, or 19/28 with d m s)")
    elif fmt in ("xyz", "enu"):
        dms = False
        if n != 15 and not (fmt == "xyz" and n == 24):
            raise LineError("column_count", f"{n} fields for {fmt} (expected {'15/24' if fmt == 'xyz' else '15'})")
    else:
        raise LineError("format_mismatch", f"not a {fmt} line")
    t = parse_time_tokens(toks[0], toks[1], time_system)
    if dms:
        lat = _dms_to_deg(toks[2], toks[3], toks[4])
        lon = _dms_to_deg(toks[5], toks[6], toks[7])
        h = _num(toks[8])
        i = 9
        pos = (lat, lon, h)
    elif fmt == "enu":
        pos = (_num(toks[2], "baseline"), _num(toks[3], "baseline"), _num(toks[4], "baseline"))
        i = 5
    else:
        pos = (_num(toks[2]), _num(toks[3]), _num(toks[4]))
        i = 5
    if fmt == "llh":
        pos = _check_llh(pos)
    elif fmt == "xyz":
        _check_ecef(pos)
    q, ns = _check_q_ns(toks[i], toks[i + 1])
    sd = _six(toks[i + 2:i + 8])
    age = _num(toks[i + 8], "age")
    ratio = _num(toks[i + 9], "ratio")
    vel = sd_vel = None
    if n - (i + 10) == 9:
        j = i + 10
        vel = (_num(toks[j], "vel"), _num(toks[j + 1], "vel"), _num(toks[j + 2], "vel"))
        sd_vel = _six(toks[j + 3:j + 9])
    return SolutionEpoch(fmt, t, q, ns, pos, sd, age, ratio, vel, sd_vel)


def solution_line_epoch_s(line: str, separator: str | None = None) -> float | None:
    """Cheap epoch time (seconds, in the line's own scale) of a solution line, for replay pacing; None if none."""
    if not line or line[0] in "%$#":
        return None
    toks = split_fields(line, separator)
    if len(toks) < 2:
        return None
    try:
        if "/" in toks[0]:
            return _calendar_day_s(toks[0]) + _clock_s(toks[1])
        return int(toks[0]) * SECONDS_PER_WEEK + float(toks[1])
    except (LineError, ValueError):
        return None


# ------------------------------------------------------------------------------------------------ NMEA

#: GGA quality -> RTKLIB Q (RTKLIB's own table: Q5 single->1, Q4 dgps->2, Q6 ppp->3, Q1 fix->4, Q2 float->5, Q7->6)
GGA_QUALITY_TO_Q: dict[int, int] = {4: 1, 5: 2, 1: 5, 2: 4, 3: 6, 6: 7}

#: NMEA carries no standard deviations: estimates per RTKLIB Q (horizontal m, vertical m, velocity m/s)
NMEA_SD_BY_Q: dict[int, tuple[float, float, float]] = {
    1: (0.02, 0.04, 0.05),  # fix
    2: (0.30, 0.60, 0.10),  # float
    3: (1.00, 2.00, 0.20),  # sbas
    4: (0.70, 1.50, 0.20),  # dgps
    5: (2.50, 5.00, 0.30),  # single
    6: (1.00, 2.00, 0.20),  # ppp (broadcast ephemeris: metre level)
    7: (10.0, 20.0, 1.00),  # dead reckoning
}

NMEA_IGNORED = frozenset({"GSA", "GSV", "GLL", "VTG", "ZDA", "GST", "GNS", "TXT", "GBS", "GRS", "DTM"})


def nmea_checksum_ok(line: str) -> list[str]:
    """Verify ``$...*HH`` and return the comma fields of the body. Raises LineError on a bad/missing checksum."""
    star = line.rfind("*")
    if star < 0:
        raise LineError("nmea_no_checksum")
    body = line[1:star]
    given = line[star + 1:star + 3]
    if len(given) != 2 or line[star + 3:].strip():
        raise LineError("nmea_malformed", "checksum field")
    cs = 0
    for ch in body.encode("ascii", "replace"):
        cs ^= ch
    try:
        ok = int(given, 16) == cs
    except ValueError:
        ok = False
    if not ok:
        raise LineError("nmea_checksum", f"{given} != {cs:02X}")
    return body.split(",")


def _nmea_latlon(value: str, hemi: str, is_lat: bool) -> float:
    if not value:
        raise LineError("nmea_malformed", "empty lat/lon")
    dot = value.find(".")
    dd = 2 if is_lat else 3
    if (dot if dot >= 0 else len(value)) != dd + 2:
        raise LineError("nmea_malformed", f"lat/lon {value!r}")
    deg = _num(value[:dd])
    mins = _num(value[dd:])
    if not 0.0 <= mins < 60.0:
        raise LineError("out_of_range", f"minutes {mins}")
    v = deg + mins / 60.0
    if hemi in ("S", "W"):
        v = -v
    elif hemi not in ("N", "E"):
        raise LineError("nmea_malformed", f"hemisphere {hemi!r}")
    if v > (90.0 if is_lat else 180.0) or v < (-90.0 if is_lat else -180.0):
        raise LineError("out_of_range", f"lat/lon {v}")
    return v


def _nmea_tod(value: str) -> float:
    if len(value) < 6:
        raise LineError("nmea_malformed", f"time {value!r}")
    try:
        h, m, s = int(value[0:2]), int(value[2:4]), float(value[4:])
    except ValueError:
        raise LineError("nmea_malformed", f"time {value!r}") from None
    if not (0 <= h <= 23 and 0 <= m <= 59 and 0.0 <= s < 61.0):
        raise LineError("nmea_malformed", f"time {value!r}")
    return h * 3600.0 + m * 60.0 + s


@dataclass(slots=True)
class Gga:
    tod_s: float  # UTC time of day
    time_str: str
    lat_deg: float
    lon_deg: float
    height_m: float  # ellipsoidal = MSL altitude + geoid separation
    gga_quality: int
    num_sats: int
    age_s: float


@dataclass(slots=True)
class Rmc:
    tod_s: float
    time_str: str
    valid: bool
    day_unix_s: float | None  # UNIX time of 00:00 UTC of the date
    speed_mps: float | None
    course_deg: float | None


def parse_nmea(line: str) -> Gga | Rmc | None:
    """One NMEA sentence -> Gga | Rmc | None (valid but unused: GSA, GSV, ...). Raises LineError."""
    f = nmea_checksum_ok(line)
    tag = f[0]
    if len(tag) != 5:
        if tag.startswith("P"):
            return None  # proprietary
        raise LineError("nmea_malformed", f"sentence {tag[:8]!r}")
    kind = tag[2:]
    if kind == "GGA":
        if len(f) < 14:
            raise LineError("nmea_malformed", f"GGA with {len(f)} fields")
        tod = _nmea_tod(f[1])
        qual = _int(f[6]) if f[6] else 0
        if qual == 0:
            raise LineError("nmea_no_fix")
        if qual not in GGA_QUALITY_TO_Q:
            raise LineError("bad_quality", f"GGA quality {qual}")
        lat = _nmea_latlon(f[2], f[3], True)
        lon = _nmea_latlon(f[4], f[5], False)
        if not f[9]:
            raise LineError("nmea_malformed", "GGA without altitude")
        alt = _num(f[9], "height")
        sep = _num(f[11], "geoid") if f[11] else 0.0
        lo, hi = BOUNDS["height"]
        if not lo <= alt + sep <= hi:
            raise LineError("out_of_range", f"height {alt + sep}")
        ns = _int(f[7]) if f[7] else 0
        if not 0 <= ns <= 255:
            raise LineError("out_of_range", f"ns={ns}")
        age = _num(f[13], "age") if f[13] else 0.0
        return Gga(tod, f[1], lat, lon, alt + sep, qual, ns, age)
    if kind == "RMC":
        if len(f) < 10:
            raise LineError("nmea_malformed", f"RMC with {len(f)} fields")
        tod = _nmea_tod(f[1])
        day = None
        d = f[9]
        if d:
            if len(d) != 6 or not d.isdigit():
                raise LineError("nmea_malformed", f"date {d!r}")
            dd, mm, yy = int(d[0:2]), int(d[2:4]), int(d[4:6])
            if not (1 <= dd <= 31 and 1 <= mm <= 12):
                raise LineError("nmea_malformed", f"date {d!r}")
            day = float(calendar.timegm((2000 + yy if yy < 80 else 1900 + yy, mm, dd, 0, 0, 0)))
        speed = _num(f[7]) * KNOT_MPS if f[7] else None
        if speed is not None and not BOUNDS["speed"][0] <= speed <= BOUNDS["speed"][1]:
            raise LineError("out_of_range", f"speed {speed} m/s")
        course = _num(f[8], "course") if f[8] else None
        return Rmc(tod, f[1], f[2] == "A", day, speed, course)
    if kind in NMEA_IGNORED:
        return None
    return None


def nmea_line_epoch_s(line: str) -> float | None:
    """UTC time of day of a GGA/RMC sentence (for replay pacing), else None. No checksum check."""
    if not line.startswith("$") or len(line) < 14 or line[3:6] not in ("GGA", "RMC"):
        return None
    try:
        return _nmea_tod(line.split(",", 2)[1])
    except (LineError, IndexError):
        return None


class NmeaAssembler:
    """Combines GGA (position, quality) and RMC (date, speed, course) of the same time into one epoch.

    RTKLIB writes RMC then GGA per epoch; an epoch is emitted on its GGA. The date comes from the RMC of the same
    time, else from the last RMC seen (with midnight rollover), else from ``now`` (the UTC day nearest to now)."""

    def __init__(self) -> None:
        self.last_rmc: Rmc | None = None
        self.last_day_s: float | None = None
        self.last_tod_s: float | None = None

    def reset(self) -> None:
        self.last_rmc = None

    def on_rmc(self, rmc: Rmc) -> None:
        self.last_rmc = rmc
        if rmc.day_unix_s is not None:
            self.last_day_s = rmc.day_unix_s
            self.last_tod_s = rmc.tod_s

    def on_gga(self, gga: Gga, now: float) -> SolutionEpoch:
        rmc = self.last_rmc if self.last_rmc is not None and self.last_rmc.time_str == gga.time_str else None
        if rmc is not None and rmc.day_unix_s is not None:
            day = rmc.day_unix_s
        elif self.last_day_s is not None and self.last_tod_s is not None:
            day = self.last_day_s
            if gga.tod_s < self.last_tod_s - 43200.0:
                day += 86400.0  # passed midnight since the last dated sentence
        else:
            base = math.floor(now / 86400.0) * 86400.0
            day = min((base - 86400.0, base, base + 86400.0), key=lambda d: abs(d + gga.tod_s - now))
        q = GGA_QUALITY_TO_Q[gga.gga_quality]
        sd_h, sd_v, sd_vel = NMEA_SD_BY_Q[q]
        vel = sdv = None
        if rmc is not None and rmc.valid and rmc.speed_mps is not None:
            c = math.radians(rmc.course_deg or 0.0)
            vel = (rmc.speed_mps * math.cos(c), rmc.speed_mps * math.sin(c), 0.0)
            sdv = (sd_vel, sd_vel, sd_vel, 0.0, 0.0, 0.0)
        return SolutionEpoch("nmea", day + gga.tod_s, q, gga.num_sats, (gga.lat_deg, gga.lon_deg, gga.height_m),
                             (sd_h, sd_h, sd_v, 0.0, 0.0, 0.0), gga.age_s, 0.0, vel, sdv)
