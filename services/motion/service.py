"""`tamp motion`: the motion planner service, a thin shell around ``plan_motion``.

Subscribe to motion requests, hand them to one worker thread (planning can take
longer than a Zenoh callback should block), publish each reply in arrival order.
"""

from __future__ import annotations

import argparse
import logging
import queue
import threading

from services.bus.config import add_bus_arguments
from services.bus.service import run_service
from services.bus.session import Bus
from services.kernel import messages as m
from services.motion.motion_planner import plan_motion

log = logging.getLogger(__name__)

QUEUE_LIMIT = 256
"""Requests waiting beyond this are refused (answered infeasible) rather than piling up."""


class MotionWorker:
    """Plans requests one at a time, in arrival order, off the bus's callback thread."""

    def __init__(self, bus: Bus, stop: threading.Event) -> None:
        self.bus = bus
        self.stop = stop
        self.requests: queue.Queue[m.MotionRequest] = queue.Queue(QUEUE_LIMIT)
        self.thread = threading.Thread(target=self._run, name="motion-worker", daemon=True)

    def submit(self, request: m.MotionRequest) -> None:
        """The subscriber callback: enqueue (never plan here)."""
        try:
            self.requests.put_nowait(request)
        except queue.Full:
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
                request = self.requests.get(timeout=0.2)
            except queue.Empty:
                continue
            self.bus.publish(m.MOTION_REPLY, answer(request))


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
