"""Issue 8, MCAP logs given to replay: damaged or random files give a clear error or the readable part.

In process: ``read_messages`` on truncated, bit-flipped, spliced and random files yields
messages or raises LogError (one line), and ``verify_messages`` on whatever was readable
returns a report; hand-made logs with malformed message data (what a recorder of another
build, or a person, could write) are read and verified without an exception. As processes:
``tamp replay LOG --rate 0`` and ``tamp replay LOG --verify`` on a few damaged files exit 0
or 2 (1 only for verify differences), print no traceback, and one line when nothing is readable.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

from services.bus.session import attachment_for
from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.kernel.step import Step
from services.motion.motion_planner import plan_motion
from services.recorder.episode_writer import EpisodeWriter
from services.recorder.logfile import LogError, read_messages
from services.replay.verify import verify_messages
from tests.fuzz.guard import no_hang
from tests.fuzz.mutate import mutated_bytes
from tests.motion.worlds import initial_world
from tests.netutil import router_in_thread
from tests.tiers import examples

REPO = Path(__file__).resolve().parents[2]
SETTINGS = settings(max_examples=examples(100), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
MS = 1_000_000


def _episode_log() -> tuple[bytes, int]:
    """A small real log (clock, robot state, a motion request and its reply) in several chunks."""
    scene = load_scene(REPO / "scenes" / "soup_demo1.json")
    request = m.MotionRequest(request_id="r1", step=Step.parse("gofromto idle loc1 ladle loc1"),
                              mode="simulate", seed=0,
                              world=initial_world(scene))
    request.header = m.Header(sender="planner", seq=0, stamp_ns=5 * MS)
    reply = plan_motion(request)
    reply.header = m.Header(sender="motion", seq=0, stamp_ns=6 * MS)
    samples: list[tuple[str, m.Message]] = []
    for i in range(12):
        clock = m.SimClock(sim_time_ns=i * 20 * MS, speed=0.0)
        clock.header = m.Header(sender="bridge", seq=i, stamp_ns=i * 20 * MS)
        state = m.RobotState(base=m.BaseState(0.5, 0.5, 0.0), arm=m.ArmState())
        state.header = m.Header(sender="bridge", seq=i, stamp_ns=i * 20 * MS)
        samples += [(m.SIM_CLOCK.key, clock), (m.ROBOT_STATE.key, state)]
        if i == 3:
            samples += [(m.MOTION_REQUEST.key, request), (m.MOTION_REPLY.key, reply)]
    out = io.BytesIO()
    writer = EpisodeWriter(out, scene_name="fuzz", chunk_size=2048, started_utc="2026-01-01T00:00:00Z")
    for n, (key, msg) in enumerate(samples):
        assert writer.add_sample(key, m.encode(msg), attachment_for(msg.header), 10**18 + n) == "written"
        if n % 6 == 5:
            writer.flush()
    writer.finish()
    return out.getvalue(), len(samples)


LOG, LOG_MESSAGES = _episode_log()


def _read_and_verify(path: Path) -> list | None:
    """Messages read (then verified) from ``path``, or None after a one-line LogError."""
    with no_hang(20.0, f"reading {path.name}"):
        try:
            messages = list(read_messages(path))
        except LogError as exc:
            assert str(exc) and "\n" not in str(exc), repr(str(exc))
            return None
        report = verify_messages(messages)
    assert report.compared + report.skipped + report.undecodable <= len(messages)
    return messages


def test_the_valid_log_reads_and_verifies(tmp_path):
    """The mutations start from a good log: all of it is read and its motion reply is reproduced."""
    path = tmp_path / "good.mcap"
    path.write_bytes(LOG)
    messages = list(read_messages(path))
    assert len(messages) == LOG_MESSAGES
    report = verify_messages(messages)
    assert report.compared == 1 and report.passed, report.summary_line()


@SETTINGS
@given(data=st.data())
def test_damaged_logs(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("log") / "damaged.mcap"
    path.write_bytes(data.draw(mutated_bytes(LOG)))
    messages = _read_and_verify(path)
    if messages is not None:
        assert len(messages) <= LOG_MESSAGES + 1  # a flip can at most split a record, never invent many


@SETTINGS
@given(raw=st.binary(max_size=4096), magic=st.booleans())
def test_random_files(tmp_path_factory, raw, magic):
    path = tmp_path_factory.mktemp("log") / "random.mcap"
    path.write_bytes((LOG[:8] if magic else b"") + raw)
    _read_and_verify(path)


def _handmade_log(path: Path, schema_id: str, payloads: list[tuple[str, bytes]]) -> None:
    """An MCAP file as another writer could make it: any schema $id, any message bytes."""
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="fuzz")
        channels: dict[str, int] = {}
        for key, _ in payloads:
            if key not in channels:
                data = b"[" * 50_000 + b"]" * 50_000 if schema_id == "deep" else json.dumps({"$id": schema_id})
                schema = writer.register_schema(name="tamp.X", encoding="jsonschema",
                                                data=data if isinstance(data, bytes) else data.encode())
                channels[key] = writer.register_channel(topic=key, message_encoding="json", schema_id=schema,
                                                        metadata={"sender": "someone"})
        for seq, (key, data) in enumerate(payloads):
            writer.add_message(channel_id=channels[key], log_time=seq, data=data, publish_time=seq, sequence=seq)
        writer.finish()


DEEP = b'{"header":{"version":1,"x":' + b"[" * 50_000 + b"]" * 50_000 + b"}}"
ODD_PAYLOADS = [
    (m.MOTION_REPLY.key, b"not json"),
    (m.MOTION_REPLY.key, DEEP),
    (m.PLAN.key, b'{"header":{"sender":"p","seq":0,"stamp_ns":0},"episode_id":"e"}'),
    (m.ROBOT_COMMAND.key, b"\xff\xfe"),
    (m.SIM_CLOCK.key, b'{"sim_time_ns": 1e400}'),
    ("tamp/not/a/topic", b"{}"),
]


@pytest.mark.parametrize("schema_id", [f"tamp.X/v{m.SCHEMA_VERSION}", "tamp.X/v\u00b2", "no version", "deep",
                                       "tamp.X/v99", f"tamp.X/v{m.SCHEMA_VERSION - 1}"])
def test_handmade_logs_with_malformed_messages(tmp_path, schema_id):
    """Regression: a 'v²' schema id crashed int(); deep nesting (schema or message) raised RecursionError."""
    path = tmp_path / "handmade.mcap"
    _handmade_log(path, schema_id, ODD_PAYLOADS)
    messages = _read_and_verify(path)
    if schema_id.endswith(("/v99", f"/v{m.SCHEMA_VERSION - 1}")):
        assert messages is None  # another schema version is refused with one line
    else:
        assert messages is not None and len(messages) == len(ODD_PAYLOADS)
        assert verify_messages(messages).undecodable >= 4


# -- as processes ------------------------------------------------------------------------------


def _damaged_files(tmp_path: Path) -> dict[str, Path]:
    rng = __import__("numpy").random.default_rng(8)
    flipped = bytearray(LOG)
    for i in rng.integers(len(LOG) // 4, len(LOG), 6):
        flipped[i] ^= 0x10
    contents = {
        "truncated.mcap": LOG[: len(LOG) * 2 // 3],
        "bit_flipped.mcap": bytes(flipped),
        "random.mcap": rng.bytes(2000),
        "empty.mcap": b"",
        "magic_then_garbage.mcap": LOG[:8] + rng.bytes(500),
    }
    out = {}
    for name, data in contents.items():
        out[name] = tmp_path / name
        out[name].write_bytes(data)
    return out


@pytest.mark.integration
def test_tamp_replay_on_damaged_logs(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    unreadable = {"random.mcap", "empty.mcap"}
    with router_in_thread() as endpoint:
        for name, path in _damaged_files(tmp_path).items():
            modes = [["--rate", "0", "--wait-subscribers", "0", "-q", "-e", endpoint]]
            if name in ("truncated.mcap", "bit_flipped.mcap", "random.mcap"):
                modes.append(["--verify"])
            for mode in modes:
                proc = subprocess.run([sys.executable, "-m", "services.cli", "replay", str(path), *mode],
                                      cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
                what = (name, mode[0], proc.returncode, proc.stderr, proc.stdout[-500:])
                assert "Traceback" not in proc.stderr, what
                assert proc.returncode in ((0, 1, 2) if mode == ["--verify"] else (0, 2)), what
                lines = proc.stderr.strip().splitlines()
                assert all(line.startswith("tamp replay") for line in lines), what
                if name in unreadable:
                    assert proc.returncode == 2 and len(lines) == 1, what


def test_damaged_files_are_really_damaged(tmp_path):
    """The process cases above mean something only if each file is not simply the good log."""
    for name, path in _damaged_files(tmp_path).items():
        data = path.read_bytes()
        assert data != LOG, name
        msgspec.json.encode(name)  # names stay printable


attachments = st.one_of(
    st.none(), st.binary(max_size=40),
    st.builds(lambda s, q, t: f"{s}\x1f{q}\x1f{t}".encode(), st.text(max_size=8),
              st.integers(-(2**40), 2**70), st.integers(-(2**70), 2**70)))
keys = st.sampled_from([t.key for t in m.TOPICS if "*" not in t.key] + ["tamp/log/x", "tamp/nope", "other"])


@settings(SETTINGS, max_examples=examples(60))
@given(samples=st.lists(st.tuples(keys, st.one_of(st.binary(max_size=200), st.just(m.encode(m.SimClock(
    sim_time_ns=1, speed=1.0)))), attachments), min_size=1, max_size=20))
def test_the_recorder_writes_or_counts_every_sample(tmp_path_factory, samples):
    """Regression: a negative or huge seq/stamp in an attachment raised struct.error inside mcap."""
    out = io.BytesIO()
    writer = EpisodeWriter(out, scene_name="fuzz", started_utc="2026-01-01T00:00:00Z")
    outcomes = [writer.add_sample(key, payload, attachment, 10**18) for key, payload, attachment in samples]
    writer.finish()
    assert set(outcomes) <= {"written", "malformed", "unknown_key", "no_attachment"}
    path = tmp_path_factory.mktemp("rec") / "rec.mcap"
    path.write_bytes(out.getvalue())
    assert len(list(read_messages(path))) == outcomes.count("written")
