"""A PlanMsg from a feasibility result: what the planner service publishes on tamp/plan.

The message carries the inputs it was computed from (initial facts, PDDL text)
so replay can check that the same inputs give the same plan.
"""

from __future__ import annotations

from services.kernel.messages import PlanMsg, StepMotion
from services.planner.feasibility import FeasibilityResult
from services.planner.symbolic_state import SymbolicState


def plan_message(result: FeasibilityResult, *, episode_id: str, plan_id: int, state: SymbolicState,
                 cause: str = "initial", world_revision: int = 0) -> PlanMsg:
    """The PlanMsg of a feasibility-loop result planned from ``state``."""
    return PlanMsg(
        episode_id=episode_id,
        plan_id=plan_id,
        status=result.status,
        cost=result.cost,
        steps=list(result.plan),
        cause=cause,
        reason=result.reason,
        iterations=list(result.iterations),
        motions=[StepMotion(step=r.step, trajectory=r.trajectory) for r in result.motions],
        initial_facts=state.facts(),
        world_revision=world_revision,
        domain_pddl=result.domain,
        problem_pddl=result.problem,
    )
