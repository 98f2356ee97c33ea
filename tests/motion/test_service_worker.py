"""The service shell's logic on a FakeBus: requests are planned off the callback, replied in order."""

from __future__ import annotations

import threading

from services.kernel import messages as m
from services.motion import service
from tests.fakebus import FakeBus
from tests.motion.worlds import box, request, world


def _wait(cond: threading.Condition, predicate, timeout_s: float = 20.0) -> bool:
    with cond:
        return cond.wait_for(predicate, timeout=timeout_s)


def test_worker_replies_in_arrival_order_with_the_request_echoed():
    bus = FakeBus("motion")
    stop = threading.Event()
    done = threading.Condition()
    bus.subscribe(m.MOTION_REPLY, lambda _msg: _notify(done))
    worker = service.MotionWorker(bus, stop)
    objects = [
        box("table", 2.0, 2.0, (0.8, 0.8, 0.6)),
        box("cup", 2.0, 1.75, (0.06, 0.06, 0.1), z=0.6, affordances=[{"name": "liquid"}]),
    ]
    steps = ["gofromto idle loc1 cup loc1", "move cup loc1 cup loc1", "ungrip cup"]  # nothing is held
    for i, step in enumerate(steps):
        req = request(step, world(objects), seed=i)
        req.request_id = f"r{i}"
        worker.submit(req)  # the callback only enqueues: nothing is published yet
    assert bus.of(m.MOTION_REPLY) == []
    worker.thread.start()
    try:
        assert _wait(done, lambda: len(bus.of(m.MOTION_REPLY)) == 3)
    finally:
        stop.set()
        worker.thread.join(5)
    replies = bus.of(m.MOTION_REPLY)
    assert [r.request_id for r in replies] == ["r0", "r1", "r2"]
    assert replies[0].feasible and str(replies[0].request.step) == steps[0]
    assert [r.stage for r in replies[1:]] == ["bad_step", "bad_step"]


def test_a_planner_bug_becomes_an_infeasible_reply(monkeypatch):
    def broken(_request):
        raise RuntimeError("boom")

    monkeypatch.setattr(service, "plan_motion", broken)
    reply = service.answer(request("ungrip cup", world([])))
    assert not reply.feasible and reply.stage == "unknown" and "boom" in reply.reason


def _notify(cond: threading.Condition) -> None:
    with cond:
        cond.notify_all()
