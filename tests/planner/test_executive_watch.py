"""What the executive watches during a step: the bridge going away (the command is lost with it, so stop
and replan) and objects that moved (only those the plan did not move itself)."""

from __future__ import annotations

import threading
from pathlib import Path

from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.kernel.step import Step
from services.planner.executive import EpisodeEnd, Executive, Replan, Timeouts
from tests.fakebus import FakeBus

SCENE = load_scene(Path(__file__).resolve().parents[2] / "scenes" / "soup_demo1.json")
STEP = Step.parse("move ladle loc1 pot loc1")


def executive(services_s: float = 5.0) -> tuple[Executive, FakeBus]:
    bus = FakeBus("planner")
    ex = Executive(bus, SCENE, timeouts=Timeouts(services_s=services_s, step_s=10.0))
    ex.watch.plan = [STEP]
    ex.inputs.on_liveliness("bridge", True)
    ex.inputs.on_liveliness("motion", True)
    return ex, bus


def feedback(command_id: str, status: str, stamp_ns: int) -> m.RobotFeedback:
    """The bridge's feedback on a command, stamped on its clock."""
    fb = m.RobotFeedback(command_id=command_id, status=status)
    fb.header = m.Header(sender="bridge", seq=1, stamp_ns=stamp_ns)
    return fb


def answer_stops(ex: Executive, bus: FakeBus, stamp_ns: int = 50) -> None:
    """A bridge that stops at once (feedback stamped ``stamp_ns``), and mocap's state from after it."""
    def bridge(cmd: m.RobotCommand) -> None:
        if cmd.kind == "stop":
            ex.inputs.on_feedback(feedback(cmd.command_id, "succeeded", stamp_ns))
            world = world_at(2, [], stamp_ns=stamp_ns)
            world.robot_stamp_ns = stamp_ns
            ex.inputs.on_world_state(world)

    bus.subscribe(m.ROBOT_COMMAND, bridge)


def test_a_bridge_restarted_during_a_step_stops_the_robot_and_replans() -> None:
    ex, bus = executive()
    answer_stops(ex, bus)
    losses = ex.inputs.loss_counts()

    def restart() -> None:
        ex.inputs.on_liveliness("bridge", False)
        threading.Timer(0.2, ex.inputs.on_liveliness, args=("bridge", True)).start()

    threading.Timer(0.1, restart).start()
    ended = ex.await_command("c1", 0, STEP, losses)
    assert isinstance(ended, Replan) and "bridge lost during 'move ladle loc1 pot loc1'" in ended.cause
    assert [c.kind for c in bus.of(m.ROBOT_COMMAND)] == ["stop"], "stopped once the bridge is back"


def test_motion_lost_during_a_step_stops_the_robot_at_once_and_replans_when_it_is_back() -> None:
    ex, bus = executive()
    answer_stops(ex, bus)
    losses = ex.inputs.loss_counts()
    stops_while_gone: list[int] = []

    def kill_motion() -> None:
        ex.inputs.on_liveliness("motion", False)
        ex.inputs.on_liveliness("planner", False)  # other services come and go without effect

    def restart_motion() -> None:
        stops_while_gone.append(len(bus.of(m.ROBOT_COMMAND)))
        ex.inputs.on_liveliness("motion", True)

    threading.Timer(0.1, kill_motion).start()
    threading.Timer(0.5, restart_motion).start()
    ended = ex.await_command("c1", 0, STEP, losses)
    assert isinstance(ended, Replan) and "motion lost during" in ended.cause
    assert stops_while_gone == [1], "the robot was stopped while motion was gone"


def test_a_bridge_that_does_not_come_back_ends_the_episode() -> None:
    ex, bus = executive(services_s=0.3)
    losses = ex.inputs.loss_counts()
    threading.Timer(0.1, ex.inputs.on_liveliness, args=("bridge", False)).start()
    ended = ex.await_command("c1", 0, STEP, losses)
    assert isinstance(ended, EpisodeEnd) and ended.state == "failed" and "went away during" in ended.reason


def test_feedback_still_ends_the_step_while_the_bridge_stays() -> None:
    ex, bus = executive()
    threading.Timer(0.1, ex.inputs.on_feedback, args=(feedback("c1", "succeeded", 42),)).start()
    assert ex.await_command("c1", 0, STEP, ex.inputs.loss_counts()) == 42
    assert bus.of(m.ROBOT_COMMAND) == []


def world_with_ladle_at(z: float, held: str | None) -> m.WorldState:
    objects = [m.ObjectState(name=o.name, pose=m.Pose(position=(o.pose.position[0], o.pose.position[1],
                                                                 z if o.name == "ladle" else o.pose.position[2])))
               for o in SCENE.objects]
    world = m.WorldState(revision=1, robot=m.BaseState(1.0, 1.0, 0.0), arm=m.ArmState(), objects=objects,
                         facts=[], held=held)
    world.header = m.Header(sender="mocap", seq=1, stamp_ns=1)
    return world


