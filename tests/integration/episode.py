"""Run `tamp up` as a user would (a subprocess) and read back what its log holds."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from services.bus import messages as m
from services.recorder.logfile import read_messages
from tests.netutil import free_port

REPO = Path(__file__).resolve().parents[2]
EPISODE_TIMEOUT_S = 240


@dataclass
class Episode:
    """A finished `tamp up` run: exit code, printed lines, and its decoded log."""

    code: int
    out: str
    log: Path
    by_topic: dict[str, list[Any]] = field(default_factory=lambda: defaultdict(list))
    stamps: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    keys: set[tuple[str, str, int]] = field(default_factory=set)

    def of(self, topic: m.Topic) -> list[Any]:
        return self.by_topic.get(topic.key, [])

    def metadata(self) -> dict[str, dict[str, str]]:
        with open(self.log, "rb") as f:
            return {rec.name: dict(rec.metadata) for rec in make_reader(f).iter_metadata()}

    def channels(self) -> list[tuple[str, str, bytes]]:
        """(topic, schema name, schema data) of every channel."""
        with open(self.log, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None, "the log has no summary: it was not finished cleanly"
        return [(ch.topic, summary.schemas[ch.schema_id].name, summary.schemas[ch.schema_id].data)
                for ch in summary.channels.values()]


def run_up(scene: str, log: Path, *extra: str, port: int | None = None) -> Episode:
    """`tamp up scenes/<scene>.json --speed 0 --log LOG ...`, then the log decoded by topic."""
    port = port or free_port()
    argv = [sys.executable, "-m", "services.cli", "up", str(REPO / "scenes" / f"{scene}.json"), "--speed", "0",
            "--log", str(log), "--listen", f"tcp/127.0.0.1:{port}", *extra]
    proc = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=EPISODE_TIMEOUT_S)
    return read_episode(proc.returncode, proc.stdout + proc.stderr, log)


def read_episode(code: int, out: str, log: Path) -> Episode:
    """An Episode with its log decoded by topic (JSON messages typed, protobuf ones as bytes)."""
    episode = Episode(code, out, log)
    if log.exists():
        for msg in read_messages(log):
            episode.keys.add((msg.topic, msg.sender, msg.seq))
            topic = m.topic_for_key(msg.topic)
            decoded = m.decode(msg.data, topic.type) if topic and msg.message_encoding == "json" else msg.data
            episode.by_topic[msg.topic].append(decoded)
            episode.stamps[msg.topic].append(msg.publish_time_ns)
    return episode


def rate_hz(stamps_ns: list[int]) -> float:
    """Messages per second of the time base over the span they cover."""
    span = (max(stamps_ns) - min(stamps_ns)) / 1e9
    return (len(stamps_ns) - 1) / span


def plan_causes(episode: Episode) -> list[str]:
    return [p.cause for p in episode.of(m.PLAN)]


def dump(obj: Any) -> str:
    return json.dumps(obj, indent=1, default=str)[:4000]
