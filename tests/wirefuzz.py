"""Fuzz machinery shared by tests/test_fuzz_wire.py (hypothesis, bounded) and bench/fuzz_wire.py (larger runs).

Targets: the rtk-relay core per solution format (llh, xyz, enu, nmea: real lines mutated) and the codec per
message schema (in-range payloads built from the schema, then mutated). A target returns "accepted" or "rejected";
anything it raises is an escape (a bug). Mutations are driven by a ``random.Random`` so hypothesis
(``st.randoms()``) and the bench (a seeded generator) share them.
"""

from __future__ import annotations

import functools
import json
import math
import random
import string
from typing import Any

import msgspec
from deckland.services.rtk_relay.core import RelayConfig, RelayCore
from deckland.shared import graph, messages
from deckland.shared.codec import DecodeError, decode, encode
from deckland.shared.geodesy import NedFrame

#: RTCM 1005 ARP of the base of the rtkrcv captures below (shared RTKLIB reference data, rtkrcv_tcp/)
JD_BASE = NedFrame.from_ecef(3774696.5547, -596647.9083, 5089485.6511)

#: real rtkrcv output lines (rtkrcv_tcp captures of the shared RTKLIB reference data), 3 consecutive epochs each
SAMPLES: dict[str, list[bytes]] = {
    "llh": [
        b"2022 218635.000   53.283627751   -8.983051880    88.4703   2  15   0.1129   0.0928   0.1907   0.0544   "
        b"0.0281  -0.0337   4.99    2.0    0.00345    0.01620    0.00802   0.03470  0.03409  0.02275  0.01493  "
        b"0.00245  0.00287",
        b"2022 218636.000   53.283627956   -8.983052089    88.4162   2  15   0.1108   0.0910   0.1877   0.0534   "
        b"0.0272  -0.0336   0.99    2.4   -0.00650   -0.00331   -0.00059   0.03428  0.03360  0.02102  0.01430 "
        b"-0.00362 -0.00306",
        b"2022 218637.000   53.283628959   -8.983055646    88.0156   1  15   0.0074   0.0056   0.0126   0.0041   "
        b"0.0013  -0.0032   0.99    3.2    0.08289   -0.17509   -0.01390   0.04753  0.09144  0.03366 -0.04857 "
        b"-0.01398 -0.02367",
    ],
    "xyz": [
        b"2022 218635.000   3774605.0147   -596694.2174   5089548.0184   2  15   0.1462   0.0976   0.1639  -0.0626   "
        b"0.0236   0.1090   4.99    2.0    0.00453    0.01568    0.00849   0.03004  0.03480  0.02777 -0.01157  "
        b"0.01371 -0.01749",
        b"2022 218636.000   3774604.9625   -596694.2232   5089547.9886   2  15   0.1438   0.0957   0.1611  -0.0616   "
        b"0.0224   0.1075   0.99    2.4    0.00428   -0.00403   -0.00435   0.02957  0.03431  0.02636 -0.01146  "
        b"0.01284 -0.01809",
        b"2022 218637.000   3774604.6006   -596694.4062   5089547.7343   1  15   0.0098   0.0061   0.0106  -0.0047   "
        b"0.0017   0.0073   0.99    3.2   -0.10118   -0.16127    0.03841   0.05556  0.08757  0.03160  0.05107 "
        b"-0.03858 -0.02490",
    ],
    "enu": [
        b"2022 218635       -60.0330       103.9699         0.2583   2  15   0.0928   0.1129   0.1907   0.0544  "
        b"-0.0337   0.0281   4.99    2.0",
        b"2022 218636       -60.0470       103.9927         0.2042   2  15   0.0910   0.1108   0.1877   0.0534  "
        b"-0.0336   0.0272   0.99    2.4",
        b"2022 218637       -60.2842       104.1043        -0.1964   1  15   0.0056   0.0074   0.0126   0.0041  "
        b"-0.0032   0.0013   0.99    3.2",
    ],
    # RMC + GGA per epoch, as RTKLIB writes them
    "nmea": [
        b"$GNRMC,124337.00,A,5317.0176650,N,00858.9831128,W,0.04,183.73,091018,0.0,E,R,V*55",
        b"$GNGGA,124337.00,5317.0176650,N,00858.9831128,W,5,15,1.0,30.747,M,57.724,M,5.0,0000*70",
        b"$GNGSA,A,3,01,03,06,11,14,17,18,19,22,23,,,1.4,0.8,1.2,1*38",
    ],
}

