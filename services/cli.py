"""The `tamp` command: one sub-command per service and tool.

Each package contributes its sub-commands through a ``command`` module with a
``register(subparsers)`` function; `COMMANDS` is the only list of them, so the
CLI and the code cannot drift (tests/test_cli.py checks that every module
registers exactly the commands listed for it).

Only the module of the sub-command being run is imported: `tamp up` starts six
processes, and importing every command module (the motion planner's trimesh,
FCL and scipy, the translator of Fast Downward) cost each of them about a
second of CPU before it could even open its bus, the router and the recorder
included.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

# Before any command module imports numpy: its OpenBLAS starts a pool of threads per core at import. Every
# service is a process of its own and multiplies only 4x4 and hull-sized matrices, so the pool bought them
# nothing and cost each start-up 0.08 CPU-s; with it, a demo-1 episode's processes took 8.8 CPU-s, without
# 8.35 (three runs each, alternating). A value the user sets wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from services.kernel.errors import InputError

COMMANDS: dict[str, str] = {
    "plan": "services.planner.command",
    "planner": "services.planner.service",
    "motion": "services.motion.service",
    "bridge": "services.robot_bridge.command",
    "mocap": "services.mocap.command",
    "natnet-emulator": "services.mocap.command",
    "record": "services.recorder.command",
    "replay": "services.replay.command",
    "view": "services.replay.command",
    "foxglove": "services.replay.command",
    "audit": "services.replay.command",
    "up": "services.launcher",
    "router": "services.bus.router_command",
    "bench": "services.bench",
    "corpus": "services.corpus.command",
    "secure-profile": "services.bus.secure_command",
}
"""Sub-command -> the module whose ``register`` adds it."""

COMMAND_MODULES = tuple(dict.fromkeys(COMMANDS.values()))
"""Every command module, in the order `tamp --help` lists them."""


def _wanted_command(argv: list[str]) -> str | None:
    """The sub-command argv names (the first word that is not an option), if it is a known one."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser: only the module of the sub-command in ``argv``, else every module (help, errors)."""
    parser = argparse.ArgumentParser(prog="tamp", description="Affordance-based TAMP runtime for the Stretch")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = _wanted_command(argv) if argv is not None else None
    for name in (COMMANDS[wanted],) if wanted else COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except InputError as exc:  # a user's file, flag or log is wrong: one line, no traceback
        print(f"tamp {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
