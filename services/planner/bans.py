"""What a failed step forbids, in each feedback mode's own form.

- The paper's pair (:func:`failing_pair`): ``man_disable(A, B)``, which forbids every
  step between A and B - a failed ``move ladle spoon`` also forbids ``gofromto ladle
  spoon``, an action nobody checked.
- The action mode's ban (:func:`action_ban`): a ``banned_<kind>`` fact naming the action
  kind that failed and its arguments, so it forbids that step and nothing else. One
  generalisation, where the failure says the step's source played no part: a ``gofromto``
  that failed on the way *to* its target (the point is out of the lift's range, no base
  pose reaches it, the arm cannot get to it) fails from anywhere, so every gofromto to that
  target location is banned (``banned_reach``); one that failed leaving (the arm could not
  retract before driving, no base path from where the robot stands) bans that gofromto only.
"""

from __future__ import annotations

from services.kernel.messages import MotionReply
from services.kernel.scene import IDLE
from services.kernel.step import Step
from services.planner.pddl import Ban
from services.planner.sim_state import SimState

DEPARTURE_STAGES = frozenset({"retract", "base_path", "start"})
"""Motion stages of failures that happen where the robot stands, before it goes anywhere."""
DEADLINE_STAGE = "deadline"
"""A checked plan too slow for a seconds deadline (feasibility.py): a gofromto blamed for it was slow from
where it started, so, like a departure failure, only that gofromto is banned."""


def failing_pair(step: Step, sim: SimState) -> tuple[str, str]:
    """The man_disable pair the paper mode adds when ``step`` fails from ``sim``."""
    if step.kind == "gofromto":
        return (IDLE, step.args[2])
    if step.kind == "grip":
        return (IDLE, step.subject)
    if step.kind == "ungrip":
        place = sim.near if sim.near and sim.near != step.subject else IDLE
        return (step.subject, place) if place != IDLE else (IDLE, step.subject)
    return (step.args[0], step.args[2])  # move, do_*, cease_*


def action_ban(step: Step, reply: MotionReply, sim: SimState) -> Ban:
    """The banned_<kind> fact the action mode adds when ``step`` fails from ``sim`` with ``reply``."""
    if step.kind == "gofromto":
        if reply.stage in DEPARTURE_STAGES or reply.stage == DEADLINE_STAGE:
            return ("banned_gofromto", *step.args)
        return ("banned_reach", step.args[2], step.args[3])
    if step.kind == "ungrip":
        return ("banned_ungrip", step.subject, sim.symbolic.tip_at or IDLE)
    return (f"banned_{step.action}", *step.args)  # grip, move, do_a, cease_a: exactly the step


def describe_ban(ban: Ban) -> str:
    """A ban as people read it, e.g. "banned_move(ladle,loc1,spoon,loc1)"."""
    return f"{ban[0]}({','.join(ban[1:])})"