#: values that broke or slipped through parsers and schemas before (and their neighbours)
NASTY_NUMBERS = ["1e308", "-1e308", "1.8e308", "1.8e19", "2.5e199", "1e29", "1e400", "-1e400", "nan", "inf",
                 "-inf", "NaN", "-0", "0", "-1", "1", "7", "8", "255", "256", "9999", "99999", "1e-320",
                 "4294967296", "9223372036854775808", "-9223372036854775809", "1" * 400, "0x10", "1_0", "",
                 "+", "-", ".", "e5", "1e", "12:34:56", "2022/13/01", "2100/01/01", "6251", "604801"]


def _nasty(rnd: random.Random) -> str:
    k = rnd.random()
    if k < 0.6:
        return rnd.choice(NASTY_NUMBERS)
    if k < 0.9:  # a number of any magnitude
        return repr(rnd.choice((-1.0, 1.0)) * 10.0 ** rnd.uniform(-10, 308))
    return "".join(rnd.choice(string.printable[:-5]) for _ in range(rnd.randint(1, 12)))


def nmea_with_checksum(body: bytes) -> bytes:
    """``$body*HH`` with the right checksum (so mutations reach the field parsing)."""
    cs = 0
    for ch in body:
        cs ^= ch
    return b"$" + body + b"*%02X" % cs


def mutate_line(line: bytes, rnd: random.Random, nmea: bool) -> bytes:
    """1-3 mutations of one solution line / NMEA sentence."""
    if nmea:
        star = line.rfind(b"*")
        body, sep = line[1:star], b","
    else:
        body, sep = line, b" "
    for _ in range(rnd.randint(1, 3)):
        toks = body.split(sep) if not nmea else body.split(b",")
        op = rnd.random()
        i = rnd.randrange(len(toks))
        if op < 0.55:
            toks[i] = _nasty(rnd).encode("ascii", "replace")
        elif op < 0.65:
            del toks[i]
        elif op < 0.72:
            toks.insert(i, toks[i])
        elif op < 0.78:
            toks.insert(i, _nasty(rnd).encode("ascii", "replace"))
        body = (sep if not nmea else b",").join(toks)
        if op >= 0.78:
            b = bytearray(body)
            if op < 0.86 and b:  # flip one byte
                j = rnd.randrange(len(b))
                b[j] = rnd.randrange(256)
            elif op < 0.93 and b:  # truncate
                del b[rnd.randrange(len(b)):]
            else:  # insert a byte (may be a line end: two lines out of one)
                b.insert(rnd.randrange(len(b) + 1), rnd.choice((rnd.randrange(256), 10, 13, 37, 36)))
            body = bytes(b)
    if nmea:
        return nmea_with_checksum(body) if rnd.random() < 0.8 else b"$" + body + line[star:]
    return body


