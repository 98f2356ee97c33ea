"""The `tamp` command: one sub-command per service and tool.

Each package contributes its sub-commands through a ``command`` module with a
``register(subparsers)`` function; this table is the only list of them, so the
CLI and the code cannot drift.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

COMMAND_MODULES = (
    "services.planner.command",   # plan
    "services.planner.service",   # planner
    "services.motion.command",    # motion
    "services.robot_bridge.command",  # bridge
    "services.mocap.command",     # mocap, natnet-emulator
    "services.recorder.command",  # record
    "services.replay.command",    # replay, view
    "services.launcher",          # up, router
    "services.bench",             # bench
    "services.bus.secure_command",  # secure-profile
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (modules not yet present are left out)."""
    parser = argparse.ArgumentParser(prog="tamp", description="Affordance-based TAMP runtime for the Stretch")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
