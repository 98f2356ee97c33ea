"""`tamp bridge` as a real process on a real Zenoh router: commands, feedback, state at the rate, watchdog."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable

import pytest

from services.bus.config import BusOptions, build_config
from services.bus.session import Bus
from services.kernel import messages as m
from tests.netutil import holds_within, router_in_thread
from tests.robot_bridge.fixtures import REPO, kitchen_dict

pytestmark = pytest.mark.integration


def wait_for(predicate: Callable[[], bool], timeout_s: float) -> bool:
    return holds_within(predicate, timeout_s)


class Probe:
    """A client bus that collects what the bridge publishes."""

    def __init__(self, service: str, endpoint: str) -> None:
        self.bus = Bus(service, build_config(BusOptions(connect=[endpoint])))
        self.lock = threading.Lock()
        self.feedback: list[m.RobotFeedback] = []
        self.states: list[m.RobotState] = []
        self.sim_ns = 0
        self.bus.subscribe(m.ROBOT_FEEDBACK, self._on(self.feedback))
        self.bus.subscribe(m.ROBOT_STATE, self._on(self.states))
        self.bus.subscribe(m.SIM_CLOCK, self._on_clock)

    def _on(self, into: list) -> Callable[[object], None]:
        def callback(msg: object) -> None:
            with self.lock:
                into.append(msg)
        return callback

    def _on_clock(self, msg: m.SimClock) -> None:
        self.sim_ns = max(self.sim_ns, msg.sim_time_ns)

    def statuses(self, command_id: str) -> list[str]:
        with self.lock:
            return [f.status for f in self.feedback if f.command_id == command_id]

    def send(self, bus: Bus, cmd: m.RobotCommand) -> None:
        bus.publish(m.ROBOT_COMMAND, cmd, stamp_ns=self.sim_ns)


@pytest.fixture
def bridge(tmp_path):
    with router_in_thread() as endpoint:
        yield from _bridge_on(endpoint, tmp_path)


def _bridge_on(endpoint: str, tmp_path):
    scene = tmp_path / "kitchen.json"
    scene.write_text(json.dumps(kitchen_dict()))
    argv = [sys.executable, "-m", "services.cli", "bridge", "--scene", str(scene), "--speed", "4",
            "-e", endpoint]
    proc = subprocess.Popen(argv, cwd=REPO, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    probe = None
    try:
        probe = Probe("tester", endpoint)
        missing = probe.bus.wait_for_services({"bridge"}, 20.0)
        assert not missing, f"bridge never became healthy (exit {proc.poll()})"
        assert wait_for(lambda: probe.sim_ns > 0, 10.0), "no sim clock"
        yield proc, probe, endpoint
    finally:
        if probe is not None:
            probe.bus.close()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_trajectory_succeeds_and_state_comes_every_tick(bridge):
    proc, probe, _ = bridge
    probe.send(probe.bus, m.RobotCommand(command_id="lift", kind="trajectory",
                                         trajectory=m.Trajectory(arm=[(0.5, 0.2)])))
    assert wait_for(lambda: "succeeded" in probe.statuses("lift"), 30.0), probe.feedback
    assert probe.statuses("lift") == ["accepted", "succeeded"]

    def at_rest_at_the_target() -> bool:
        with probe.lock:
            last = probe.states[-1]
        return not last.moving and last.arm.lift_m == pytest.approx(0.5) and last.arm.extension_m == pytest.approx(0.2)

    # the state of the tick that ended the command precedes its feedback on the wire, but each subscriber's
    # callbacks run on a thread of their own, so the feedback can be heard first (seen once in a full suite)
    assert wait_for(at_rest_at_the_target, 10.0), probe.states[-1]
    with probe.lock:
        states = list(probe.states)
    # 50 Hz of simulated time: consecutive states are one 20 ms tick apart, none missing
    recent = states[-40:]
    stamps = [s.header.stamp_ns for s in recent]
    seqs = [s.header.seq for s in recent]
    assert all(b - a == 20_000_000 for a, b in zip(stamps, stamps[1:], strict=False)), stamps
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert any(s.moving and s.command_id == "lift" for s in states)

    probe.send(probe.bus, m.RobotCommand(command_id="bad", kind="trajectory",
                                         trajectory=m.Trajectory(arm=[(3.0, 0.0)])))
    assert wait_for(lambda: probe.statuses("bad") == ["refused"], 10.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0


def test_watchdog_stops_the_robot_when_the_commander_dies(bridge):
    _, probe, endpoint = bridge
    commander = Bus("commander", build_config(BusOptions(connect=[endpoint])))
    commander.declare_health()
    assert not probe.bus.wait_for_services({"commander"}, 10.0)
    probe.send(commander, m.RobotCommand(command_id="far", kind="trajectory",
                                         trajectory=m.Trajectory(base=[(3.5, 3.5, 0.0)])))
    assert wait_for(lambda: "accepted" in probe.statuses("far"), 10.0)
    commander.close()  # its liveliness token goes with it
    assert wait_for(lambda: "stopped" in probe.statuses("far"), 10.0), probe.feedback
    with probe.lock:
        [stopped] = [f for f in probe.feedback if f.command_id == "far" and f.status == "stopped"]
    assert "watchdog" in stopped.reason and "commander" in stopped.reason
    assert wait_for(lambda: probe.states and not probe.states[-1].moving, 5.0)


def test_a_bridge_told_to_stop_stops_the_robot_and_says_so(bridge):
    proc, probe, _ = bridge
    probe.send(probe.bus, m.RobotCommand(command_id="far", kind="trajectory",
                                         trajectory=m.Trajectory(base=[(3.5, 3.5, 0.0)])))
    assert wait_for(lambda: "accepted" in probe.statuses("far"), 10.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    assert wait_for(lambda: "stopped" in probe.statuses("far"), 5.0), probe.feedback
    with probe.lock:
        [stopped] = [f for f in probe.feedback if f.status == "stopped"]
    assert "shutting down" in stopped.reason
