"""rtk-relay pure core: every real RTKLIB file in the shared reference data, format agreement, malformed input."""

from __future__ import annotations

import calendar
import collections
import math
import random
import re
from pathlib import Path

import pytest
from conftest import DATA
from deckland.services.rtk_relay.core import RelayConfig, RelayCore
from deckland.services.rtk_relay.parsers import (
    LineError,
    leap_seconds_gpst,
    nmea_checksum_ok,
    parse_nmea,
    parse_solution_fields,
)
from deckland.shared.geodesy import NedFrame
from deckland.shared.timebase import gpst_to_unix

RTK = DATA / "rtklib" / "solutions"
JD_BASE = NedFrame.from_ecef(3774696.5547, -596647.9083, 5089485.6511)  # RTCM 1005 ARP of the jd base
GEONET_BASE = NedFrame.from_ecef(-3978241.958, 3382840.234, 3649900.853)


def fmt_of(name: str) -> str:
    return "nmea" if name.endswith(".nmea") or "_nmea_" in name else "xyz" if "xyz" in name else \
        "enu" if "enu" in name else "llh"


def parse(path: Path, fmt: str | None = None, origin: NedFrame | None = None, **kw):
    fmt = fmt or fmt_of(path.name)
    if origin is None:
        origin = GEONET_BASE if path.name.startswith("geonet") else JD_BASE
    core = RelayCore(RelayConfig(rover="r", source_format=fmt, origin=origin, **kw))
    sols = core.feed(path.read_bytes(), 1.8e9) + core.flush(1.8e9)
    return sols, core


# (file, epochs, {Q: count}, has_velocity) as stated in the shared rtklib README
EXPECTED = [
    ("rnx2rtkp/jd_kin_llh_vel.pos", 714, {1: 300, 2: 414}, True),
    ("rnx2rtkp/jd_kin_xyz_vel.pos", 714, {1: 300, 2: 414}, True),
    ("rnx2rtkp/jd_kin_enu.pos", 714, {1: 300, 2: 414}, False),
    ("rnx2rtkp/jd_kin.nmea", 714, {1: 300, 2: 414}, True),
    ("rnx2rtkp/jd_kin_llh_hms_novel.pos", 714, {1: 300, 2: 414}, False),
    ("rnx2rtkp/jd_kin_llh_utc_dms_novel.pos", 714, {1: 300, 2: 414}, False),
    ("rnx2rtkp/jd_single_llh_vel.pos", 719, {5: 719}, True),
    ("rnx2rtkp/geonet_kin_llh_vel.pos", 115, {1: 115}, True),
    ("rnx2rtkp/geonet_kin.nmea", 115, {1: 115}, True),
    ("rnx2rtkp/geonet_single_llh_vel.pos", 115, {5: 115}, True),
    ("rnx2rtkp/geonet_single.nmea", 115, {5: 115}, True),
    ("rnx2rtkp/geonet_dgps_llh_vel.pos", 115, {4: 115}, True),
    ("rnx2rtkp/geonet_dgps.nmea", 115, {4: 115}, True),
    ("rnx2rtkp/geonet_pppkin_llh_vel.pos", 115, {6: 115}, True),
    ("rnx2rtkp/geonet_pppkin.nmea", 115, {6: 115}, True),
    ("rnx2rtkp/geonet_cli_kin_xyz_hms.pos", 115, {1: 115}, False),
    ("rtkrcv_tcp/rtkrcv_outstr1_llh_vel_tcpsvr52001.txt", 62, {2: 4, 1: 58}, True),
    ("rtkrcv_tcp/rtkrcv_outstr2_nmea_tcpsvr52002.txt", 62, {2: 4, 1: 58}, True),
    ("rtkrcv_tcp/rtkrcv_outstr1_xyz_vel_tcpsvr52011.txt", 62, {2: 4, 1: 58}, True),
    ("rtkrcv_tcp/rtkrcv_outstr2_enu_tcpsvr52012.txt", 62, {2: 4, 1: 58}, False),
    ("rtkrcv_tcp/rtkrcv_outstr1_enu_tcpsvr52021.txt", 62, {2: 4, 1: 58}, False),
    ("rtkrcv_tcp/rtkrcv_outstr2_llh_tcpsvr52022.txt", 62, {2: 4, 1: 58}, False),
]


