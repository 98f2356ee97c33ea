"""`tamp view LOG`: an episode log as a Rerun recording on its sim-time timeline.

The log front end of the view: it reads the log, hands every message to the drawing
module (services.replay.view_drawing, shared with the live view) in the log's order, then
draws the overlaps `tamp audit` finds in the whole log, and sends the recording where the
flags say (services.replay.view_output).
"""

from __future__ import annotations

import argparse
import sys

import rerun as rr

from services.kernel import messages as m
from services.recorder.logfile import LoggedMessage
from services.replay.audit import audit_messages, log_scene
from services.replay.view_drawing import EpisodeView, blueprint, scene_file_message
from services.replay.view_output import close_recording, open_recording, view_flags_problem


def build_view(messages: list[LoggedMessage], rec: rr.RecordingStream, rate_hz: float = 30.0) -> EpisodeView:
    """Log every message of an episode into ``rec``, then the overlaps `tamp audit` finds in it."""
    view = EpisodeView(rec=rec, rate_hz=rate_hz)
    for logged in messages:
        view.draw(logged)
    if view.scene is not None and any(x.topic == m.ROBOT_STATE.key for x in messages):
        try:
            view.log_contacts(audit_messages(messages, view.scene).overlaps)
        except Exception as exc:  # a scene the contact check cannot build (say, a missing mesh)
            view.log("logs/view", rr.TextLog(f"no contact check: {exc}", level=rr.TextLogLevel.WARN))
    return view


def run_view(args: argparse.Namespace) -> int:
    """`tamp view LOG`: build the recording, then save it (--save), serve it (--web), send it (--url) or spawn."""
    from services.replay.replayer import load_log

    problem = view_flags_problem(args, "tamp view")
    if problem:
        print(problem, file=sys.stderr)
        return 2
    loaded = load_log(args.log, prog="tamp view")
    if loaded is None:
        return 2
    messages, _ = loaded
    if args.scene:
        stamp_ns = min((x.publish_time_ns for x in messages), default=0)
        log_ns = min((x.log_time_ns for x in messages), default=0)
        messages = [scene_file_message(args.scene, stamp_ns, log_ns), *messages]
    elif not any(msg.topic == m.SCENE.key for msg in messages):
        print("tamp view: the log has no tamp/scene message; objects are drawn without their shapes "
              "(give the scene with --scene FILE)", file=sys.stderr)
    rec = open_recording(args, blueprint(log_scene(messages)))
    view = build_view(messages, rec, rate_hz=args.rate_hz)
    if view.skipped:
        print(f"tamp view: {view.skipped} messages could not be shown (see logs/view)", file=sys.stderr)
    close_recording(rec, args)
    if args.save:
        print(f"tamp view: wrote {args.save} ({len(messages)} messages)", file=sys.stderr)
    return 0