def relay_target(fmt: str, rnd: random.Random) -> str:
    """Feed good + mutated + good in one chunk. Escape if feed raises, a good line is lost, or a published
    solution would not decode at its subscribers. Returns whether the mutated line gave a solution."""
    lines = SAMPLES[fmt]
    core = RelayCore(RelayConfig(rover="r", source_format=fmt, origin=JD_BASE))
    now = 1.8e9
    if fmt == "nmea":  # epoch 1 complete, then a mutated RMC/GGA/GSA, then the same epoch's GGA again
        good_before, good_after = lines[0] + b"\r\n" + lines[1], lines[1]
        bad = mutate_line(rnd.choice(lines), rnd, nmea=True)
        expect = 2
    else:
        i = rnd.randrange(len(lines))
        good_before, good_after = lines[(i + 1) % 3], lines[(i + 2) % 3]
        bad = mutate_line(lines[i], rnd, nmea=False)
        expect = 2
    chunk = good_before + b"\r\n" + bad + b"\r\n" + good_after + b"\r\n"
    sols = core.feed(chunk, now)
    for s in sols:
        decode(encode(s), messages.RtkSolution)
    if core.counters.rejected.get("internal_error"):
        raise AssertionError(f"internal_error on {bad!r}: {list(core.rejects)[-1]}")
    extra = len(sols) - expect
    if extra < 0:
        raise AssertionError(f"a good line was lost beside {bad!r}: {len(sols)} solutions, {core.counters}")
    return "accepted" if extra > 0 else "rejected"


# ------------------------------------------------------------------------------------------------ codec


@functools.cache
def _type_info(cls: type) -> msgspec.inspect.Type:
    return msgspec.inspect.type_info(cls)

#: one class per schema of the topic graph (CommandResult is on two topics)
SCHEMAS: list[type[messages.Message]] = list(dict.fromkeys(t.schema for t in graph.TOPICS))


def _value(t: msgspec.inspect.Type, rnd: random.Random, depth: int = 0) -> Any:
    """A random in-range value of a msgspec type (from the schema's own constraints)."""
    I = msgspec.inspect  # noqa: E741, N806
    while isinstance(t, I.Metadata):
        t = t.type
    if isinstance(t, I.FloatType | I.IntType):
        lo = t.ge if t.ge is not None else -1.0e6
        hi = t.le if t.le is not None else 1.0e6
        k = rnd.random()
        v = lo if k < 0.1 else hi if k < 0.2 else min(max(0, lo), hi) if k < 0.3 else rnd.uniform(lo, hi)
        return int(v) if isinstance(t, I.IntType) else float(v)
    if isinstance(t, I.BoolType):
        return rnd.random() < 0.5
    if isinstance(t, I.StrType):
        n = rnd.randint(0, min(t.max_length or 20, 20))
        return "".join(rnd.choice(string.ascii_letters + "_-/ ") for _ in range(n))
    if isinstance(t, I.LiteralType):
        return rnd.choice(t.values)
    if isinstance(t, I.ListType):
        return [_value(t.item_type, rnd, depth + 1) for _ in range(rnd.randint(0, 3 if depth else 5))]
    if isinstance(t, I.DictType):
        return {_value(t.key_type, rnd, depth + 1): _value(t.value_type, rnd, depth + 1)
                for _ in range(rnd.randint(0, 3))}
    if isinstance(t, I.UnionType):
        return _value(rnd.choice([u for u in t.types if not isinstance(u, I.NoneType)]), rnd, depth)
    if isinstance(t, I.NoneType):
        return None
    if isinstance(t, I.StructType):
        return {f.encode_name: _value(f.type, rnd, depth + 1) for f in t.fields
                if f.required or rnd.random() < 0.5}
    raise TypeError(f"no generator for {t!r}")


def valid_payload(cls: type[messages.Message], rnd: random.Random) -> dict[str, Any]:
    """An in-range, consistent payload of ``cls`` as a JSON-ready dict."""
    d = _value(_type_info(cls), rnd)
    if cls is messages.RtkSolution:
        d["quality"] = q = rnd.randint(1, 7)
        d["fix"] = messages.RTKLIB_Q[q]
        if not d["has_velocity"]:
            for k in ("vn_mps", "ve_mps", "vd_mps", "sd_vel_mps"):
                d.pop(k, None)
    return d


