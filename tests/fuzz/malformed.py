"""A catalogue of malformed bus payloads, built for any message type from a valid example of it.

Two lists: :func:`refused_payloads` are payloads the Bus must refuse (count and drop) on a key
of that type, :func:`accepted_oddities` are odd payloads the current schema lets through
(documented here so the tests can check they are *not* counted, and so the report can say
which ones the Bus might refuse in future).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import msgspec

from services.kernel import messages as m
from tests.bus.examples import example

VALID_HEADER = {"sender": "fuzzer", "seq": 0, "stamp_ns": 0, "version": m.SCHEMA_VERSION}


def valid_dict(msg_type: type) -> dict[str, Any]:
    """A populated, valid message of ``msg_type`` as a JSON-ready dict (header valid, stamp 0)."""
    msg = example(msg_type)
    msg.header = m.Header(sender="fuzzer", seq=0, stamp_ns=0)
    return m.to_builtins(msg)


def _json(doc: Any) -> bytes:
    return msgspec.json.encode(doc)


def _with(doc: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    """A deep copy of ``doc`` with ``doc[path...] = value``."""
    out = msgspec.json.decode(msgspec.json.encode(doc))
    target = out
    for name in path[:-1]:
        target = target[name]
    target[path[-1]] = value
    return out


def _without(doc: dict[str, Any], name: str) -> dict[str, Any]:
    out = dict(doc)
    del out[name]
    return out


def _first_required_field(msg_type: type) -> str:
    """The first field (after the header) that has no default: leaving it out must be refused."""
    info = msgspec.inspect.type_info(msg_type)
    for f in info.fields:
        if f.name != "header" and f.required:
            return f.name
    raise ValueError(f"{msg_type.__name__} has no required field")


def _deep(depth: int) -> bytes:
    return b'{"a":' * depth + b"1" + b"}" * depth


def _replace_value(raw: bytes, field: str, token: bytes) -> bytes:
    """Put a raw (possibly invalid) JSON token as the value of the header field ``field``."""
    marker = f'"{field}":'.encode()
    start = raw.index(marker) + len(marker)
    end = start
    while raw[end:end + 1] not in (b",", b"}"):
        end += 1
    return raw[:start] + token + raw[end:]


PayloadBuilder = Callable[[type], bytes]


def _refused_builders() -> dict[str, PayloadBuilder]:
    def v(t: type) -> bytes:
        return _json(valid_dict(t))

    def wrong_type(t: type) -> bytes:
        other: m.Message = (m.DropReport(dropped={}, total=0) if t is m.LogRecord
                            else m.LogRecord(level="info", text="a log line, not this message"))
        other.header = m.Header(sender="fuzzer", seq=0, stamp_ns=0)
        return m.encode(other)

    return {
        "empty": lambda t: b"",
        "whitespace_only": lambda t: b" \n\t ",
        "not_json": lambda t: b"definitely not json",
        "truncated_half": lambda t: v(t)[: len(v(t)) // 2],
        "truncated_last_byte": lambda t: v(t)[:-1],
        "non_utf8": lambda t: b"\xff\xfe\xfd\x80garbage",
        "non_utf8_in_string": lambda t: v(t).replace(b'"fuzzer"', b'"fu\xff\xfezzer"', 1),
        "nul_bytes": lambda t: b"\x00" * 64,
        "json_null": lambda t: b"null",
        "json_array": lambda t: b"[]",
        "json_number": lambda t: b"42",
        "json_string": lambda t: _json(t.__name__),
        "empty_object": lambda t: b"{}",
        "header_not_object": lambda t: _json(_with(valid_dict(t), ("header",), "header")),
        "header_missing_fields": lambda t: _json(_with(valid_dict(t), ("header",), {})),
        "schema_version_newer": lambda t: _json(_with(valid_dict(t), ("header", "version"),
                                                      m.SCHEMA_VERSION + 1)),
        "schema_version_zero": lambda t: _json(_with(valid_dict(t), ("header", "version"), 0)),
        "seq_as_string": lambda t: _json(_with(valid_dict(t), ("header", "seq"), "0")),
        "seq_as_bool": lambda t: _json(_with(valid_dict(t), ("header", "seq"), True)),
        "stamp_as_float": lambda t: _json(_with(valid_dict(t), ("header", "stamp_ns"), 1.5)),
        "stamp_float_overflow": lambda t: _replace_value(v(t), "stamp_ns", b"1e400"),
        "stamp_nan_token": lambda t: _replace_value(v(t), "stamp_ns", b"NaN"),
        "stamp_infinity_token": lambda t: _replace_value(v(t), "stamp_ns", b"-Infinity"),
        "required_field_missing": lambda t: _json(_without(valid_dict(t), _first_required_field(t))),
        "required_field_null": lambda t: _json(_with(valid_dict(t), (_first_required_field(t),), None)),
        "field_wrong_type": lambda t: _json(_with(valid_dict(t), (_first_required_field(t),), [True, None])),
        "deep_nesting": lambda t: b"[" * 100_000 + b"]" * 100_000,
        "deep_nesting_in_header": lambda t: v(t).replace(b'"header":', b'"header":' + _deep(3000)[:-1] + b",",
                                                         1),
        "valid_message_of_wrong_type": wrong_type,
        "trailing_garbage": lambda t: v(t) + b" and then some",
        "two_messages_concatenated": lambda t: v(t) + v(t),
        "utf8_bom_prefix": lambda t: b"\xef\xbb\xbf" + v(t),
        "single_quoted": lambda t: v(t).replace(b'"', b"'"),
        "json_comment": lambda t: b"// a comment\n" + v(t),
        "big_garbage_256k": lambda t: b"{" + b"\x01\x02\x03\x04" * 65_536,
    }


REFUSED_KINDS: tuple[str, ...] = tuple(_refused_builders())


def refused_payloads(msg_type: type) -> dict[str, bytes]:
    """Every kind of payload the Bus must refuse on a key of ``msg_type``, by kind name."""
    return {name: build(msg_type) for name, build in _refused_builders().items()}


def accepted_oddities(msg_type: type) -> dict[str, bytes]:
    """Odd payloads the schema currently accepts (msgspec defaults, unbounded ints, unknown fields)."""
    doc = valid_dict(msg_type)
    return {
        "missing_header": _json(_without(doc, "header")),
        "unknown_extra_field": _json({**doc, "no_such_field": [1, 2, 3]}),
        "negative_seq": _json(_with(doc, ("header", "seq"), -1)),
        "int_beyond_64_bits": _json(_with(doc, ("header", "stamp_ns"), 10**30)),
        "duplicate_key": _json(doc)[:-1] + b',"header":' + _json(VALID_HEADER) + b"}",
    }


def struct_types() -> list[type]:
    """Every message type of the topic table, sorted by name."""
    return sorted({t.type for t in m.TOPICS}, key=lambda t: t.__name__)
