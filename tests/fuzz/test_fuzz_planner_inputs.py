"""Issue 8, the planner's bus inputs: any decodable WorldState ends the episode with a status.

The executive plans from the world state mocap publishes. One naming an object or location the
planner's scene does not have (a mocap started on another scene, a bad publisher) made invalid
PDDL; the SolverError killed the episode thread, so no terminal status was ever published and
`tamp up` waited for its timeout. Now every episode ends with succeeded/failed/infeasible.
The motion service is absent here (FakeBus, short timeouts): episodes that get as far as a
motion check end "failed: no motion reply", which is a status too.
"""

from __future__ import annotations

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.planner.executive import Executive, Timeouts
from services.planner.symbolic_planner import Planner
from tests.fakebus import FakeBus
from tests.fuzz.guard import no_hang
from tests.tiers import examples

SCENE = load_scene(Path(__file__).resolve().parents[2] / "scenes" / "soup_demo1.json")
NAMES = sorted(o.name for o in SCENE.objects)
PLANNER = Planner()
TIMEOUTS = Timeouts(services_s=0.1, world_s=0.5, motion_s=0.05, motion_resend_s=0.05, step_s=0.05, effect_s=0.05)
TERMINAL = {"succeeded", "failed", "infeasible"}

objects = st.sampled_from([*NAMES, "ghost", "idle", "Ladle", ""])
locations = st.sampled_from(["loc1", "loc2", "loc0", "loc-1", "loc99", "locX", "idle"])
facts = st.lists(st.one_of(
    st.builds(lambda o, loc: f"robot_at({o},{loc})", objects, locations),
    st.builds(lambda a, o: f"has_{a}({o})", st.sampled_from(["liquid", "x", ""]), objects),
    st.builds(lambda a, b: f"inside({a},{b})", objects, objects),
    st.text(max_size=20),
), max_size=6)


def world_state(facts_: list[str], held: str | None, held_loc: int | None) -> m.WorldState:
    return m.WorldState(revision=1, robot=m.BaseState(0.5, 0.5, 0.0), arm=m.ArmState(),
                        objects=[m.ObjectState(name=o.name, pose=m.Pose(position=tuple(o.pose.position)))
                                 for o in SCENE.objects],
                        facts=facts_, held=held, held_loc=held_loc)


def _run_episode(world: m.WorldState) -> tuple[str, str]:
    bus = FakeBus("planner")
    executive = Executive(bus, SCENE, planner=PLANNER, timeouts=TIMEOUTS)
    executive.inputs.on_world_state(world)
    with no_hang(60.0, f"an episode from facts {world.facts}, held {world.held}/{world.held_loc}"):
        end = executive.run()
    statuses = bus.of(m.EPISODE_STATUS)
    assert statuses and statuses[-1].state in TERMINAL, [s.state for s in statuses]
    assert statuses[-1].state == end.state and end.reason
    return end.state, end.reason


def test_unknown_held_object_ends_the_episode_with_a_reason():
    """Regression: this world state killed the episode thread with a SolverError (invalid PDDL)."""
    state, reason = _run_episode(world_state(["robot_at(ladle,loc1)"], "ghost", 1))
    assert state == "failed" and "planner error" in reason, reason


@settings(max_examples=examples(25), deadline=None, suppress_health_check=[HealthCheck.too_slow])  # Fast Downward runs
@given(facts_=facts, real=st.booleans(), held=st.one_of(st.none(), objects),
       held_loc=st.one_of(st.none(), st.integers(-2, 9)))
def test_any_world_state_ends_the_episode_with_a_status(facts_, real, held, held_loc):
    # with demo 1's real initial fact the goal is reachable, so planning goes on to the motion checks
    _run_episode(world_state(["has_liquid(pot)", *facts_] if real else facts_, held, held_loc))
