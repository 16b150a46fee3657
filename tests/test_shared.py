"""Shared library: codec validation, parameter validation, keys, zenoh config."""

from __future__ import annotations

import time
from typing import Annotated, Literal

import pytest
from deckland.shared import graph, keys
from deckland.shared.codec import DecodeError, decode, encode, json_schema
from deckland.shared.deck import DeckRadius
from deckland.shared.graph import TOPICS, schema_for_key
from deckland.shared.messages import FsmState, OperatorCommand, ParamDefinition, RtkSolution
from deckland.shared.params import (
    Bool,
    Choice,
    Float,
    Int,
    ParamError,
    Params,
    Text,
    definitions,
    load,
    update,
)
from deckland.shared.zenoh_config import ZenohSettings, settings_from


class _P(Params, kw_only=True):
    gain: Annotated[float, Float("1/s", 0.0, 10.0, "a gain")] = 1.0
    policy: Annotated[Literal["a", "b"], Choice("a policy")] = "a"


def test_roundtrip_and_rejects_nonfinite_and_garbage():
    m = OperatorCommand(stamp_s=1.0, sample_time_s=1.0, id="x", command="land")
    assert decode(encode(m), OperatorCommand) == m
    for bad in (b"\x00\xffgarbage", b'{"stamp_s":1e999,"sample_time_s":1,"id":"x","command":"land"}',
                b'{"stamp_s":1,"sample_time_s":1,"id":"x","command":"jump"}',
                b'{"stamp_s":1,"sample_time_s":1,"id":"x","command":"land","extra":1}',
                b'{"stamp_s":"1","sample_time_s":1,"id":"x","command":"land"}'):
        with pytest.raises(DecodeError):
            decode(bad, OperatorCommand)


def test_nan_rejected_at_construction():
    with pytest.raises(ValueError, match="finite"):
        OperatorCommand(stamp_s=float("nan"), sample_time_s=1.0, id="x", command="land")


def test_every_schema_is_a_json_object_with_described_fields():
    for cls in {t.schema for t in TOPICS}:
        s = json_schema(cls)
        assert s["type"] == "object", cls
        assert "stamp_s" in s["properties"] and "sample_time_s" in s["properties"]
    props = json_schema(RtkSolution)["properties"]
    assert "NED" in props["north_m"]["description"]


def test_schema_for_key():
    assert schema_for_key(keys.rtk_solution("platform")) is RtkSolution
    assert schema_for_key(keys.fsm_state("hexa1")) is FsmState
    assert schema_for_key("deckland/nope") is None


def test_params_refuse_out_of_range_with_message():
    p = load(_P)
    with pytest.raises(ParamError) as ei:
        update(p, {"gain": 11.0, "nope": 1})
    assert "gain" in ei.value.errors and "[0.0, 10.0]" in ei.value.errors["gain"]
    assert "unknown" in ei.value.errors["nope"]
    assert update(p, {"gain": 2}).gain == 2.0
    assert p.gain == 1.0  # unchanged
    d = {x.name: x for x in definitions(_P)}
    assert d["gain"].unit == "1/s" and d["gain"].max == 10.0 and d["policy"].choices == ["a", "b"]


class _Q(Params, kw_only=True):
    f: Annotated[float, Float("m", -1.0, None, "a float")] = 0.5
    i: Annotated[int, Int("", 0, 7, "an int")] = 3
    b: Annotated[bool, Bool("a bool")] = True
    t: Annotated[str, Text("a text")] = "x"
    c: Annotated[Literal["p", "q"], Choice("a choice")] = "q"
    r: Annotated[float, DeckRadius("the deck")] = 1.5


