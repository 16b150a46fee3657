"""GNSS time <-> UNIX time, with the GPS-UTC leap seconds."""

from __future__ import annotations

import calendar

GPS_EPOCH_UNIX_S = 315964800.0  # 1980-01-06 00:00:00 UTC
SECONDS_PER_WEEK = 604800.0
#: GPST - UTC, valid since 2017-01-01 (no leap second announced since)
GPS_UTC_LEAP_S = 18.0

#: (UTC instant from which it applies, UNIX s; GPST - UTC in s). GPST - UTC = 0 at 1980-01-06.
LEAP_TABLE: tuple[tuple[float, float], ...] = tuple(
    (float(calendar.timegm((y, m, 1, 0, 0, 0))), float(n))
    for (y, m, n) in (
        (1981, 7, 1), (1982, 7, 2), (1983, 7, 3), (1985, 7, 4), (1988, 1, 5), (1990, 1, 6), (1991, 1, 7),
        (1992, 7, 8), (1993, 7, 9), (1994, 7, 10), (1996, 1, 11), (1997, 7, 12), (1999, 1, 13), (2006, 1, 14),
        (2009, 1, 15), (2012, 7, 16), (2015, 7, 17), (2017, 1, 18),
    )
)


def leap_seconds_utc(unix_s: float) -> float:
    """GPST - UTC (s) at a UTC instant (UNIX seconds)."""
    for start_utc, n in reversed(LEAP_TABLE):
        if unix_s >= start_utc:
            return n
    return 0.0


def leap_seconds_gpst(gpst_calendar_s: float) -> float:
    """GPST - UTC (s) at a GPST instant given as calendar seconds since 1970 in the GPST scale."""
    for start_utc, n in reversed(LEAP_TABLE):
        if gpst_calendar_s - n >= start_utc:
            return n
    return 0.0


def gpst_to_unix(week: int, tow_s: float, leap_s: float | None = None) -> float:
    """GPS week + time of week (GPST) -> UNIX seconds (UTC); the leap seconds from the table unless given."""
    gpst_calendar = GPS_EPOCH_UNIX_S + week * SECONDS_PER_WEEK + tow_s
    return gpst_calendar - (leap_seconds_gpst(gpst_calendar) if leap_s is None else leap_s)


def unix_to_gpst(unix_s: float, leap_s: float | None = None) -> tuple[int, float]:
    """UNIX seconds (UTC) -> (GPS week, time of week in GPST); the leap seconds from the table unless given."""
    gps = unix_s - GPS_EPOCH_UNIX_S + (leap_seconds_utc(unix_s) if leap_s is None else leap_s)
    week = int(gps // SECONDS_PER_WEEK)
    return week, gps - week * SECONDS_PER_WEEK
