"""A service that hears the bridge's robot state every tick takes the time base from its stamps (Bus.follow_stamps)
instead of a second message per tick on tamp/sim/clock: real sessions through a real router."""

from __future__ import annotations

import threading

from services.bus.clock import FollowedClock
from services.bus.config import BusOptions, build_config
from services.bus.session import Bus
from services.kernel import messages as m
from tests.recorder.harness import client_bus, router, wait_until

MS = 1_000_000


def robot_state() -> m.RobotState:
    return m.RobotState(base=m.BaseState(x=0.0, y=0.0, theta=0.0), arm=m.ArmState())


def test_the_clock_is_at_the_stamp_before_the_handler_runs_and_never_goes_back() -> None:
    clock = FollowedClock()
    seen: list[tuple[int, int]] = []
    done = threading.Event()
    with router() as endpoint, client_bus("bridge", endpoint) as bridge:
        follower = Bus("planner", build_config(BusOptions(connect=[endpoint])), clock=clock)
        try:
            follower.follow_stamps(m.ROBOT_STATE, clock)
            assert follower.unheard_stamps() == [m.ROBOT_STATE.key], "nobody subscribed yet: its clock would stand"

            def on_state(msg: m.RobotState) -> None:
                seen.append((msg.header.stamp_ns, clock.now_ns()))
                if msg.header.stamp_ns == 30 * MS:  # the last one sent
                    done.set()

            follower.subscribe(m.ROBOT_STATE, on_state)
            assert follower.unheard_stamps() == []
            # the first put may go out before the router has the subscription: keep the tick going until heard
            assert wait_until(lambda: (bridge.publish(m.ROBOT_STATE, robot_state(), stamp_ns=20 * MS), bool(seen))[1])
            for stamp in (40 * MS, 30 * MS):  # a stamp from before (a log replayed onto the bus) does not win
                bridge.publish(m.ROBOT_STATE, robot_state(), stamp_ns=stamp)
            assert done.wait(10.0), seen
            assert all(pair == (20 * MS, 20 * MS) for pair in seen[:-2]), seen  # the clock was there already
            assert seen[-2:] == [(40 * MS, 40 * MS), (30 * MS, 40 * MS)]
            assert follower.clock.now_ns() == 40 * MS
        finally:
            follower.close()
