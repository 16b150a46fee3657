"""GNSS time <-> UNIX time."""

from __future__ import annotations

GPS_EPOCH_UNIX_S = 315964800.0  # 1980-01-06 00:00:00 UTC
SECONDS_PER_WEEK = 604800.0
#: GPST - UTC, valid since 2017-01-01 (no leap second announced since)
GPS_UTC_LEAP_S = 18.0


def gpst_to_unix(week: int, tow_s: float, leap_s: float = GPS_UTC_LEAP_S) -> float:
    """GPS week + time of week (GPST) -> UNIX seconds (UTC)."""
    return GPS_EPOCH_UNIX_S + week * SECONDS_PER_WEEK + tow_s - leap_s


def unix_to_gpst(unix_s: float, leap_s: float = GPS_UTC_LEAP_S) -> tuple[int, float]:
    """UNIX seconds (UTC) -> (GPS week, time of week in GPST)."""
    gps = unix_s - GPS_EPOCH_UNIX_S + leap_s
    week = int(gps // SECONDS_PER_WEEK)
    return week, gps - week * SECONDS_PER_WEEK
