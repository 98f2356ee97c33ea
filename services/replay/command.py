"""`tamp replay` (play back or verify a log) and `tamp view` (the episode in Rerun)."""

from __future__ import annotations

import argparse

from services.bus.config import add_bus_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `replay` and `view` sub-commands."""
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

    v = subparsers.add_parser("view", help="show an episode log in Rerun",
                              description="Build a Rerun recording of an episode log: scene, robot, "
                              "plans, logs.")
    v.add_argument("log", metavar="LOG", help="an MCAP log written by tamp record")
    v.add_argument("--web", action="store_true", help="serve the web viewer (same as --serve)")
    v.add_argument("--rate-hz", type=float, default=30.0, help="pose sampling rate of the view (default 30)")
    v.add_argument("--scene", metavar="FILE", help="scene file, for a log without a tamp/scene message")
    add_rerun_arguments(v)
    v.set_defaults(func=_view)


def add_rerun_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rr.script_add_args`` (what ``rr.script_setup`` reads), without importing rerun.

    Importing rerun costs half a second, which every `tamp` command would pay at start-up;
    tests/replay/test_view.py checks that these stay the same as rerun's.
    """
    group = parser.add_argument_group("rerun")
    group.add_argument("--headless", action="store_true", help="don't show the viewer")
    group.add_argument("--connect", action="store_true", help="connect to an external viewer")
    group.add_argument("--serve", action="store_true", help="host a gRPC + web server, open a web viewer")
    group.add_argument("--url", type=str, default=None, help="connect to this Rerun URL")
    group.add_argument("--save", type=str, default=None, metavar="OUT.rrd",
                       help="write the recording to a .rrd file instead of showing it")
    group.add_argument("--stdout", action="store_true", help="write the recording to standard output")


def _replay(args: argparse.Namespace) -> int:
    from services.replay.replayer import run_replay

    return run_replay(args)


def _view(args: argparse.Namespace) -> int:
    from services.replay.view import run_view

    return run_view(args)
