"""Ranges everywhere on the wire (issue 9): the rtk-relay's parsers range-check every column before any arithmetic
and one bad line never costs its neighbours; every message field has physical bounds in its schema (checked on
decode, written into the JSON Schema); what the system itself produces stays inside them."""

from __future__ import annotations

import json
import random

import msgspec
import pytest
from deckland.services.rtk_relay import core as relay_core
from deckland.services.rtk_relay.core import RelayConfig, RelayCore
from deckland.shared import messages
from deckland.shared.codec import DecodeError, decode, json_schema, validate
from wirefuzz import JD_BASE, SAMPLES, SCHEMAS, nmea_with_checksum, valid_payload

NOW = 1.8e9


def _core(fmt: str) -> RelayCore:
    return RelayCore(RelayConfig(rover="r", source_format=fmt, origin=JD_BASE))


def _col(line: bytes, i: int, value: bytes) -> bytes:
    toks = line.split()
    toks[i] = value
    return b" ".join(toks)


def _nmea_field(sentence: bytes, i: int, value: bytes) -> bytes:
    f = sentence[1:sentence.rindex(b"*")].split(b",")
    f[i] = value
    return nmea_with_checksum(b",".join(f))


def _chunk(*lines: bytes) -> bytes:
    return b"\r\n".join(lines) + b"\r\n"


# ------------------------------------------------------------------------------------------------ rtk-relay


@pytest.mark.parametrize("col,value", [(2, b"1e200"), (3, b"-1.7e308"), (4, b"1.7e308"), (2, b"7e6")])
def test_xyz_huge_coordinates_are_rejected_and_the_good_lines_beside_them_kept(col, value):
    """Was an OverflowError in the radius check (x**2): 'tick failed', the rest of the TCP chunk lost."""
    good = SAMPLES["xyz"]
    core = _core("xyz")
    sols = core.feed(_chunk(good[0], _col(good[1], col, value), good[2]), NOW)
    assert len(sols) == 2
    assert core.counters.rejected == {"out_of_range": 1}


def test_xyz_huge_standard_deviations_do_not_overflow_in_convert():
    """sd**2 in the covariance rotation overflowed."""
    good = SAMPLES["xyz"]
    core = _core("xyz")
    bad = [_col(good[1], 7, b"1e200"), _col(good[1], 10, b"-1e300"), _col(good[1], 21, b"1e250")]
    sols = core.feed(_chunk(good[0], *bad, good[2]), NOW)
    assert len(sols) == 2 and core.counters.rejected == {"out_of_range": 3}


@pytest.mark.parametrize("fmt,col,value", [
    ("llh", 7, b"1.7e308"),  # sdn
    ("llh", 15, b"2.5e199"),  # vn
    ("llh", 14, b"1e29"),  # ratio
    ("llh", 13, b"1e12"),  # age
    ("llh", 4, b"1e6"),  # height
    ("llh", 18, b"-0.5"),  # sdvn negative
    ("llh", 21, b"1e5"),  # sdvne cross term
    ("enu", 2, b"2e6"),  # baseline
    ("enu", 9, b"1.7e308"),
    ("enu", 14, b"1e29"),
    ("xyz", 15, b"2.5e199"),  # vx
])
def test_absurd_but_finite_columns_are_rejected(fmt, col, value):
    good = SAMPLES[fmt]
    core = _core(fmt)
    sols = core.feed(_chunk(good[0], _col(good[1], col, value), good[2]), NOW)
    assert len(sols) == 2, core.take_rejects()
    assert core.counters.rejected == {"out_of_range": 1}