def test_the_tool_the_plan_releases_may_fall_but_a_tool_moved_by_someone_else_replans() -> None:
    """A plan made with the ladle already in hand (after a restart) has no grip step, only its ungrip."""
    ex, _ = executive()
    ex.watch.plan = [Step.parse("move ladle loc1 bowl loc1"), Step.parse("ungrip ladle")]
    ex.watch.planned_at = {o.name: o.pose.position for o in world_with_ladle_at(1.0, "ladle").objects}
    ex.inputs.on_world_state(world_with_ladle_at(0.6, None))  # released: it dropped 0.4 m
    assert ex.world_change(1, during=True) == ""
    # before its ungrip, nobody of ours let go of it
    assert ex.world_change(0, during=True) == "world changed: moved ladle 0.400 m"


def world_at(revision: int, facts: list[str], stamp_ns: int | None = None) -> m.WorldState:
    world = m.WorldState(revision=revision, robot=m.BaseState(1.0, 1.0, 0.0), arm=m.ArmState(),
                         objects=[m.ObjectState(name=o.name, pose=o.pose) for o in SCENE.objects], facts=facts)
    world.header = m.Header(sender="mocap", seq=revision, stamp_ns=revision if stamp_ns is None else stamp_ns)
    return world


def test_a_replan_for_a_world_event_plans_from_a_state_that_shows_it() -> None:
    """The event (the pot lost its soup, revision 5) can arrive before the world state of revision 5:
    planned from revision 4 the plan would still scoop from the pot (seen in the spilled-pot episode)."""
    ex, _ = executive()
    ex.watch.plan = [Step.parse("move ladle loc1 pot loc1"), Step.parse("do_liquid ladle loc1 pot loc1")]
    ex.inputs.on_world_state(world_at(4, ["has_liquid(pot)"]))
    ex.inputs.on_world_event(m.WorldEvent(kind="fact_removed", object="pot", detail="has_liquid(pot)", revision=5))
    assert ex.world_change(0) == "world changed: fact_removed pot has_liquid(pot)"
    threading.Timer(0.2, ex.inputs.on_world_state, args=(world_at(5, []),)).start()
    world = ex._world_to_plan_from()
    assert world.revision == 5 and world.facts == []


def test_a_replan_does_not_wait_past_effect_s_for_a_revision_a_restarted_mocap_never_reaches() -> None:
    ex, _ = executive()
    ex.t = Timeouts(services_s=5.0, step_s=10.0, effect_s=0.2)
    ex.watch.plan = [Step.parse("do_liquid ladle loc1 pot loc1")]
    ex.inputs.on_world_state(world_at(40, ["has_liquid(pot)"]))
    ex.inputs.on_world_event(m.WorldEvent(kind="fact_removed", object="pot", detail="has_liquid(pot)", revision=41))
    assert ex.world_change(0)
    ex.inputs.on_world_state(world_at(3, [], stamp_ns=100))  # a restarted mocap: later, counting from 1 again
    assert ex._world_to_plan_from().revision == 3
    ex.t = Timeouts(services_s=5.0, step_s=10.0, effect_s=30.0)
    done = threading.Event()
    threading.Thread(target=lambda: (ex._world_to_plan_from(), done.set()), daemon=True).start()
    assert done.wait(5.0), "the next replan waited again for revision 41"


def catching_up(revision: int) -> tuple[m.WorldState, m.WorldState]:
    """Mocap catching up after the robot came to rest at 1000: a state whose frames are still from before
    (990), then one whose frames and robot state are both from after."""
    frames_late = world_at(revision, [], stamp_ns=990)
    frames_late.robot_stamp_ns = 1005
    at_rest = world_at(revision + 1, [], stamp_ns=1010)
    at_rest.robot_stamp_ns = 1005
    return frames_late, at_rest


def catches_up_later(ex: Executive, states: tuple[m.WorldState, ...]) -> None:
    """Mocap's ``states`` reach the executive 0.1 s from now, 0.2 s apart."""
    for i, state in enumerate(states):
        threading.Timer(0.1 + 0.2 * i, ex.inputs.on_world_state, args=(state,)).start()


def stops_then_catches_up(ex: Executive, bus: FakeBus, *states: m.WorldState) -> None:
    """A bridge that stops at once (feedback stamped 1000), then mocap's ``states`` later."""
    def bridge(cmd: m.RobotCommand) -> None:
        if cmd.kind == "stop":
            for status in ("accepted", "succeeded"):
                ex.inputs.on_feedback(feedback(cmd.command_id, status, 1000))
            catches_up_later(ex, states)

    bus.subscribe(m.ROBOT_COMMAND, bridge)


def test_after_a_service_is_back_the_replan_waits_for_a_world_from_after_the_stop() -> None:
    """After an outage the planner's latest world state can be from before it (a router restart in a stress run:
    the replan used a state 25 s old, every move of the ladle infeasible). The replan must wait for the stop's
    feedback and a state whose frames and robot state both come after it."""
    ex, bus = executive()
    mixed = world_at(7, [], stamp_ns=100)
    mixed.robot_stamp_ns = 900  # from before the outage
    ex.inputs.on_world_state(mixed)
    frames_late, at_rest = catching_up(8)  # the first newer than the mixed one, but its frames predate the stop
    stops_then_catches_up(ex, bus, frames_late, at_rest)
    ended = ex._service_lost("bridge", STEP)
    assert isinstance(ended, Replan) and "bridge lost during" in ended.cause
    assert [c.kind for c in bus.of(m.ROBOT_COMMAND)] == ["stop"]
    assert ex._world_to_plan_from().revision == at_rest.revision


