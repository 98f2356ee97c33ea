"""The executive as a follower of the simulator (services.bus.follow): it holds the simulator while a command
runs, at what mocap has shown, and lets go before it waits for time to pass."""

from __future__ import annotations

from services.kernel import messages as m
from services.kernel.step import Step
from services.planner.executive import Replan
from tests.fakebus import FakeBus
from tests.planner.test_executive_watch import SCENE, answer_stops, executive, feedback, world_at

S = 1_000_000_000
FIRST = Step.parse("gofromto idle loc1 ladle loc1")


def mocap_at(through_ns: int) -> m.SimFollow:
    msg = m.SimFollow(follower="mocap", through_ns=through_ns)
    msg.header = m.Header(sender="mocap", seq=0, stamp_ns=through_ns)
    return msg


def world() -> m.WorldState:
    """Mocap's world state of demo 1's start (poses as the bus carries them)."""
    state = world_at(1, [])
    state.objects = [m.ObjectState(name=o.name, pose=m.Pose(position=o.pose.position)) for o in SCENE.objects]
    return state


def follows(bus: FakeBus) -> list[tuple[int, bool]]:
    return [(msg.through_ns, msg.holding) for msg in bus.of(m.SIM_FOLLOW)]


def answer_motion(ex, bus: FakeBus) -> None:
    """A motion service that finds every step feasible, with a one-waypoint drive."""
    def motion(req: m.MotionRequest) -> None:
        ex.inputs.on_motion_reply(m.MotionReply(request_id=req.request_id, step=req.step, feasible=True,
                                                trajectory=m.Trajectory(base=[(1.0, 2.0, 0.0)])))

    bus.subscribe(m.MOTION_REQUEST, motion)


def test_a_step_holds_the_simulator_from_before_its_command_to_its_end() -> None:
    ex, bus = executive()
    ex.watch.plan = [FIRST]
    ex.inputs.on_world_state(world())
    ex.inputs.on_follow(mocap_at(2 * S))
    answer_motion(ex, bus)
    heard_at_command: list[list[tuple[int, bool]]] = []

    def bridge(cmd: m.RobotCommand) -> None:
        heard_at_command.append(follows(bus))
        ex.inputs.on_follow(mocap_at(3 * S))  # mocap goes on while the command runs
        ex.inputs.on_feedback(feedback(cmd.command_id, "succeeded", 3 * S))

    bus.subscribe(m.ROBOT_COMMAND, bridge)
    ex.t.catch_up_s = 0.2  # no world state from after the step comes: the step ends there
    ex._execute(0, FIRST, SCENE)
    assert heard_at_command == [[(2 * S, True)]], "the hold goes out before the command"
    assert follows(bus)[-1] == (follows(bus)[-2][0], False), "released once the command ended"
    assert all(through in (2 * S, 3 * S) for through, _ in follows(bus)), follows(bus)


def test_without_a_simulating_mocap_nothing_is_held() -> None:
    """The real OptiTrack (or a log) says nothing on tamp/sim/follow: there is no simulator to hold."""
    ex, bus = executive()
    ex.watch.plan = [FIRST]
    ex.inputs.on_world_state(world())
    answer_motion(ex, bus)
    bus.subscribe(m.ROBOT_COMMAND, lambda cmd: ex.inputs.on_feedback(feedback(cmd.command_id, "succeeded", 5)))
    ex.t.catch_up_s = 0.2
    ex._execute(0, FIRST, SCENE)
    assert bus.of(m.ROBOT_COMMAND) and follows(bus) == []


def test_a_world_change_during_a_step_stops_the_robot_before_letting_the_simulator_go() -> None:
    """The release after the stop: the bridge hears the stop first, so no tick passes with the robot driving
    on unwatched; and the release before waiting for the robot to come to rest, which takes ticks."""
    ex, bus = executive()
    ex.watch.plan = [Step.parse("move ladle loc1 pot loc1"), Step.parse("do_liquid ladle loc1 pot loc1")]
    ex.inputs.on_world_state(world_at(4, ["has_liquid(pot)"]))
    ex.inputs.on_follow(mocap_at(S))
    answer_stops(ex, bus)
    ex._hold()
    ex.inputs.on_world_event(m.WorldEvent(kind="fact_removed", object="pot", detail="has_liquid(pot)", revision=5))
    ended = ex.await_command("c1", 0, ex.watch.plan[0], ex.inputs.loss_counts())
    assert isinstance(ended, Replan) and "has_liquid(pot)" in ended.cause
    sent = [(m.topic_for_key(key), msg) for key, msg in bus.sent]
    stop_at = next(i for i, (t, msg) in enumerate(sent) if t == m.ROBOT_COMMAND and msg.kind == "stop")
    release_at = next(i for i, (t, msg) in enumerate(sent) if t == m.SIM_FOLLOW and not msg.holding)
    assert stop_at < release_at


def test_a_step_lets_go_once_mocap_is_gone() -> None:
    """A dead mocap's progress says nothing: held there, the simulator would make nothing for the restarted
    mocap to catch up on, and the step would wait out the stall bound."""
    ex, bus = executive()
    ex.inputs.on_liveliness("mocap", True)
    ex.inputs.on_follow(mocap_at(S))
    ex._hold()
    assert follows(bus) == [(S, True)]
    ex.inputs.on_liveliness("mocap", False)
    ex._hold()
    assert follows(bus) == [(S, True), (S, False)]
    ex.inputs.on_follow(mocap_at(2 * S))  # restarted, and following again
    ex._hold()
    assert follows(bus)[-1] == (2 * S, True)


def test_only_mocaps_progress_counts() -> None:
    ex, _ = executive()
    other = m.SimFollow(follower="probe", through_ns=9 * S)
    ex.inputs.on_follow(other)
    assert ex.inputs.mocap_through_ns is None
    ex.inputs.on_follow(mocap_at(S))
    assert ex.inputs.mocap_through_ns == S
