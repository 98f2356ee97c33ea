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
- Pushing (:func:`unreachable_fact`): in a scene with a push tool, a step that fails because
  no base pose reaches a pushable object (stage ``base_pose``) does not ban the step; it
  tells the planner the object is ``unreachable``, so the next plan either uses something
  else or pushes the object within reach first. The object is unreachable where it is now,
  so the fact holds from the start of the plan. A reach or grip of an object that failed after the
  plan pushed it is banned as ``banned_reach_pushed``/``banned_grip_pushed``: it failed where the push
  leaves the object, not where it lies now (services/planner/pddl.py says how the two apply).
"""

from __future__ import annotations

from services.kernel.messages import MotionReply
from services.kernel.push import is_pushable, push_tools
from services.kernel.scene import IDLE, Scene
from services.kernel.scene_loader import derive_can_carry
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


def action_ban(step: Step, reply: MotionReply, sim: SimState, pushed: frozenset[str] = frozenset()) -> Ban:
    """The banned_<kind> fact the action mode adds when ``step`` fails from ``sim`` with ``reply``; ``pushed``:
    the objects the plan pushed before the step (a reach or grip of one of them failed where the push left it)."""
    if step.kind == "gofromto":
        if reply.stage in DEPARTURE_STAGES or reply.stage == DEADLINE_STAGE:
            return ("banned_gofromto", *step.args)
        return ("banned_reach_pushed" if step.args[2] in pushed else "banned_reach", step.args[2], step.args[3])
    if step.kind == "grip" and step.subject in pushed:
        return ("banned_grip_pushed", *step.args)
    if step.kind == "ungrip":
        return ("banned_ungrip", step.subject, sim.symbolic.tip_at or IDLE)
    return (f"banned_{step.action}", *step.args)  # grip, move, do_a, cease_a: exactly the step


def describe_ban(ban: Ban) -> str:
    """A ban as people read it, e.g. "banned_move(ladle,loc1,spoon,loc1)"."""
    return f"{ban[0]}({','.join(ban[1:])})"


REACH_STEPS = frozenset({"gofromto", "grip", "move"})
"""Step kinds whose base_pose failure means the robot cannot get to their target object."""


def unreachable_fact(step: Step, reply: MotionReply, scene: Scene, plan: list[Step], failed: int) -> Ban | None:
    """("unreachable", OBJ) when ``step`` failed for want of a base pose reaching a pushable OBJ, else None.

    Not when the plan already pushed OBJ before the step (the push promised a reach it did not
    give: the ordinary ban applies) or when the scene has no push tool.
    """
    if reply.stage != "base_pose" or step.kind not in REACH_STEPS or not push_tools(scene):
        return None
    obj = step.subject if step.kind == "grip" else step.target
    if obj is None or obj == IDLE or any(s.pushes(obj) for s in plan[:failed]):
        return None
    try:
        spec = scene.object(obj)
    except KeyError:
        return None
    if not is_pushable(spec, bool(derive_can_carry(scene).get(obj))):
        return None
    return ("unreachable", obj)
