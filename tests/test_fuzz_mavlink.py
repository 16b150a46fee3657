"""Property-based fuzz of the gateway's MAVLink input (hypothesis): random bytes, frames from other systems and
mutated frames from the autopilot go through MavlinkLink.feed (parser, signature and identity checks) and then
decode_event and GatewayCore.step, exactly as on the link thread and the loop thread. Nothing may raise; nothing from
another system id reaches the core; with signing on, nothing unsigned does. CI runs the example counts below;
bench/fuzz_wire.py runs larger wire campaigns."""

from __future__ import annotations

import logging
import time

from deckland.services.gateway.core import GatewayCore, Inputs
from deckland.services.gateway.link import MavlinkLink, signing_timestamp
from deckland.services.gateway.mavcodec import decode_event
from deckland.services.gateway.params import GatewayParams
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

EXAMPLES = 300  # per property in CI


def _frames(sysid: int, compid: int, key: bytes | None = None) -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = signing_timestamp(time.time())  # fresh: older ones are refused as replays
    msgs = [mavlink2.MAVLink_heartbeat_message(2, 3, 217, 4, 4, 3),
            mavlink2.MAVLink_command_ack_message(22, 0, 0, 0, 1, 191),
            mavlink2.MAVLink_statustext_message(4, b"Arm: Need Position Estimate"),
            mavlink2.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
            mavlink2.MAVLink_extended_sys_state_message(0, 2),
            mavlink2.MAVLink_param_value_message(b"GUID_TIMEOUT", 1.0, 9, 80, 12)]
    return [bytes(m.pack(mav)) for m in msgs]


GOOD = _frames(1, 1)
FOREIGN = _frames(7, 1) + _frames(1, 2)
KEY = bytes(range(32))


def _mutate(frame: bytes, data: st.DataObject) -> bytes:
    b = bytearray(frame)
    if not b:
        return frame
    for _ in range(data.draw(st.integers(0, 4))):
        i = data.draw(st.integers(0, len(b) - 1))
        b[i] = data.draw(st.integers(0, 255))
    return bytes(b)


def _run(chunks: list[bytes], signing_key: bytes | None = None) -> tuple[list, MavlinkLink, GatewayCore]:
    got: list = []
    link = MavlinkLink("tcp:127.0.0.1:1", on_message=lambda m, t: got.append(m), signing_key=signing_key,
                       log=logging.getLogger("fuzz"))
    parser = link._new_parser()
    core = GatewayCore(GatewayParams())
    now = 1000.0
    for c in chunks:
        parser = link.feed(parser, c, now)
        events = [e for e in (decode_event(m) for m in got) if e is not None]
        got_ids = {(m.get_srcSystem(), m.get_srcComponent()) for m in got}
        assert got_ids <= {(1, 1)}, got_ids
        core.step(Inputs(events=events), now)
        got.clear()
        now += 0.02
    return got, link, core


chunk = st.one_of(
    st.binary(max_size=300),
    st.sampled_from(GOOD + FOREIGN),
    st.builds(lambda f, junk: f + junk, st.sampled_from(GOOD), st.binary(max_size=40)),
)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(chunk, max_size=12), st.data())
def test_random_and_foreign_frames_never_raise_and_never_reach_the_core_as_another_system(chunks, data):
    mutated = [_mutate(c, data) if data.draw(st.booleans()) else c for c in chunks]
    _run(mutated)


@settings(max_examples=EXAMPLES // 3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(GOOD + FOREIGN), min_size=1, max_size=8))
def test_with_signing_unsigned_frames_are_rejected_even_from_the_autopilot_id(frames):
    accepted: list = []
    link = MavlinkLink("tcp:127.0.0.1:1", on_message=lambda m, t: accepted.append(m), signing_key=KEY,
                       log=logging.getLogger("fuzz"))
    parser = link._new_parser()
    for f in frames:
        parser = link.feed(parser, f, 1000.0)
    assert accepted == []
    assert link.counters["rx_unsigned_rejected"] + link.counters["rx_other_system"] >= 1


def test_signed_autopilot_frames_pass():
    accepted: list = []
    link = MavlinkLink("tcp:127.0.0.1:1", on_message=lambda m, t: accepted.append(m), signing_key=KEY,
                       log=logging.getLogger("fuzz"))
    parser = link._new_parser()
    signed = _frames(1, 1, KEY)  # made now: the link refuses timestamps older than a minute as replays
    for f in signed:
        parser = link.feed(parser, f, 1000.0)
    assert len(accepted) == len(signed)