@pytest.mark.parametrize("sentence,field,value", [
    (1, 9, b"1.7e308"),  # GGA altitude
    (1, 11, b"1e300"),  # GGA geoid separation
    (1, 9, b"99990.0"),  # altitude + separation above 100 km
    (1, 7, b"300"),  # satellites
    (1, 13, b"1e29"),  # age of differential
    (0, 7, b"2.5e199"),  # RMC speed, knots
    (0, 8, b"400.0"),  # RMC course
])
def test_nmea_absurd_fields_are_rejected(sentence, field, value):
    rmc, gga, _ = SAMPLES["nmea"]
    bad = _nmea_field(SAMPLES["nmea"][sentence], field, value)
    core = _core("nmea")
    sols = core.feed(_chunk(rmc, gga, bad, gga), NOW)
    assert len(sols) == 2, core.take_rejects()
    assert core.counters.rejected == {"out_of_range": 1}


def test_times_past_the_schema_stamps_are_rejected():
    good = SAMPLES["llh"]
    core = _core("llh")
    late = b" ".join([b"2100/01/01", b"00:00:00.000", *good[1].split()[2:]])
    sols = core.feed(_chunk(good[0], _col(good[1], 0, b"6251"), late, good[2]), NOW)
    assert len(sols) == 2 and core.counters.rejected == {"bad_time": 2}


def test_header_ref_pos_with_huge_numbers_is_ignored():
    core = RelayCore(RelayConfig(rover="r", source_format="xyz"))
    sols = core.feed(_chunk(b"% ref pos   : 1e300 1e300 1e300", SAMPLES["xyz"][0],
                            b"% ref pos   : 3774696.5547 -596647.9083 5089485.6511", SAMPLES["xyz"][1]), NOW)
    assert len(sols) == 1 and core.counters.rejected == {"no_origin": 1}


def test_a_rover_beyond_the_schema_bounds_is_not_published():
    """Parsed and converted fine, but 1000+ km from the origin: the subscribers would reject it."""
    core = RelayCore(RelayConfig(rover="r", source_format="llh", origin=JD_BASE))
    line = _col(_col(SAMPLES["llh"][1], 2, b"-33.0"), 3, b"151.0")  # Sydney, with the origin in Ireland
    sols = core.feed(_chunk(SAMPLES["llh"][0], line, SAMPLES["llh"][2]), NOW)
    assert len(sols) == 2 and core.counters.rejected == {"out_of_range": 1}


def test_no_exception_escapes_feed_and_neighbours_survive(monkeypatch):
    """A parser bug (any exception) is a counted rejection of that one line."""
    real = relay_core.parse_solution_fields

    def flaky(toks, fmt, ts):
        if toks[1] == "218636.000":
            raise ZeroDivisionError("boom")
        return real(toks, fmt, ts)

    monkeypatch.setattr(relay_core, "parse_solution_fields", flaky)
    core = _core("llh")
    sols = core.feed(_chunk(*SAMPLES["llh"]), NOW)
    assert len(sols) == 2
    assert core.counters.rejected == {"internal_error": 1}
    assert core.take_rejects()[0].detail.startswith("ZeroDivisionError")
    assert core.flush(NOW) == []


# ------------------------------------------------------------------------------------------------ schemas


def _numeric_props(schema: dict, defs: dict, path: str = ""):
    """(path, property schema) of every number/integer/string/array/object property, refs followed."""
    for name, prop in schema.get("properties", {}).items():
        p = prop
        if "$ref" in p:
            p = defs[p["$ref"].split("/")[-1]]
        for alt in p.get("anyOf", [p]):  # Optional fields: every non-null alternative
            if alt.get("type") != "null":
                yield f"{path}{name}", alt
        if p.get("type") == "array" and "$ref" in p.get("items", {}):
            yield from _numeric_props(defs[p["items"]["$ref"].split("/")[-1]], defs, f"{path}{name}[].")


@pytest.mark.parametrize("cls", SCHEMAS, ids=lambda c: c.__name__)
def test_every_field_has_bounds_in_the_json_schema(cls):
    """What the recorder writes into the MCAP (codec.json_schema): minimum/maximum on every number, maxLength on
    every string, maxItems/maxProperties on every list/dict (ParamDefinition's free min/max/default aside)."""
    s = json_schema(cls)
    defs = s.get("$defs", {})
    missing = []
    for name, p in _numeric_props(s, defs):
        t = p.get("type")
        if t in ("number", "integer"):
            if "minimum" not in p or "maximum" not in p:
                missing.append(name)
        elif t == "string" and "enum" not in p:
            if "maxLength" not in p:
                missing.append(name)
        elif t == "array":
            if "maxItems" not in p or (p["items"].get("type") == "number" and "maximum" not in p["items"]):
                missing.append(name)
        elif t == "object" and "maxProperties" not in p:
            missing.append(name)
    assert missing == []