def test_every_reference_file_is_covered():
    files = {str(p.relative_to(RTK)) for p in RTK.glob("*/*")}
    covered = {e[0] for e in EXPECTED} | {"rtkrcv_tcp/rtkrcv_outstr1_llh_vel_tcpcli52031.txt"}
    assert files == covered


@pytest.mark.parametrize("name,epochs,qcount,has_vel", EXPECTED, ids=[e[0].split("/")[1] for e in EXPECTED])
def test_reference_file_counts(name, epochs, qcount, has_vel):
    sols, core = parse(RTK / name)
    assert core.counters.lines_rejected == 0, list(core.rejects)[:3]
    assert len(sols) == epochs == core.counters.epochs
    assert dict(collections.Counter(s.quality for s in sols)) == qcount
    assert all(s.has_velocity == has_vel for s in sols)
    assert all(s.rover == "r" and s.source_format == fmt_of(name) for s in sols)
    fixes = {1: "fix", 2: "float", 4: "dgps", 5: "single", 6: "ppp"}
    assert all(s.fix == fixes[s.quality] for s in sols)
    times = [s.sample_time_s for s in sols]
    assert times == sorted(times)
    if name.startswith("rtkrcv_tcp"):
        # rtkrcv capture A..C: TOW 218635 .. 218696 GPST, 1 Hz
        assert times[0] == gpst_to_unix(2022, 218635.0, 18.0)
        assert times[-1] == gpst_to_unix(2022, 218696.0, 18.0)
        assert max(b - a for a, b in zip(times, times[1:], strict=False)) == pytest.approx(1.0, abs=0.02)


def test_jd_first_epoch_and_gap():
    sols, _ = parse(RTK / "rnx2rtkp/jd_kin_llh_vel.pos")
    assert sols[0].sample_time_s == gpst_to_unix(2022, 218401.0, 18.0)
    gaps = [b.sample_time_s - a.sample_time_s for a, b in zip(sols, sols[1:], strict=False)]
    assert max(gaps) == pytest.approx(7.0)
    big = [a for a, b in zip(sols, sols[1:], strict=False) if b.sample_time_s - a.sample_time_s > 1.5]
    assert [a.sample_time_s for a in big] == [gpst_to_unix(2022, 218623.0, 18.0)]


def test_geonet_2005_uses_13_leap_seconds():
    sols, _ = parse(RTK / "rnx2rtkp/geonet_cli_kin_xyz_hms.pos")
    assert sols[0].sample_time_s == calendar.timegm((2005, 4, 2, 0, 0, 0)) - 13.0
    assert leap_seconds_gpst(calendar.timegm((2018, 10, 9, 0, 0, 0))) == 18.0


def test_tcpcli_capture_with_header_and_burst():
    sols, core = parse(RTK / "rtkrcv_tcp/rtkrcv_outstr1_llh_vel_tcpcli52031.txt")
    assert core.counters.lines_rejected == 0 and core.counters.header_lines == 2
    assert core.header.time_system == "gpst" and core.header.source_format == "llh" and core.header.has_velocity
    tows = [round(s.sample_time_s - gpst_to_unix(2022, 0.0, 18.0)) for s in sols]
    assert tows[0] == 217377 and tows[-1] == 218651
    assert 218601 in tows and 217438 in tows
    assert all(t <= 217438 or t >= 218601 for t in tows)  # the jump over the lost burst lines


def by_time(sols):
    return {round(s.sample_time_s, 2): s for s in sols}


def ned(s):
    return (s.north_m, s.east_m, s.down_m)


def dist(a, b):
    return math.dist(ned(a), ned(b))


