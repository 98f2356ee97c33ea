"""The simulated bridge at --speed 0 ticks no further than the lockstep lead past a holding follower
(services.bus.follow), and not at all for one whose token is gone; at a real-time speed it waits for nobody."""

from __future__ import annotations

import threading
import time

from services.bus.clock import ManualClock
from services.bus.follow import LEAD_NS, Followers
from services.kernel import messages as m
from services.robot_bridge.service import BridgeService
from services.robot_bridge.sim_backend import SimStretch
from tests.fakebus import FakeBus
from tests.robot_bridge.fixtures import kitchen

S = 1_000_000_000
RATE_HZ = 50.0
DEADLINE_S = 30.0


class Spy:
    """The stall clock of the bridge's Followers: each call while a tick is held back is a sign it waits."""

    def __init__(self) -> None:
        self.waiting = threading.Condition()
        self.calls = 0

    def __call__(self) -> float:
        with self.waiting:
            self.calls += 1
            self.waiting.notify_all()
        return time.monotonic()


def bridge(speed: float = 0.0) -> tuple[BridgeService, FakeBus, Spy]:
    clock = ManualClock()
    bus = FakeBus("bridge", clock=clock)
    service = BridgeService(bus, SimStretch(kitchen()), clock=clock, speed=speed)
    spy = Spy()
    service.followers = Followers(clock_s=spy)
    return service, bus, spy


def report(through_ns: int, holding: bool = True) -> m.SimFollow:
    return m.SimFollow(follower="mocap", through_ns=through_ns, holding=holding)


def held_at(service: BridgeService, spy: Spy, tick_ns: int) -> None:
    """Wait until the loop is waiting to tick at ``tick_ns`` (its clock one tick before)."""
    def waiting() -> bool:
        return (service.clock.ns + round(S / RATE_HZ) == tick_ns
                and service.followers.holding_back(tick_ns, 0) != [])

    with spy.waiting:
        assert spy.waiting.wait_for(waiting, DEADLINE_S), f"the clock went on to {service.clock.ns / S:.2f} s"


def drive(service: BridgeService, bus: FakeBus) -> None:
    """A long drive, so the loop runs flat out (idle, --speed 0 runs at real time)."""
    cmd = m.RobotCommand(command_id="c1", kind="trajectory",
                         trajectory=m.Trajectory(base=[(1.0, 1.0, 3.1), (1.0, 1.0, -3.1), (1.0, 1.0, 3.1)]))
    cmd.header = m.Header(sender="planner", seq=0, stamp_ns=0)
    service.on_command(cmd)
    assert [f.status for f in bus.of(m.ROBOT_FEEDBACK)] == ["accepted"]


def test_the_simulator_waits_a_lead_past_a_holding_follower_and_goes_on_as_it_reports() -> None:
    service, bus, spy = bridge()
    service.on_liveliness("mocap", True)
    service.followers.on_follow(report(0))
    drive(service, bus)
    ticked = threading.Condition()

    def on_clock(_: m.SimClock) -> None:
        with ticked:
            ticked.notify_all()

    bus.subscribe(m.SIM_CLOCK, on_clock)
    stop = threading.Event()
    loop = threading.Thread(target=service.run, args=(stop, RATE_HZ))
    loop.start()
    try:
        dt = round(S / RATE_HZ)
        held_at(service, spy, LEAD_NS + dt)
        assert service.clock.ns == LEAD_NS, "ticks up to the lead past the follower went out"
        service.followers.on_follow(report(2 * S))
        held_at(service, spy, 3 * S + dt)
        assert max(c.sim_time_ns for c in bus.of(m.SIM_CLOCK)) == 3 * S
        service.on_liveliness("mocap", False)  # gone: its hold goes with it
        with ticked:
            assert ticked.wait_for(lambda: service.clock.ns > 3 * S + 5 * dt, DEADLINE_S)
    finally:
        stop.set()
        loop.join(DEADLINE_S)
    assert not loop.is_alive()


def test_a_released_follower_and_a_real_time_speed_hold_nothing() -> None:
    service, _, spy = bridge()
    service.on_liveliness("mocap", True)
    service.followers.on_follow(report(0, holding=False))
    assert service.lockstep and service.followers.holding_back(5 * S, 0) == []
    real_time, _, _ = bridge(speed=1.0)
    assert not real_time.lockstep
