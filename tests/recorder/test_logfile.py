"""Reading logs: truncated files, files that are not logs, and logs of another schema version."""

from __future__ import annotations

import json

import pytest
from mcap.writer import Writer

from services.kernel import messages as m
from services.recorder.logfile import LogError, SchemaVersionError, TruncatedLogError, read_messages


def _log_with(path, *, schema_version: int, header_version: int, n: int = 3) -> None:
    schema = m.json_schema(m.LogRecord)
    schema["$id"] = f"tamp.LogRecord/v{schema_version}"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("tamp.LogRecord", "jsonschema", json.dumps(schema).encode())
        cid = w.register_channel("tamp/log/a", "json", sid, {"sender": "a"})
        for i in range(n):
            msg = m.LogRecord(level="info", text=str(i))
            msg.header = m.Header("a", i, i, version=header_version)
            w.add_message(cid, i, m.encode(msg), i, i)
        w.finish()


def test_complete_log_reads_strictly(tmp_path):
    path = tmp_path / "ok.mcap"
    _log_with(path, schema_version=m.SCHEMA_VERSION, header_version=m.SCHEMA_VERSION)
    assert [x.seq for x in read_messages(path, tolerant=False)] == [0, 1, 2]


def test_truncated_log_strict_raises_tolerant_returns_prefix(tmp_path):
    path = tmp_path / "ok.mcap"
    _log_with(path, schema_version=m.SCHEMA_VERSION, header_version=m.SCHEMA_VERSION)
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) - 40])  # inside the summary: every message is still there
    assert [x.seq for x in read_messages(cut)] == [0, 1, 2]
    with pytest.raises(TruncatedLogError, match="ends early"):
        list(read_messages(cut, tolerant=False))


@pytest.mark.parametrize(("content", "problem"), [
    (None, "no such file"), (b"", "empty file"), (b"hello world, not mcap", "not an MCAP file")])
def test_bad_files_give_one_clear_error(tmp_path, content, problem):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(LogError, match=problem) as err:
        read_messages(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(("schema_version", "header_version", "what"), [
    (m.SCHEMA_VERSION + 1, m.SCHEMA_VERSION, "schema tamp.LogRecord v"),
    (m.SCHEMA_VERSION, m.SCHEMA_VERSION + 1, "header.version"),
])
def test_other_schema_version_is_refused(tmp_path, schema_version, header_version, what):
    path = tmp_path / "old.mcap"
    _log_with(path, schema_version=schema_version, header_version=header_version)
    with pytest.raises(SchemaVersionError, match=what):
        list(read_messages(path))
    assert len(list(read_messages(path, check_version=False))) == 3