@pytest.mark.parametrize("other,tol_m", [
    ("rnx2rtkp/jd_kin_xyz_vel.pos", 0.002), ("rnx2rtkp/jd_kin_enu.pos", 0.002),
    ("rnx2rtkp/jd_kin_llh_hms_novel.pos", 1e-6), ("rnx2rtkp/jd_kin_llh_utc_dms_novel.pos", 0.001),
    ("rnx2rtkp/jd_kin.nmea", 0.01),
])
def test_formats_agree_in_ned(other, tol_m):
    ref = by_time(parse(RTK / "rnx2rtkp/jd_kin_llh_vel.pos")[0])
    oth = by_time(parse(RTK / other)[0])
    assert set(ref) == set(oth)  # same epochs, same times (tow/gpst vs hms, UTC, NMEA UTC)
    worst = max(dist(ref[t], oth[t]) for t in ref)
    assert worst < tol_m
    assert all(ref[t].quality == oth[t].quality and ref[t].num_sats == oth[t].num_sats for t in ref)
    # the rover walks 50-150 m from the base
    assert all(30.0 < math.hypot(s.north_m, s.east_m) < 300.0 for s in ref.values())
    if "xyz" in other:  # rotated ECEF covariance and velocity match the local ones
        for t in ref:
            a, b = ref[t], oth[t]
            for x, y in ((a.sd_north_m, b.sd_north_m), (a.sd_east_m, b.sd_east_m), (a.sd_down_m, b.sd_down_m)):
                assert x == pytest.approx(y, rel=0.02, abs=0.002)
            for x, y in ((a.vn_mps, b.vn_mps), (a.ve_mps, b.ve_mps), (a.vd_mps, b.vd_mps)):
                assert x == pytest.approx(y, abs=2e-4)
    if "enu" in other:
        for t in ref:
            # enu is rotated at the base, llh at the rover: equal up to the last printed digit
            assert (ref[t].sd_north_m, ref[t].sd_east_m, ref[t].sd_down_m) == pytest.approx(
                (oth[t].sd_north_m, oth[t].sd_east_m, oth[t].sd_down_m), abs=2e-4)
            assert ref[t].lat_deg == pytest.approx(oth[t].lat_deg, abs=1e-8)
    if other.endswith(".nmea"):  # RMC speed/course -> NE velocity
        # RTKLIB's RMC speed is the norm of the 3-D velocity; its course only updates above 1 m/s
        fast = [t for t in ref if math.hypot(ref[t].vn_mps, ref[t].ve_mps) > 1.2]
        assert len(fast) > 20
        for t in ref:
            sp_ref = math.hypot(ref[t].vn_mps, ref[t].ve_mps, ref[t].vd_mps)
            assert math.hypot(oth[t].vn_mps, oth[t].ve_mps) == pytest.approx(sp_ref, abs=0.006)
            assert oth[t].vd_mps == 0.0
        for t in fast:
            course = math.degrees(math.atan2(oth[t].ve_mps, oth[t].vn_mps))
            course_ref = math.degrees(math.atan2(ref[t].ve_mps, ref[t].vn_mps))
            assert abs((course - course_ref + 180.0) % 360.0 - 180.0) < 0.02


def test_rtkrcv_captures_agree():
    d = RTK / "rtkrcv_tcp"
    ref = by_time(parse(d / "rtkrcv_outstr1_llh_vel_tcpsvr52001.txt")[0])
    for name, tol in (("rtkrcv_outstr1_xyz_vel_tcpsvr52011.txt", 0.002), ("rtkrcv_outstr2_enu_tcpsvr52012.txt", 0.002),
                      ("rtkrcv_outstr1_enu_tcpsvr52021.txt", 0.002), ("rtkrcv_outstr2_llh_tcpsvr52022.txt", 1e-6),
                      ("rtkrcv_outstr2_nmea_tcpsvr52002.txt", 0.01)):
        oth = by_time(parse(d / name)[0])
        assert set(oth) == set(ref), name
        assert max(dist(ref[t], oth[t]) for t in ref) < tol, name


def test_header_ref_pos_gives_origin_when_none_configured():
    for name in ("jd_kin_llh_vel.pos", "jd_kin_xyz_vel.pos", "jd_kin_llh_utc_dms_novel.pos", "jd_kin_enu.pos"):
        core = RelayCore(RelayConfig(rover="r", source_format=fmt_of(name)))
        sols = core.feed((RTK / "rnx2rtkp" / name).read_bytes(), 0.0)
        assert len(sols) == 714 and core.counters.lines_rejected == 0, name
        o = core.origin
        assert o is not None
        assert JD_BASE.llh_to_ned(o.lat_deg, o.lon_deg, o.height_m) == pytest.approx((0, 0, 0), abs=0.01), name
        assert sols[0].north_m == pytest.approx(98.0893, abs=0.002) and sols[0].east_m == pytest.approx(-41.3733, abs=0.002)
    # llh without header and without origin: rejected as no_origin, counted
    body = b"".join(ln for ln in (RTK / "rnx2rtkp/jd_kin_llh_vel.pos").read_bytes().splitlines(True)
                    if not ln.startswith(b"%"))
    core = RelayCore(RelayConfig(rover="r", source_format="llh"))
    assert core.feed(body, 0.0) == [] and core.counters.rejected["no_origin"] == 714


