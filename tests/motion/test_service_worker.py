"""The service shell's logic on a FakeBus: requests are planned off the callback, replied in order."""

from __future__ import annotations

import threading

import msgspec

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


class Planner:
    """plan_motion's stand-in: counts its calls and holds each one until released."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.release = threading.Event()
        self.changed = threading.Condition()

    def __call__(self, request: m.MotionRequest) -> m.MotionReply:
        with self.changed:
            self.calls.append(request.request_id)
            self.changed.notify_all()
        assert self.release.wait(20), "never released"
        return m.MotionReply(request_id=request.request_id, step=request.step, feasible=True,
                             reason=f"seed {request.seed}", request=request)


def _worker_with(planner: Planner, monkeypatch) -> tuple[service.MotionWorker, FakeBus, threading.Event,
                                                         threading.Condition]:
    """A worker (not started) planning with ``planner``; ``done`` is notified at every reply."""
    monkeypatch.setattr(service, "plan_motion", planner)
    bus = FakeBus("motion")
    done = threading.Condition()
    bus.subscribe(m.MOTION_REPLY, lambda _msg: _notify(done))
    stop = threading.Event()
    return service.MotionWorker(bus, stop), bus, stop, done


def _resent(req: m.MotionRequest, seq: int) -> m.MotionRequest:
    """The same request as the executive sends it again: the same content under a header of its own."""
    return msgspec.structs.replace(req, header=m.Header(sender="planner", seq=seq, stamp_ns=seq))


def test_a_request_sent_again_is_planned_once_and_answered_again_from_memory(monkeypatch):
    """The executive resends a request every 5 s until it hears a reply. A copy that arrives while the
    request is planned is dropped (each used to be planned in turn, and the next request waited behind
    them); one that arrives after the reply gets the same reply at once (the first may have been lost)."""
    planner = Planner()
    worker, bus, stop, done = _worker_with(planner, monkeypatch)
    first = request("ungrip cup", world([]), seed=7)
    first.request_id = "r0"
    worker.thread.start()
    try:
        worker.submit(_resent(first, 0))
        assert _wait(planner.changed, lambda: planner.calls == ["r0"])
        worker.submit(_resent(first, 1))
        worker.submit(_resent(first, 2))
        planner.release.set()
        assert _wait(done, lambda: len(bus.of(m.MOTION_REPLY)) == 1)
        worker.submit(_resent(first, 3))  # after the reply: answered on the callback, not planned
        assert len(bus.of(m.MOTION_REPLY)) == 2
        other = request("ungrip cup", world([]), seed=8)
        other.request_id = "r1"
        worker.submit(other)
        assert _wait(done, lambda: len(bus.of(m.MOTION_REPLY)) == 3)
    finally:
        stop.set()
        worker.thread.join(5)
    assert planner.calls == ["r0", "r1"]
    assert worker.repeats == 3
    replies = bus.of(m.MOTION_REPLY)
    assert [r.request_id for r in replies] == ["r0", "r0", "r1"]
    assert replies[0].reason == replies[1].reason == "seed 7" and replies[2].reason == "seed 8"
    assert [r.header.seq for r in replies] == [0, 1, 2], "each reply is a message of its own"


def test_the_same_id_asking_something_else_is_planned_as_asked(monkeypatch):
    planner = Planner()
    planner.release.set()
    worker, bus, stop, done = _worker_with(planner, monkeypatch)
    worker.thread.start()
    try:
        for n, seed in enumerate((1, 2)):
            req = request("ungrip cup", world([]), seed=seed)
            req.request_id = "same"
            worker.submit(req)
            assert _wait(done, lambda n=n: len(bus.of(m.MOTION_REPLY)) == n + 1)
    finally:
        stop.set()
        worker.thread.join(5)
    assert planner.calls == ["same", "same"] and worker.repeats == 0
    assert [r.reason for r in bus.of(m.MOTION_REPLY)] == ["seed 1", "seed 2"]


def _notify(cond: threading.Condition) -> None:
    with cond:
        cond.notify_all()
