"""Property-based fuzz tests (hypothesis) of the wire's untrusted inputs: the rtk-relay parsers, per format, and the
codec, per schema. Bounded for CI: 200 examples per relay format (4 x 200), 100 mutated and 50 in-range payloads
per schema (15 x 150): 3,050 examples, about 15-20 s. bench/fuzz_wire.py runs the same targets at 50,000 lines per format and 20,000 payloads per schema and counts.

Properties: a mutated line beside two good ones never raises out of ``feed``, never costs a good line, and every
solution published decodes at its subscribers; a mutated payload decodes to an in-range message or raises
DecodeError, nothing else; every in-range payload built from a schema's own bounds decodes."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wirefuzz import SCHEMAS, codec_target, codec_valid_target, relay_target

RELAY_EXAMPLES = 200
CODEC_EXAMPLES = 100
CODEC_VALID_EXAMPLES = 50

_settings = dict(deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("fmt", ["llh", "xyz", "enu", "nmea"])
def test_relay_mutated_lines(fmt):
    @settings(max_examples=RELAY_EXAMPLES, **_settings)
    @given(st.randoms(use_true_random=False))
    def run(rnd):
        assert relay_target(fmt, rnd) in ("accepted", "rejected")

    run()


@pytest.mark.parametrize("cls", SCHEMAS, ids=lambda c: c.__name__)
def test_codec_mutated_payloads(cls):
    @settings(max_examples=CODEC_EXAMPLES, **_settings)
    @given(st.randoms(use_true_random=False))
    def run(rnd):
        assert codec_target(cls, rnd) in ("accepted", "rejected")

    run()


@pytest.mark.parametrize("cls", SCHEMAS, ids=lambda c: c.__name__)
def test_codec_in_range_payloads_decode(cls):
    @settings(max_examples=CODEC_VALID_EXAMPLES, **_settings)
    @given(st.randoms(use_true_random=False))
    def run(rnd):
        assert codec_valid_target(cls, rnd) == "accepted"

    run()