def test_enu_moved_origin_goes_through_ecef():
    """enu is relative to RTKLIB's base (header ref pos); an origin elsewhere gets a proper transform."""
    origin = NedFrame(*JD_BASE.ned_to_llh(40.0, -25.0, 3.0))
    llh = by_time(parse(RTK / "rnx2rtkp/jd_kin_llh_vel.pos", origin=origin)[0])
    enu = by_time(parse(RTK / "rnx2rtkp/jd_kin_enu.pos", origin=origin)[0])
    assert max(dist(llh[t], enu[t]) for t in llh) < 0.002
    # without the header, the enu baseline is taken as already relative to the origin (n, e, -u)
    body = b"".join(ln for ln in (RTK / "rnx2rtkp/jd_kin_enu.pos").read_bytes().splitlines(True)
                    if not ln.startswith(b"%"))
    sols = RelayCore(RelayConfig(rover="r", source_format="enu")).feed(body, 0.0)
    assert (sols[0].north_m, sols[0].east_m, sols[0].down_m) == (98.0893, -41.3733, -11.7346)


def test_time_systems_and_header_label():
    path = RTK / "rnx2rtkp/jd_kin_llh_utc_dms_novel.pos"
    body = b"".join(ln for ln in path.read_bytes().splitlines(True) if not ln.startswith(b"%"))
    ref = [s.sample_time_s for s in parse(RTK / "rnx2rtkp/jd_kin_llh_vel.pos")[0]]
    # with the header: UTC read from the column label
    assert [s.sample_time_s for s in parse(path)[0]] == ref
    # without the header: the option decides (default GPST would be 18 s late)
    assert [s.sample_time_s for s in parse(path, time_system="utc")[0]] == ref
    core = RelayCore(RelayConfig(rover="r", source_format="llh", origin=JD_BASE))
    assert [s.sample_time_s + 18.0 for s in core.feed(body, 0.0)] == ref  # UTC read as GPST
    # JST calendar time and UTC week/tow, made from the real lines
    line = "2022 218401.000   53.283574912   -8.982772110    99.9464   2  10   0.7047   0.7250   1.4684" \
           "  -0.3132   0.4203  -0.2610  -3.01    1.2"
    toks = line.split()
    t_gpst = parse_solution_fields(toks, "llh", "gpst").sample_time_s
    assert parse_solution_fields(["2022", "218383.000", *toks[2:]], "llh", "utc").sample_time_s == t_gpst
    assert parse_solution_fields(["2018/10/09", "21:39:43.000", *toks[2:]], "llh", "jst").sample_time_s == t_gpst
    assert parse_solution_fields(["2018/10/09", "12:40:01.000", *toks[2:]], "llh", "gpst").sample_time_s == t_gpst
    # any number of TOW decimals
    assert parse_solution_fields(["2022", "218401", *toks[2:]], "llh", "gpst").sample_time_s == t_gpst
    assert parse_solution_fields(["2022", "218400.99912", *toks[2:]], "llh", "gpst").sample_time_s == \
        pytest.approx(t_gpst - 0.00088, abs=1e-6)


