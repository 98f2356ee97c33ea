"""The life cycle every service shares: open the bus, follow the clock, declare health, run until told to stop.

A service module only says what it subscribes to and what it calls; this module
does the rest the same way for all of them.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Callable

import zenoh

from services.bus.clock import Clock, FollowedClock
from services.bus.config import BusConfigError, build_config, options_from_args, zenoh_reason
from services.bus.session import Bus
from services.kernel import messages as m

DROP_REPORT_PERIOD_S = 1.0


def open_bus(service: str, args: argparse.Namespace, *, clock: Clock | None = None,
             follow_sim_clock: bool = True, clock_from: m.Topic = m.SIM_CLOCK) -> Bus:
    """A Bus for ``service`` from the parsed bus flags; follows the bridge's time base unless given a clock.

    clock_from: tamp/sim/clock, or a topic the bridge stamps every tick that the service subscribes to
    anyway (tamp/robot/state): its stamps are the same time, one message fewer per tick (Bus.follow_stamps).
    """
    conf = build_config(options_from_args(args))
    if clock is None and follow_sim_clock:
        followed = FollowedClock()
        bus = Bus(service, conf, clock=followed)
        if clock_from is m.SIM_CLOCK:
            bus.subscribe(m.SIM_CLOCK, lambda msg: followed.update(msg.sim_time_ns))
        else:
            bus.follow_stamps(clock_from, followed)
        return bus
    return Bus(service, conf, clock=clock)


def run_service(service: str, args: argparse.Namespace, setup: Callable[[Bus, threading.Event], None], *,
                clock: Clock | None = None, follow_sim_clock: bool = True, clock_from: m.Topic = m.SIM_CLOCK,
                linger_s: float = 0.0, before_close: Callable[[], None] | None = None) -> int:
    """Open the bus, call ``setup(bus, stop)``, declare health and block until SIGINT/SIGTERM or ``stop``.

    linger_s: keep the subscriptions open this long after the stop (the recorder uses it to
    catch messages still in flight when everything is stopped at once).
    before_close: called once stopped, with the bus still open (the planner ends its episode there, so
    its last status and the robot's stop go out).
    Returns the process exit code: 0 on a clean stop, 2 on bad bus flags or a bus it cannot open
    (no router at the endpoint, credentials or certificate refused).
    """
    try:
        bus = open_bus(service, args, clock=clock, follow_sim_clock=follow_sim_clock, clock_from=clock_from)
    except BusConfigError as exc:
        print(f"tamp {service}: {exc}", file=sys.stderr)
        return 2
    except zenoh.ZError as exc:
        print(f"tamp {service}: cannot open the bus: {zenoh_reason(exc)}", file=sys.stderr)
        return 2
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    try:
        setup(bus, stop)
        if unheard := bus.unheard_stamps():
            raise RuntimeError(f"{service} follows the stamps of {', '.join(unheard)} but does not subscribe to it")
        bus.declare_health()
        last_total = -1
        while not stop.wait(DROP_REPORT_PERIOD_S):
            total = bus.drops.total
            if total != last_total:
                bus.publish_drops()
                last_total = total
        if before_close is not None:
            before_close()
        if linger_s > 0:
            time.sleep(linger_s)
    finally:
        bus.close()
    return 0
