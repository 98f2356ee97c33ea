"""What a plan step means to the robot: its command, and the effect the world must then show.

Shared by the executive (which sends the command and checks the effect) and the
replay verifier (which recomputes the command from the logged motion reply), so both
turn a step into the same command.
"""

from __future__ import annotations

from services.kernel import messages as m
from services.kernel.step import Step, loc_index


def command_for(step: Step, trajectory: m.Trajectory, command_id: str) -> m.RobotCommand:
    """The robot command that executes ``step`` along ``trajectory``."""
    if step.kind == "grip":
        return m.RobotCommand(command_id=command_id, kind="grip", step=step, trajectory=trajectory,
                              object=step.subject, grasp_loc=loc_index(step.args[1]))
    if step.kind == "ungrip":
        return m.RobotCommand(command_id=command_id, kind="ungrip", step=step, trajectory=trajectory,
                              object=step.subject)
    effect: dict[str, str] = {}
    if step.kind in ("do", "cease"):
        effect = {"kind": step.kind, "affordance": step.affordance, "receiver": step.receiver or "",
                  "sender": step.sender or ""}
    return m.RobotCommand(command_id=command_id, kind="trajectory", step=step, trajectory=trajectory,
                          object=step.target or "", effect=effect)


def expected_after(step: Step, world: m.WorldState) -> str:
    """Why the world does not show the step's effect ("" when it does).

    The executive checks this after the bridge reports success, so a step that
    "succeeded" without its effect (the grip closed on nothing, the tool was not in
    the soup) leads to a replan instead of a silently wrong plan.
    """
    if step.kind == "grip" and world.held != step.subject:
        return f"{step.subject} is not held after grip"
    if step.kind == "ungrip" and world.held is not None:
        return f"{world.held} is still held after ungrip"
    if step.kind in ("do", "cease"):
        fact = f"has_{step.affordance}({step.receiver})"
        if fact not in world.facts:
            return f"{fact} not observed after {step.action}"
    return ""
