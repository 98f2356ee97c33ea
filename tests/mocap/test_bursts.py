"""What mocap makes of one truth sample goes out as one burst (services.bus.session.Bus.batch), under its lock.

A burst costs the bus one wake-up instead of one per message. It must still be what was published before,
in the same order, and a robot state handled on another thread meanwhile must not overtake it: its world
state's sequence number comes after the burst's.
"""

from __future__ import annotations

import threading

from services.kernel import messages as m
from services.mocap.frames import ContentsObservation
from services.mocap.pipeline import MocapPipeline
from tests.fakebus import FakeBus
from tests.mocap.helpers import MS, scene_frame
from tests.mocap.scenes import demo1


def test_the_frames_of_a_truth_sample_and_what_they_make_go_out_as_one_burst_under_the_lock():
    scene = demo1()
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, scene, gripper=None, viz_period_ns=10 * MS)
    locked: list[bool] = []
    bus.subscribe(m.MOCAP_FRAME, lambda _msg: locked.append(pipeline._lock.locked()))
    pipeline.on_sim_output([scene_frame(scene, (1 + 4 * i) * MS, i) for i in range(5)],
                           ContentsObservation(stamp_ns=17 * MS, has={"pot": ["liquid"]}))
    assert len(bus.bursts) == 1
    [burst] = bus.bursts
    assert burst.count(m.MOCAP_FRAME.key) == 5 and m.WORLD_STATE.key in burst and m.VIZ_TRANSFORMS_KEY in burst
    assert len(bus.sent) + len(bus.raw) == len(burst), "nothing went out outside the burst"
    assert locked == [True] * 5, "the lock is held until the burst is sent"
    assert [f.frame for f in bus.of(m.MOCAP_FRAME)] == [0, 1, 2, 3, 4]


def test_a_robot_state_on_another_thread_waits_for_the_burst():
    scene = demo1()
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, scene, gripper=None)
    pipeline.on_frame(scene_frame(scene, 1 * MS, 0))
    sending = threading.Event()
    other: list[threading.Thread] = []

    def robot_state_meanwhile(_msg: m.MocapFrame) -> None:
        if other:
            return
        state = m.RobotState(base=m.BaseState(x=0.5, y=0.0, theta=0.0), arm=m.ArmState(), moving=True)
        state.header = m.Header(sender="bridge", seq=0, stamp_ns=2 * MS)
        other.append(threading.Thread(target=pipeline.on_robot_state, args=(state,)))
        other[0].start()
        sending.set()

    bus.subscribe(m.MOCAP_FRAME, robot_state_meanwhile)
    pipeline.on_sim_output([scene_frame(scene, (5 + 4 * i) * MS, 1 + i, moved={"ladle": (1.0 + 0.1 * i, 3.0, 0.8)})
                            for i in range(5)], None)
    assert sending.is_set()
    other[0].join(10)
    states = bus.of(m.WORLD_STATE)
    assert [s.header.seq for s in states] == list(range(len(states))), "sent in the order of their numbers"
