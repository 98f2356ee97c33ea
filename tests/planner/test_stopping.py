"""A planner told to stop ends its executive before it exits, wherever the executive was waiting.

The executive is a daemon thread. Left running at exit, it could be inside a Zenoh call when the
interpreter finalises, and CPython's pthread_exit of it in PyO3's frames aborts the process
(services/bus/joined.py). So a stop closes the executive's mailbox, every wait in it returns at once, and
the planner joins the executive before it returns.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import pytest

from services.bus.config import BusOptions, build_config
from services.bus.session import Bus
from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.kernel.step import Step
from services.planner.executive import STOPPED, Executive, MotionUnavailable, Timeouts
from services.planner.mailbox import Mailbox
from tests.fakebus import FakeBus
from tests.recorder.harness import router

ROOT = Path(__file__).resolve().parents[2]
LONG_S = 120.0
"""Every wait below would last this long if closing did not end it; the joins give up long before."""

WAITS: dict[str, Callable[[Mailbox], object]] = {
    "world": lambda box: box.wait_world(LONG_S),
    "world state of a revision": lambda box: box.wait_world(LONG_S, lambda w: w.revision > 99),
    "motion reply": lambda box: box.wait_reply("never", LONG_S),
    "service": lambda box: box.wait_alive("motion", LONG_S),
    "feedback": lambda box: box.next_feedback(LONG_S),
}


@pytest.mark.parametrize("wait", sorted(WAITS))
def test_closing_the_mailbox_ends_a_wait_with_nothing(wait: str) -> None:
    box = Mailbox()
    got: list[object] = []
    waiter = threading.Thread(target=lambda: got.append(WAITS[wait](box)))
    waiter.start()
    box.close()
    waiter.join(20)
    assert not waiter.is_alive() and got in ([None], [False]), f"the {wait} wait did not end with nothing"
    assert WAITS[wait](box) in (None, False), "a wait after the close returns at once too"


def test_a_stopped_executive_ends_as_stopped_and_stops_the_robot() -> None:
    bus = FakeBus("planner")
    stop = threading.Event()
    ex = Executive(bus, load_scene(ROOT / "scenes" / "soup_demo1.json"), stop=stop,
                   timeouts=Timeouts(world_s=LONG_S))
    ended: list[object] = []
    runner = threading.Thread(target=lambda: ended.append(ex.run()))
    runner.start()  # waits for a world state that never comes
    stop.set()
    ex.inputs.close()
    runner.join(20)
    assert not runner.is_alive() and ended == [STOPPED]
    assert [c.kind for c in bus.of(m.ROBOT_COMMAND)] == ["stop"]
    assert bus.of(m.EPISODE_STATUS)[-1].reason == "planner stopped"


def test_a_planner_stopped_while_it_waits_for_the_services_ends_its_episode_and_exits_0() -> None:
    with router() as endpoint:
        probe = Bus("probe", build_config(BusOptions(connect=[endpoint])))
        waiting = threading.Event()
        probe.subscribe(m.EPISODE_STATUS, lambda msg: waiting.set() if msg.state == "waiting" else None)
        planner = subprocess.Popen(
            [sys.executable, "-m", "services.cli", "-v", "planner", "--scene", str(ROOT / "scenes" / "soup_demo1.json"),
             "--connect", endpoint, "--wait", str(LONG_S)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert waiting.wait(60), "the planner never said it was waiting for the services"
            planner.send_signal(signal.SIGINT)
            out, err = planner.communicate(timeout=30)
        finally:
            if planner.poll() is None:
                planner.kill()
            probe.close()
    assert planner.returncode == 0, err[-500:]
    assert "planner stopped before the episode began" in err, "the executive did not end before the exit"
    assert "Traceback" not in err


def test_a_planner_stopped_while_it_waits_for_a_motion_check_says_it_was_stopped() -> None:
    scene = load_scene(ROOT / "scenes" / "soup_demo1.json")
    ex = Executive(FakeBus("planner"), scene, stop=threading.Event(),
                   timeouts=Timeouts(motion_s=LONG_S, motion_resend_s=LONG_S))
    world = m.MotionWorld(scene=scene, robot=m.BaseState(x=0.0, y=0.0, theta=0.0), arm=m.ArmState(), objects=[])
    raised: list[BaseException] = []

    def check() -> None:
        try:
            ex.check_step(Step.parse("gofromto idle loc1 ladle loc1"), world, 0)
        except MotionUnavailable as exc:
            raised.append(exc)

    asking = threading.Thread(target=check)
    asking.start()  # no motion service answers
    ex.stop.set()
    ex.inputs.close()
    asking.join(20)
    assert not asking.is_alive() and [str(e) for e in raised] == ["planner stopped"], (
        "a stop is not 'no motion reply within 120 s'")
