"""`tamp motion`: the motion planner service, a thin shell around ``plan_motion``.

Subscribe to motion requests, hand them to one worker thread (planning can take
longer than a Zenoh callback should block), publish each reply in arrival order.
A request sent again (the executive resends every few seconds until it hears a
reply) is planned once: a copy of one still waiting or being planned is dropped,
and one already answered gets the same reply again at once.
"""

from __future__ import annotations

import argparse
import logging
import queue
import threading
from collections import OrderedDict

import msgspec

from services.bus.config import add_bus_arguments
from services.bus.service import run_service
from services.bus.session import Bus
from services.kernel import messages as m
from services.motion.motion_planner import plan_motion

log = logging.getLogger(__name__)

QUEUE_LIMIT = 256
"""Requests waiting beyond this are refused (answered infeasible) rather than piling up."""

ANSWERED_KEPT = 64
"""Replies kept to answer a request sent again without planning it again."""

_NO_HEADER = m.Header(sender="", seq=0, stamp_ns=0)


def _content(request: m.MotionRequest) -> bytes:
    """What a request asks, without its header (each resend has a sequence number of its own)."""
    return m.encode(msgspec.structs.replace(request, header=_NO_HEADER))


class MotionWorker:
    """Plans requests one at a time, in arrival order, off the bus's callback thread."""

    def __init__(self, bus: Bus, stop: threading.Event) -> None:
        self.bus = bus
        self.stop = stop
        self.requests: queue.Queue[tuple[m.MotionRequest, bytes]] = queue.Queue(QUEUE_LIMIT)
        """(request, its content) in arrival order."""
        self.thread = threading.Thread(target=self._run, name="motion-worker", daemon=True)
        self._lock = threading.Lock()
        self._pending: dict[str, bytes] = {}
        """request id -> content of the requests queued or being planned."""
        self._answered: OrderedDict[str, tuple[bytes, m.MotionReply]] = OrderedDict()
        """request id -> (content, reply) of the last ANSWERED_KEPT requests answered."""
        self.repeats = 0
        """Requests sent again that were not planned again (dropped while pending, or answered from memory)."""

    def submit(self, request: m.MotionRequest) -> None:
        """The subscriber callback: enqueue (never plan here); a request sent again is not planned again.

        Why: the executive sends a request again every few seconds until it hears the reply. Each copy
        used to be planned in turn, so a check slower than the resend period (a lattice search, a loaded
        machine) queued copies of itself, and the next request waited behind them until the executive
        gave up on it. A copy of a request answered already is answered again at once: its reply may be
        the one that was lost (a router restarted in between).
        """
        content = _content(request)
        with self._lock:
            kept = self._answered.get(request.request_id)
            if kept is not None and kept[0] == content:
                self.repeats += 1
                reply = kept[1]
            elif self._pending.get(request.request_id) == content:
                self.repeats += 1
                return
            else:  # new (or the same id asking something else: planned as asked)
                reply = None
                self._pending[request.request_id] = content
        if reply is not None:
            self.bus.publish(m.MOTION_REPLY, msgspec.structs.replace(reply))
            return
        try:
            self.requests.put_nowait((request, content))
        except queue.Full:
            self._done(request.request_id, content, None)
            self.bus.publish(
                m.MOTION_REPLY,
                m.MotionReply(
                    request_id=request.request_id,
                    step=request.step,
                    feasible=False,
                    stage="unknown",
                    reason=f"motion planner busy ({QUEUE_LIMIT} requests queued)",
                    request=request,
                ),
            )

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                item = self.requests.get(timeout=0.2)
            except queue.Empty:
                continue
            request, content = item
            reply = answer(request)
            self._done(request.request_id, content, reply)
            self.bus.publish(m.MOTION_REPLY, msgspec.structs.replace(reply))

    def _done(self, request_id: str, content: bytes, reply: m.MotionReply | None) -> None:
        """The request is no longer pending; its reply (if any) is kept for a request sent again."""
        with self._lock:
            if self._pending.get(request_id) == content:
                del self._pending[request_id]
            if reply is not None:
                self._answered[request_id] = (content, reply)
                self._answered.move_to_end(request_id)
                while len(self._answered) > ANSWERED_KEPT:
                    self._answered.popitem(last=False)


def answer(request: m.MotionRequest) -> m.MotionReply:
    """plan_motion, with a planner bug turned into an infeasible reply instead of a dead service."""
    try:
        return plan_motion(request)
    except Exception as exc:  # noqa: BLE001 - a bug must not take the service down; it is logged
        log.exception("plan_motion failed on %r", request.step)
        return m.MotionReply(
            request_id=request.request_id,
            step=request.step,
            feasible=False,
            stage="unknown",
            reason=f"motion planner error: {type(exc).__name__}: {exc}",
            request=request,
        )


def setup(bus: Bus, stop: threading.Event) -> None:
    """Wire the service: requests in, worker, replies out."""
    worker = MotionWorker(bus, stop)
    worker.thread.start()
    bus.subscribe(m.MOTION_REQUEST, worker.submit)
    bus.log("info", "motion planner ready")


def main(args: argparse.Namespace) -> int:
    return run_service("motion", args, setup)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `tamp motion`."""
    parser = subparsers.add_parser("motion", help="motion planner service (feasibility checks, trajectories)")
    add_bus_arguments(parser)
    parser.set_defaults(func=main)