def test_param_helpers_give_the_definitions():
    """Fields are ``Annotated[<type>, Float|Int|Bool|Text|Choice|DeckRadius(...)]``: each helper's metadata gives the
    definition the ground station and the CLI show (as the call-expression annotations did before)."""


    assert definitions(_Q) == [
        ParamDefinition(name="f", type="float", default=0.5, unit="m", min=-1.0, max=None, choices=[],
                        description="a float"),
        ParamDefinition(name="i", type="int", default=3, unit="", min=0, max=7, choices=[], description="an int"),
        ParamDefinition(name="b", type="bool", default=True, unit="", min=None, max=None, choices=[],
                        description="a bool"),
        ParamDefinition(name="t", type="str", default="x", unit="", min=None, max=None, choices=[],
                        description="a text"),
        ParamDefinition(name="c", type="str", default="q", unit="", min=None, max=None, choices=["p", "q"],
                        description="a choice"),
        ParamDefinition(name="r", type="float", default=1.5, unit="m", min=0.3, max=20.0, choices=[],
                        description="the deck"),
    ]
    with pytest.raises(ParamError, match="c"):
        load(_Q, {"c": "z"})


def test_every_params_class_declares_each_field_fully():
    """Every service's parameters: each field has a description, a default, and a definition of its Python type."""
    import typing

    from deckland.groundstation.params import GroundstationParams
    from deckland.groundstation.synthetic import SyntheticFsmParams
    from deckland.services.controller.params import ControllerParams
    from deckland.services.estimator.params import EstimatorParams
    from deckland.services.fsm.params import FsmParams
    from deckland.services.gateway.params import GatewayParams
    from deckland.services.recorder.params import RecorderParams
    from deckland.services.rtk_relay.params import RtkRelayParams
    from deckland.services.sim.params import SimParams

    from deckland.lockstep import LockstepParams

    kinds = {float: "float", int: "int", bool: "bool", str: "str"}
    for cls in (ControllerParams, EstimatorParams, FsmParams, GatewayParams, RecorderParams, RtkRelayParams,
                SimParams, GroundstationParams, SyntheticFsmParams, LockstepParams):
        hints = typing.get_type_hints(cls, include_extras=True)
        for d in definitions(cls):
            assert d.description, (cls.__name__, d.name)
            t = typing.get_args(hints[d.name])[0]
            if typing.get_origin(t) is typing.Literal:
                assert d.type == "str" and set(d.choices) == set(typing.get_args(t)), (cls.__name__, d.name)
                assert d.default in d.choices, (cls.__name__, d.name)
            else:
                assert d.type == kinds[t], (cls.__name__, d.name)
        load(cls)  # the defaults are valid


def test_keys_validate_segments():
    with pytest.raises(ValueError):
        keys.fsm_state("bad/id")
    assert keys.parse_alive(keys.alive("hexa1", "fsm")) == ("hexa1", "fsm")


def test_zenoh_settings_defaults_and_errors():
    import argparse

    s = settings_from(argparse.Namespace(), None)
    assert s.connect == ["tcp/127.0.0.1:7447"] and not s.multicast and s.mode == "peer"
    with pytest.raises(ValueError, match="endpoint"):
        ZenohSettings(connect=["127.0.0.1:7447"]).validate()


def test_alive_watch_gone_only_after_a_token_was_held():
    """The gateway's rule: never seen is not gone (it may start first); a held token that goes is, until it is back."""
    from deckland.shared.service import AliveWatch

    class S:
        def __init__(self, kind: str) -> None:
            self.key_expr, self.kind = keys.alive("hexa1", "controller"), f"SampleKind.{kind}"

    w = AliveWatch("hexa1", ("controller",))
    assert not w.gone("controller")
    w._on_sample(S("PUT"))
    assert not w.gone("controller")
    w._on_sample(S("DELETE"))
    assert w.gone("controller") and w.losses["controller"] == 1
    w._on_sample(S("PUT"))
    assert not w.gone("controller")


def test_alive_watch_across_the_link_counts_the_token_not_the_heartbeat():
    """The fsm (air) watches the platform's RTK relay (ground): a saturated radio link may hold its 1 Hz Health back
    for seconds, so its token alone counts; a peer on the same computer needs both."""
    from deckland.shared.service import AliveWatch

    peers = graph.watched("fsm", "hexa1")
    across = graph.watched_across_the_link("fsm", "hexa1")
    assert across == {"rtk-relay:platform"} and peers["rtk-relay:platform"] == ("platform", "rtk-relay")
    w = AliveWatch("", peers, heartbeat_timeout_s=2.5, token_only=across)

    class S:
        def __init__(self, scope: str, service: str) -> None:
            self.key_expr, self.kind = keys.alive(scope, service), "SampleKind.PUT"

    for scope, service in peers.values():
        w._on_sample(S(scope, service))
    later = time.time() + 10.0  # no Health heard from anyone for 10 s
    assert w.snapshot(later) == {n: n in across for n in peers}


