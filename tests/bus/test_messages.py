"""Every message type round-trips through its wire form and validates against the schema we record."""

from __future__ import annotations

import jsonschema
import msgspec
import pytest

from services.kernel import messages as m
from tests.bus.examples import example

TOPIC_IDS = [t.key for t in m.TOPICS]


@pytest.mark.parametrize("topic", m.TOPICS, ids=TOPIC_IDS)
def test_round_trip_is_identity(topic: m.Topic) -> None:
    msg = example(topic.type)
    msg.header = m.Header(sender="svc", seq=3, stamp_ns=123)
    assert m.decode(m.encode(msg), topic.type) == msg


@pytest.mark.parametrize("topic", m.TOPICS, ids=TOPIC_IDS)
def test_wire_form_validates_against_recorded_schema(topic: m.Topic) -> None:
    msg = example(topic.type)
    schema = m.json_schema(topic.type)
    assert schema["$defs"], "schema must describe the message"
    jsonschema.validate(msgspec.json.decode(m.encode(msg)), schema)


@pytest.mark.parametrize("topic", m.TOPICS, ids=TOPIC_IDS)
def test_missing_required_field_is_refused_with_its_name(topic: m.Topic) -> None:
    required = [f.encode_name for f in msgspec.inspect.type_info(topic.type).fields if f.required]
    assert required, f"{topic.type.__name__} should require its payload fields"
    wire = m.to_builtins(example(topic.type))
    del wire[required[0]]
    with pytest.raises(msgspec.ValidationError, match=required[0]):
        m.decode(msgspec.json.encode(wire), topic.type)


def test_every_message_type_is_on_exactly_one_topic() -> None:
    types = [t.type for t in m.TOPICS]
    assert len(types) == len(set(types))
    assert all(t.key.startswith("tamp/") for t in m.TOPICS)


def test_other_schema_version_is_refused() -> None:
    msg = m.RobotFeedback(command_id="c", status="accepted")
    msg.header = m.Header(sender="s", seq=0, stamp_ns=0, version=m.SCHEMA_VERSION + 1)
    with pytest.raises(msgspec.ValidationError, match="schema version"):
        m.decode(m.encode(msg), m.RobotFeedback)


@pytest.mark.parametrize(("path", "value"), [
    (("header", "seq"), -1), (("header", "stamp_ns"), -5), (("header", "stamp_ns"), 2**63),
    (("sim_time_ns",), 10**30), (("sim_time_ns",), -1)])
def test_counters_and_stamps_outside_int64_are_refused_where_they_are(path: tuple[str, ...], value: int) -> None:
    """One bad clock message must not push every follower's clock to the year 10^13."""
    wire = m.to_builtins(example(m.SimClock))
    target = wire
    for part in path[:-1]:
        target = target[part]
    target[path[-1]] = value
    with pytest.raises(msgspec.ValidationError, match=r"\$\." + r"\.".join(path)):
        m.decode(msgspec.json.encode(wire), m.SimClock)


@pytest.mark.parametrize(("key", "expected"), [
    ("tamp/robot/state", m.ROBOT_STATE),
    ("tamp/log/planner", m.LOG),
    ("tamp/drops/mocap", m.DROPS),
    ("tamp/log/a/b", None),
    ("tamp/log/", None),
    ("tamp/unknown", None),
    ("other/robot/state", None),
])
def test_topic_for_key(key: str, expected: m.Topic | None) -> None:
    assert m.topic_for_key(key) == expected
