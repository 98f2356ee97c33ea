"""`tamp router`: a Zenoh router (zenoh-python in router mode) in this process.

Its own command module, apart from `tamp up`'s launcher: the router process of every
episode imports only the bus, not the launcher's scene loader, planner modes and
bridge events (0.3 CPU-s at each start).
"""

from __future__ import annotations

import argparse
import sys

from services.bus.config import BusConfigError, add_bus_arguments, options_from_args
from services.bus.router import router_config, run_router


def run_router_command(args: argparse.Namespace) -> int:
    """`tamp router`: a Zenoh router in this process until SIGINT/SIGTERM."""
    opts = options_from_args(args)
    try:
        conf = router_config(opts.listen, opts)
    except BusConfigError as exc:
        print(f"tamp router: {exc}", file=sys.stderr)
        return 2
    try:
        run_router(conf)
    except Exception as exc:  # zenoh refuses e.g. an address in use
        print(f"tamp router: cannot start: {str(exc).split(' at /', 1)[0]}", file=sys.stderr)
        return 1
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `tamp router`."""
    router = sub.add_parser("router", help="run a Zenoh router (zenoh-python, router mode)")
    add_bus_arguments(router, default_mode="router")
    router.set_defaults(func=run_router_command)
