"""SIGTERM to `tamp up` (how systemd, docker or `kill` stop it) stops its services too, as Ctrl-C does.

Without a handler, SIGTERM ended the launcher alone: the router and the five services went on running,
the robot's bridge included.
"""

from __future__ import annotations

import os
import signal

import pytest

from tests.integration.episode import LiveEpisode


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.integration
def test_sigterm_stops_every_service_and_the_log_is_finished(tmp_path) -> None:
    # still running when told: the probe holds the simulator once the first step runs (LiveEpisode.wait_for)
    episode = LiveEpisode("soup_demo1", tmp_path / "demo1.mcap")
    try:
        episode.wait_for(lambda: any(s.state == "executing" for s in episode.statuses), "the first step")
        pids = dict(episode.pids)
        episode.proc.send_signal(signal.SIGTERM)
        ended = episode.finish()
    finally:
        episode.close()
    assert ended.code == 143, ended.out[-2000:]
    assert "stopped (SIGTERM)" in ended.out
    assert set(pids) >= {"router", "recorder", "mocap", "motion", "bridge", "planner"}, pids
    assert [name for name, pid in pids.items() if alive(pid)] == []
    assert ended.channels(), "the recorder finished its log (it has a summary)"
