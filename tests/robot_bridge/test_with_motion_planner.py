"""The paper's demonstrations: the real motion planner's trajectories executed on the simulated Stretch.

Each step is planned from the simulator's own ground truth (as mocap would report it),
so the bridge and the planner must agree on the Stretch model, grasp points, tool
tips and the execution order of a trajectory for the bowl to end up with soup.
"""

from __future__ import annotations

import pytest

from services.bus import messages as m
from services.motion.primitives import plan_motion
from services.robot_bridge.sim_backend import SimStretch
from services.scene.load import load_scene, scene_to_dict
from tests.robot_bridge.fixtures import REPO, run_until_idle

DEMO1 = ["gofromto idle loc1 ladle loc1", "grip ladle loc1", "move ladle loc1 pot loc1",
         "do_liquid ladle loc1 pot loc1", "move ladle loc1 bowl loc1", "cease_liquid ladle loc1 bowl loc1",
         "ungrip ladle"]
DEMO2 = ["gofromto idle loc1 ladle loc1", "grip ladle loc1", "move ladle loc1 bowl loc1",
         "cease_liquid ladle loc1 bowl loc1", "ungrip ladle"]


def command_for(step: str, index: int, trajectory: m.Trajectory) -> m.RobotCommand:
    """The paper's step as a bridge command (what the planner's executive sends)."""
    tokens = step.split()
    action = tokens[0]
    if action == "grip":
        return m.RobotCommand(command_id=str(index), kind="grip", step=step, trajectory=trajectory,
                              object=tokens[1], grasp_loc=int(tokens[2][3:]))
    if action == "ungrip":
        return m.RobotCommand(command_id=str(index), kind="ungrip", step=step, trajectory=trajectory,
                              object=tokens[1])
    effect: dict[str, str] = {}
    if action.startswith("do_"):
        effect = {"kind": "do", "affordance": action[3:], "receiver": tokens[1], "sender": tokens[3]}
    elif action.startswith("cease_"):
        effect = {"kind": "cease", "affordance": action[6:], "receiver": tokens[3], "sender": tokens[1]}
    return m.RobotCommand(command_id=str(index), kind="trajectory", step=step, trajectory=trajectory,
                          effect=effect)


def world_from_truth(sim: SimStretch, scene_dict: dict) -> m.MotionWorld:
    state = sim.state()
    _, bodies = sim.truth()
    return m.MotionWorld(scene=scene_dict, robot=state.base, arm=state.arm,
                         objects=[m.ObjectState(name=b.name, pose=b.pose) for b in bodies if b.present],
                         held=state.held, held_loc=state.held_loc)


@pytest.mark.parametrize(("scene_name", "plan"), [("soup_demo1", DEMO1), ("soup_demo2", DEMO2)])
def test_paper_demo_fills_the_bowl(scene_name, plan):
    scene = load_scene(REPO / "scenes" / f"{scene_name}.json")
    scene_dict = scene_to_dict(scene)
    sim = SimStretch(scene)
    for index, step in enumerate(plan):
        reply = plan_motion(m.MotionRequest(request_id=str(index), step=step, mode="execute", seed=0,
                                            world=world_from_truth(sim, scene_dict)))
        assert reply.feasible, f"{step}: {reply.reason}"
        [outcome] = run_until_idle(sim, command_for(step, index, reply.trajectory))
        assert outcome.status == "succeeded", f"{step}: {outcome.reason}"
    has = {b.name: b.has for b in sim.truth()[1]}
    assert has["bowl"] == ["liquid"]
    assert has["ladle"] == []
    assert sim.state().held is None