def _rtk(**kw) -> bytes:
    d = valid_payload(messages.RtkSolution, random.Random(1))
    d.update(kw)
    return json.dumps(d).encode()


@pytest.mark.parametrize("change", [
    {"lat_deg": 1.8e19}, {"lon_deg": 181.0}, {"quality": 0}, {"quality": 8}, {"sd_north_m": -0.01},
    {"stamp_s": 1e308}, {"sample_time_s": -1.0}, {"num_sats": 256}, {"ratio": 1e29}, {"height_m": 1.8e308},
    {"vn_mps": 2.5e199, "has_velocity": True}, {"quality": 1, "fix": "float"}, {"quality": 2, "fix": "fix"},
    {"has_velocity": False, "vn_mps": 1.0}, {"rover": "x" * 1000},
])
def test_out_of_range_payloads_are_rejected_on_decode(change):
    assert decode(_rtk(quality=1, fix="fix"), messages.RtkSolution).quality == 1
    with pytest.raises(DecodeError):
        decode(_rtk(**change), messages.RtkSolution)


def test_bounds_of_other_schemas_on_decode():
    rnd = random.Random(3)
    for cls, change in [(messages.DeckState, {"forecast_down_m": [0.0, 2e6]}),
                        (messages.DeckState, {"heave_sigma_m": -1.0}),
                        (messages.AutopilotStatus, {"battery_remaining_pct": 101.0}),
                        (messages.FsmState, {"retries": -1}),
                        (messages.SimTruth, {"sea_state": 10}),
                        (messages.ContactEvent, {"deck_tilt_rad": -0.1}),
                        (messages.VelocityCommand, {"yaw_rad": 7.0}),
                        (messages.Health, {"uptime_s": 1e308}),
                        (messages.AutopilotOdometry, {"time_boot_s": -1.0})]:
        d = valid_payload(cls, rnd)
        decode(json.dumps(d).encode(), cls)
        with pytest.raises(DecodeError):
            decode(json.dumps({**d, **change}).encode(), cls)


def test_validate_checks_a_message_built_in_python():
    good = decode(_rtk(quality=1, fix="fix"), messages.RtkSolution)
    assert validate(good) is not good and validate(good) == good
    with pytest.raises(DecodeError, match="lat_deg"):
        validate(msgspec.structs.replace(good, lat_deg=1.8e19))  # construction does not check bounds
    with pytest.raises(DecodeError, match="disagrees"):
        validate(msgspec.structs.replace(good, fix="float"))


def test_what_the_lockstep_system_produces_is_inside_the_bounds(monkeypatch):
    """Every message the cores publish in a lockstep landing (sea state 4, wind 8 m/s) passes the subscribers'
    checks: the bounds reject nothing the real system produces."""
    from deckland.shared import bus

    from deckland import lockstep
    from deckland.envelope import load_profile

    seen: dict[str, int] = {}
    real_put = bus.BusPublisher.put

    def checked_put(self, msg, now):
        if isinstance(msg, messages.Message):
            validate(msg)
            seen[type(msg).__name__] = seen.get(type(msg).__name__, 0) + 1
        real_put(self, msg, now)

    monkeypatch.setattr(bus.BusPublisher, "put", checked_put)
    r = lockstep.fly_landing(load_profile("default"), wind_mps=8.0, sea_state=4, seed=2, timeout_s=150.0)
    assert set(seen) >= {"RtkSolution", "DeckState", "FsmState", "VelocityCommand", "AutopilotOdometry",
                         "AutopilotStatus"}, seen
    assert r is not None