def test_line_endings_splits_and_separator_do_not_change_the_result():
    path = RTK / "rtkrcv_tcp/rtkrcv_outstr2_nmea_tcpsvr52002.txt"
    data = path.read_bytes()
    assert b"\r\n" in data
    ref = [ned(s) + (s.sample_time_s, s.vn_mps) for s in parse(path)[0]]
    rng = random.Random(7)
    for variant in (data.replace(b"\r\n", b"\n"), data.replace(b"\r\n", b"\r")):
        core = RelayCore(RelayConfig(rover="r", source_format="nmea", origin=JD_BASE))
        assert [ned(s) + (s.sample_time_s, s.vn_mps) for s in core.feed(variant, 0.0)] == ref
    core = RelayCore(RelayConfig(rover="r", source_format="nmea", origin=JD_BASE))
    out, i = [], 0
    while i < len(data):  # random read sizes: sentences and epochs split across reads
        n = rng.randint(1, 200)
        out += core.feed(data[i:i + n], 0.0)
        i += n
    assert [ned(s) + (s.sample_time_s, s.vn_mps) for s in out] == ref
    assert core.counters.lines_rejected == 0 and core.counters.lines_ignored == 682 - 124

    llh = RTK / "rtkrcv_tcp/rtkrcv_outstr1_llh_vel_tcpsvr52001.txt"
    ref_llh = [ned(s) for s in parse(llh)[0]]
    core = RelayCore(RelayConfig(rover="r", source_format="llh", origin=JD_BASE))
    data = llh.read_bytes()
    assert [ned(s) for b in range(len(data)) for s in core.feed(data[b:b + 1], 0.0)] == ref_llh
    sep = b"".join(b",".join(ln.split()) + b"\r\n" for ln in data.splitlines())
    assert [ned(s) for s in parse_bytes(sep, "llh", separator=",")] == ref_llh
    sep2 = b"".join(re.sub(rb" ( *)(\S)", rb";\1\2", ln) + b"\n" for ln in data.splitlines())
    assert [ned(s) for s in parse_bytes(sep2, "llh", separator=";")] == ref_llh
    core = RelayCore(RelayConfig(rover="r", source_format="llh", origin=JD_BASE))
    assert core.feed(sep, 0.0) == [] and core.counters.lines_rejected == 62  # separator not configured
    tabs = b"".join(b"\t".join(ln.split()) + b"\n" for ln in data.splitlines())
    assert [ned(s) for s in parse_bytes(tabs, "llh")] == ref_llh
    assert [ned(s) for s in parse_bytes(tabs, "llh", separator="\t")] == ref_llh


def parse_bytes(data: bytes, fmt: str, **kw):
    core = RelayCore(RelayConfig(rover="r", source_format=fmt, origin=JD_BASE, **kw))
    return core.feed(data, 0.0)


def test_malformed_lines_rejected_counted_and_neighbours_kept():
    good = [ln for ln in (RTK / "rtkrcv_tcp/rtkrcv_outstr1_llh_vel_tcpsvr52001.txt").read_bytes().splitlines()]
    g = good[5].split()
    bad = {
        "not_ascii": b"\x00\xff\xfe\x81garbage \xc3\x28",
        "column_count": good[3][:40],  # truncated line
        "non_finite": b" ".join(g[:8] + [b"nan"] + g[9:]),
        "bad_number": b" ".join(g[:3] + [b"53.2x83"] + g[4:]),
        "format_mismatch": b"$GNGGA,124338.00,5317.0176773,N,00858.9831253,W,5,15,1.0,30.693,M,57.724,M,1.0,0000*7C",
        "bad_quality": b" ".join(g[:5] + [b"0"] + g[6:]),
        "out_of_range": b" ".join(g[:2] + [b"95.0"] + g[3:]),
        "bad_time": b" ".join([b"2022", b"-5.000"] + g[2:]),
    }
    extra_col = b" ".join(g + [b"1.0"])
    stream = []
    for i, ln in enumerate(good):
        stream.append(ln)
        if i == 10:
            stream += list(bad.values()) + [extra_col]
    core = RelayCore(RelayConfig(rover="r", source_format="llh", origin=JD_BASE))
    sols = core.feed(b"\r\n".join(stream) + b"\r\n", 0.0)
    ref = [ned(s) for s in parse(RTK / "rtkrcv_tcp/rtkrcv_outstr1_llh_vel_tcpsvr52001.txt")[0]]
    assert [ned(s) for s in sols] == ref
    expected = collections.Counter(bad.keys())
    expected["column_count"] += 1
    assert core.counters.rejected == expected
    assert core.counters.lines_rejected == len(bad) + 1 and core.counters.lines_ok == 62
    assert {r.reason for r in core.take_rejects()} == set(bad)
    # a line that never ends is dropped once it exceeds the limit, then parsing resumes
    core.feed(b"x" * 5000, 0.0)
    assert core.counters.rejected["line_too_long"] == 1
    # the rest of that line (up to its end) is dropped too, the next line parses
    assert len(core.feed(good[0] + b"\r\n" + good[1] + b"\r\n", 0.0)) == 1
    assert len(core.feed(good[2] + b"\r\n", 0.0)) == 1


