"""The real `tamp motion` process on a real Zenoh router: a request over the bus gets its reply."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from services.bus.clock import ManualClock
from services.bus.config import BusOptions, build_config
from services.bus.session import Bus
from services.kernel import messages as m
from services.motion.motion_planner import plan_motion
from tests.motion.worlds import box, request, world
from tests.netutil import router_in_thread, stop_process

pytestmark = pytest.mark.integration

TIMEOUT_S = 20.0


@pytest.fixture
def router():
    with router_in_thread() as endpoint:
        yield endpoint


def test_motion_process_answers_requests_in_order(router):
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "motion", "-e", router],
        cwd=os.getcwd(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    bus = Bus("probe", build_config(BusOptions(connect=[router])), clock=ManualClock())
    replies: list[m.MotionReply] = []
    cond = threading.Condition()

    def on_reply(msg: m.MotionReply) -> None:
        with cond:
            replies.append(msg)
            cond.notify_all()

    objects = [
        box("table", 2.0, 2.0, (0.8, 0.8, 0.6)),
        box("cup", 2.0, 1.75, (0.06, 0.06, 0.1), z=0.6, affordances=[{"name": "liquid"}]),
    ]
    good = request("gofromto idle loc1 cup loc1", world(objects), seed=3)
    good.request_id = "a"
    bad = request("ungrip cup", world(objects))  # nothing is held
    bad.request_id = "b"
    try:
        bus.subscribe(m.MOTION_REPLY, on_reply)
        assert bus.wait_for_services({"motion"}, 10) == set(), stop_process(proc)
        # the service may still be wiring its subscriber right after its token: resend until answered
        with cond:
            for _ in range(int(TIMEOUT_S / 0.5)):
                if any(r.request_id == "a" for r in replies):
                    break
                bus.publish(m.MOTION_REQUEST, good)
                cond.wait_for(lambda: any(r.request_id == "a" for r in replies), timeout=0.5)
        bus.publish(m.MOTION_REQUEST, bad)
        with cond:
            assert cond.wait_for(lambda: any(r.request_id == "b" for r in replies), timeout=TIMEOUT_S)
    finally:
        bus.close()
        err = stop_process(proc)
    assert proc.returncode == 0, err
    first = next(r for r in replies if r.request_id == "a")
    assert first.header.sender == "motion"
    assert first.feasible and first.request is not None and first.request.step == good.step
    expected = plan_motion(good)  # the service computes exactly what the library does
    assert first.trajectory == expected.trajectory and first.end_robot == expected.end_robot
    last = next(r for r in replies if r.request_id == "b")
    assert not last.feasible and last.stage == "bad_step"
    assert replies.index(last) > replies.index(first)