def test_a_stop_nobody_answers_does_not_hold_the_replan_past_effect_s() -> None:
    ex, bus = executive()
    ex.t = Timeouts(services_s=5.0, step_s=10.0, effect_s=0.2)
    ex.inputs.on_world_state(world_at(7, []))
    done = threading.Event()
    threading.Thread(target=lambda: (ex._service_lost("bridge", STEP), done.set()), daemon=True).start()
    assert done.wait(5.0), "the replan waited past effect_s for a stop's feedback that never came"
    assert ex._world_to_plan_from().revision == 7


def bridge_state(command_id: str, last: m.RobotFeedback | None) -> m.RobotState:
    state = m.RobotState(base=m.BaseState(1.0, 1.0, 0.0), arm=m.ArmState(), command_id=command_id,
                         last_feedback=last)
    state.header = m.Header(sender="bridge", seq=1, stamp_ns=last.header.stamp_ns if last else 1)
    return state


def test_a_restarted_planner_numbers_its_plans_after_the_dead_planners() -> None:
    """Killed right after step 1 succeeded: the bridge repeats "p0/s0 succeeded" in every state."""
    ex, _ = executive()
    dead = f"{ex.episode_id}/p0/s0"
    ex.inputs.on_robot_state(bridge_state("", feedback(dead, "succeeded", 10)))
    ex.begin_plan()
    assert ex.plan_id == 1 and ex.ids.command(0) != dead
    # the dead planner's repeated success is not the success of this planner's first command
    threading.Timer(0.2, ex.inputs.on_feedback, args=(feedback(ex.ids.command(0), "succeeded", 99),)).start()
    assert ex.await_command(ex.ids.command(0), 0, STEP, ex.inputs.loss_counts()) == 99


def test_plans_are_numbered_from_0_and_on_whatever_the_bridge_ran_before() -> None:
    ex, _ = executive()
    ex.inputs.on_robot_state(bridge_state("other-episode/p7/s1", feedback("other-episode/stop7", "succeeded", 5)))
    ex.begin_plan()
    assert ex.plan_id == 0, "another episode's commands do not count"
    ex.inputs.on_robot_state(bridge_state(ex.ids.command(2), feedback(ex.ids.command(1), "succeeded", 6)))
    ex.begin_plan()
    assert ex.plan_id == 1, "this planner's own plan is counted once"
    ex.inputs.on_robot_state(bridge_state("", feedback(f"{ex.episode_id}/stop4", "succeeded", 7)))
    ex.begin_plan()
    assert ex.plan_id == 5


def test_a_replan_for_a_world_changed_during_a_step_waits_for_a_world_from_after_the_stop() -> None:
    """At --speed 0 mocap's frames trail the bridge by seconds of sim time: planned from the latest state
    after the stop, the next drive started where the robot had been 3 s before it stopped
    (test_ladle_moved_at_full_speed's log)."""
    ex, bus = executive()
    start = world_at(6, [], stamp_ns=50)
    ex.inputs.on_world_state(start)
    ex.watch.planned_at = {o.name: o.pose.position for o in start.objects}
    moved = world_at(7, [], stamp_ns=100)
    pot = next(o for o in moved.objects if o.name == "pot")
    pot.pose = m.Pose(position=(pot.pose.position[0] + 0.3, *pot.pose.position[1:]))
    frames_late, at_rest = catching_up(8)
    for world in (frames_late, at_rest):
        world.objects = moved.objects
    stops_then_catches_up(ex, bus, frames_late, at_rest)
    threading.Timer(0.1, ex.inputs.on_world_state, args=(moved,)).start()
    ended = ex.await_command("c1", 0, STEP, ex.inputs.loss_counts())
    assert isinstance(ended, Replan) and "moved pot" in ended.cause, ended
    assert [c.kind for c in bus.of(m.ROBOT_COMMAND)] == ["stop"]
    assert ex._world_to_plan_from().revision == at_rest.revision


def test_a_replan_for_a_failed_step_waits_for_a_world_from_after_the_failure() -> None:
    ex, _ = executive()
    ex.inputs.on_world_state(world_at(6, [], stamp_ns=100))
    frames_late, at_rest = catching_up(7)

    def fail() -> None:
        ex.inputs.on_feedback(feedback("c1", "failed", 1000))
        catches_up_later(ex, (frames_late, at_rest))

    threading.Timer(0.1, fail).start()
    ended = ex.await_command("c1", 0, STEP, ex.inputs.loss_counts())
    assert isinstance(ended, Replan) and "failed" in ended.cause
    assert ex._world_to_plan_from().revision == at_rest.revision