def test_service_runtime_over_real_zenoh(zenoh_router, zsession):
    """Heartbeat, liveliness, a bad payload counted and survived, and a live parameter change echoed."""
    import threading

    from deckland.shared.messages import Health, ParamState, ParamUpdate, ParamUpdateResult
    from deckland.shared.service import Service, ServiceContext

    ctx = ServiceContext(name="probe", scope="hexa1", vehicle="hexa1",
                         zenoh=ZenohSettings(connect=[zenoh_router]))
    svc = Service(ctx, params=_P())
    got = svc.subscribe(graph.FSM_COMMAND, vehicle="hexa1")
    t = threading.Thread(target=svc.run, args=(None, 20.0), daemon=True)
    alive, health, results, states = [], [], [], []
    zsession.liveliness().declare_subscriber(keys.ALL_ALIVE, lambda s: alive.append(str(s.kind)), history=True)
    zsession.declare_subscriber(keys.health("hexa1", "probe"), lambda s: health.append(decode(s.payload.to_bytes(), Health)))
    zsession.declare_subscriber(keys.params_result("hexa1", "probe"), lambda s: results.append(decode(s.payload.to_bytes(), ParamUpdateResult)))
    zsession.declare_subscriber(keys.params("hexa1", "probe"), lambda s: states.append(decode(s.payload.to_bytes(), ParamState)))
    t.start()
    try:
        deadline = time.time() + 5
        while time.time() < deadline and not (alive and health):
            time.sleep(0.05)
        assert alive and health
        zsession.put(keys.fsm_command("hexa1"), b"not json")
        zsession.put(keys.fsm_command("hexa1"), encode(OperatorCommand(stamp_s=1, sample_time_s=1, id="a", command="land")))
        deadline = time.time() + 5
        while time.time() < deadline and got.get() is None:
            time.sleep(0.05)
        assert got.get().id == "a" and svc.counters["rejected"] == 1
        for i, v in enumerate((20.0, 3.5)):
            zsession.put(keys.params_set("hexa1", "probe"),
                         encode(ParamUpdate(stamp_s=1, sample_time_s=1, id=f"u{i}", values={"gain": v})))
        deadline = time.time() + 5
        # The result and the new state go out on topics of different priority: wait for both, not one.
        while time.time() < deadline and not (len(results) >= 2 and states and states[-1].values["gain"] == 3.5):
            time.sleep(0.05)
        assert [r.accepted for r in results] == [False, True]
        assert svc.params.gain == 3.5 and states[-1].values["gain"] == 3.5
        replies = list(zsession.get(keys.params("hexa1", "probe")))
        assert decode(replies[0].ok.payload.to_bytes(), ParamState).values["gain"] == 3.5
    finally:
        svc.stop()
        t.join(5)
    assert not t.is_alive()


def test_timebase_leap_seconds_and_round_trip():
    import calendar

    from deckland.shared.timebase import gpst_to_unix, leap_seconds_utc, unix_to_gpst

    assert leap_seconds_utc(calendar.timegm((2005, 4, 2, 0, 0, 0))) == 13.0  # the GEONET data's epoch
    assert leap_seconds_utc(calendar.timegm((2018, 10, 9, 0, 0, 0))) == 18.0
    assert leap_seconds_utc(calendar.timegm((1979, 1, 1, 0, 0, 0))) == 0.0
    for u in (calendar.timegm((2005, 4, 2, 0, 0, 30)), calendar.timegm((2018, 10, 9, 12, 43, 55)) + 0.25,
              1797000000.125):
        week, tow = unix_to_gpst(u)
        assert abs(gpst_to_unix(week, tow) - u) < 1e-6
    # RTKLIB's 2018 example: week 2022, TOW 218635 GPST = 12:43:37 UTC
    assert gpst_to_unix(2022, 218635.0) == calendar.timegm((2018, 10, 9, 12, 43, 37))
