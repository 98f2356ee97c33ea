"""`tamp view --live`: the episode in Rerun as it runs, from the bus, joining at any moment.

The live front end of the view: it subscribes to the keys the drawing module draws and the
contact audit reads, asks the publishers for what it missed (services.bus.latest: the scene,
task, plan, world state and status; services.replay.live_feed), and hands every message to the
same drawing module as the log view (services.replay.view_drawing), in arrival order, on one
thread. The audit runs as the robot states come (services.replay.audit.ContactAudit), one time
stamp at a time, so the contact lane turns red while the episode runs. It only subscribes: it
declares its health token (tamp/health/view, so `tamp up --view` knows it listens) and
publishes nothing. SIGINT or SIGTERM ends it: it draws what is still on its way, then closes
the recording (a --save file is complete and valid).
"""

from __future__ import annotations

import argparse
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable

import rerun as rr
import zenoh

from services.bus.config import BusConfigError, build_config, options_from_args, zenoh_reason
from services.bus.session import Bus
from services.kernel import messages as m
from services.recorder.logfile import LoggedMessage
from services.replay.audit import AUDITED, TRUTH, WORLD, ContactAudit
from services.replay.live_feed import LiveFeed
from services.replay.view_drawing import DRAWN_KEYS, EpisodeView, blueprint, scene_file_message
from services.replay.view_output import close_recording, open_recording, view_flags_problem

SERVICE = "view"
LIVE_KEYS: tuple[str, ...] = tuple(sorted(set(DRAWN_KEYS) | set(AUDITED)))
LINGER_S = 0.3
"""After the stop, keep receiving this long: what was published just before it is still on its way."""
DRAIN_TIMEOUT_S = 30.0
"""The longest the view draws a backlog after the stop before it closes the recording anyway."""


class LiveView:
    """The drawing module and the contact audit, fed one message at a time as the bus delivers them."""

    def __init__(self, rec: rr.RecordingStream, rate_hz: float = 30.0) -> None:
        self.rec = rec
        self.view = EpisodeView(rec=rec, rate_hz=rate_hz)
        self.drawn = 0
        self._audit: ContactAudit | None = None
        self._audit_failed = False
        self._lane = False
        self._stamp: int | None = None
        self._group: list[LoggedMessage] = []

    def draw(self, logged: LoggedMessage) -> None:
        """Draw one message; the first scene also sets the layout's camera and starts the audit."""
        had_scene = self.view.scene is not None
        self.view.draw(logged)
        self.drawn += 1
        if not had_scene and self.view.scene is not None:
            self.rec.send_blueprint(blueprint(self.view.scene))
            self._start_audit()
        if logged.topic in AUDITED:
            self._feed_audit(logged)

    def _start_audit(self) -> None:
        try:
            self._audit = ContactAudit(self.view.scene, source=WORLD)  # truth, once the simulator's comes
        except Exception as exc:  # a scene the contact check cannot build (say, a missing mesh)
            self._no_audit(exc)

    def _no_audit(self, exc: Exception) -> None:
        self._audit, self._audit_failed = None, True
        self.view.log("logs/view", rr.TextLog(f"no contact check: {exc}", level=rr.TextLogLevel.WARN))

    def _feed_audit(self, logged: LoggedMessage) -> None:
        """Group the audit's messages by stamp as they come (the log view groups a whole log)."""
        if self._audit is None:
            return
        if logged.topic == TRUTH:
            self._audit.source = TRUTH  # the simulator's truth, like the log view's audit of a simulated episode
        if logged.topic == m.ROBOT_STATE.key and not self._lane:
            self._lane = True
            self.view.start_contact_lane()
        if self._stamp is not None and logged.publish_time_ns != self._stamp:
            self._audit_stamp()
        self._stamp = logged.publish_time_ns
        self._group.append(logged)

    def _audit_stamp(self) -> None:
        group, stamp, self._group, self._stamp = self._group, self._stamp, [], None
        if self._audit is None or stamp is None:
            return
        try:
            changes = self._audit.add_stamp(stamp, group)
        except Exception as exc:
            self._no_audit(exc)
            return
        for change in changes:
            self.view.contact_changed(change)

    def finish(self) -> None:
        """Audit the last time stamp (nothing comes after it to close its group); log the overlaps still on."""
        self._audit_stamp()
        if self._audit is not None:
            for span in self._audit.finish().overlaps:
                if span.cleared_s is None:
                    self.view.contact_lasted(span)


def draw_queued(messages: queue.SimpleQueue, draw: Callable[[LoggedMessage], None], *,
                until_s: float) -> int:
    """Draw what is queued, and what arrives meanwhile, until the queue is empty or ``until_s`` (monotonic)."""
    count = 0
    while time.monotonic() < until_s:
        try:
            logged = messages.get_nowait()
        except queue.Empty:
            break
        draw(logged)
        count += 1
    return count


def run_live_view(args: argparse.Namespace) -> int:
    """`tamp view --live`: draw the bus into Rerun until SIGINT/SIGTERM; 2 for bad flags or no bus."""
    problem = view_flags_problem(args, "tamp view")
    if problem:
        print(problem, file=sys.stderr)
        return 2
    scene_msg = scene_file_message(args.scene) if args.scene else None  # a bad file: InputError, exit 2
    try:
        bus = Bus(SERVICE, build_config(options_from_args(args)))
    except BusConfigError as exc:
        print(f"tamp view: {exc}", file=sys.stderr)
        return 2
    except zenoh.ZError as exc:
        print(f"tamp view: cannot open the bus: {zenoh_reason(exc)}", file=sys.stderr)
        return 2
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    rec = open_recording(args, blueprint(None))
    live = LiveView(rec, rate_hz=args.rate_hz)
    feed = LiveFeed(bus, LIVE_KEYS)
    try:
        if scene_msg is not None:
            live.draw(scene_msg)
        feed.start()
        bus.declare_health()
        print(f"tamp view: live, caught up on {feed.caught_up} messages", file=sys.stderr, flush=True)
        while not stop.is_set():
            try:
                logged = feed.messages.get(timeout=0.2)
            except queue.Empty:
                continue
            live.draw(logged)
        linger_end = time.monotonic() + LINGER_S  # still subscribed: what was sent just before the stop
        while time.monotonic() < linger_end:
            try:
                live.draw(feed.messages.get(timeout=max(0.0, linger_end - time.monotonic())))
            except queue.Empty:
                break
    finally:
        bus.close()
        left = draw_queued(feed.messages, live.draw, until_s=time.monotonic() + DRAIN_TIMEOUT_S)
        live.finish()
        close_recording(rec, args, keep_serving=False)
    skipped = f", {live.view.skipped} not shown (see logs/view)" if live.view.skipped else ""
    saved = f"; wrote {args.save}" if args.save else ""
    unsent = feed.messages.qsize()
    behind = f", {unsent} still queued after {DRAIN_TIMEOUT_S:.0f} s not drawn" if unsent else ""
    print(f"tamp view: drew {live.drawn} messages ({left} after the stop){behind}{skipped}{saved}",
          file=sys.stderr)
    return 0
