"""`tamp planner`: the planner service, a thin shell around the executive.

Subscribes to world state and events (mocap), robot feedback (bridge) and
motion replies (motion); runs one episode of the scene's task in a thread once
the services it needs are up; publishes plans, motion requests, commands and
the episode status. It stays up after the episode (so a viewer or replay can
keep talking to it) until SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import threading
from typing import Any

from services.bus.config import add_bus_arguments
from services.bus.service import run_service
from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.planner.executive import REQUIRED_SERVICES, Executive, Timeouts
from services.planner.feasibility import DEFAULT_MODE, MODES
from services.planner.symbolic_planner import Planner

EXECUTIVE_JOIN_S = 5.0
"""How long a stopping planner waits for its executive to end (its waits return at once; a plan search
under way finishes first)."""


def run_planner(args: argparse.Namespace) -> int:
    """The `tamp planner` command; returns the exit code."""
    scene = load_scene(args.scene)
    planner = Planner()  # warm: translator imported, search binary located, before any request
    outcome: dict[str, Any] = {}
    running: dict[str, Any] = {}  # the executive and its thread, once setup has made them

    def setup(bus: Any, stop: threading.Event) -> None:
        executive = Executive(bus, scene, mode=args.feasibility, seed=args.seed, planner=planner,
                              timeouts=Timeouts(services_s=args.wait), stop=stop)
        bus.subscribe(m.WORLD_STATE, executive.inputs.on_world_state)
        bus.subscribe(m.WORLD_EVENT, executive.inputs.on_world_event)
        bus.subscribe(m.ROBOT_FEEDBACK, executive.inputs.on_feedback)
        bus.subscribe(m.ROBOT_STATE, executive.inputs.on_robot_state)
        bus.subscribe(m.MOTION_REPLY, executive.inputs.on_motion_reply)
        bus.subscribe(m.SIM_COLLISION, executive.inputs.on_collision)
        bus.subscribe(m.SIM_FOLLOW, executive.inputs.on_follow, key=m.follow_key("mocap"))
        bus.watch_health(executive.inputs.on_liveliness, history=True)

        def episode() -> None:
            executive.status("waiting", reason="waiting for " + ", ".join(sorted(REQUIRED_SERVICES)))
            missing = bus.wait_for_services(set(REQUIRED_SERVICES), args.wait, stop=stop)
            if stop.is_set():
                outcome["state"] = "failed"
                bus.log("info", "episode failed: planner stopped before the episode began")
                return
            if missing:
                executive.status("failed", reason=f"services not up: {', '.join(sorted(missing))}")
                outcome["state"] = "failed"
                return
            end = executive.run()
            outcome["state"] = end.state
            bus.log("info", f"episode {end.state}: {end.reason}")
            if args.exit_when_done:
                stop.set()

        running["executive"] = executive
        running["thread"] = threading.Thread(target=episode, name="executive", daemon=True)
        running["thread"].start()

    def end_the_episode() -> None:
        """Stopped: the executive's waits return, it stops the robot and says why, with the bus still open.
        Joined, it is not left inside a Zenoh call as the interpreter finalises, where CPython's
        pthread_exit of it in PyO3's frames would abort the process (services/bus/joined.py)."""
        if "thread" in running:
            running["executive"].inputs.close()
            running["thread"].join(EXECUTIVE_JOIN_S)

    # the time base from the robot state it hears every tick anyway (Bus.follow_stamps), not tamp/sim/clock
    code = run_service("planner", args, setup, clock_from=m.ROBOT_STATE, before_close=end_the_episode)
    if code == 0 and args.exit_when_done:
        return 0 if outcome.get("state") == "succeeded" else 1
    return code


def register(sub: argparse._SubParsersAction) -> None:
    """Add `tamp planner`."""
    parser = sub.add_parser("planner", help="run the planner service (plans, checks, executes the task)")
    parser.add_argument("--scene", required=True, help="scene file whose task to run")
    parser.add_argument("--feasibility", choices=MODES, default=DEFAULT_MODE,
                        help="feasibility feedback mode (--mode is the zenoh session mode)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the motion sampling")
    parser.add_argument("--wait", type=float, default=60.0, help="seconds to wait for motion, bridge, mocap")
    parser.add_argument("--exit-when-done", action="store_true",
                        help="exit when the episode ends (0 if the goal holds, else 1)")
    add_bus_arguments(parser)
    parser.set_defaults(func=run_planner)
