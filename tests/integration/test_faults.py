"""Services and the router killed with SIGKILL in the middle of demo 1 and started again (`tamp up --restart N`).

The robot stops while the planner is gone or unreachable (the bridge's watchdog) and while motion is gone
(the executive), the clients reconnect, a restarted simulated bridge continues its world from its
checkpoint, and the episode continues, re-planned from the current state, and reaches the goal.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from services.bus import messages as m
from services.recorder.logfile import read_messages
from tests.integration.episode import EPISODE_TIMEOUT_S, REPO, free_port

KILL_AT = "[3/7] move ladle loc1 pot loc1"


def run_and_kill(service: str, log: Path) -> tuple[int, str]:
    """Demo 1 at 3x real time; SIGKILL ``service`` one wall second into step 3; its output."""
    argv = [sys.executable, "-m", "services.cli", "up", str(REPO / "scenes/soup_demo1.json"), "--speed", "3",
            "--log", str(log), "--listen", f"tcp/127.0.0.1:{free_port()}", "--restart", "2"]
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pids: dict[str, int] = {}
    lines: list[str] = []
    deadline = time.monotonic() + EPISODE_TIMEOUT_S
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append(line)
        started = re.search(r"tamp up: (\w+) up \(pid (\d+)\)", line)
        if started:
            pids[started.group(1)] = int(started.group(2))
        if KILL_AT in line and service in pids:
            time.sleep(1.0)
            os.kill(pids.pop(service), signal.SIGKILL)
        if time.monotonic() > deadline:
            proc.kill()
    return proc.wait(), "".join(lines)


@pytest.mark.parametrize("service", ["motion", "planner", "mocap", "router", "bridge"])
def test_episode_survives_a_killed_service(tmp_path: Path, service: str) -> None:
    log = tmp_path / "L.mcap"
    code, out = run_and_kill(service, log)
    assert f"{service} died (code -9); restarted" in out, out
    assert code == 0, out
    if service != "router":
        # the recorder stayed up and connected: the log of the whole episode has nothing missing
        with open(log, "rb") as f:
            stats = next(dict(r.metadata) for r in make_reader(f).iter_metadata() if r.name == "tamp.recorder")
        assert stats["gaps"] == "0" and stats["dropped_backlog"] == "0", stats
    feedback = [m.decode(x.data, m.RobotFeedback) for x in read_messages(log) if x.topic == m.ROBOT_FEEDBACK.key]
    if service == "planner":
        watchdog = [f for f in feedback if f.status == "stopped" and "watchdog" in f.reason]
        assert watchdog, "the robot was stopped while the planner was gone"
        plans = [m.decode(x.data, m.PlanMsg) for x in read_messages(log) if x.topic == m.PLAN.key]
        assert plans[-1].steps[0].startswith("move ladle"), "re-planned from the current state: ladle in hand"
    if service == "motion":
        # the executive cannot re-check a changing world without motion: the robot waits at rest
        assert any(f.status == "stopped" for f in feedback), "the robot was stopped while motion was gone"
        plans = [m.decode(x.data, m.PlanMsg) for x in read_messages(log) if x.topic == m.PLAN.key]
        assert "motion lost" in plans[-1].cause and plans[-1].steps[0].startswith("move ladle"), plans[-1]
    if service == "bridge":
        # the simulated world survived its simulator: the restarted bridge still holds the ladle
        states = [m.decode(x.data, m.RobotState) for x in read_messages(log) if x.topic == m.ROBOT_STATE.key]
        restarted = [i for i in range(1, len(states)) if states[i].header.seq < states[i - 1].header.seq]
        assert restarted, "the bridge's sequence restarted"
        assert states[restarted[0]].held == "ladle"
        plans = [m.decode(x.data, m.PlanMsg) for x in read_messages(log) if x.topic == m.PLAN.key]
        assert len(plans) >= 2 and plans[-1].steps[0].startswith("move ladle"), [p.steps for p in plans]
        assert "bridge" in plans[-1].cause, plans[-1].cause


def test_killed_recorder_loses_only_its_own_window(tmp_path: Path) -> None:
    log = tmp_path / "L.mcap"
    code, out = run_and_kill("recorder", log)
    assert code == 0, out
    second = tmp_path / "L.restart1.mcap"
    fixed = tmp_path / "fixed.mcap"
    subprocess.run([sys.executable, "-m", "services.cli", "record", "--recover", str(log), "-o", str(fixed)],
                   cwd=REPO, check=True, capture_output=True, timeout=60)
    first = list(read_messages(fixed))
    after = list(read_messages(second))
    assert first and after
    # per publisher and key, the sequence numbers either side of the kill window are all there
    for part in (first, after):
        seqs: dict[tuple[str, str], list[int]] = {}
        for msg in part:
            seqs.setdefault((msg.topic, msg.sender), []).append(msg.seq)
        for key, values in seqs.items():
            assert values == list(range(values[0], values[0] + len(values))), f"hole inside a part: {key}"
    window_s = (after[0].log_time_ns - first[-1].log_time_ns) / 1e9
    assert 0 < window_s < 10, "only the kill and restart are missing"
    steps = [m.decode(x.data, m.RobotCommand).step for x in first + after if x.topic == m.ROBOT_COMMAND.key]
    assert steps[-1] == "ungrip ladle"
