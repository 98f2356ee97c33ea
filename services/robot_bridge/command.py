"""`tamp bridge`: the robot bridge (simulated Stretch by default, or the real one through stretch_body)."""

from __future__ import annotations

import argparse

from services.bus.config import add_bus_arguments
from services.robot_bridge import sim_backend, stretch_backend  # noqa: F401 - each registers its --backend
from services.robot_bridge.backend import BACKENDS


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `bridge` sub-command."""
    parser = subparsers.add_parser("bridge", help="run the robot bridge (sim or real Stretch)",
                                   description="Execute robot commands on a simulated or real Stretch.")
    parser.add_argument("--backend", choices=sorted(BACKENDS), default="sim",
                        help="robot backend (default sim)")
    parser.add_argument("--scene", metavar="SCENE",
                        help="scene file to simulate (default: the one published on tamp/scene)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="simulated time per real time; 0: as fast as possible while moving (default 1)")
    parser.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                        help="control and publish rate in Hz of the time base (default 50)")
    parser.add_argument("--event", action="append", default=[], metavar="T:KIND:ARGS",
                        help="inject a world event at sim time T s: move:OBJ:x,y,z, remove:OBJ, spill:OBJ, "
                             "grip_fail:OBJ (repeatable)")
    parser.add_argument("--faults", metavar="FILE",
                        help="JSON file of simulated failure modes (overrides the scene's sim section)")
    parser.add_argument("--state", metavar="FILE",
                        help="checkpoint the simulated world to FILE and, if FILE exists, continue from it: "
                             "a bridge restarted on the same file carries on the same world (sim only)")
    parser.add_argument("--check", action="store_true",
                        help="with --backend stretch: start the robot, print its preflight (stretch_body version, "
                             "homed, runstop, battery, joint ranges, speed profile) and exit 0 if ready, 1 if not")
    add_bus_arguments(parser)

    def run(args: argparse.Namespace) -> int:
        from services.robot_bridge.service import run_bridge

        return run_bridge(args)

    parser.set_defaults(func=run)