def test_nmea_malformed():
    lines = (RTK / "rtkrcv_tcp/rtkrcv_outstr2_nmea_tcpsvr52002.txt").read_bytes().splitlines()
    gga = next(ln for ln in lines if b"GGA" in ln)
    flipped = gga.replace(b",W,5,", b",W,4,")  # content changed, checksum not
    body = gga[1:gga.rindex(b"*")]
    no_fix = body.replace(b",W,5,", b",W,0,")
    cs = 0
    for ch in no_fix:
        cs ^= ch
    bad = {
        "nmea_checksum": flipped,
        "nmea_no_checksum": gga[:gga.rindex(b"*")],
        "nmea_no_fix": b"$" + no_fix + b"*%02X" % cs,
        "format_mismatch": b"2022 218635.000   53.283627751   -8.983051880",
        "not_ascii": b"$GNGGA,\xff\xfe*00",
    }
    stream = lines[:50] + list(bad.values()) + lines[50:]
    core = RelayCore(RelayConfig(rover="r", source_format="nmea", origin=JD_BASE))
    sols = core.feed(b"\r\n".join(stream) + b"\r\n", 0.0)
    assert len(sols) == 62
    assert core.counters.rejected == collections.Counter(bad.keys())
    with pytest.raises(LineError) as ei:
        nmea_checksum_ok(flipped.decode())
    assert ei.value.reason == "nmea_checksum"
    assert parse_nmea(lines[2].decode()) is None  # GSA: valid, unused


def test_nmea_quality_mapping():
    for name, q in (("geonet_single.nmea", 5), ("geonet_dgps.nmea", 4), ("geonet_pppkin.nmea", 6),
                    ("geonet_kin.nmea", 1), ("jd_kin.nmea", None)):
        sols, core = parse(RTK / "rnx2rtkp" / name)
        gga_q = collections.Counter(
            int(ln.split(b",")[6]) for ln in (RTK / "rnx2rtkp" / name).read_bytes().splitlines() if b"GGA" in ln)
        mapped = collections.Counter(s.quality for s in sols)
        table = {1: 5, 2: 4, 3: 6, 4: 1, 5: 2, 6: 7}
        assert mapped == collections.Counter({table[k]: v for k, v in gga_q.items()})
        if q is not None:
            assert set(mapped) == {q}
        # NMEA has no sd: estimates by fix type, worse fix -> larger
        sd = {s.fix: s.sd_north_m for s in sols}
        assert all(v > 0 for v in sd.values())
    fix, _ = parse(RTK / "rnx2rtkp/geonet_kin.nmea")
    single, _ = parse(RTK / "rnx2rtkp/geonet_single.nmea")
    assert fix[0].sd_north_m < single[0].sd_north_m


def test_header_contradicting_the_configured_format_is_reported():
    core = RelayCore(RelayConfig(rover="r", source_format="llh", origin=JD_BASE))
    sols = core.feed((RTK / "rnx2rtkp/jd_kin_xyz_vel.pos").read_bytes(), 0.0)
    assert sols == []
    assert core.counters.rejected["format_mismatch"] == 1  # the legend line, once
    assert core.counters.rejected["out_of_range"] == 714  # ECEF metres are no latitudes


def test_nmea_gga_without_rmc_takes_the_date_from_the_last_rmc_or_from_now():
    lines = (RTK / "rnx2rtkp/jd_kin.nmea").read_bytes().splitlines(keepends=True)
    ref = [s.sample_time_s for s in parse(RTK / "rnx2rtkp/jd_kin.nmea")[0]]
    gga = b"".join(ln for ln in lines if b"GGA" in ln)
    # no RMC at all: the UTC day nearest to `now`
    core = RelayCore(RelayConfig(rover="r", source_format="nmea", origin=JD_BASE))
    sols = core.feed(gga, ref[0] + 3600.0)
    assert [s.sample_time_s for s in sols] == ref and not any(s.has_velocity for s in sols)
    # only the first RMC: its date carries on
    core = RelayCore(RelayConfig(rover="r", source_format="nmea", origin=JD_BASE))
    sols = core.feed(lines[0] + gga, 0.0)
    assert [s.sample_time_s for s in sols] == ref
    assert sum(s.has_velocity for s in sols) == 1
