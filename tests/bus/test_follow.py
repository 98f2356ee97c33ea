"""Lockstep at --speed 0 (services.bus.follow): what a follower says, and when the simulator waits for it."""

from __future__ import annotations

import threading

from services.bus.follow import LEAD_NS, PERIOD_NS, Follower, Followers
from services.kernel import messages as m
from tests.fakebus import FakeBus

S = 1_000_000_000


def follows(bus: FakeBus) -> list[tuple[int, bool]]:
    return [(msg.through_ns, msg.holding) for msg in bus.of(m.SIM_FOLLOW)]


def report(name: str, through_ns: int, holding: bool = True) -> m.SimFollow:
    return m.SimFollow(follower=name, through_ns=through_ns, holding=holding)


def test_a_follower_reports_when_its_hold_starts_then_once_per_period_and_never_goes_back() -> None:
    bus = FakeBus("mocap")
    follower = Follower(bus, "mocap")
    for through in (10, 20, PERIOD_NS - 1, PERIOD_NS + 10, PERIOD_NS + 20, 5, 2 * PERIOD_NS + 10):
        follower.handled(through)
    assert follows(bus) == [(10, True), (PERIOD_NS + 10, True), (2 * PERIOD_NS + 10, True)]
    assert all(msg.follower == "mocap" for msg in bus.of(m.SIM_FOLLOW))


def test_a_release_is_said_once_and_the_next_hold_is_said_at_once() -> None:
    bus = FakeBus("planner")
    follower = Follower(bus, "planner")
    follower.release()  # not holding: nothing to say
    follower.handled(3 * S)
    follower.release()
    follower.release()
    follower.handled(3 * S + 1)  # within the period, but a new hold
    assert follows(bus) == [(3 * S, True), (3 * S, False), (3 * S + 1, True)]
    assert follower.holding


def test_only_a_live_holding_follower_behind_by_more_than_the_lead_holds_a_tick_back() -> None:
    followers = Followers()
    tick = 10 * S
    followers.on_follow(report("mocap", tick - LEAD_NS - 1))
    assert followers.holding_back(tick, since_ns=0) == [], "no health token heard yet: not waited for"
    followers.on_liveliness("mocap", True)
    assert followers.holding_back(tick, since_ns=0) == ["mocap"]
    followers.on_follow(report("mocap", tick - LEAD_NS))
    assert followers.holding_back(tick, since_ns=0) == [], "exactly the lead ahead is allowed"
    followers.on_liveliness("planner", True)
    followers.on_follow(report("planner", 0, holding=False))
    assert followers.holding_back(tick, since_ns=0) == [], "a released follower is not waited for"
    followers.on_follow(report("planner", 2 * S))
    assert followers.holding_back(tick, since_ns=0) == ["planner"]


def test_a_lost_follower_is_forgotten_until_it_reports_again() -> None:
    followers = Followers()
    followers.on_liveliness("planner", True)
    followers.on_follow(report("planner", 0))
    assert followers.holding_back(5 * S, since_ns=0) == ["planner"]
    followers.on_liveliness("planner", False)
    assert followers.holding_back(5 * S, since_ns=0) == [], "a killed planner must not freeze the world"
    followers.on_liveliness("planner", True)  # restarted: its old hold died with it
    assert followers.holding_back(5 * S, since_ns=0) == []
    followers.on_follow(report("planner", S))
    assert followers.holding_back(5 * S, since_ns=0) == ["planner"]


def test_a_resumed_simulator_runs_its_first_lead_before_waiting() -> None:
    """Followers last reported the dead simulator's time; they can only catch up on the new one's ticks."""
    followers = Followers()
    followers.on_liveliness("mocap", True)
    followers.on_follow(report("mocap", 20 * S))
    resumed = 27 * S
    assert followers.holding_back(resumed + LEAD_NS, since_ns=resumed) == []
    assert followers.holding_back(resumed + LEAD_NS + 1, since_ns=resumed) == ["mocap"]


def test_a_waiting_tick_goes_on_when_the_follower_catches_up() -> None:
    followers = Followers()
    followers.on_liveliness("mocap", True)
    followers.on_follow(report("mocap", 0))
    tick = LEAD_NS + 5 * S
    done = threading.Event()
    waiter = threading.Thread(target=lambda: (followers.wait(tick, 0, threading.Event()), done.set()))
    waiter.start()
    followers.on_follow(report("mocap", 5 * S))
    assert done.wait(10.0), "the report did not wake the waiting tick"
    waiter.join(10.0)


def test_a_waiting_tick_returns_when_stopped() -> None:
    followers = Followers()
    followers.on_liveliness("mocap", True)
    followers.on_follow(report("mocap", 0))
    stop = threading.Event()
    done = threading.Event()
    waiter = threading.Thread(target=lambda: (followers.wait(5 * S, 0, stop), done.set()))
    waiter.start()
    stop.set()
    assert done.wait(10.0), "a stopping bridge stayed in the wait"
    waiter.join(10.0)


def test_a_follower_silent_for_the_stall_bound_is_let_go_with_a_warning_and_taken_back_when_it_reports() -> None:
    now = [100.0]
    followers = Followers(stall_s=10.0, clock_s=lambda: now[0])
    followers.on_liveliness("planner", True)
    followers.on_follow(report("planner", 0))
    now[0] = 110.0  # its report is 10 s old: the wait lets it go without blocking
    warnings: list[str] = []
    followers.wait(5 * S, 0, threading.Event(), warnings.append)
    assert followers.let_go == 1 and len(warnings) == 1
    assert "lockstep: planner" in warnings[0] and "0.00 s" in warnings[0]
    assert followers.holding_back(5 * S, since_ns=0) == []
    followers.on_follow(report("planner", S))
    assert followers.holding_back(5 * S, since_ns=0) == ["planner"]
