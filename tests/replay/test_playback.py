"""The playback schedule, with a fake clock: selection, timing scaled by rate, stop, loop."""

from __future__ import annotations

import pytest

from services.recorder.logfile import LoggedMessage
from services.replay.playback import due_offsets_s, play, select_messages


def _msg(topic: str, log_s: float) -> LoggedMessage:
    return LoggedMessage(topic=topic, sender="s", seq=0, log_time_ns=int(log_s * 1e9),
                         publish_time_ns=int(log_s * 1e9), schema_name="", data=b"")


LOG = [_msg("tamp/robot/state", 10.0), _msg("tamp/log/planner", 10.5), _msg("tamp/robot/state", 11.0),
       _msg("tamp/plan", 12.0)]


class FakeTime:
    def __init__(self, stop_after: int | None = None) -> None:
        self.t = 100.0
        self.waits = 0
        self.stop_after = stop_after

    def now(self) -> float:
        return self.t

    def wait(self, seconds: float) -> bool:
        self.waits += 1
        self.t += seconds
        return self.stop_after is not None and self.waits > self.stop_after


def test_select_by_start_and_globs():
    assert select_messages(LOG, start_s=1.0) == LOG[2:]
    assert [x.topic for x in select_messages(LOG, topics=["tamp/robot/*"])] == ["tamp/robot/state"] * 2
    assert [x.topic for x in select_messages(LOG, topics=["tamp/plan", "tamp/log/*"])] == [
        "tamp/log/planner", "tamp/plan"]
    assert select_messages([], start_s=3) == []


@pytest.mark.parametrize("rate", [0.5, 1.0, 2.0])
def test_publish_times_follow_log_deltas_scaled_by_rate(rate):
    clock = FakeTime()
    sent_at: list[float] = []
    n = play(LOG, lambda msg: sent_at.append(clock.t - 100.0), rate=rate, now_s=clock.now, wait_s=clock.wait)
    assert n == 4
    assert sent_at == pytest.approx([0.0, 0.5 / rate, 1.0 / rate, 2.0 / rate])


def test_rate_zero_never_waits():
    assert due_offsets_s(LOG, 0) == [0.0] * 4
    clock = FakeTime()
    play(LOG, lambda msg: None, rate=0, now_s=clock.now, wait_s=clock.wait)
    assert clock.t == 100.0
    with pytest.raises(ValueError):
        due_offsets_s(LOG, -1)


def test_stop_ends_playback_and_loop_repeats():
    clock = FakeTime(stop_after=2)
    sent: list[str] = []
    assert play(LOG, lambda msg: sent.append(msg.topic), rate=1, now_s=clock.now, wait_s=clock.wait) == 2
    clock = FakeTime(stop_after=9)
    assert play(LOG, lambda msg: None, rate=1, now_s=clock.now, wait_s=clock.wait, loop=True) == 9