_NASTY_JSON: list[Any] = [1.8e19, 1e308, -1e308, -1.0, 0, 8, -2, 2**64, -(2**63) - 1, 4.2e9, 1e-320, True, None,
                          "x" * 5000, "", [], {}, [1.0] * 2000, {"a": 1}, math.nan, math.inf, "NaN", [[[[[[[]]]]]]]]


def mutate_payload(d: dict[str, Any], rnd: random.Random) -> bytes:
    d = dict(d)
    for _ in range(rnd.randint(1, 3)):
        op = rnd.random()
        keys = list(d)
        if op < 0.6 and keys:
            k = rnd.choice(keys)
            v = d[k]
            if isinstance(v, float | int) and not isinstance(v, bool) and rnd.random() < 0.5:
                d[k] = v * rnd.choice((-1, 10.0, 1e3, 1e300, 1 + 1e-9)) + rnd.choice((0, 1, -1))
            elif isinstance(v, list) and v and rnd.random() < 0.5:
                d[k] = [*v, rnd.choice(_NASTY_JSON)]
            else:
                d[k] = rnd.choice(_NASTY_JSON)
        elif op < 0.7 and keys:
            del d[rnd.choice(keys)]
        elif op < 0.75:
            d[rnd.choice(["extra", "stamp", "Stamp_s", ""])] = 1
    raw = json.dumps(d).encode()
    if rnd.random() < 0.15:  # byte-level damage
        b = bytearray(raw)
        j = rnd.randrange(len(b))
        if rnd.random() < 0.5:
            b[j] = rnd.randrange(256)
        else:
            del b[j:]
        raw = bytes(b)
    return raw


def in_range(msg: msgspec.Struct) -> None:
    """Independent of the decoder: every field of a decoded message within its schema's bounds, finite."""
    info = _type_info(type(msg))
    for f in info.fields:
        _check(getattr(msg, f.name), f.type, f.name)
    if isinstance(msg, messages.Message):
        msg.check_consistency()


def _check(v: Any, t: msgspec.inspect.Type, where: str) -> None:
    I = msgspec.inspect  # noqa: E741, N806
    while isinstance(t, I.Metadata):
        t = t.type
    if isinstance(t, I.FloatType | I.IntType):
        if isinstance(v, float) and not math.isfinite(v):
            raise AssertionError(f"{where} = {v!r} not finite")
        if (t.ge is not None and v < t.ge) or (t.le is not None and v > t.le):
            raise AssertionError(f"{where} = {v!r} outside {t.ge}..{t.le}")
    elif isinstance(t, I.StrType | I.ListType | I.DictType):
        if t.max_length is not None and len(v) > t.max_length:
            raise AssertionError(f"{where}: length {len(v)} > {t.max_length}")
        if isinstance(t, I.ListType):
            for i, item in enumerate(v):
                _check(item, t.item_type, f"{where}[{i}]")
        elif isinstance(t, I.DictType):
            for key, item in v.items():
                _check(key, t.key_type, f"{where} key")
                _check(item, t.value_type, f"{where}[{key!r}]")
    elif isinstance(t, I.StructType):
        for f in t.fields:
            _check(getattr(v, f.name), f.type, f"{where}.{f.name}")
    elif isinstance(t, I.UnionType):
        if isinstance(v, float) and not math.isfinite(v):
            raise AssertionError(f"{where} = {v!r} not finite")


def codec_target(cls: type[messages.Message], rnd: random.Random) -> str:
    """decode() of a mutated payload returns an in-range message or raises DecodeError; anything else escapes."""
    raw = mutate_payload(valid_payload(cls, rnd), rnd)
    try:
        msg = decode(raw, cls)
    except DecodeError:
        return "rejected"
    in_range(msg)
    return "accepted"


def codec_valid_target(cls: type[messages.Message], rnd: random.Random) -> str:
    """Every in-range payload built from the schema decodes (the bounds are self-consistent)."""
    d = valid_payload(cls, rnd)
    msg = decode(json.dumps(d).encode(), cls)
    in_range(msg)
    return "accepted"
