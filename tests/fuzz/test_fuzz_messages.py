"""Issue 8, bus payloads: ``messages.decode`` on random and mutated payloads: a message or a msgspec error.

That is the Bus's contract with its subscribers: it catches exactly msgspec.ValidationError and
msgspec.DecodeError (and UnicodeDecodeError) and counts them; anything else would escape the
Zenoh callback uncounted. Every topic type of the table is covered.
"""

from __future__ import annotations

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.kernel import messages as m
from tests.fuzz.guard import no_hang
from tests.fuzz.malformed import REFUSED_KINDS, refused_payloads, struct_types, valid_dict
from tests.fuzz.mutate import json_values, mutated_bytes, mutated_documents
from tests.tiers import examples

TYPES = struct_types()
REFUSALS = (msgspec.ValidationError, msgspec.DecodeError)
SETTINGS = settings(max_examples=examples(200), deadline=None)


def _decode_or_refuse(payload: bytes, msg_type: type) -> object | None:
    """The decoded message, or None when refused with a msgspec error (anything else fails the test)."""
    with no_hang(5.0, f"decoding {len(payload)} bytes as {msg_type.__name__}"):
        try:
            msg = m.decode(payload, msg_type)
        except REFUSALS:
            return None
    assert isinstance(msg, msg_type)
    assert msg.header.version == m.SCHEMA_VERSION
    # what decodes must encode again and decode to the same message (the recorder and replay rely on it)
    assert m.decode(m.encode(msg), msg_type) == msg
    return msg


@pytest.mark.parametrize("msg_type", TYPES, ids=lambda t: t.__name__)
def test_every_malformed_kind_is_refused(msg_type):
    """The catalogue the process test sends: each kind must be refused on a key of every type."""
    payloads = refused_payloads(msg_type)
    assert set(payloads) == set(REFUSED_KINDS) and len(payloads) >= 30
    accepted = [kind for kind, payload in payloads.items()
                if _decode_or_refuse(payload, msg_type) is not None]
    assert accepted == []


@pytest.mark.parametrize("msg_type", TYPES, ids=lambda t: t.__name__)
def test_the_valid_example_decodes(msg_type):
    """The mutations start from a valid payload: it must be accepted, or they would prove nothing."""
    assert _decode_or_refuse(msgspec.json.encode(valid_dict(msg_type)), msg_type) is not None


@SETTINGS
@given(msg_type=st.sampled_from(TYPES), payload=st.binary(max_size=1024))
def test_random_bytes(msg_type, payload):
    _decode_or_refuse(payload, msg_type)


@SETTINGS
@given(msg_type=st.sampled_from(TYPES), doc=json_values)
def test_random_json(msg_type, doc):
    _decode_or_refuse(msgspec.json.encode(doc), msg_type)


@SETTINGS
@given(data=st.data(), msg_type=st.sampled_from(TYPES))
def test_mutated_valid_payload_bytes(data, msg_type):
    payload = data.draw(mutated_bytes(msgspec.json.encode(valid_dict(msg_type))))
    _decode_or_refuse(payload, msg_type)


@SETTINGS
@given(data=st.data(), msg_type=st.sampled_from(TYPES))
def test_mutated_valid_documents(data, msg_type):
    doc = data.draw(mutated_documents(valid_dict(msg_type)))
    _decode_or_refuse(msgspec.json.encode(doc), msg_type)


@SETTINGS
@given(msg_type=st.sampled_from(TYPES), depth=st.integers(500, 20_000),
       where=st.sampled_from(["top", "field"]))
def test_deep_nesting_is_refused_not_a_recursion_error(msg_type, depth, where):
    """Regression: nesting inside an unknown field raised RecursionError, which the Bus did not count."""
    nested = b'{"a":' * depth + b"1" + b"}" * depth
    valid = msgspec.json.encode(valid_dict(msg_type))
    payload = nested if where == "top" else valid[:-1] + b',"x":' + nested + b"}"
    msg = _decode_or_refuse(payload, msg_type)
    if depth > 5000:  # far beyond any real message
        assert msg is None
