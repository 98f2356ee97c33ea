"""The emulated boards' framing agrees with stretch_body's own CobbsFraming, byte for byte, both ways."""

from __future__ import annotations

import array

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from stretch_body.cobbs_framing import CobbsFraming

from tests.robot_bridge import firmware_framing as framing
from tests.tiers import examples

# zero bytes, and runs around COBS's 254-byte block limit, are where encoders go wrong
payloads = st.one_of(
    st.binary(max_size=600),
    st.lists(st.sampled_from([0, 1, 0xFF]), max_size=600).map(bytes),
    st.integers(250, 260).flatmap(lambda n: st.tuples(st.just(b"\x07" * n), st.binary(max_size=4)))
    .map(lambda parts: parts[0] + parts[1]),
)


@settings(max_examples=examples(300))
@given(payloads)
def test_a_packet_framed_here_is_what_stretch_body_frames_and_decodes(payload):
    theirs = bytes(CobbsFraming().encode_data(array.array("B", payload)))
    assert framing.frame(payload) == theirs
    ok, nr, decoded = CobbsFraming().decode_data(array.array("B", theirs[:-1]))
    assert ok and bytes(decoded[:nr]) == payload
    assert framing.unframe(theirs[:-1]) == payload


def test_the_crc_is_modbus():
    # the CRC-16/MODBUS check value of the standard "123456789" test vector
    assert framing.crc16_modbus(b"123456789") == 0x4B37


@pytest.mark.parametrize("flip", [0, 3, -1])
def test_a_corrupted_packet_is_refused(flip):
    wire = bytearray(framing.frame(b"\x01\x02\x00\x03 status")[:-1])
    wire[flip] ^= 0x10
    with pytest.raises(ValueError):
        framing.unframe(bytes(wire))
