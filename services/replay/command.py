"""`tamp replay` (play back or verify a log), `tamp view` (an episode in Rerun, from its log or live from the
bus), `tamp foxglove` (the bus for the Foxglove app) and `tamp audit` (contact).

The modules doing the work are imported when their command runs: rerun, FCL and the
URDF meshes cost every other `tamp` command nothing at start-up.
"""

from __future__ import annotations

import argparse
import sys

from services.bus.config import add_bus_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `replay`, `view`, `foxglove` and `audit` sub-commands."""
    p = subparsers.add_parser(
        "replay", help="play a log back onto the bus, or --verify it",
        description="Publish a log's messages with their original timing and headers. With --verify, "
        "recompute every logged output from its logged inputs and compare (exit 1 on a difference).")
    p.add_argument("log", metavar="LOG", help="an MCAP log written by tamp record")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (2: twice as fast, 0: no waiting)")
    p.add_argument("--start", type=float, default=0.0, metavar="T", help="start T seconds into the log")
    p.add_argument("--topics", nargs="+", metavar="GLOB", help="only keys matching these globs")
    p.add_argument("--loop", action="store_true", help="start over at the end until interrupted")
    p.add_argument("--verify", action="store_true", help="deterministic replay test instead of publishing")
    p.add_argument("--wait-subscribers", type=float, default=2.0, metavar="S",
                   help="wait up to S seconds for a subscriber before playing (0: do not wait)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    add_bus_arguments(p)
    p.set_defaults(func=_replay)

    v = subparsers.add_parser(
        "view", help="show an episode in Rerun: from its log, or --live from the bus",
        description="Build a Rerun recording of an episode: scene, robot, plans, logs. From a log (tamp view "
        "LOG), or live from the bus as the messages arrive (tamp view --live [bus flags]), joining at any moment.",
        epilog="Put LOG before a bare --url, or --url would take it for the viewer's address.")
    v.add_argument("log", metavar="LOG", nargs="?", help="an MCAP log written by tamp record (not with --live)")
    v.add_argument("--live", action="store_true", help="subscribe to the bus and draw the episode as it runs")
    v.add_argument("--rate-hz", type=float, default=30.0, help="pose sampling rate of the view (default 30)")
    v.add_argument("--scene", metavar="FILE", help="scene file, for a log (or a bus) without a tamp/scene message")
    add_rerun_arguments(v)
    add_bus_arguments(v)
    v.set_defaults(func=_view)

    f = subparsers.add_parser(
        "foxglove", help="serve the bus over Foxglove's WebSocket protocol (subscribe only)",
        description="Serve every tamp/** topic to the Foxglove app as a channel with its JSON Schema, the poses "
        "as foxglove.FrameTransforms and the scene as foxglove.SceneUpdate boxes. It only subscribes: it "
        "never publishes on the bus. Open the Foxglove app and connect to ws://HOST:PORT.")
    f.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765, 0: any free port)")
    f.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; 0.0.0.0: all)")
    add_bus_arguments(f)
    f.set_defaults(func=_foxglove)

    a = subparsers.add_parser(
        "audit", help="recompute contact between the URDF Stretch and the world from a log",
        description="List every overlap of the robot's URDF links (and what it holds) with a body, from the "
        "logged robot states and the logged truth (or, without truth, the mocap world state). Exit 0 if "
        "none, 1 if any, 2 for a log it cannot audit.")
    a.add_argument("log", metavar="LOG", help="an MCAP log written by tamp record")
    a.add_argument("--scene", metavar="FILE", help="scene file, for a log without a tamp/scene message")
    a.set_defaults(func=_audit)


DEFAULT_RERUN_URL = "rerun+http://127.0.0.1:9876/proxy"
"""Where a Rerun Viewer started with `rerun` listens (Rerun's own default for connect_grpc)."""


def add_rerun_arguments(parser: argparse.ArgumentParser) -> None:
    """Where the recording goes (services.replay.view_output), without importing rerun.

    Importing rerun costs half a second, which every `tamp` command would pay at start-up.
    ``--url`` stands for Rerun's ``--connect`` switch: the live view's ``--connect`` is the bus endpoint.
    """
    group = parser.add_argument_group("rerun output (default: spawn a viewer)")
    group.add_argument("--save", metavar="OUT.rrd", help="write the recording to a .rrd file")
    group.add_argument("--web", "--serve", dest="web", action="store_true",
                       help="serve the recording and open the web viewer on it")
    group.add_argument("--url", nargs="?", const=DEFAULT_RERUN_URL, metavar="URL",
                       help=f"stream to a running Rerun Viewer (without URL: {DEFAULT_RERUN_URL})")
    group.add_argument("--stdout", action="store_true", help="write the recording to standard output (| rerun -)")


def _replay(args: argparse.Namespace) -> int:
    from services.replay.replayer import run_replay

    return run_replay(args)


RERUN_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")


def view_usage_problem(args: argparse.Namespace) -> str | None:
    """What is wrong with a `tamp view` command line (one line), or None."""
    if args.live and args.log:
        return f"{args.log} and --live: give a LOG to view it, or --live to view the bus, not both"
    if not args.live and not args.log:
        return "give a LOG to view, or --live to view the bus as it runs"
    bus_flags = args.connect or args.listen or args.cfg or args.config_file or args.mode != "client"
    if not args.live and bus_flags:
        return "--connect, --listen, --mode, --config and --cfg are bus flags: they go with --live"
    outputs = [flag for flag, given in (("--save", args.save), ("--web", args.web),
                                        ("--url", args.url is not None), ("--stdout", args.stdout)) if given]
    if len(outputs) > 1:
        return f"{' and '.join(outputs)}: give one output"
    if args.url is not None and not args.url.startswith(RERUN_SCHEMES):
        return f"--url {args.url}: expected a Rerun Viewer address such as {DEFAULT_RERUN_URL}"
    return None


def _view(args: argparse.Namespace) -> int:
    problem = view_usage_problem(args)
    if problem:
        print(f"tamp view: {problem}", file=sys.stderr)
        return 2
    if args.live:
        from services.replay.view_live import run_live_view

        return run_live_view(args)
    from services.replay.view import run_view

    return run_view(args)


def _foxglove(args: argparse.Namespace) -> int:
    from services.replay.foxglove_bridge import run_foxglove

    return run_foxglove(args)


def _audit(args: argparse.Namespace) -> int:
    from services.replay.audit import run_audit

    return run_audit(args)
