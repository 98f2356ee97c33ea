"""What a plan step means to the rest of the system: its objects, its robot command, its expected effect.

Pure functions over the paper's step strings ("move ladle loc1 pot loc1"), shared
by the executive and the replay verifier so both turn a step into the same
command.
"""

from __future__ import annotations

from services.bus import messages as m
from services.planner.symbolic_state import loc_index
from services.scene.load import IDLE


def step_objects(step: str) -> set[str]:
    """The scene objects a step names (the pseudo-object idle is not one)."""
    _, *args = step.split()
    return {a for a in args if not a.startswith("loc") and a != IDLE}


def command_for(step: str, trajectory: m.Trajectory, command_id: str) -> m.RobotCommand:
    """The robot command that executes ``step`` along ``trajectory``."""
    name, *args = step.split()
    if name == "grip":
        return m.RobotCommand(command_id=command_id, kind="grip", step=step, trajectory=trajectory,
                              object=args[0], grasp_loc=loc_index(args[1]))
    if name == "ungrip":
        return m.RobotCommand(command_id=command_id, kind="ungrip", step=step, trajectory=trajectory,
                              object=args[0])
    effect: dict[str, str] = {}
    obj = args[2] if len(args) == 4 else ""
    if name.startswith("do_"):
        effect = {"kind": "do", "affordance": name[len("do_"):], "receiver": args[0], "sender": args[2]}
    elif name.startswith("cease_"):
        effect = {"kind": "cease", "affordance": name[len("cease_"):], "sender": args[0], "receiver": args[2]}
    return m.RobotCommand(command_id=command_id, kind="trajectory", step=step, trajectory=trajectory,
                          object=obj, effect=effect)


def expected_after(step: str, world: m.WorldState) -> str:
    """Why the world does not show the step's effect ("" when it does).

    The executive checks this after the bridge reports success, so a step that
    "succeeded" without its effect (the grip closed on nothing, the tool was not in
    the soup) leads to a replan instead of a silently wrong plan.
    """
    name, *args = step.split()
    facts = set(world.facts)
    if name == "grip" and world.held != args[0]:
        return f"{args[0]} is not held after grip"
    if name == "ungrip" and world.held is not None:
        return f"{world.held} is still held after ungrip"
    if name.startswith("do_"):
        fact = f"has_{name[len('do_'):]}({args[0]})"
        if fact not in facts:
            return f"{fact} not observed after {name}"
    if name.startswith("cease_"):
        fact = f"has_{name[len('cease_'):]}({args[2]})"
        if fact not in facts:
            return f"{fact} not observed after {name}"
    return ""
