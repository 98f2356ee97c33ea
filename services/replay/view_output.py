"""Where a `tamp view` recording goes: a file, an external viewer, the web viewer, stdout, or a spawned viewer.

One choice for both views (the log and the live one), made from the flags of
:func:`services.replay.command.add_rerun_arguments`. ``--url`` replaced Rerun's own
``--connect`` switch, which would clash with the bus flag ``--connect ENDPOINT`` of the
live view; ``--url`` without a value is Rerun's default viewer address.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import rerun as rr
import rerun.blueprint as rrb

from services.replay.view_drawing import APP_ID


def view_flags_problem(args: argparse.Namespace, prog: str) -> str | None:
    """What is wrong with a view's flags (--rate-hz, the output), as one line, or None."""
    if args.rate_hz <= 0:
        return f"{prog}: --rate-hz {args.rate_hz}: must be > 0"
    return output_problem(args, prog)


def output_problem(args: argparse.Namespace, prog: str) -> str | None:
    """Why the chosen output cannot work here (one line), or None: a viewer to spawn needs a display."""
    if wants_window(args) and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return f"{prog}: no display to open the viewer on; use --save OUT.rrd, --web or --url [URL]"
    return None


def wants_window(args: argparse.Namespace) -> bool:
    """No other output was asked for: spawn a native viewer."""
    return not (args.save or args.web or args.url is not None or args.stdout)


def open_recording(args: argparse.Namespace, blueprint: rrb.Blueprint) -> rr.RecordingStream:
    """A recording stream sent where the flags say, with ``blueprint`` as its default layout."""
    rec = rr.RecordingStream(APP_ID)
    if args.stdout:
        rec.stdout(default_blueprint=blueprint)
    elif args.web:
        served = rec.serve_grpc(default_blueprint=blueprint)  # 9876, or a free port if taken
        rr.serve_web_viewer(open_browser=True, connect_to=served)
        print(f"tamp view: serving {served} (the web viewer opens on it; Ctrl-C stops)", file=sys.stderr)
    elif args.url is not None:
        rec.connect_grpc(args.url, default_blueprint=blueprint)
    elif args.save:
        rec.save(args.save, default_blueprint=blueprint)
    else:
        rec.spawn(default_blueprint=blueprint)
    return rec


def close_recording(rec: rr.RecordingStream, args: argparse.Namespace, *, keep_serving: bool = True) -> None:
    """Flush everything to its output and close it; the web viewer's server stays up until Ctrl-C."""
    rec.flush()
    if args.web and keep_serving:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    rec.disconnect()
