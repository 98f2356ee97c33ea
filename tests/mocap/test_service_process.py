"""The real `tamp mocap` process on a real Zenoh router: sim truth in, frames and world state out.

The router runs in a thread of the test; the service is a subprocess. Waits are on
liveliness and on messages, with timeouts.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import msgspec
import pytest

from services.bus.clock import ManualClock
from services.bus.config import BusOptions, build_config
from services.bus.session import Bus
from services.kernel import messages as m
from services.mocap.natnet_emulator import EmulatorOptions, NatNetEmulator, script_from_struct
from services.mocap.sim_source import NS_PER_S
from tests.mocap.scenes import LADLE_IN_POT, demo2
from tests.mocap.test_natnet import SCRIPT
from tests.netutil import router_in_thread, stop_process

pytestmark = pytest.mark.integration

TIMEOUT_S = 20.0


class Collector:
    """Messages of one topic, with a wait for a condition on them."""

    def __init__(self) -> None:
        self.items: list = []
        self._cond = threading.Condition()

    def __call__(self, msg) -> None:
        with self._cond:
            self.items.append(msg)
            self._cond.notify_all()

    def wait_for(self, predicate, timeout_s: float = TIMEOUT_S) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.items), timeout=timeout_s)


@pytest.fixture
def router():
    with router_in_thread() as endpoint:
        yield endpoint


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "soup_demo2.json"
    path.write_bytes(msgspec.json.encode(demo2()))
    return path


def start_mocap(endpoint: str, *flags: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "services.cli", "mocap", "-e", endpoint, *flags]
    return subprocess.Popen(cmd, cwd=os.getcwd(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def truth(stamp_ns: int) -> m.SimTruth:
    scene = demo2()
    bodies = [m.TruthBody(name=o.name, pose=m.Pose(position=tuple(o.pose.position)),
                          has=["liquid"] if o.name in ("pot", "ladle") else []) for o in scene.objects]
    for b in bodies:
        if b.name == "ladle":
            b.pose = m.Pose(position=LADLE_IN_POT)
    return m.SimTruth(robot=m.Pose(position=(0.0, 0.0, 0.0)), bodies=bodies)


def test_mocap_process_turns_sim_truth_into_frames_and_world_state(router, scene_file):
    proc = start_mocap(router, "--source", "sim", "--scene", str(scene_file))
    bus = Bus("probe", build_config(BusOptions(connect=[router])), clock=ManualClock())
    frames, states = Collector(), Collector()
    try:
        bus.subscribe(m.MOCAP_FRAME, frames)
        bus.subscribe(m.WORLD_STATE, states)
        assert bus.wait_for_services({"mocap"}, 10) == set(), stop_process(proc)
        # feed 50 Hz truth until the service has answered (it may join a moment after its token)
        k = 0
        deadline = time.monotonic() + TIMEOUT_S
        while time.monotonic() < deadline and not (len(frames.items) >= 48 and states.items):
            for _ in range(10):
                stamp = NS_PER_S + k * NS_PER_S // 50
                bus.publish(m.SIM_CLOCK, m.SimClock(sim_time_ns=stamp, speed=1.0), stamp_ns=stamp)
                bus.publish(m.SIM_TRUTH, truth(stamp), stamp_ns=stamp)
                k += 1
            frames.wait_for(lambda items: len(items) >= 48, timeout_s=0.2)
        assert frames.wait_for(lambda items: len(items) >= 48), stop_process(proc)
        assert states.wait_for(lambda items: bool(items)), stop_process(proc)
    finally:
        bus.close()
        stop_process(proc)
    got = frames.items
    numbers = [f.frame for f in got]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))  # 240 Hz grid, none lost
    assert all(f.header.stamp_ns == f.frame * NS_PER_S // 240 for f in got)  # the frame's own sim time
    assert {b.name for b in got[-1].bodies} == {"stretch", "pot", "bowl", "ladle"}
    state = states.items[-1]
    assert {"inside(ladle,pot)", "has_liquid(ladle)", "has_liquid(pot)"} <= set(state.facts)
    assert len(states.items) < len(got) / 10  # on change and at a low rate, not per frame


def test_mocap_process_publishes_natnet_poses(router, scene_file):
    emulator = NatNetEmulator(script_from_struct(SCRIPT), EmulatorOptions(command_port=0)).start()
    proc = start_mocap(router, "--source", "natnet", "--scene", str(scene_file), "--unicast",
                       "--command-port", str(emulator.command_port),
                       "--map", "Ladle_RB=ladle", "--map", "Pot_RB=pot", "--map", "Bowl_RB=bowl")
    bus = Bus("probe", build_config(BusOptions(connect=[router])), clock=ManualClock())
    frames, states = Collector(), Collector()
    try:
        bus.subscribe(m.MOCAP_FRAME, frames)
        bus.subscribe(m.WORLD_STATE, states)
        assert bus.wait_for_services({"mocap"}, 10) == set(), stop_process(proc)
        assert frames.wait_for(lambda items: len(items) >= 10), stop_process(proc)
        assert states.wait_for(lambda items: bool(items)), stop_process(proc)
    finally:
        bus.close()
        stop_process(proc)
        emulator.stop()
    ladle = [b for b in frames.items[-1].bodies if b.name == "ladle"][0]
    assert ladle.pose.position == pytest.approx((0.95, 0.5, 0.8), abs=1e-6)
    assert "has_liquid(ladle)" in states.items[-1].facts


def test_bad_flags_are_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    for flags, needle in ((["--source", "log"], "--source log needs --log"),
                          (["--scene", str(bad)], "bad.json"),
                          (["--map", "nothing"], "expected BODY=OBJECT")):
        proc = subprocess.run([sys.executable, "-m", "services.cli", "mocap", *flags], capture_output=True,
                              text=True, timeout=30)
        assert proc.returncode == 2
        assert needle in proc.stderr and "Traceback" not in proc.stderr
