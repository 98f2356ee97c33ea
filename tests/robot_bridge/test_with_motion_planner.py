"""The paper's demonstrations: the real motion planner's trajectories executed on the simulated Stretch.

Each step is planned from the simulator's own ground truth (as mocap would report it),
so the bridge and the planner must agree on the Stretch model, grasp points, tool
tips and the execution order of a trajectory for the bowl to end up with soup.
"""

from __future__ import annotations

import math

import msgspec
import pytest

from services.kernel import messages as m
from services.kernel.scene import Scene
from services.kernel.scene_loader import load_scene
from services.kernel.step import Step
from services.motion.motion_planner import plan_motion
from services.planner.step_commands import command_for
from services.robot_bridge.sim_backend import SimStretch
from tests.motion.worlds import affordance, box, scene
from tests.robot_bridge.fixtures import REPO, run_until_idle

DEMO1 = ["gofromto idle loc1 ladle loc1", "grip ladle loc1", "move ladle loc1 pot loc1",
         "do_liquid ladle loc1 pot loc1", "move ladle loc1 bowl loc1", "cease_liquid ladle loc1 bowl loc1",
         "ungrip ladle"]
DEMO2 = ["gofromto idle loc1 ladle loc1", "grip ladle loc1", "move ladle loc1 bowl loc1",
         "cease_liquid ladle loc1 bowl loc1", "ungrip ladle"]


def world_from_truth(sim: SimStretch, scene: Scene) -> m.MotionWorld:
    state = sim.state()
    _, bodies = sim.truth()
    return m.MotionWorld(scene=scene, robot=state.base, arm=state.arm,
                         objects=[m.ObjectState(name=b.name, pose=b.pose) for b in bodies if b.present],
                         held=state.held, held_loc=state.held_loc)


@pytest.mark.parametrize(("scene_name", "plan"), [("soup_demo1", DEMO1), ("soup_demo2", DEMO2)])
def test_paper_demo_fills_the_bowl(scene_name, plan):
    scene = load_scene(REPO / "scenes" / f"{scene_name}.json")
    sim = SimStretch(scene)
    for index, step in enumerate(map(Step.parse, plan)):
        reply = plan_motion(m.MotionRequest(request_id=str(index), step=step, mode="execute", seed=0,
                                            world=world_from_truth(sim, scene)))
        assert reply.feasible, f"{step}: {reply.reason}"
        # the command the planner's executive sends for it
        [outcome] = run_until_idle(sim, command_for(step, reply.trajectory, str(index)))
        assert outcome.status == "succeeded", f"{step}: {outcome.reason}"
    has = {b.name: b.has for b in sim.truth()[1]}
    assert has["bowl"] == ["liquid"]
    assert has["ladle"] == []
    assert sim.state().held is None


def test_the_robot_turns_away_from_a_cabinet_the_long_way_and_the_simulator_sees_no_contact():
    """Beside a cabinet taller than the lift, the arm pointing past it: turning the short way to drive off
    sweeps the arm through the cabinet, so the planner sends the long way round as waypoints where the
    base stands (services/motion/drive.py:drive_route). The simulator's contact judge (the robot's URDF
    links against the world) passes that turn, and stops the same trajectory turned the short way."""
    objects = [box("cabinet", 2.24, 1.084, (0.3, 0.3, 1.2)), box("table", 3.4, 1.5, (0.4, 0.6, 0.6)),
               box("cup", 3.28, 1.5, (0.06, 0.06, 0.1), z=0.6, affordances=[affordance()], mass=0.1)]
    kitchen = scene(objects, robot=(2.0, 1.5, math.radians(-10)))
    step = Step.parse("gofromto idle loc1 cup loc1")

    def planned(sim: SimStretch) -> m.MotionReply:
        reply = plan_motion(m.MotionRequest(request_id="0", step=step, mode="execute", seed=0,
                                            world=world_from_truth(sim, kitchen)))
        assert reply.feasible, reply.reason
        return reply

    sim = SimStretch(kitchen)
    reply = planned(sim)
    base = reply.trajectory.base
    in_place = [w for w in base[1:] if math.hypot(w[0] - base[0][0], w[1] - base[0][1]) < 1e-6]
    assert len(in_place) >= 2, f"no turn the long way round in {base}"
    [outcome] = run_until_idle(sim, command_for(step, reply.trajectory, "0"))
    assert outcome.status == "succeeded", outcome.reason
    assert sim.collisions() == []

    short_way = msgspec.structs.replace(reply.trajectory, base=[base[0], *base[1 + len(in_place):]])
    sim = SimStretch(kitchen)
    [outcome] = run_until_idle(sim, command_for(step, short_way, "1"))
    assert outcome.status == "failed" and "cabinet" in outcome.reason, outcome.reason
