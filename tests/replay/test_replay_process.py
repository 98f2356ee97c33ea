"""`tamp replay` as a real process over a real router: timing by rate, topic filter, original headers."""

from __future__ import annotations

import threading
import time

from services.bus import messages as m
from services.bus.session import parse_attachment
from tests.recorder.harness import client_bus, router, tamp, wait_until
from tests.replay.logs import SEC, write_log

N = 9
SPAN_S = 0.8


def _log(tmp_path):
    entries = []
    for i in range(N):
        t = int(i * SPAN_S / (N - 1) * SEC)
        status = m.EpisodeStatus(episode_id="e", state="executing", step_index=i)
        entries.append((m.EPISODE_STATUS.key, status, "planner", 5 * SEC + t, 77 + t))
        entries.append((m.log_key("planner"), m.LogRecord(level="info", text=str(i)), "planner",
                        5 * SEC + t + 1, 78 + t))
    return write_log(tmp_path / "ep.mcap", entries)


def _replay(endpoint: str, log, *extra: str) -> list[tuple[float, str, tuple[str, int, int]]]:
    """Run `tamp replay` and return (receive time, key, attachment) of what a subscriber got."""
    got: list[tuple[float, str, tuple[str, int, int]]] = []
    lock = threading.Lock()

    def on_sample(sample):
        with lock:
            att = parse_attachment(sample.attachment.to_bytes())
            got.append((time.monotonic(), str(sample.key_expr), att))

    with client_bus("probe", endpoint) as probe:
        probe.subscribe_raw("tamp/**", on_sample)
        proc = tamp("replay", str(log), "-e", endpoint, "-q", *extra)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        expected = sum(1 for _ in range(N)) * (1 if "--topics" in extra else 2)
        assert wait_until(lambda: len(got) >= expected, timeout_s=10), (len(got), err)
    return got


def _span(got) -> float:
    return got[-1][0] - got[0][0]


def test_rate_scales_the_logged_timing_and_headers_survive(tmp_path):
    log = _log(tmp_path)
    with router() as endpoint:
        real = _replay(endpoint, log, "--rate", "1")
        fast = _replay(endpoint, log, "--rate", "0")
        double = _replay(endpoint, log, "--rate", "2")
    assert 0.7 * SPAN_S < _span(real) < 3.0 * SPAN_S
    assert _span(fast) < 0.5 * _span(real)
    assert 0.25 * _span(real) < _span(double) < 0.9 * _span(real)
    statuses = [att for _, key, att in real if key == m.EPISODE_STATUS.key]
    assert statuses == [("planner", i, 77 + int(i * SPAN_S / (N - 1) * SEC)) for i in range(N)]


def test_topic_filter_and_start(tmp_path):
    log = _log(tmp_path)
    with router() as endpoint:
        got = _replay(endpoint, log, "--rate", "0", "--topics", "tamp/log/*")
        assert {key for _, key, _ in got} == {"tamp/log/planner"}
        assert [att[1] for _, _, att in got] == list(range(N))
